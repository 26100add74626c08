"""Property tests (Hypothesis) of the circuit and the simulator on random
layouts, positions, loads, grades and commands.

Circuit (with random inverters and wayside storages): KCL and the power
identity hold, node voltages stay within what the sources and squeezing
allow, diodes never conduct backwards (only an inverter takes current, above
its start, up to its cap), a storage charges only above its threshold and
discharges only below its other, within its tapered droop line and power
cap, and a braking train never draws traction power. Simulator: speed never negative, position
monotone along the route, the power identity on every step and the
work-energy balance of every train's step.
"""
import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kernels import layout
from kernels.circuit import CIRCUIT_OK
from kernels.integrate import simulate

from .conftest import AS_PYTHON, NUMERICS, circuit_at, make_feeding, make_trains, newton_floor_W
from .test_integrate import driver_for, empty_trajectory

PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# Whole runs as plain Python take a third of a second each: a sample there.
RUN_PROPERTY = settings(PROPERTY, max_examples=20 if AS_PYTHON else 150)
LINE_M = 6000.0


@st.composite
def networks(draw):
    """1-4 substations and 1-6 trains anywhere on a 6 km line, with random
    EMFs, resistances, auxiliary loads, commands in [-1, 1] and speeds."""
    n_sub = draw(st.integers(1, 4))
    n_trains = draw(st.integers(1, 6))
    floats = lambda lo, hi, n: draw(st.lists(st.floats(lo, hi), min_size=n, max_size=n))  # noqa: E731
    emf = np.array(floats(1450.0, 1650.0, n_sub))
    # Some substations reversible: an inverter from 20-300 V above the EMF.
    reversible = np.array(draw(st.lists(st.booleans(), min_size=n_sub, max_size=n_sub)))
    inverters = layout.Inverters(
        np.where(reversible, emf + np.array(floats(20.0, 300.0, n_sub)), np.inf),
        np.array(floats(0.01, 0.2, n_sub)), np.where(reversible, floats(100.0, 4000.0, n_sub), 0.0),
        np.where(reversible, floats(0.8, 1.0, n_sub), 0.0), np.where(reversible, floats(0.0, 1.0, n_sub), 0.0))
    # 0-2 wayside storages anywhere, charging 5-200 V above the highest EMF,
    # discharging 10-300 V below it, at any SOC (tapered near the bounds).
    n_store = draw(st.integers(0, 2))
    charge_above = emf.max() + np.array(floats(5.0, 200.0, n_store))
    storages = layout.Storages(
        np.array(floats(0.0, LINE_M, n_store)), np.array(floats(1e6, 2e8, n_store)), np.full(n_store, 0.1),
        np.full(n_store, 0.9), np.array(floats(0.1, 0.9, n_store)), np.array(floats(1e5, 5e6, n_store)),
        np.array(floats(0.8, 1.0, n_store)), np.array(floats(0.8, 1.0, n_store)), charge_above,
        emf.max() - np.array(floats(10.0, 300.0, n_store)), np.array(floats(0.01, 0.2, n_store)),
        np.array(floats(0.02, 0.3, n_store)), np.zeros(n_store), np.full(n_store, 50.0))
    feeding = make_feeding(positions=np.sort(floats(0.0, LINE_M, n_sub)), emf=emf,
                           resistance=floats(0.01, 0.15, n_sub), line=draw(st.floats(1e-5, 1e-4)),
                           inverters=inverters, storages=storages)
    trains = make_trains(n_trains, aux_power_W=floats(0.0, 3e5, n_trains))
    x = np.array(floats(0.0, LINE_M, n_trains))
    u = np.array(floats(-1.0, 1.0, n_trains))
    v = np.array(floats(0.0, 27.0, n_trains))
    return feeding, trains, x, u, v


