# ars-tune result (docs/tune.md): the tuned knobs of scenario 'mppi_road' as a params overlay.
# Run with:  ars-sim run mppi_road --params THIS_FILE
# (its kind, params_overlay, is no scenario kind: ars-sim run refuses the file alone)
#
# job: tests/tune/mppi_road_poor.yaml; seeds: 0 2; lap figure: last
# algorithm: bobyqa; status: max_evaluations; evaluations: 16 of at most 16 (0 non-finite); best: evaluation 13
# objective: lap_time 1, track_limit_violation 30, collision 100, cte_rms 0, cte_max 5, steer_rate_rms 0, no_finish 1000
#
#          eval         cost  lap_time_s violations collisions  cte_rms_m  cte_max_m steer_rate_rms not_finished
#   before    1      1364.89         200          2          0      3.137      20.98       0.287061            1
#   after    13      103.565     101.332          0          0     0.1292     0.4466       0.184764            0
#
#   knob                       initial              tuned                min                max
#   mppi_w_rate_steer        0.1                  1.265                0.02               5
#   mppi_lambda              10                   12.3396893           2                  40
#   mppi_w_cte               20                   32.5346602           5                  60
name: mppi_road
kind: params_overlay
description: "ars-tune: cost 1364.89 -> 103.565 in 16 evaluations (bobyqa, max_evaluations)"
params:
  mppi_w_rate_steer: 1.2650000000000001
  mppi_lambda: 12.339689302659025
  mppi_w_cte: 32.534660219835622
