# yaml-language-server: $schema=./schema.json
name: storage_sweep
description: >
  The t_s = 65 s paper case, where about 88 MJ of regeneration is squeezed
  away, with one wayside storage (docs/model.md sec. 2) at 3 positions (at the
  substation, mid-line, at the far terminal) x 3 sizes, and without one.
  The storage charges above 1600 V (between the 1500 V EMF and the trains'
  1750 V squeezing start) and discharges below 1450 V, each along a 0.02 ohm
  droop line up to its power limit, 95 % efficient each way, its SOC kept in
  [0.1, 0.9] by a taper over the last 0.12. Sizes assumed, energy and power
  scaled together: 10 MJ / 2 MW (a supercapacitor bank), 40 MJ / 4 MW and
  160 MJ / 8 MW (about one train's braking from 100 km/h). What the run
  leaves the storage holding less than at the start is priced into J at the
  discharge efficiency (pipeline.model.energy.storage_end_price_MJ).
base: base/ko_miyatake_2006.yaml

trains:
  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 65.0}

optimizer:
  max_iterations: 3000

sweep:
  zip:
    feeding.storages:
      - []
      - [{position_m: 0.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 0.0, capacity_MJ: 40.0, max_power_W: 4.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 0.0, capacity_MJ: 160.0, max_power_W: 8.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 1090.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 1090.0, capacity_MJ: 40.0, max_power_W: 4.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 1090.0, capacity_MJ: 160.0, max_power_W: 8.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 2180.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 2180.0, capacity_MJ: 40.0, max_power_W: 4.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 2180.0, capacity_MJ: 160.0, max_power_W: 8.0e+6, charge_above_V: 1600.0, discharge_below_V: 1450.0, droop_ohm: 0.02, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
