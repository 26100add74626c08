# yaml-language-server: $schema=./schema.json
name: reversible_substation
description: >
  The t_s = 65 s paper case, where a third of the regeneration is squeezed
  away, with the substation made reversible: an inverter beside its diode
  returns the line's surplus to the grid above a start voltage (docs/model.md
  sec. 2), credited to J in full. Off, then on at three start voltages, all
  below the trains' squeezing start (1750 V). The inverter's figures are
  assumed (a 2 MW, 95 % inverter with a stiff droop).
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 65.0}

optimizer:
  max_iterations: 3000

sweep:
  zip:
    feeding.substations[0].inverter:
      - null
      - {start_V: 1600.0, droop_ohm: 0.02, efficiency: 0.95, max_power_W: 2.0e+6, credit: 1.0}
      - {start_V: 1650.0, droop_ohm: 0.02, efficiency: 0.95, max_power_W: 2.0e+6, credit: 1.0}
      - {start_V: 1700.0, droop_ohm: 0.02, efficiency: 0.95, max_power_W: 2.0e+6, credit: 1.0}
