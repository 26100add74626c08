"""Kernel inputs built directly (no study files), so kernel tests stand alone."""
import os

import numpy as np
import pytest
from hypothesis import settings

from kernels import layout
from kernels.circuit import CIRCUIT_WORK_ROWS, RUNNING, STANDING, solve_circuit

KMH = 1 / 3.6

# make test runs tests/kernels twice, compiled and as plain Python
# (NUMBA_DISABLE_JIT=1). The second pass checks that the kernels run as
# Python, not their numbers again: a test that takes half a minute or more
# there (hundreds of runs, or thousands of steps) runs compiled only.
AS_PYTHON = os.environ.get("NUMBA_DISABLE_JIT") == "1"
compiled_only = pytest.mark.skipif(AS_PYTHON, reason="takes minutes as plain Python; "
                                   "the compiled pass runs the same code")

# The property tests draw new examples on every run here (and replay the
# failures stored in .hypothesis/), which is how they find new bugs; CI, a
# gate on a fresh clone, draws the same ones every time, so that what it says
# of a commit does not depend on the draw.
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("CI"):
    settings.load_profile("ci")


def envelope(force0, corners, top=100.0):
    """Dense parametric envelope: constant force, then 1/v, then 1/v^2."""
    speed = np.unique(np.concatenate([[0.0], np.geomspace(corners[0], top, 2000), corners]))
    force = np.where(speed <= corners[0], force0, force0 * corners[0] / np.maximum(speed, corners[0]))
    if len(corners) > 1:
        beyond = speed > corners[1]
        force[beyond] = force0 * corners[0] * corners[1] / speed[beyond] ** 2
    return speed, force


def make_trains(n=1, **overrides):
    """n identical 400 t EMUs; any field may be overridden with an (n,) list."""
    mass = 400e3
    mass_eff = 440e3
    traction = envelope(mass_eff * 3.0 * KMH, [40 * KMH, 60 * KMH])
    brake = envelope(mass_eff * 4.0 * KMH, [70 * KMH])
    fields = dict(
        mass_kg=mass, mass_eff_kg=mass_eff, max_decel_mps2=4.0 * KMH, base_voltage_V=1500.0,
        eta_motoring=0.856, eta_braking=0.856, squeeze_start_V=1750.0, squeeze_end_V=1850.0,
        squeeze_smoothing_V=2.0, electric_blend_N=0.005 * mass_eff * 4.0 * KMH,
        max_current_A=np.inf, aux_power_W=0.0, davis_a_N=5000.0, davis_b_N_per_mps=200.0,
        davis_c_N_per_mps2=12.0, max_speed_mps=np.inf, origin_m=0.0, direction=1.0, route_length_m=2000.0,
    )
    steps = {"departure_step": overrides.pop("departure_step", np.zeros(n)),
             "arrival_step": overrides.pop("arrival_step", np.full(n, 10**9)),
             "present_from_step": overrides.pop("present_from_step", np.zeros(n)),
             "present_until_step": overrides.pop("present_until_step", np.full(n, 10**9))}
    arrays = {k: np.full(n, float(v)) for k, v in fields.items()}
    for key, value in overrides.items():
        arrays[key] = np.asarray(value, dtype=float)
    return layout.Trains(
        **arrays,
        **{k: np.asarray(v, dtype=np.int64) for k, v in steps.items()},
        traction_offset=np.arange(n + 1, dtype=np.int64) * len(traction[0]),
        traction_speed_mps=np.tile(traction[0], n), traction_force_N=np.tile(traction[1], n),
        brake_offset=np.arange(n + 1, dtype=np.int64) * len(brake[0]),
        brake_speed_mps=np.tile(brake[0], n), brake_force_N=np.tile(brake[1], n),
        tunnel_offset=np.zeros(n + 1, dtype=np.int64), tunnel_area_m2=np.zeros(0), tunnel_c_N_per_mps2=np.zeros(0),
    )


