"""Wayside storage: its control law against closed forms, its state of charge
by hand, the energy identity with storage, and the exact gradient through the
SOC costate (Taylor test)."""
import numpy as np
import pytest

from kernels import layout
from kernels.circuit import CIRCUIT_OK
from kernels.costate import objective_value, price_current
from kernels.integrate import simulate

from .conftest import NUMERICS, circuit_at, level_line, make_feeding, make_trains
from .test_costate import SPEED_PENALTY, STEPS, TERMINAL, exact_gradient, slope
from .test_integrate import driver_for, empty_trajectory

REL = 1e-9  # Newton stops within 1e-9 V: relative errors of that order
LINE_OHM_PER_M = 4e-5


def storages(position_m=1500.0, capacity_J=50e6, soc_min=0.1, soc_max=0.9, initial_soc=0.5,
             max_power_W=1e9, charge_efficiency=0.9, discharge_efficiency=0.8, charge_above_V=1600.0,
             discharge_below_V=1450.0, droop_ohm=0.05, taper_soc=0.05, commanded=0.0, command_fade_V=50.0):
    """One storage (a huge power limit unless given: on its droop lines;
    commanded = 1 follows its schedule instead)."""
    values = dict(locals())
    return layout.Storages(**{name: np.array([values[name]], float) for name in layout.Storages._fields})


def with_storage(**kw):
    return make_feeding(storages=storages(**kw))


def constant_power(power_W):
    """A standing train drawing power_W (a source when negative)."""
    return make_trains(1, aux_power_W=[power_W])


@pytest.mark.parametrize("distance_m", [0.0, 300.0])
@pytest.mark.parametrize("power_W", [0.5e6, 2.0e6])
def test_a_lone_source_charges_the_storage_on_its_droop_line(distance_m, power_W):
    """Substation at 0 m blocked, a source P at 1500 m + d feeding only the
    storage at 1500 m: (R_droop + r d) I^2 + V_charge I - P = 0."""
    current = np.empty(1)
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        constant_power(-power_W), with_storage(), [1500.0 + distance_m], [0.0], [0.0], [False],
        storage_current=current)
    assert status == CIRCUIT_OK
    loop = 0.05 + LINE_OHM_PER_M * distance_m
    taken = (-1600.0 + np.sqrt(1600.0**2 + 4 * loop * power_W)) / (2 * loop)
    assert sub_current[0] == 0.0
    assert current[0] == pytest.approx(taken, rel=REL)
    assert voltage[2] == pytest.approx(1600.0 + 0.05 * taken, rel=REL)  # the storage node
    assert voltage[1] == pytest.approx(power_W / taken, rel=REL)        # the source's
    assert line_loss == pytest.approx(LINE_OHM_PER_M * distance_m * taken**2, rel=REL, abs=1e-9)


def test_a_load_beside_the_storage_shares_with_the_substation_as_the_closed_form_says():
    """Load P at the storage (1500 m), substation at 0 m through R + r x:
    e ((E - e) / (R + r x) + (V_discharge - e) / R_droop) = P, higher root."""
    power_W = 3.0e6
    current = np.empty(1)
    status, voltage, sub_current, train_current, _ = circuit_at(
        constant_power(power_W), with_storage(), [1500.0], [0.0], [0.0], [False], storage_current=current)
    assert status == CIRCUIT_OK
    g_sub, g_store = 1.0 / (0.05 + LINE_OHM_PER_M * 1500.0), 1.0 / 0.05
    a, b = g_sub + g_store, 1500.0 * g_sub + 1450.0 * g_store
    e = (b + np.sqrt(b * b - 4 * a * power_W)) / (2 * a)
    assert voltage[1] == pytest.approx(e, rel=REL)
    assert current[0] == pytest.approx(-(1450.0 - e) / 0.05, rel=1e-7)
    assert sub_current[0] == pytest.approx((1500.0 - e) * g_sub, rel=1e-7)
    assert train_current[0] == pytest.approx(sub_current[0] - current[0], rel=1e-9)


def test_at_its_power_limit_the_storage_feeds_exactly_its_limit():
    current = np.empty(1)
    status, voltage, _, _, _ = circuit_at(constant_power(3.0e6), with_storage(max_power_W=0.5e6), [1500.0],
                                          [0.0], [0.0], [False], storage_current=current)
    assert status == CIRCUIT_OK
    assert voltage[2] < 1450.0 - 0.05 * 0.5e6 / voltage[2]  # past the droop line's reach of the cap
    assert -voltage[2] * current[0] == pytest.approx(0.5e6, rel=REL)


