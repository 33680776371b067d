# ars-tune on the dynamic MPPI (issue 14; docs/mppi.md): the line weight, the temperature and
# the pedal noise over seeds 0 and 1 of mppi_road (seed 1 spins with the defaults). About 2 min
# an evaluation on 2 cores:
#   ars-tune tests/tune/mppi_road.yaml --out out/mppi_road_tuned.yaml --threads 2
scenario: mppi_road
seeds: [0, 1]
algorithm: bobyqa
max_evaluations: 10
lap: last
objective: {lap_time: 1.0, track_limit_violation: 30.0, collision: 100.0, cte_rms: 0.0, cte_max: 5.0, no_finish: 1000.0}
parameters:
  mppi_w_cte: {min: 5.0, max: 60.0, initial: 20.0}
  mppi_lambda: {min: 2.0, max: 50.0, initial: 10.0}
  mppi_sigma_pedal: {min: 0.05, max: 0.4, initial: 0.2}
