name: a
track: ims
laps: 1
vmax_kph: 200
opponents:
  - {s0: 50, speed_scale: 0.9, length: 4.9}
plant:
  tyre_peak_scale: 0.95
