# One train on a stiff supply: the classic single-train problem. The
# substation sits under the whole line (no line resistance, 1 micro-ohm
# inside), so the pantograph always sees ~1500 V; nothing absorbs
# regeneration, so braking costs nothing and earns nothing.
base: ../../studies/base/ko_miyatake_2006.yaml
feeding:
  line_resistance_ohm_per_m: 0.0
  substations:
    - {position_m: 0.0, emf_V: 1500.0, resistance_ohm: 1.0e-6}
# Pinned to the values its Algorithm III xfail (test_optimize.py) was
# measured with, so that a recalibration of the base does not move this
# method test's case.
train_defaults: {passenger_load_kg_per_car: 16399.2, eta_braking: 0.856}
trains:
  - {name: alone, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
numerics:
  time_step_s: 0.2
baseline_driver:
  brake_fraction: 0.98
optimizer:
  control_interval_s: 1.0
  max_iterations: 4000   # L-BFGS-B needs ~2900 here