def make_feeding(positions=(0.0,), emf=(1500.0,), resistance=(0.05,), line=4e-5, min_voltage=900.0,
                 inverters=None, storages=None):
    inverters = layout.no_inverters(len(positions)) if inverters is None else inverters
    storages = layout.no_storages() if storages is None else storages
    return layout.Feeding(np.array(positions, float), np.array(emf, float),
                          np.array(resistance, float), float(line), float(min_voltage), *inverters, *storages)


NUMERICS = layout.Numerics(dt_s=0.1, newton_tolerance_V=1e-9, newton_max_iterations=80,
                           newton_max_step_V=100.0, fallback_bisections=30)


def level_line(limit_kmh=100.0):
    return layout.make_line([-np.inf, np.inf], [0.0], [-np.inf, np.inf], [limit_kmh * KMH])


def circuit_at(trains, feeding, x, u, v, active, numerics=NUMERICS, guess=None, line=None, soc=None,
               storage_current=None, storage_charge=None, storage_discharge=None):
    """Solve one step at controls u in [-1, 1] (storages at state of charge
    soc and, where commanded, at commands storage_charge, storage_discharge;
    their currents into storage_current if given); returns (status,
    voltages, substation I, train i, line loss)."""
    n_trains = len(x)
    n_store = len(feeding.storage_position_m)
    n = n_trains + len(feeding.substation_emf_V) + n_store
    soc = feeding.storage_initial_soc.copy() if soc is None else np.asarray(soc, float)
    storage_current = np.empty(n_store) if storage_current is None else storage_current
    charge = np.zeros(n_store) if storage_charge is None else np.asarray(storage_charge, float)
    discharge = np.zeros(n_store) if storage_discharge is None else np.asarray(storage_discharge, float)
    voltage = np.full(n, feeding.substation_emf_V.max() if guess is None else guess)
    order = np.arange(n)
    work = np.empty((CIRCUIT_WORK_ROWS, n))
    sub_current = np.empty(len(feeding.substation_emf_V))
    train_current = np.empty(n_trains)
    u = np.asarray(u, float)
    step = layout.CircuitStep(
        np.asarray(x, float), np.maximum(u, 0.0), np.maximum(-u, 0.0), np.asarray(v, float),
        np.where(np.asarray(active, bool), RUNNING, STANDING), voltage, order, work, sub_current, train_current,
        soc, charge, discharge, storage_current)
    status, iterations, line_loss = solve_circuit(trains, feeding, level_line() if line is None else line, numerics,
                                                  step, n, 1.0)
    return status, voltage, sub_current, train_current, line_loss


@pytest.fixture
def trains1():
    return make_trains(1)


def newton_floor_W(feeding, trains=None, traj=None, k=None):
    """Power a circuit solve may leave unbalanced [W]: it stops within
    newton_tolerance_V of its root, where each node passes dP/de times that.
    Summed over the nodes: the substations (E / R, or e / R_droop where the
    inverter takes current, up to its cap) and, at step k of a run,
    each train, regenerating in its squeezing band (eta_b capacity v / (end -
    start), some 5e4 W/V for a 400 t train braking at 20 m/s) or with its
    voltage-scaled force (|P| / e)."""
    inverter = np.isfinite(feeding.inverter_start_V)  # layout.no_inverters starts at inf
    inverting_top_V = np.where(inverter, feeding.inverter_start_V, 0.0) + \
        feeding.inverter_max_current_A * feeding.inverter_droop_ohm
    stiffness = np.sum(np.maximum(feeding.substation_emf_V / feeding.substation_resistance_ohm,
                                  inverting_top_V / feeding.inverter_droop_ohm))
    if traj is not None:
        squeeze = (trains.eta_braking * traj.electric_brake_capacity_N[:, k] * traj.mean_speed_mps[:, k]
                   / (trains.squeeze_end_V - trains.squeeze_start_V))
        stiffness += np.sum(squeeze + np.abs(traj.power_W[:, k]) / traj.voltage_V[:, k])
    return NUMERICS.newton_tolerance_V * stiffness
