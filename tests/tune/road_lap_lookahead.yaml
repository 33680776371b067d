# ars-tune's demonstration (docs/tune.md): pure pursuit's look-ahead on the road course
# (road_lap: two laps on the centreline at up to 195 km/h), from a deliberately poor start
# (look-ahead 15 m + 0.9 s x v leaves the track in the first lap). road_lap drives on ground
# truth with no opponents, so one seed is enough: every seed runs the same.
#   ars-tune tests/tune/road_lap_lookahead.yaml --out out/road_lap_tuned.yaml
#   ars-sim run road_lap --params out/road_lap_tuned.yaml
scenario: road_lap
seeds: [0]
algorithm: bobyqa
max_evaluations: 30
lap: best
objective: {lap_time: 1.0, track_limit_violation: 30.0, collision: 100.0, cte_rms: 0.0, cte_max: 5.0, no_finish: 1000.0}
parameters:
  pp_lookahead_gain: {min: 0.05, max: 1.2, initial: 0.9}
  pp_lookahead_min: {min: 2.0, max: 20.0, initial: 15.0}
