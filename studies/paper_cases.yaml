# yaml-language-server: $schema=./schema.json
name: paper_cases
description: >
  The paper's three two-train cases (Ko & Miyatake 2006, sec. 4): train 1
  leaves x = 0 at t = 0, train 2 leaves x = 2180 m at t_s = 90, 65, 40 s;
  both run 2180 m in 130 s. Paper's optimal energies: 244.1, 280.4,
  329.1 MJ. Each case is optimised by every method.
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 90.0}

optimizer:
  max_iterations: 3000   # L-BFGS-B needs up to ~1300 here; Algorithm III always uses all

sweep:
  grid:
    trains[1].departure_s: [90.0, 65.0, 40.0]
    optimizer.method: [algorithm3, exact_cg, lbfgsb]

reference:
  source: Ko & Miyatake (2006), sec. 4, optimal energies
  parameter: trains[1].departure_s
  energy_MJ: {90.0: 244.1, 65.0: 280.4, 40.0: 329.1}