@pytest.mark.parametrize("soc", [0.86, 0.88, 0.895])
def test_the_taper_scales_the_charging_droop(soc):
    """At SOC in the last taper_soc = 0.05 before soc_max = 0.9, the droop
    line's slope is kept in share (0.9 - soc) / 0.05: the storage acts as a
    droop of R_droop / share."""
    power_W = 1.0e6
    current = np.empty(1)
    status, voltage, _, _, _ = circuit_at(constant_power(-power_W), with_storage(), [1500.0], [0.0], [0.0],
                                          [False], soc=[soc], storage_current=current)
    assert status == CIRCUIT_OK
    share = (0.9 - soc) / 0.05
    loop = 0.05 / share
    taken = (-1600.0 + np.sqrt(1600.0**2 + 4 * loop * power_W)) / (2 * loop)
    assert current[0] == pytest.approx(taken, rel=REL)


def braking_into_storage(capacity_J=50e6, **kw):
    """One train from 0 to 2000 m by the baseline driver (it brakes to a stop
    at 2000 m), a storage at 1950 m; the substation at 0 m."""
    trains = make_trains(1, arrival_step=[1300], present_until_step=[1300])
    feeding = with_storage(position_m=1950.0, capacity_J=capacity_J, **kw)
    traj = empty_trajectory(1, 1, 1300, n_store=1)
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(1, coast_speed_mps=25.0), traj)
    return trains, feeding, traj


def test_one_train_braking_into_a_storage_beside_it_matches_the_closed_form_each_step():
    """Where the train regenerates, the substation blocks and the storage
    takes everything: its current solves (R_droop + r |x - x_s|) I^2 +
    V_charge I + P = 0 with the train's pantograph power P < 0, and its SOC
    moves by dt eta_c e_s I / C over the step."""
    trains, feeding, traj = braking_into_storage(capacity_J=500e6)  # away from its taper
    assert not traj.step_flags.any()
    k = np.flatnonzero((traj.power_W[0] < 0.0) & (traj.substation_current_A[0] == 0.0))
    assert len(k) > 100  # the train brakes into the storage for >10 s
    x = traj.distance_m[0, k]
    loop = 0.05 + LINE_OHM_PER_M * np.abs(x - 1950.0)
    power = -traj.power_W[0, k]
    by_hand = (-1600.0 + np.sqrt(1600.0**2 + 4 * loop * power)) / (2 * loop)
    np.testing.assert_allclose(traj.storage_current_A[0, k], by_hand, rtol=1e-8)
    np.testing.assert_allclose(traj.storage_voltage_V[0, k], 1600.0 + 0.05 * by_hand, rtol=1e-12)
    soc_change = NUMERICS.dt_s * 0.9 * traj.storage_voltage_V[0, k] * by_hand / 500e6
    np.testing.assert_allclose(np.diff(traj.storage_soc[0])[k], soc_change, rtol=1e-8)
    assert traj.storage_soc[0, -1] - traj.storage_soc[0, 0] > 0.05  # > 25 MJ stored


def test_energy_identity_with_storage_at_every_step_and_over_the_run():
    """Every step: sum E I = sum R I^2 + line loss + trains' e i + storage's
    e I (to 1e-9 of the power moved). Over the run: the energy the storage
    drew is what it holds more plus its conversion losses."""
    trains, feeding, traj = braking_into_storage(capacity_J=8e6, max_power_W=2e6)
    drawing = traj.substation_current_A[0]
    supplied = 1500.0 * drawing - 0.05 * drawing**2
    at_storage = traj.storage_voltage_V[0] * traj.storage_current_A[0]
    at_trains = traj.voltage_V[0] * traj.current_A[0]
    scale = np.abs(supplied).max() + np.abs(at_trains).max()
    np.testing.assert_allclose(supplied - traj.line_loss_W - at_trains - at_storage, 0.0, atol=1e-9 * scale)
    charged = np.maximum(at_storage, 0.0).sum() * NUMERICS.dt_s
    discharged = -np.minimum(at_storage, 0.0).sum() * NUMERICS.dt_s
    assert charged > 1e6 and discharged > 1e6  # it charges while the train brakes, feeds while it pulls away
    held = 8e6 * (traj.storage_soc[0, -1] - traj.storage_soc[0, 0])
    losses = 0.1 * charged + (1 / 0.8 - 1) * discharged
    assert charged - discharged == pytest.approx(held + losses, rel=1e-12, abs=1e-3)


def test_the_soc_stays_within_its_bounds_as_the_taper_cuts_the_current():
    """A storage too small for one braking (8 MJ, SOC 0.5 to 0.9): the SOC
    climbs into the taper band and stays at or below soc_max, the current
    kept under the tapered droop line and power limit; the train's surplus
    lifts the line into squeezing instead."""
    trains, feeding, traj = braking_into_storage(capacity_J=8e6, max_power_W=4e6)
    assert not traj.step_flags.any()
    soc, current, e = traj.storage_soc[0], traj.storage_current_A[0], traj.storage_voltage_V[0]
    assert soc.max() <= 0.9
    assert soc.max() > 0.9 - 0.05 / 2  # deep in the taper band
    share = np.clip((0.9 - soc[:-1]) / 0.05, 0.0, 1.0)
    charging = current > 0.0
    assert np.all(current[charging] <= share[charging] * (e[charging] - 1600.0) / 0.05 * (1 + 1e-12))
    assert np.all(e[charging] * current[charging] <= share[charging] * 4e6 * (1 + 1e-12))
    assert np.any(charging & (share < 0.5))


