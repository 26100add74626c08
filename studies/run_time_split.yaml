# yaml-language-server: $schema=./schema.json
name: run_time_split
description: >
  A journey's running time split between its two sections with the run
  curves (pipeline.optimize.timetable): train 2 stops half-way, at 1090 m,
  for 20 s, and arrives at the far end 240 s after it departs; how much of
  its 220 s of running the first section takes is free in [90, 130] s, the
  second taking the rest. Train 1 runs the paper's 130 s the other way.
  Searched from three starting splits (docs/model.md sec. 7).
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 20.0, run_time_s: 240.0,
     stops: [{position_m: 1090.0, run_time_s: {min_s: 90.0, max_s: 130.0, start_s: 110.0}, dwell_s: 20.0}]}

optimizer:
  method: lbfgsb

sweep:
  grid:
    trains[1].stops[0].run_time_s.start_s: [90.0, 110.0, 130.0]
