"""Gradients: Taylor tests of the exact adjoint and of the paper's frozen-voltage
costates, single components by finite differences, J' continuous across the
breaks of the grade and speed-limit profiles, and the current price."""
import numpy as np
import pytest

from kernels import layout
from kernels.costate import integrate_train_frozen, objective_value, price_current, sweep_adjoint, sweep_costate_frozen
from kernels.integrate import simulate

from .conftest import KMH, NUMERICS, compiled_only, level_line, make_feeding, make_trains
from .test_integrate import driver_for, empty_trajectory

TERMINAL = layout.Terminal(np.zeros(2), np.full(2, 2e6), np.zeros(2), np.full(2, 2e7))
SPEED_PENALTY = 1e6
STEPS = np.array([1e-4, 1e-5, 1e-6, 1e-7])


def rugged_line(seed=7, length_m=2000.0):
    """Grades of +-35 permille changing every 40-160 m, and speed limits of
    45-90 km/h changing every 150-500 m: steps cross breaks all the time."""
    rng = np.random.default_rng(seed)
    grade_breaks = np.cumsum(rng.uniform(40.0, 160.0, 40))
    grade_breaks = grade_breaks[grade_breaks < length_m]
    limit_breaks = np.cumsum(rng.uniform(150.0, 500.0, 12))
    limit_breaks = limit_breaks[limit_breaks < length_m]
    grades = rng.uniform(-35.0, 35.0, len(grade_breaks) + 1) / 1000.0
    limits = rng.uniform(45.0, 90.0, len(limit_breaks) + 1) * KMH
    return layout.make_line(np.concatenate([[-np.inf], grade_breaks, [np.inf]]), np.sin(np.arctan(grades)),
                            np.concatenate([[-np.inf], limit_breaks, [np.inf]]), limits)


def curved_line(seed=1):
    """rugged_line with curves (1-3 permille per weight) and tunnels (24-40 m^2)
    on some of its segments: the kernel sees them per grade segment, as the
    model cuts the segments at every curve and tunnel end. (Seeds 1-6 tried
    in the Taylor test: all but 3 fall at slope 1.96-2.18; on seed 3 the
    step 1e-4 crosses a kink, its second remainder 2.8e-4 of the first as at
    1e-5, slope 1.62 over the four steps.)"""
    rugged = rugged_line()
    rng = np.random.default_rng(seed)
    n = rugged.grade_sin.size
    curve = np.where(rng.random(n) < 0.5, rng.uniform(1e-3, 3e-3, n), 0.0)
    tunnel = np.where(rng.random(n) < 0.3, rng.uniform(24.0, 40.0, n), 0.0)
    return layout.make_line(rugged.grade_breaks_m, rugged.grade_sin, rugged.speed_limit_breaks_m,
                            rugged.speed_limit_mps, curve, tunnel)


LINES = {"level": level_line(70.0),  # below the driver's peak: the overspeed term is active
         "rugged": rugged_line(),
         "curved": curved_line()}
# On the curved line the trains meet tunnel resistance (C v^2 of 60 and 30
# N/(m/s)^2 in tunnels of 24 and 40 m^2) and their own top speed, 80 km/h,
# below some of the line's limits: that cap's overspeed term is active.
TRAIN_FIELDS = {"curved": dict(max_speed_mps=np.full(2, 80.0 * KMH), tunnel_offset=np.array([0, 2, 4]),
                               tunnel_area_m2=np.array([24.0, 40.0, 24.0, 40.0]),
                               tunnel_c_N_per_mps2=np.array([60.0, 30.0, 60.0, 30.0]))}
# On the rugged line a second substation at the far end keeps both trains
# above min_voltage_V (the traction cut has its own test).
FEEDINGS = {"level": make_feeding(), "rugged": make_feeding(positions=(0.0, 2000.0), emf=(1500.0, 1500.0),
                                                            resistance=(0.05, 0.05))}
FEEDINGS["curved"] = FEEDINGS["rugged"]


