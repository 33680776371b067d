# ars-tune from a deliberately poor start on the dynamic MPPI (issue 14; docs/mppi.md): the
# steering-rate weight at 0.1 s^2/rad^2, where the plan steers bang-bang on the steering's
# 0.6 rad/s rate limit (seed 0 leaves the track after 21 s, seed 2 spins and runs out of time),
# with the temperature and the line weight. About 1 min an evaluation on 2 cores:
#   ars-tune tests/tune/mppi_road_poor.yaml --out out/mppi_road_tuned.yaml --threads 2
scenario: mppi_road
seeds: [0, 2]
algorithm: bobyqa
max_evaluations: 16
lap: last
objective: {lap_time: 1.0, track_limit_violation: 30.0, collision: 100.0, cte_rms: 0.0, cte_max: 5.0, no_finish: 1000.0}
parameters:
  mppi_w_rate_steer: {min: 0.02, max: 5.0, initial: 0.1}
  mppi_lambda: {min: 2.0, max: 40.0, initial: 10.0}
  mppi_w_cte: {min: 5.0, max: 60.0, initial: 20.0}
