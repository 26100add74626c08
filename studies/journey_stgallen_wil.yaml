# yaml-language-server: $schema=./schema.json
name: journey_stgallen_wil
description: >
  TTOBench's journey on St. Gallen - Wil (data/ttobench/journeys), run by the
  KISS of TTOBench's train library: a stop at 15 km, two passing points with
  windows of time (held by the optimiser) and of speed (checked). The feeding
  is assumed (studies/base/open_data_dc.yaml), a substation every 3.7 km.
  The journey's window at 20 km, 1200-1250 s, cannot be kept on this track:
  the 9.56 km from there to Wil take at least 345 s at the speed limits, and
  it arrives by 1450 s (`validate` says so). The study moves that window to
  1040-1080 s, which the limits allow, and keeps every other value of the file.
base: base/open_data_dc.yaml
open_data:
  journey: ../data/ttobench/journeys/CH_StGallen_Wil_Journey_01.json
  train: ../data/ttobench/trains/CH_Stadler_KISS_SBB.json
feeding:
  substations:
    - {position_m: 0.0, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 3694.5, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 7389.0, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 11083.5, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 14778.0, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 18472.6, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 22167.1, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 25861.6, emf_V: 1650.0, resistance_ohm: 0.02}
    - {position_m: 29556.1, emf_V: 1650.0, resistance_ohm: 0.02}
trains:   # amends the journey's train, named by its id
  - name: CH_StGallen_Wil_Journey_01
    passing_points:
      - {position_m: 12500.0, earliest_s: 480.0, latest_s: 540.0, min_speed_kmh: 10.0}
      - {position_m: 20000.0, earliest_s: 1040.0, latest_s: 1080.0}
numerics: {time_step_s: 0.5}
optimizer: {control_interval_s: 2.0, max_iterations: 20000}