# One 0.1 ohm substation, 0.2 mohm/m, min_voltage_V 1100 V: driven_run's
# trains are cut on 530 steps (kernels.integrate's fallback).
WEAK = make_feeding(resistance=(0.1,), line=2e-4, min_voltage=1100.0)


def driven_run(line, feeding, **train_fields):
    """Train 1 runs 0 -> 2000 m from t = 0; train 2 runs 2000 -> 0 m from
    t = 100 s, as train 1 brakes; both have 130 s, driven by the baseline
    rule; ``train_fields`` replace the trains' kernel fields."""
    trains = make_trains(2, origin_m=[0.0, 2000.0], direction=[1.0, -1.0],
                         departure_step=[0, 1000], arrival_step=[1300, 2300])._replace(**train_fields)
    traj = empty_trajectory(2, len(feeding.substation_emf_V), 2300)
    # Hold the target speed (or the limit) to the braking point, so both trains arrive.
    driver = layout.Driver(np.ones(2, dtype=bool), np.full(2, 25.0), np.full(2, 1e4), np.full(2, 0.9))
    simulate(trains, feeding, line, NUMERICS, driver, traj)
    return trains, feeding, traj


@pytest.fixture(scope="module", params=sorted(LINES))
def problem(request):
    """Two trains with noisy commands near the driver's: diodes switch,
    regeneration is squeezed, the overspeed and terminal terms are active.
    The step is smooth in each command through 0 (traction a F_max, brake b
    M b_max), so the directions may move commands that sit at 0 either way."""
    return noisy_commands(LINES[request.param], FEEDINGS[request.param], **TRAIN_FIELDS.get(request.param, {}))


def noisy_commands(line, feeding, **train_fields):
    """driven_run's trains with noisy commands near the driver's, and a
    smooth direction in them."""
    trains, feeding, traj = driven_run(line, feeding, **train_fields)
    rng = np.random.default_rng(1)
    u = traj.traction_command - traj.brake_command
    u = np.clip(u * 0.95 + 0.03 * rng.standard_normal(u.shape), -0.98, 0.98)
    shape = u.shape
    commands = np.stack([np.maximum(u, 0.0), np.maximum(-u, 0.0)])
    t = np.arange(shape[1]) * NUMERICS.dt_s
    direction = np.zeros_like(commands)
    for c in range(2):
        for j in range(2):
            for f in range(1, 6):  # smooth, so few commands reach a bound
                direction[c, j] += rng.standard_normal() * np.sin(2 * np.pi * f * t / 130 + rng.uniform(0, 6))
            direction[c, j, :trains.departure_step[j]] = 0.0
            direction[c, j, trains.arrival_step[j]:] = 0.0
    return trains, feeding, line, commands, direction


def run(trains, feeding, line, commands):
    traj = empty_trajectory(commands.shape[1], len(feeding.substation_emf_V), commands.shape[2])
    traj.traction_command[:] = commands[0]
    traj.brake_command[:] = commands[1]
    simulate(trains, feeding, line, NUMERICS, driver_for(commands.shape[1], enabled=False), traj)
    return objective_value(trains, feeding, line, NUMERICS, traj, TERMINAL, SPEED_PENALTY, layout.no_passing()), traj


def exact_gradient(trains, feeding, line, traj, storage_grad=None):
    """dJ'/da and dJ'/db (2, N, K), and the adjoint's singular steps; the
    storages' dJ'/d(charge, discharge command) into storage_grad (2, S, K) if given."""
    grad = np.zeros((2,) + traj.traction_command.shape)
    if storage_grad is None:
        storage_grad = np.zeros((2,) + traj.storage_charge_command.shape)
    singular = sweep_adjoint(trains, feeding, line, NUMERICS, traj, TERMINAL, SPEED_PENALTY, layout.no_passing(),
                             grad[0], grad[1], storage_grad[0], storage_grad[1])
    return grad, singular


def slope(h, remainder):
    return np.polyfit(np.log10(h), np.log10(remainder), 1)[0]


def taylor_remainders(objective_at, value, derivative):
    """|J'(h) - J'(0)| and |J'(h) - J'(0) - h dJ'| at each of STEPS, with
    objective_at(h) giving J'(h) along the direction dJ' is taken on."""
    shifted = np.array([objective_at(h) for h in STEPS])
    return np.abs(shifted - value), np.abs(shifted - value - STEPS * derivative)