def storage_problem():
    """Two trains as in test_costate's driven run, a 20 MJ storage at 1000 m
    between SOC 0.3 and 0.7 from 0.6: it charges while train 1 brakes (until
    the taper), and discharges as the trains draw, noisy commands."""
    feeding = with_storage(position_m=1000.0, capacity_J=20e6, soc_min=0.3, soc_max=0.7, initial_soc=0.6,
                           max_power_W=3e6, charge_above_V=1580.0, discharge_below_V=1480.0, droop_ohm=0.05,
                           taper_soc=0.1)
    trains = make_trains(2, origin_m=[0.0, 2000.0], direction=[1.0, -1.0],
                         departure_step=[0, 1000], arrival_step=[1300, 2300])
    traj = empty_trajectory(2, 1, 2300, n_store=1)
    driver = layout.Driver(np.ones(2, dtype=bool), np.full(2, 25.0), np.full(2, 1e4), np.full(2, 0.9))
    simulate(trains, feeding, level_line(), NUMERICS, driver, traj)
    rng = np.random.default_rng(3)
    u = traj.traction_command - traj.brake_command
    u = np.clip(u * 0.95 + 0.03 * rng.standard_normal(u.shape), -0.98, 0.98)
    commands = np.stack([np.maximum(u, 0.0), np.maximum(-u, 0.0)])
    t = np.arange(u.shape[1]) * NUMERICS.dt_s
    direction = np.zeros_like(commands)
    for c in range(2):
        for j in range(2):
            for f in range(1, 6):
                direction[c, j] += rng.standard_normal() * np.sin(2 * np.pi * f * t / 130 + rng.uniform(0, 6))
            direction[c, j, :trains.departure_step[j]] = 0.0
            direction[c, j, trains.arrival_step[j]:] = 0.0
    return trains, feeding, commands, direction


def run(trains, feeding, commands):
    traj = empty_trajectory(2, 1, commands.shape[2], n_store=1)
    traj.traction_command[:] = commands[0]
    traj.brake_command[:] = commands[1]
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(2, enabled=False), traj)
    value = objective_value(trains, feeding, level_line(), NUMERICS, traj, TERMINAL, SPEED_PENALTY, layout.no_passing())
    return value, traj


def test_taylor_remainders_through_a_charging_and_discharging_storage():
    trains, feeding, commands, direction = storage_problem()
    value, traj = run(trains, feeding, commands)
    current, soc = traj.storage_current_A[0], traj.storage_soc[0, :-1]
    # What the test must exercise: charging, discharging, the taper, and the
    # end-of-run price of the SOC it leaves.
    assert (current > 0).sum() > 50 and (current < 0).sum() > 50
    tapered = (soc > 0.6) | (soc < 0.4)
    assert (tapered & (current != 0.0)).sum() > 50
    assert abs(traj.storage_soc[0, -1] - 0.6) > 0.01
    assert not traj.step_flags.any()
    grad, singular = exact_gradient(trains, feeding, level_line(), traj)
    assert singular == 0
    derivative = np.sum(grad * direction)
    first, second = [], []
    for h in STEPS:
        shifted, _ = run(trains, feeding, commands + h * direction)
        first.append(abs(shifted - value))
        second.append(abs(shifted - value - h * derivative))
    assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
    # The second-order remainder is fitted over the three larger steps: at
    # h = 1e-7 it is ~3e-3 J, at the floor of Newton-tolerance noise in J'
    # (~1e-2 J on this 2.5e3 MJ run: central differences at h = 3e-7 leave
    # 0.02 J), where no slope can be read.
    assert slope(STEPS[:3], second[:3]) >= 1.8
    assert second[2] < 1e-5 * first[2]



def test_algorithm3_prices_a_train_beside_a_discharging_storage_by_both_sources():
    """A standing 3 MW load with the storage and the substation at its node
    (no line between): the storage on its discharge droop is a second source,
    its ampere worth e (it returns eta_d x 1 / eta_d of it at the end price),
    so the load's price is the conductance-weighted mean (E / R + e / R_d) /
    (1 / R + 1 / R_d) (eqns 17-18 with the storage's price)."""
    steps = 5
    trains = make_trains(1, aux_power_W=[3.0e6], origin_m=[0.0], departure_step=[steps], arrival_step=[steps])
    feeding = with_storage(position_m=0.0)
    traj = empty_trajectory(1, 1, steps, n_store=1)
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(1, enabled=False), traj)
    assert np.all(traj.storage_current_A[0] < 0.0)  # discharging, on its droop line
    price = np.zeros((1, steps))
    price_current(trains, feeding, traj, price)
    e = traj.voltage_V[0]
    np.testing.assert_allclose(price[0], (1500.0 / 0.05 + e / 0.05) / (1 / 0.05 + 1 / 0.05), rtol=1e-12)
