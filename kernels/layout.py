"""The flat arrays the kernels take, grouped in named tuples.

The model layer (:mod:`pipeline.model`) builds these; kernels only read them
(and write the ``Trajectory`` arrays). Every field is SI; shapes use
N = trains, M = substations, S = storages, K = time steps. Circuit nodes are
numbered substations first (0..M-1), then trains (M..M+N-1), then storages.
"""
from collections import namedtuple

import numpy as np

GRAVITY_MPS2 = 9.80665

# Per-train arrays, shape (N,) unless noted. Tabulated characteristics are
# stored end to end: train j's knots are [offset[j], offset[j + 1]).
Trains = namedtuple(
    "Trains",
    [
        "mass_kg",                 # static mass, for gravity [kg]
        "mass_eff_kg",             # mass with rotary allowance, for inertia [kg]
        "max_decel_mps2",          # blended-brake deceleration at u = -1 [m/s^2]
        "base_voltage_V",          # voltage at which the tables hold [V]
        "eta_motoring",            # pantograph -> wheel efficiency [-]
        "eta_braking",             # wheel -> pantograph efficiency [-]
        "squeeze_start_V",         # regeneration starts to be cut here [V]
        "squeeze_end_V",           # regeneration fully cut here [V]
        "squeeze_smoothing_V",     # half-width of the rounded corner at squeeze_start_V [V]
        "electric_blend_N",        # half-width of the rounded corner of min(demand, B_max) [N]
        "max_current_A",           # line-current limit, inf if none [A]
        "aux_power_W",             # auxiliary load, drawn while in the circuit [W]
        "davis_a_N",               # running resistance A + B v + C v^2 [N]
        "davis_b_N_per_mps",       # [N s/m]
        "davis_c_N_per_mps2",      # [N s^2/m^2]
        "max_speed_mps",           # the train's own top speed, inf if none: its limit is min(line, this) [m/s]
        "origin_m",                # route start in line coordinates [m]
        "direction",               # +1 towards increasing x, -1 otherwise [-]
        "route_length_m",          # route length along the line [m]
        "departure_step",          # first active step (int64) [-]
        "arrival_step",            # first step after the run (int64) [-]
        "present_from_step",       # first step in the circuit, standing or running (int64) [-]
        "present_until_step",      # first step out of the circuit again (int64) [-]
        "traction_offset",         # (N + 1,) int64 into the traction table
        "traction_speed_mps",      # knots of F_max at base voltage [m/s]
        "traction_force_N",        # F_max at those knots [N]
        "brake_offset",            # (N + 1,) int64 into the brake table
        "brake_speed_mps",         # knots of B_max at base voltage [m/s]
        "brake_force_N",           # B_max at those knots [N]
        "tunnel_offset",           # (N + 1,) int64 into the tunnel table (none: no tunnel resistance)
        "tunnel_area_m2",          # knots: tunnel cross sections [m^2]
        "tunnel_c_N_per_mps2",     # C v^2 added in a tunnel of that cross section [N s^2/m^2]
    ],
)

# The DC feeding network.
Feeding = namedtuple(
    "Feeding",
    [
        "substation_position_m",   # (M,) [m]
        "substation_emf_V",        # (M,) no-load source voltage E_m [V]
        "substation_resistance_ohm",  # (M,) internal resistance R_m [ohm]
        "line_resistance_ohm_per_m",  # loop resistance, feeder plus rail [ohm/m]
        "min_voltage_V",           # traction is cut to keep trains above this [V]
        "inverter_start_V",        # (M,) the inverters (see Inverters below), flat for the kernels
        "inverter_droop_ohm",
        "inverter_max_current_A",
        "inverter_efficiency",
        "inverter_credit",
        "storage_position_m",      # (S,) the wayside storages (see Storages below), flat for the kernels
        "storage_capacity_J",
        "storage_soc_min",
        "storage_soc_max",
        "storage_initial_soc",
        "storage_max_power_W",
        "storage_charge_efficiency",
        "storage_discharge_efficiency",
        "storage_charge_above_V",
        "storage_discharge_below_V",
        "storage_droop_ohm",
        "storage_taper_soc",
        "storage_commanded",
        "storage_command_fade_V",
    ],
)

# Each substation's inverter (reversible substation), (M,) each: above
# start_V it takes current (e - start_V) / resistance_ohm from the line (its
# droop line), up to max_current_A, and returns efficiency of the power e I
# it takes to the grid, credited to J at credit (a share of the tariff). A
# substation without one has start_V = inf and the rest zero.
Inverters = namedtuple("Inverters", ["start_V", "droop_ohm", "max_current_A", "efficiency", "credit"])


def no_inverters(n: int) -> Inverters:
    return Inverters(np.full(n, np.inf), np.ones(n), np.zeros(n), np.zeros(n), np.zeros(n))


