# yaml-language-server: $schema=./schema.json
name: storage_joint
description: >
  The storages of storage_sweep (the t_s = 65 s paper case; 3 positions x 3
  sizes), each run twice: on its voltage law (control: rule), and with a
  schedule of charge and discharge commands on top of that law, one each
  per time step, optimised jointly with the trains' controls (control:
  optimised, docs/model.md sec. 2). Each command raises its path from what the
  law asks towards the storage's power limit; the scheduled part fades
  over 50 V as the line falls to discharge_below_V (1450 V) or rises to
  the substation's EMF (1500 V). The optimised run starts from the rule's
  optimum with the commands at 0, where it is that optimum exactly, so its
  J is that optimum's or below (pipeline.optimize.joint; the summary's
  rule_storage_energy_MJ is the first stage's J). What the run leaves the
  storage holding less than at the start is priced into J at the discharge
  efficiency, as in storage_sweep.
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 65.0}

optimizer:
  max_iterations: 3000

# The control axis after the storages: axes apply in this order, and the
# storages axis sets the whole list.
sweep:
  grid:
    feeding.storages:
      - [{position_m: 0.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 0.0, capacity_MJ: 40.0, max_power_W: 4.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 0.0, capacity_MJ: 160.0, max_power_W: 8.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 1090.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 1090.0, capacity_MJ: 40.0, max_power_W: 4.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 1090.0, capacity_MJ: 160.0, max_power_W: 8.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 2180.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 2180.0, capacity_MJ: 40.0, max_power_W: 4.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 2180.0, capacity_MJ: 160.0, max_power_W: 8.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
    feeding.storages[0].control: [rule, optimised]
