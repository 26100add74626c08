# yaml-language-server: $schema=./schema.json
name: calibration
description: >
  Fit the passenger load (the unknown of docs/model.md sec. 6) and one value of
  the paper's missing Figure 2 by least squares on the optimal energies of
  the paper's three cases (t_s = 90, 65, 40 s); the sensitivity of every
  candidate value is tabled first, and each case is then predicted from a
  fit on the other two (leave-one-out).
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 90.0}

optimizer:
  method: lbfgsb

# Ranges are physical; steps are large, to move J well beyond the
# optimiser's ~0.15 % scatter where a parameter matters at all.
calibration:
  parameters:
    # empty cars to ~250 % of 160 people at 55 kg
    - {path: "trains[*].passenger_load_kg_per_car", lower: 0.0, upper: 22000.0, step: 2000.0}
    # gear 0.97-0.985 x motor 0.88-0.95 x inverter 0.95-0.98 (0.856 assumed
    # before this fit, which gave 0.917)
    - {path: "trains[*].eta_braking", lower: 0.80, upper: 0.92, step: 0.04}
  fit:
    - {set: {"trains[1].departure_s": 90.0}, target_energy_MJ: 244.1}
    - {set: {"trains[1].departure_s": 65.0}, target_energy_MJ: 280.4}
    - {set: {"trains[1].departure_s": 40.0}, target_energy_MJ: 329.1}
  candidates:
    # the electric brake's constant-force corner at 1500 V; 70 km/h assumed
    - {path: "trains[*].electric_brake.constant_force_until_kmh", lower: 50.0, upper: 90.0, step: 10.0}
    # the squeezing band, 1750 -> 1850 V assumed, each end moved alone
    - {path: "trains[*].squeeze_start_V", lower: 1650.0, upper: 1800.0, step: 50.0}
    - {path: "trains[*].squeeze_end_V", lower: 1800.0, upper: 1900.0, step: 50.0}
    # anywhere on the line; x = 0 assumed (the text's cheap power near train 1's start)
    - {path: "feeding.substations[0].position_m", lower: 0.0, upper: 2180.0, step: 400.0}
