# yaml-language-server: $schema=./schema.json
name: phase_sweep
description: >
  Train 2's departure swept over 0..130 s in 1 s steps: when should the
  second train leave so that the pair draws the least energy? A coarser time
  step and control interval than paper_cases keep 131 optimisations cheap.
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 0.0}

numerics:
  time_step_s: 0.2
optimizer:
  method: lbfgsb
  control_interval_s: 2.0
  max_iterations: 400

sweep:
  grid:
    trains[1].departure_s: {start: 0.0, stop: 130.0, step: 1.0}
  # Each departure starts from the optimum of the one before (chains of 16).
  warm_start: trains[1].departure_s
