# yaml-language-server: $schema=./schema.json
name: dwell_free
description: >
  A dwell chosen with the run curves (pipeline.optimize.timetable): train 2
  stops half-way, at 1090 m, arriving there 100 s after it departs and at
  the far end 220 s after; how long it stands there is free in [10, 40] s,
  the run after the stop taking what the dwell leaves. Train 1 runs the
  paper's 130 s the other way. Searched from three starting dwells
  (docs/model.md sec. 7).
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 20.0, run_time_s: 220.0,
     stops: [{position_m: 1090.0, run_time_s: 100.0, dwell_s: {min_s: 10.0, max_s: 40.0, start_s: 10.0}}]}

optimizer:
  method: lbfgsb

sweep:
  grid:
    trains[1].stops[0].dwell_s.start_s: [10.0, 25.0, 40.0]