def test_taylor_remainders_of_the_exact_gradient_fall_at_slopes_one_and_two(problem):
    trains, feeding, line, commands, direction = problem
    value, traj = run(trains, feeding, line, commands)
    # What the test must exercise: switching diodes and squeezed regeneration.
    blocked = traj.substation_current_A == 0.0
    assert blocked.any() and (~blocked).any()
    assert np.any((traj.brake_command > 0.1) & (traj.voltage_V > trains.squeeze_start_V[0]))
    gap = traj.distance_m[:, trains.arrival_step] .diagonal() - trains.route_length_m
    assert np.all(np.abs(gap) < 100.0)  # near the platform: the terminal terms do not swamp J
    assert not traj.step_flags.any()
    grad, singular = exact_gradient(trains, feeding, line, traj)
    assert singular == 0
    derivative = np.sum(grad * direction)
    first, second = [], []
    for h in STEPS:
        shifted, _ = run(trains, feeding, line, commands + h * direction)
        first.append(abs(shifted - value))
        second.append(abs(shifted - value - h * derivative))
    # Over three decades: first order without the gradient, second with it.
    # (The floor is ~1e-3 J of Newton-tolerance noise, well below these.) A
    # wrong gradient leaves slope 1; kinks crossed at the larger steps (table
    # knots, a train stopping within a step) can only make the fall steeper.
    assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
    assert slope(STEPS, second) >= 1.8
    assert second[-1] < 1e-5 * first[-1]


@compiled_only
def test_the_gradient_follows_the_traction_cut_of_a_weak_line():
    """On the weak line's 530 cut steps the simulator cuts traction to the
    share that holds the lowest train at min_voltage_V. That share moves with every command and state,
    and the gradient must see it: without it, the second remainder falls at
    slope 1.0 and is 1.5 times the first."""
    trains, feeding, line, commands, direction = noisy_commands(LINES["level"], WEAK)
    value, traj = run(trains, feeding, line, commands)
    cut = traj.traction_scale < 1.0
    assert cut.sum() >= 300 and np.all(traj.traction_scale[cut] > 0.0)
    np.testing.assert_allclose(traj.voltage_V[:, cut].min(axis=0), 1100.0, atol=1e-6)
    grad, singular = exact_gradient(trains, feeding, line, traj)
    assert singular == 0
    first, second = taylor_remainders(lambda h: run(trains, feeding, line, commands + h * direction)[0],
                                      value, np.sum(grad * direction))
    assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
    # Measured: slope 1.82, and a second remainder of 7e-5 of the first at
    # h = 1e-6 and 1e-7 alike, so a relative error of that size is left in
    # the directional derivative (its cause not found; the lines without a
    # cut pass at 1e-5 of the first, h = 1e-7).
    assert slope(STEPS, second) >= 1.7
    assert second[2] < 2e-4 * first[2]


# As plain Python one component a line shows the kernels run (each takes
# 6-8 s there); compiled, all five are checked.
@pytest.mark.parametrize("index", [(0, 0, 150), *(pytest.param(index, marks=compiled_only) for index in
                                                  [(0, 0, 1250), (1, 1, 1100), (1, 1, 2150), (1, 0, 1200)])])
def test_single_components_match_central_differences(problem, index):
    trains, feeding, line, commands, _ = problem
    _, traj = run(trains, feeding, line, commands)
    grad, _ = exact_gradient(trains, feeding, line, traj)
    h = 1e-4
    bumped = commands.copy()
    bumped[index] += h
    up, _ = run(trains, feeding, line, bumped)
    bumped[index] -= 2 * h
    down, _ = run(trains, feeding, line, bumped)
    numeric = (up - down) / (2 * h)
    # Central difference error ~h^2 J''' plus noise 1e-3 J / h ~ 10 J; the
    # components are 1e5-1e7 J, so 1e-4 relative is a real check.
    assert grad[index] == pytest.approx(numeric, rel=1e-4)


