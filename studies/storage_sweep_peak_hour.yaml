# yaml-language-server: $schema=./schema.json
name: storage_sweep_peak_hour
description: >
  The storage_sweep on the Beijing Yizhuang line of line_peak_hour (20
  trains, 7 diode substations of 825 V, a 750 V line): one wayside storage
  at 3 positions (at the substation at 8254 m, midway between it and the
  next at 10160 m, midway in the longest gap, 15757-20108 m, at 17932 m) x 3
  sizes, and without one. It charges above 840 V (between the 825 V EMF and
  the trains' 862.5 V squeezing start) and discharges below 780 V along a
  0.01 ohm droop line, 95 % efficient each way, SOC in [0.1, 0.9], taper
  0.12. Sizes assumed: 10 MJ / 1 MW, 40 MJ / 2 MW, 160 MJ / 4 MW. The SOC
  left below its start is priced into J at the discharge efficiency.
base: base/yizhuang_line.yaml
open_data:
  track: ../data/ttobench/tracks/CN_Songjiazhuang_Yizhuang.json
  train: ../data/ttobench/trains/CN_Beijing_Subway.json
trains: []

sweep:
  zip:
    feeding.storages:
      - []
      - [{position_m: 8254.0, capacity_MJ: 10.0, max_power_W: 1.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 8254.0, capacity_MJ: 40.0, max_power_W: 2.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 8254.0, capacity_MJ: 160.0, max_power_W: 4.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 10160.0, capacity_MJ: 10.0, max_power_W: 1.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 10160.0, capacity_MJ: 40.0, max_power_W: 2.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 10160.0, capacity_MJ: 160.0, max_power_W: 4.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 17932.0, capacity_MJ: 10.0, max_power_W: 1.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 17932.0, capacity_MJ: 40.0, max_power_W: 2.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
      - [{position_m: 17932.0, capacity_MJ: 160.0, max_power_W: 4.0e+6, charge_above_V: 840.0, discharge_below_V: 780.0, droop_ohm: 0.01, soc_min: 0.1, soc_max: 0.9, initial_soc: 0.5, taper_soc: 0.12}]
