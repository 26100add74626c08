# yaml-language-server: $schema=../schema.json
# The feeding network assumed for TTOBench's mainline tracks, which give none
# (studies/open_data_library.yaml): a 1500 V DC line, as the Dutch network
# the VIRM runs on. Every value is an assumption, documented here; the
# substations' positions are the generator's (pipeline/tools/open_data_library.py).
feeding:
  # Heavy catenary and the running rails of both tracks tied: 0.02 ohm/km loop.
  line_resistance_ohm_per_m: 2.0e-5
  # EN 50163, 1500 V systems: lowest non-permanent voltage U_min1 = 1000 V.
  min_voltage_V: 1000.0
  # A 12-pulse diode rectifier substation, 1650 V at no load (1.1 x 1500 V)
  # behind 0.02 ohm; placed every 4 km or less by the generator.
  substations:
    - {position_m: 0.0, emf_V: 1650.0, resistance_ohm: 0.02}

train_defaults:
  base_voltage_V: 1500.0
  passenger_load_kg_per_car: 0.0   # TTOBench's mass is the train as it runs
  aux_power_W: 100000.0            # assumed: heating, ventilation, lights
