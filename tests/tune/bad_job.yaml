# A tune file with a misspelt key: ars-tune refuses it, naming the file, the key and its line.
scenario: road_lap
algoritm: bobyqa
parameters:
  pp_lookahead_gain: {min: 0.05, max: 1.2, initial: 0.9}