def power_residual(feeding, sub_current, sub_voltage, voltage_trains, train_current, line_loss, floor):
    """sum E I - sum R I^2 (rectifiers) - sum e |I| (inverters) - line loss
    - sum e i (trains) [W], and the scale to judge it by (floor: newton_floor_W)."""
    drawing = np.maximum(sub_current, 0.0)
    supplied = np.sum(feeding.substation_emf_V * drawing)
    internal = np.sum(feeding.substation_resistance_ohm * drawing ** 2)
    inverted = np.sum(sub_voltage * np.maximum(-sub_current, 0.0))
    at_trains = np.sum(voltage_trains * train_current)
    scale = supplied + internal + inverted + line_loss + np.sum(np.abs(voltage_trains * train_current))
    return supplied - internal - inverted - line_loss - at_trains, 1e-9 * scale + floor


@PROPERTY
@given(networks())
def test_circuit_keeps_kcl_power_balance_voltage_bounds_and_diodes(network):
    feeding, trains, x, u, v = network
    n_sub = len(feeding.substation_emf_V)
    n_fixed = n_sub + len(x)
    stored = np.empty(len(feeding.storage_position_m))
    status, voltage, sub_current, train_current, line_loss = circuit_at(trains, feeding, x, u, v,
                                                                        np.ones(len(x), bool),
                                                                        storage_current=stored)
    assume(status == CIRCUIT_OK)  # no solution: the simulator's fallback takes over (tested there)
    # KCL over the whole line: what the substations send is what the trains and storages take.
    total = np.sum(np.abs(sub_current)) + np.sum(np.abs(train_current)) + np.sum(np.abs(stored))
    assert abs(np.sum(sub_current) - np.sum(train_current) - np.sum(stored)) <= 1e-6 * (1.0 + total)
    at_storages = voltage[n_fixed:] * stored
    residual, tolerance = power_residual(feeding, sub_current, voltage[:n_sub], voltage[n_sub:n_fixed],
                                         train_current, line_loss, newton_floor_W(feeding))
    assert abs(residual - np.sum(at_storages)) <= tolerance + 1e-9 * np.sum(np.abs(at_storages))
    # Storages: charging only above their threshold, discharging only below
    # theirs, within the tapered droop line and the power cap.
    e_s = voltage[n_fixed:]
    charging, discharging = stored > 0.0, stored < 0.0
    assert np.all(e_s[charging] > feeding.storage_charge_above_V[charging])
    assert np.all(e_s[discharging] < feeding.storage_discharge_below_V[discharging])
    droop = np.maximum(e_s - feeding.storage_charge_above_V, feeding.storage_discharge_below_V - e_s)
    assert np.all(np.abs(stored) <= np.maximum(droop, 0.0) / feeding.storage_droop_ohm * (1 + 1e-9) + 1e-9)
    assert np.all(np.abs(stored) * e_s <= feeding.storage_max_power_W * (1 + 1e-9))
    # Diodes: a rectifier never absorbs and draws only below its EMF; only an
    # inverter takes current, only above its start voltage, at most its cap.
    drawing = sub_current > 0.0
    assert np.all(voltage[:n_sub][drawing] <= feeding.substation_emf_V[drawing] + 1e-9)
    taking = sub_current < 0.0
    assert np.all(voltage[:n_sub][taking] >= feeding.inverter_start_V[taking] - 1e-9)
    assert np.all(-sub_current <= feeding.inverter_max_current_A * (1 + 1e-12))
    # Voltages: no train above the squeeze end (regeneration is cut to nothing there) or
    # the highest EMF, none below zero; every node within the sources' reach of each other.
    ceiling = max(feeding.substation_emf_V.max(), trains.squeeze_end_V.max()) + 1e-6
    assert np.all(voltage <= ceiling) and np.all(voltage > 0.0)
    # A braking train draws at most its auxiliary load: no traction power.
    braking = u < 0.0
    assert np.all(voltage[n_sub:n_fixed][braking] * train_current[braking] <= trains.aux_power_W[braking] * (1 + 1e-9)
                  + 1e-6)


