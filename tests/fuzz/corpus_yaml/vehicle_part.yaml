mass: 787
lf: 1.72
tyre_lat_front:
  B: 17.2
  C: 1.67
steering:
  ratio: 15
powertrain:
  gear_ratios: [2.9, 1.9, 1.4, 1.1, 0.96, 0.89]