# The wayside storages, (S,) each (docs/model.md sec. 2; kernels.circuit.storage_current
# states the control law). A storage is a node at position_m holding
# capacity_J at state of charge 1; its SOC [-] starts at initial_soc and stays
# in [soc_min, soc_max]. Above charge_above_V it draws (e - charge_above_V) /
# droop_ohm from the line, below discharge_below_V it feeds (discharge_below_V
# - e) / droop_ohm into it, each capped at max_power_W / e and tapered to zero
# over the last taper_soc before its SOC bound. Charge efficiency applies on
# the way in, discharge efficiency on the way out. A storage with commanded
# = 1 (control: optimised) keeps that law and follows, on top of it, the
# schedule Trajectory.storage_charge_command and storage_discharge_command
# (kernels.circuit.storage_exchange), the scheduled part faded to zero over
# command_fade_V before the line reaches the opposite threshold.
Storages = namedtuple("Storages", [
    "position_m", "capacity_J", "soc_min", "soc_max", "initial_soc", "max_power_W", "charge_efficiency",
    "discharge_efficiency", "charge_above_V", "discharge_below_V", "droop_ohm", "taper_soc", "commanded",
    "command_fade_V"])


def no_storages() -> Storages:
    return Storages(*(np.zeros(0) for _ in Storages._fields))

# Piecewise-constant profiles in line coordinates: value[i] holds on
# [breaks[i], breaks[i + 1]), breaks[0] = -inf and breaks[-1] = +inf. The
# elevation h is their integral: h(x) = elevation_m[i] + grade_sin[i] *
# (x - elevation_anchor_m[i]) on segment i, continuous across the breaks.
# The grade segments are cut wherever a curve or a tunnel starts or ends, so
# each segment also holds one curve resistance and one tunnel cross section
# (whose added resistance each train's tunnel table gives).
Line = namedtuple(
    "Line",
    [
        "grade_breaks_m",          # (G + 1,) [m]
        "grade_sin",               # (G,) sine of the slope, rising towards +x [-]
        "curve_resistance",        # (G,) curve resistance per weight, opposing motion either way [N/N]
        "tunnel_area_m2",          # (G,) the tunnel's cross section, 0 outside tunnels [m^2]
        "elevation_anchor_m",      # (G,) a point of segment i where h is given [m]
        "elevation_m",             # (G,) h at that point [m]
        "speed_limit_breaks_m",    # (S + 1,) [m]
        "speed_limit_mps",         # (S,) [m/s]
    ],
)



def make_line(grade_breaks_m, grade_sin, speed_limit_breaks_m, speed_limit_mps, curve_resistance=None,
              tunnel_area_m2=None) -> Line:
    """A Line with its elevation integrated from the grade profile, h = 0 at
    the first finite grade break (at x = 0 on a line of one grade); no curves
    or tunnels unless given."""
    breaks = np.asarray(grade_breaks_m, dtype=float)
    sin = np.asarray(grade_sin, dtype=float)
    curve = np.zeros_like(sin) if curve_resistance is None else np.asarray(curve_resistance, dtype=float)
    tunnel = np.zeros_like(sin) if tunnel_area_m2 is None else np.asarray(tunnel_area_m2, dtype=float)
    anchor = breaks[1:-1] if len(sin) > 1 else np.zeros(1)
    anchor = np.concatenate([anchor[:1], anchor])[:len(sin)]
    height = np.concatenate([[0.0, 0.0], np.cumsum(sin[1:-1] * np.diff(breaks[1:-1]))])[:len(sin)]
    return Line(breaks, sin, curve, tunnel, anchor, height, np.asarray(speed_limit_breaks_m, dtype=float),
                np.asarray(speed_limit_mps, dtype=float))


Numerics = namedtuple(
    "Numerics",
    [
        "dt_s",                    # time step [s]
        "newton_tolerance_V",      # stop when no node voltage moves more [V]
        "newton_max_iterations",   # per circuit solve [-]
        "newton_max_step_V",       # largest voltage change per iteration [V]
        "fallback_bisections",     # the traction cut is found to 2^-n [-]
    ],
)

# The baseline driver's per-train set points (see kernels.integrate).
Driver = namedtuple(
    "Driver",
    [
        "enabled",                 # (N,) bool: compute u from the rule, else replay u
        "coast_speed_mps",         # (N,) accelerate to this speed [m/s]
        "coast_start_m",           # (N,) hold that speed until here, then coast [m]
        "brake_fraction",          # (N,) brake when the stop needs this share of b_max [-]
    ],
)

