# A scenario file to copy and edit: run it with `ars-sim run examples/scenarios/ims_follow.yaml`.
# Every key of ars::sim::Scenario may appear; absent keys keep their defaults, unknown keys are
# reported with their line.
name: ims_follow
description: Two laps of IMS behind a slower car on a parallel line
track: ims            # embedded name (ims, lvms, road) or a racetrack-database CSV path
vehicle: av24         # preset name or a YAML vehicle file (see ars::io::save_vehicle_params)
laps: 2
vmax_kph: 205         # race-control speed cap
start_speed_kph: 120
mu: 0.6               # friction ratio the speed profile plans with (rear tyre peak 0.77)
seed: 3
dt: 0.001             # physics step [s]
control_rate_hz: 100
actuation_latency: 0.01
opponents:
  - {name: car2, s0: 250, lateral_offset: 4.5, speed_scale: 0.85}