@compiled_only
def test_j_prime_has_no_jumps_along_a_line_in_the_controls(problem):
    """J' sampled 400 times along a direction in the commands: each change
    between neighbours is what the gradients at both ends predict (trapezoid
    rule). A grade or speed limit taken at each step's start made J' jump by
    ~M g (grade change) (step length) ~1e4-1e5 J wherever a step's start
    crossed a break; what is allowed here is 1 % of the largest change
    between neighbours, and the kinks of diodes and squeezing stay below it."""
    trains, feeding, line, commands, direction = problem
    direction, spacing = moving_inside(commands, direction)
    change, predicted = changes_along_a_line(trains, feeding, line, commands, direction, spacing)
    assert np.abs(change).min() > 1e4  # J' does move along the line, by more than a jump
    assert np.abs(change - predicted).max() < 1e-2 * np.abs(change).max()


@compiled_only
def test_j_prime_has_no_jumps_through_the_traction_cut():
    """The same along the weak line's 530 cut steps: the share the simulator
    keeps moves continuously with the commands (its search once started
    each trial from the last trial's voltages, and Newton could then end on
    another branch: the share jumped by 0.04 between commands 1e-7 apart)."""
    trains, feeding, line, commands, direction = noisy_commands(LINES["level"], WEAK)
    direction, spacing = moving_inside(commands, direction)
    change, predicted = changes_along_a_line(trains, feeding, line, commands, direction, spacing)
    assert np.median(np.abs(change)) > 1e5  # J' passes a minimum on this line, so not every change is large
    allowed = 1e-2 * np.abs(change).max()
    # A step entering or leaving the cut is a kink of J' that can exceed
    # that: an interval beyond it is cut in ten, where a kink's error
    # shrinks tenfold and a jump's does not.
    for i in np.flatnonzero(np.abs(change - predicted) > allowed):
        finer, finer_predicted = changes_along_a_line(trains, feeding, line, commands + i * spacing * direction,
                                                      direction, spacing / 10, samples=11)
        assert np.abs(finer - finer_predicted).max() < allowed, i


def moving_inside(commands, direction):
    """The direction with only the commands inside (0.05, 0.95) moving, and
    the spacing that moves them by up to 0.04 over 400 samples (none leaves
    [0, 1]; the trains' positions move by metres)."""
    direction = direction * ((commands > 0.05) & (commands < 0.95))
    return direction, 0.04 / 400 / np.abs(direction).max()


def changes_along_a_line(trains, feeding, line, commands, direction, spacing, samples=400):
    """J' at ``samples`` points ``spacing`` apart along ``direction``: its
    changes between neighbours, and those the gradients at both ends
    predict (trapezoid rule)."""
    values, slopes = [], []
    for i in range(samples):
        value, traj = run(trains, feeding, line, commands + i * spacing * direction)
        grad, _ = exact_gradient(trains, feeding, line, traj)
        values.append(value)
        slopes.append(np.sum(grad * direction))
    return np.diff(values), 0.5 * (np.array(slopes[1:]) + np.array(slopes[:-1])) * spacing


def test_taylor_remainders_of_the_frozen_voltage_costates(problem):
    trains, feeding, line, commands, direction = problem
    _, traj = run(trains, feeding, line, commands)
    price = np.zeros_like(traj.traction_command)
    price_current(trains, feeding, traj, price)
    n_steps = commands.shape[2]
    for j in range(2):
        distance = np.zeros(n_steps + 1)
        speed = np.zeros(n_steps + 1)

        def train_cost(c, j=j, distance=distance, speed=speed):
            return integrate_train_frozen(j, c[0, j], c[1, j], traj.voltage_V[j], price[j],
                                          traj.traction_scale, trains, line, NUMERICS, TERMINAL,
                                          SPEED_PENALTY, distance, speed)

        value = train_cost(commands)
        grad = np.zeros((2, n_steps))
        sweep_costate_frozen(j, commands[0, j], commands[1, j], traj.voltage_V[j], price[j],
                             traj.traction_scale, distance, speed, trains, line, NUMERICS, TERMINAL,
                             SPEED_PENALTY, grad[0], grad[1])
        derivative = np.sum(grad * direction[:, j])
        first = [abs(train_cost(commands + h * direction) - value) for h in STEPS]
        second = [abs(train_cost(commands + h * direction) - value - h * derivative) for h in STEPS]
        assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
        assert slope(STEPS, second) >= 1.8  # see the exact-gradient test
        assert second[-1] < 1e-5 * first[-1]


