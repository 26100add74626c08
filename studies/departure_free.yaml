# yaml-language-server: $schema=./schema.json
name: departure_free
description: >
  The phase sweep's question answered by the optimiser: train 2's departure
  free in [0, 130] s, chosen with both trains' run curves
  (pipeline.optimize.timetable), from three starts, at paper grade (dt
  0.1 s, 1 s controls, the default budget). Set beside the phase sweep at the
  same grade (docs/model.md sec. 7): the same offset within its 1 s grid, at
  no more energy.
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0,
     departure_s: {earliest_s: 0.0, latest_s: 130.0, start_s: 20.0}}

optimizer:
  method: lbfgsb

sweep:
  grid:
    trains[1].departure_s.start_s: [20.0, 65.0, 120.0]
