# yaml-language-server: $schema=../schema.json
# The paper's line (Ko & Miyatake 2006, sec. 4) with the assumptions of
# docs/model.md sec. 6 for what its missing Figures 1 and 2 held.
feeding:
  line_resistance_ohm_per_m: 4.0e-5      # stated: 0.04 mohm/m, feeder plus rail
  min_voltage_V: 900.0                   # assumed: traction cut below this
  substations:
    - {position_m: 0.0, emf_V: 1500.0, resistance_ohm: 0.05}   # stated E, R; position assumed

line:
  grade_permille: [{start_m: 0.0, value: 0.0}]      # assumed level
  speed_limit_kmh: [{start_m: 0.0, value: 100.0}]   # assumed

# A typical Japanese 1500 V ten-car commuter EMU, 6M4T (assumed).
train_defaults:
  run_time_s: 130.0                      # stated
  cars:
    - {count: 6, empty_mass_kg: 32800.0, rotary_allowance: 0.10, motored: true}
    - {count: 4, empty_mass_kg: 26300.0, rotary_allowance: 0.05, motored: false}
  # Calibrated with eta_braking below: `make study STUDY=calibration` fits
  # both by least squares on the three cases' optimal energies (lbfgsb,
  # dt = 0.1 s): 18186.5 kg, about 207 % of a car's 160 people at 55 kg
  # (physical range 0 to 22000 kg); residuals +0.23, -0.28, -0.01 % at the
  # fit, +0.39, -0.20, +0.01 % with today's stopping test (docs/paper_reproduction.md).
  passenger_load_kg_per_car: 18186.5
  max_decel_kmh_per_s: 4.0
  traction: {model: parametric, max_accel_kmh_per_s: 3.0,
             constant_force_until_kmh: 40.0, constant_power_until_kmh: 60.0}
  electric_brake: {model: parametric, constant_force_until_kmh: 70.0}
  running_resistance: {model: jnr_emu}
  base_voltage_V: 1500.0
  eta_motoring: 0.856                    # gear 0.98 x motor 0.92 x inverter 0.95
  # Calibrated with the load (above): 0.917, in its physical range 0.80 to
  # 0.92 (gear 0.97-0.985 x motor 0.88-0.95 x inverter 0.95-0.98), near its top.
  eta_braking: 0.917
  squeeze_start_V: 1750.0
  squeeze_end_V: 1850.0
  aux_power_W: 0.0

numerics:
  time_step_s: 0.1