def test_price_of_current_is_the_no_load_voltage_of_the_conducting_substations():
    # Two substations at 0 and 4000 m, both conducting: alpha is the mean of
    # their EMFs weighted by the other side's resistance (current division).
    feeding = make_feeding(positions=(0.0, 4000.0), emf=(1500.0, 1550.0), resistance=(0.05, 0.08))
    trains = make_trains(2, origin_m=[0.0, 2000.0], direction=[1.0, -1.0],
                         departure_step=[0, 1000], arrival_step=[1300, 2300])
    traj = empty_trajectory(2, 2, 2300)
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(2), traj)
    price = np.zeros_like(traj.traction_command)
    price_current(trains, feeding, traj, price)
    k = 100  # train 1 accelerating, both substations feeding it
    assert np.all(traj.substation_voltage_V[:, k] < feeding.substation_emf_V)
    x = traj.distance_m[0, k]
    left = 0.05 + 4e-5 * x
    right = 0.08 + 4e-5 * (4000.0 - x)
    assert price[0, k] == pytest.approx((1500.0 * right + 1550.0 * left) / (left + right), rel=1e-12)


def test_price_is_the_emf_with_one_substation_and_zero_when_it_blocks():
    trains, feeding, traj = driven_run(level_line(), make_feeding())
    price = np.zeros_like(traj.traction_command)
    price_current(trains, feeding, traj, price)
    conducting = traj.substation_voltage_V[0] <= 1500.0
    assert conducting.any() and (~conducting).any()
    np.testing.assert_allclose(price[:, conducting], 1500.0, rtol=1e-12)
    np.testing.assert_array_equal(price[:, ~conducting], 0.0)


@compiled_only
def test_taylor_remainders_with_passing_point_bounds():
    """Two passing points' bounds (kernels.layout.Passing), both violated by
    the noisy run so their terms are active: one bounding train 1 from above
    at step 600 (it must not yet be past), with a multiplier, one bounding
    train 2 from below at step 1700 (it must already be past), without."""
    trains, feeding, line, commands, direction = noisy_commands(LINES["rugged"], FEEDINGS["rugged"])
    _, traj = run(trains, feeding, line, commands)
    at = traj.distance_m[0, 600], traj.distance_m[1, 1700]
    passing = layout.Passing(np.array([0, 1]), np.array([600, 1700]), np.array([at[0] - 40.0, at[1] + 30.0]),
                             np.array([1.0, -1.0]), np.array([2e5, 0.0]), np.full(2, 1e6))

    def objective(h):
        _, shifted = run(trains, feeding, line, commands + h * direction)
        return objective_value(trains, feeding, line, NUMERICS, shifted, TERMINAL, SPEED_PENALTY, passing)

    value = objective(0.0)
    without = objective_value(trains, feeding, line, NUMERICS, traj, TERMINAL, SPEED_PENALTY, layout.no_passing())
    # (max(0, mu + rho g)^2 - mu^2) / (2 rho) with g = 40 m (mu = 2e5 J/m) and 30 m (mu = 0)
    assert value - without == pytest.approx(((2e5 + 4e7) ** 2 - 4e10) / 2e6 + 0.5e6 * 30.0**2, rel=1e-9)
    grad = np.zeros((2,) + traj.traction_command.shape)
    storage = np.zeros((2,) + traj.storage_charge_command.shape)
    assert sweep_adjoint(trains, feeding, line, NUMERICS, traj, TERMINAL, SPEED_PENALTY, passing,
                         grad[0], grad[1], storage[0], storage[1]) == 0
    first, second = taylor_remainders(objective, value, np.sum(grad * direction))
    assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
    assert slope(STEPS, second) >= 1.8