@st.composite
def lines_and_runs(draw):
    """One or two trains on a random graded line with speed-limit steps,
    random piecewise-constant commands (held 5 s), and 1-3 substations,
    some of them reversible."""
    n_grades = draw(st.integers(1, 6))
    breaks = np.sort(draw(st.lists(st.floats(100.0, 1900.0), min_size=n_grades - 1, max_size=n_grades - 1,
                                   unique=True)))
    grade_sin = np.array(draw(st.lists(st.floats(-0.035, 0.035), min_size=n_grades, max_size=n_grades)))
    n_limits = draw(st.integers(1, 3))
    limit_breaks = np.sort(draw(st.lists(st.floats(100.0, 1900.0), min_size=n_limits - 1, max_size=n_limits - 1,
                                         unique=True)))
    limits = np.array(draw(st.lists(st.floats(10.0, 30.0), min_size=n_limits, max_size=n_limits)))
    line = layout.make_line(np.concatenate([[-np.inf], breaks, [np.inf]]), grade_sin,
                            np.concatenate([[-np.inf], limit_breaks, [np.inf]]), limits)
    n_trains = draw(st.integers(1, 2))
    n_sub = draw(st.integers(1, 3))
    reversible = np.array(draw(st.lists(st.booleans(), min_size=n_sub, max_size=n_sub)))
    inverters = layout.Inverters(np.where(reversible, 1650.0, np.inf), np.full(n_sub, 0.05),
                                 np.where(reversible, 1500.0, 0.0), np.where(reversible, 0.9, 0.0),
                                 np.where(reversible, 1.0, 0.0))
    feeding = make_feeding(positions=np.sort(draw(st.lists(st.floats(0.0, 2000.0), min_size=n_sub,
                                                           max_size=n_sub))),
                           emf=[1500.0] * n_sub, resistance=[0.05] * n_sub, inverters=inverters)
    trains = make_trains(n_trains, origin_m=[0.0, 2000.0][:n_trains], direction=[1.0, -1.0][:n_trains],
                         aux_power_W=draw(st.lists(st.floats(0.0, 2e5), min_size=n_trains, max_size=n_trains)))
    n_steps = 600
    held = 50
    commands = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=n_trains * n_steps // held,
                                      max_size=n_trains * n_steps // held))).reshape(n_trains, -1)
    return line, feeding, trains, np.repeat(commands, held, axis=1)


@RUN_PROPERTY
@given(lines_and_runs())
def test_simulator_speed_position_and_energy_per_step(run):
    line, feeding, trains, u = run
    n_trains, n_steps = u.shape
    traj = empty_trajectory(n_trains, len(feeding.substation_emf_V), n_steps)
    traj.traction_command[:] = np.maximum(u, 0.0)
    traj.brake_command[:] = np.maximum(-u, 0.0)
    simulate(trains, feeding, line, NUMERICS, driver_for(n_trains, enabled=False), traj)
    assert np.all(traj.speed_mps >= 0.0)
    assert np.all(np.diff(traj.distance_m, axis=1) >= 0.0)
    for k in range(n_steps):
        residual, tolerance = power_residual(feeding, traj.substation_current_A[:, k],
                                             traj.substation_voltage_V[:, k], traj.voltage_V[:, k],
                                             traj.current_A[:, k], traj.line_loss_W[k],
                                             newton_floor_W(feeding, trains, traj, k))
        assert abs(residual) <= tolerance, k
    # Work-energy per train and step: the held force over the step's distance
    # is the change of kinetic energy (gravity as the mean grade force).
    ds = traj.mean_speed_mps * NUMERICS.dt_s
    work = (traj.tractive_force_N - traj.brake_force_N - traj.resistance_force_N - traj.grade_force_N) * ds
    kinetic = 0.5 * trains.mass_eff_kg[:, None] * traj.speed_mps ** 2
    scale = np.maximum(kinetic.max(), trains.mass_eff_kg.max())
    assert np.all(np.abs(work - np.diff(kinetic, axis=1)) <= 1e-9 * scale)
