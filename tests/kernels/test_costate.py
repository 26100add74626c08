"""Gradients: Taylor tests of the exact adjoint and of the paper's frozen-voltage
costates, single components by finite differences, and the current price."""
import numpy as np
import pytest

from kernels import layout
from kernels.costate import (integrate_train_frozen, objective_value, price_current,
                             sweep_adjoint, sweep_costate_frozen)
from kernels.integrate import simulate

from .conftest import NUMERICS, level_line, make_feeding
from .test_integrate import driver_for, empty_trajectory, two_train_run

LINE = level_line(70.0)  # below the driver's peak, so the overspeed term is active
TERMINAL = layout.Terminal(np.zeros(2), np.full(2, 2e6), np.zeros(2), np.full(2, 2e7))
SPEED_PENALTY = 1e6
STEPS = np.array([1e-4, 1e-5, 1e-6, 1e-7])


def slope(h, remainder):
    return np.polyfit(np.log10(h), np.log10(remainder), 1)[0]


@pytest.fixture(scope="module")
def problem():
    """Two trains with noisy controls near the driver's: diodes switch,
    regeneration is squeezed, the overspeed and terminal terms are active."""
    trains, feeding, traj = two_train_run()
    rng = np.random.default_rng(1)
    u = np.clip(traj.u * 0.95 + 0.03 * rng.standard_normal(traj.u.shape), -0.98, 0.98)
    t = np.arange(u.shape[1]) * NUMERICS.dt_s
    direction = np.zeros_like(u)
    for j in range(2):
        for f in range(1, 6):  # smooth, so few controls cross the kink at u = 0
            direction[j] += rng.standard_normal() * np.sin(2 * np.pi * f * t / 130 + rng.uniform(0, 6))
        direction[j, :trains.departure_step[j]] = 0.0
        direction[j, trains.arrival_step[j]:] = 0.0
    return trains, feeding, u, direction


def run(trains, feeding, u):
    traj = empty_trajectory(len(u), 1, u.shape[1])
    traj.u[:] = u
    simulate(trains, feeding, LINE, NUMERICS, driver_for(len(u), enabled=False), traj)
    return objective_value(trains, feeding, LINE, NUMERICS, traj, TERMINAL, SPEED_PENALTY), traj


def exact_gradient(trains, feeding, traj):
    plus = np.zeros_like(traj.u)
    minus = np.zeros_like(traj.u)
    singular = sweep_adjoint(trains, feeding, LINE, NUMERICS, traj, TERMINAL, SPEED_PENALTY, plus, minus)
    return plus, minus, singular


def test_taylor_remainders_of_the_exact_gradient_fall_at_slopes_one_and_two(problem):
    trains, feeding, u, direction = problem
    value, traj = run(trains, feeding, u)
    # What the test must exercise: switching diodes and squeezed regeneration.
    blocked = traj.substation_current_A[0] == 0.0
    assert blocked.any() and (~blocked).any()
    assert np.any((traj.u < 0) & (traj.voltage_V > trains.squeeze_start_V[0]))
    assert not traj.step_flags.any()
    plus, minus, singular = exact_gradient(trains, feeding, traj)
    assert singular == 0
    np.testing.assert_array_equal(plus, minus)  # no control sits exactly at 0
    derivative = np.sum(plus * direction)
    first, second = [], []
    for h in STEPS:
        shifted, _ = run(trains, feeding, u + h * direction)
        first.append(abs(shifted - value))
        second.append(abs(shifted - value - h * derivative))
    # Over three decades: first order without the gradient, second with it.
    # (The floor is ~1e-3 J of Newton-tolerance noise, well below these.) A
    # wrong gradient leaves slope 1; kinks crossed at the larger steps (table
    # knots, a train stopping within a step) can only make the fall steeper.
    assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
    assert slope(STEPS, second) >= 1.8
    assert second[-1] < 1e-5 * first[-1]


@pytest.mark.parametrize("index", [(0, 150), (0, 1250), (1, 1100), (1, 2150)])
def test_single_components_match_central_differences(problem, index):
    trains, feeding, u, _ = problem
    _, traj = run(trains, feeding, u)
    plus, _, _ = exact_gradient(trains, feeding, traj)
    h = 1e-4
    bumped = u.copy()
    bumped[index] += h
    up, _ = run(trains, feeding, bumped)
    bumped[index] -= 2 * h
    down, _ = run(trains, feeding, bumped)
    numeric = (up - down) / (2 * h)
    # Central difference error ~h^2 J''' plus noise 1e-3 J / h ~ 10 J; the
    # components are 1e5-1e7 J, so 1e-4 relative is a real check.
    assert plus[index] == pytest.approx(numeric, rel=1e-4)


def test_taylor_remainders_of_the_frozen_voltage_costates(problem):
    trains, feeding, u, direction = problem
    _, traj = run(trains, feeding, u)
    price = np.zeros_like(traj.u)
    price_current(trains, feeding, traj, price)
    n_steps = u.shape[1]
    for j in range(2):
        distance = np.zeros(n_steps + 1)
        speed = np.zeros(n_steps + 1)

        def train_cost(controls):
            return integrate_train_frozen(j, controls, traj.voltage_V[j], price[j], traj.traction_scale,
                                          trains, LINE, NUMERICS, TERMINAL, SPEED_PENALTY, distance, speed)

        value = train_cost(u[j])
        plus = np.zeros(n_steps)
        minus = np.zeros(n_steps)
        sweep_costate_frozen(j, u[j], traj.voltage_V[j], price[j], traj.traction_scale, distance, speed,
                             trains, LINE, NUMERICS, TERMINAL, SPEED_PENALTY, plus, minus)
        derivative = np.sum(plus * direction[j])
        first = [abs(train_cost(u[j] + h * direction[j]) - value) for h in STEPS]
        second = [abs(train_cost(u[j] + h * direction[j]) - value - h * derivative) for h in STEPS]
        assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
        assert slope(STEPS, second) >= 1.8  # see the exact-gradient test
        assert second[-1] < 1e-5 * first[-1]


def test_price_of_current_is_the_no_load_voltage_of_the_conducting_substations():
    # Two substations at 0 and 4000 m, both conducting: alpha is the mean of
    # their EMFs weighted by the other side's resistance (current division).
    trains, _, traj = two_train_run(feeding=make_feeding(
        positions=(0.0, 4000.0), emf=(1500.0, 1550.0), resistance=(0.05, 0.08)))
    feeding = make_feeding(positions=(0.0, 4000.0), emf=(1500.0, 1550.0), resistance=(0.05, 0.08))
    price = np.zeros_like(traj.u)
    price_current(trains, feeding, traj, price)
    k = 100  # train 1 accelerating, both substations feeding it
    assert np.all(traj.substation_voltage_V[:, k] < feeding.substation_emf_V)
    x = traj.distance_m[0, k]
    left = 0.05 + 4e-5 * x
    right = 0.08 + 4e-5 * (4000.0 - x)
    assert price[0, k] == pytest.approx((1500.0 * right + 1550.0 * left) / (left + right), rel=1e-12)


def test_price_is_the_emf_with_one_substation_and_zero_when_it_blocks():
    trains, feeding, traj = two_train_run()
    price = np.zeros_like(traj.u)
    price_current(trains, feeding, traj, price)
    conducting = traj.substation_voltage_V[0] <= 1500.0
    assert conducting.any() and (~conducting).any()
    np.testing.assert_allclose(price[:, conducting], 1500.0, rtol=1e-12)
    np.testing.assert_array_equal(price[:, ~conducting], 0.0)