# One circuit solve's per-step inputs and outputs (kernels.circuit.solve_circuit):
# the forward sweep (kernels.integrate.simulate_into) builds it once from its
# work space, refills the inputs each step and reads the outputs back, so a
# solve is called with this, the step's node count and its traction share,
# and an input the circuit needs is one field here. Not built by the model
# layer: kernel work space. Nodes are numbered as in the module docstring
# (M + N + S of them), the storages' fields are (S,) each.
CircuitStep = namedtuple(
    "CircuitStep",
    [
        "train_x_m",               # (N,) line position [m]
        "train_traction",          # (N,) traction command a in [0, 1] [-]
        "train_brake",             # (N,) brake command b in [0, 1] [-]
        "train_speed_mps",         # (N,) speed at the step's start [m/s]
        "train_state",             # (N,) int64 kernels.circuit.ABSENT, STANDING or RUNNING (gather_nodes)
        "voltage_V",               # (M + N + S,) in: Newton's start; out: node voltages [V]
        "order",                   # (M + N + S,) int64 node ids by position, kept between steps
                                   # (the first n_active in the circuit: kernels.circuit.gather_nodes)
        "work",                    # (CIRCUIT_WORK_ROWS, M + N + S) work space; out: its MOTION_* rows
        "substation_current_A",    # (M,) out: sent into the line [A]
        "train_current_A",         # (N,) out: drawn from the line, < 0 regenerating [A]
        "storage_soc",             # (S,) state of charge at the step's start [-]
        "storage_charge_command",  # (S,) the step's commands, read where commanded [-]
        "storage_discharge_command",
        "storage_current_A",       # (S,) out: drawn from the line, > 0 charging [A]
    ],
)

# What a forward simulation writes; every array is preallocated by the caller.
Trajectory = namedtuple(
    "Trajectory",
    [
        "traction_command",        # (N, K) a in [0, 1] (written by the driver)
        "brake_command",           # (N, K) b in [0, 1]; the paper's u is a - b
        "distance_m",              # (N, K + 1) s_j along the route [m]
        "speed_mps",               # (N, K + 1) [m/s]
        "mean_speed_mps",          # (N, K) distance over the step / dt [m/s]
        "voltage_V",               # (N, K) pantograph voltage [V]
        "current_A",               # (N, K) drawn from the line, < 0 regenerating [A]
        "power_W",                 # (N, K) pantograph power, < 0 regenerating [W]
        "tractive_force_N",        # (N, K) [N]
        "brake_force_N",           # (N, K) total blended brake [N]
        "electric_brake_force_N",  # (N, K) regenerating part [N]
        "electric_brake_capacity_N",  # (N, K) min(brake, B_max): before squeezing [N]
        "resistance_force_N",      # (N, K) running resistance [N]
        "grade_force_N",           # (N, K) mean gravity force over the step, + opposes [N]
        "substation_voltage_V",    # (M, K) [V]
        "substation_current_A",    # (M, K) [A]
        "storage_voltage_V",       # (S, K) [V]
        "storage_current_A",       # (S, K) drawn from the line, > 0 charging [A]
        "storage_soc",             # (S, K + 1) state of charge at the start of each step [-]
        "storage_charge_command",  # (S, K) in [0, 1]: share of the room above the law's charging, to its limit [-]
        "storage_discharge_command",  # (S, K) in [0, 1]: the same for discharging; read only where commanded
        "storage_charging_W",      # (S, K) power drawn through its charging path [W]
        "storage_discharging_W",   # (S, K) power fed through its discharging path; charging - this = e I [W]
        "line_loss_W",             # (K,) [W]
        "traction_scale",          # (K,) share of traction kept by the fallback [-]
        "step_flags",              # (K,) int64 bit set, see kernels.integrate
        "newton_iterations",       # (K,) int64 [-]
    ],
)

# Passing points' time windows, each a bound g = sense (s_k - distance_m) <= 0
# on one train section's route position at one step: a train that must pass
# distance_m no earlier than t is at most there at t (sense +1), one that
# must pass it no later than t at least there (sense -1). Held by the
# augmented-Lagrangian term (max(0, mu + rho g)^2 - mu^2) / (2 rho), with
# mu = multiplier_J_per_m and rho = weight_J_per_m2. Each field is (P,).
Passing = namedtuple(
    "Passing",
    [
        "train",                   # the train section (int64) [-]
        "step",                    # the step k whose start state s_k is bounded (int64) [-]
        "distance_m",              # the point's route distance from the section's origin [m]
        "sense",                   # +1: s_k <= distance_m; -1: s_k >= distance_m [-]
        "multiplier_J_per_m",      # mu >= 0 [J/m]
        "weight_J_per_m2",         # rho > 0 [J/m^2]
    ],
)


def no_passing() -> Passing:
    return Passing(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), *(np.zeros(0) for _ in range(4)))


# Terminal conditions (eqn 5) as an augmented-Lagrangian term per train:
# mu_s g_s + rho_s g_s^2 / 2 + mu_v g_v + rho_v g_v^2 / 2, with
# g_s = s(t_f) - L and g_v = v(t_f). The paper's penalty (eqn 11) is mu = 0,
# rho = 2 p. Each field is (N,).
Terminal = namedtuple(
    "Terminal",
    [
        "position_multiplier_J_per_m",
        "position_weight_J_per_m2",
        "speed_multiplier_J_per_mps",
        "speed_weight_J_per_mps2",
    ],
)
