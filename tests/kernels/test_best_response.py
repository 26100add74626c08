"""Algorithm III's per-train steps in one call (kernels.best_response): the
trains are independent, so the threads change nothing, and each train that
moves lowers its own share U_j at the frozen voltages."""
import numba
import numpy as np
import pytest

from kernels.best_response import best_responses
from kernels.costate import integrate_train_frozen, price_current
from kernels.intervals import spread

from .conftest import AS_PYTHON, NUMERICS
from .test_costate import FEEDINGS, LINES, SPEED_PENALTY, TERMINAL, driven_run, run

INTERVAL_STEPS = 10


def intervals(trains, n_steps):
    """Each train's 1 s intervals over its run: (train_begin, first_step, length)."""
    begin, first, length = [0], [], []
    for j in range(trains.mass_kg.shape[0]):
        for k in range(trains.departure_step[j], trains.arrival_step[j], INTERVAL_STEPS):
            first.append(k)
            length.append(min(INTERVAL_STEPS, trains.arrival_step[j] - k))
        begin.append(len(first))
    return np.array(begin), np.array(first), np.array(length)


def one_outer_step(threads, inner_steps=1, calls=1):
    """Steps (b)-(e) on test_costate's rugged line from the driver's interval
    means, on ``threads`` threads, ``calls`` times in a row at the same
    frozen voltages with ``inner_steps`` CG steps each: the start, the new
    commands, which trains moved, the CG memory, and U_j as a function of
    commands."""
    trains, feeding, traj = driven_run(LINES["rugged"], FEEDINGS["rugged"])
    line = LINES["rugged"]
    n, steps = traj.traction_command.shape
    begin, first, length = intervals(trains, steps)
    u = np.array([np.mean(traj.traction_command[j, k:k + m] - traj.brake_command[j, k:k + m])
                  for j in range(n) for k, m in zip(first[begin[j]:begin[j + 1]], length[begin[j]:begin[j + 1]])])
    per_step = expand(u, trains, begin, first, length, steps)
    _, traj = run(trains, feeding, line, np.stack([np.maximum(per_step, 0.0), np.maximum(-per_step, 0.0)]))
    price = np.zeros((n, steps))
    price_current(trains, feeding, traj, price)
    size = u.size
    memory = [np.zeros(size), np.zeros(size), np.zeros(n)]
    out_u, moved = u.copy(), np.zeros(n, dtype=bool)
    work = (*(np.zeros((n, steps)) for _ in range(4)), np.zeros((n, steps + 1)), np.zeros((n, steps + 1)),
            *(np.zeros(size) for _ in range(4)))
    if not AS_PYTHON:
        numba.set_num_threads(threads)
    try:
        for _ in range(calls):
            best_responses(out_u.copy(), begin, first, length, traj.voltage_V, price, traj.traction_scale, trains,
                           line, NUMERICS, TERMINAL, SPEED_PENALTY, inner_steps, *memory, out_u, moved, *work)
    finally:
        if not AS_PYTHON:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    def own_share(j, commands):
        a = np.maximum(expand(commands, trains, begin, first, length, steps)[j], 0.0)
        b = np.maximum(-expand(commands, trains, begin, first, length, steps)[j], 0.0)
        return integrate_train_frozen(j, a, b, traj.voltage_V[j], price[j], traj.traction_scale, trains, line,
                                      NUMERICS, TERMINAL, SPEED_PENALTY, np.zeros(steps + 1), np.zeros(steps + 1))
    return u, out_u, moved, memory, own_share


def expand(u, trains, begin, first, length, steps):
    """Interval u -> (N, K) per-step u."""
    out = np.zeros((trains.mass_kg.shape[0], steps))
    spread(u, np.repeat(np.arange(out.shape[0]), np.diff(begin)), first, length, out)
    return out


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2 and not AS_PYTHON, reason="one core")
def test_the_trains_steps_are_the_same_on_one_thread_and_on_two():
    _, one, moved_one, memory_one, _ = one_outer_step(1)
    _, two, moved_two, memory_two, _ = one_outer_step(2)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(moved_one, moved_two)
    for a, b in zip(memory_one, memory_two):
        np.testing.assert_array_equal(a, b)


def test_each_train_that_moves_lowers_its_own_share_within_the_bounds():
    u, new, moved, (_, _, step), own_share = one_outer_step(2)
    assert moved.all()
    assert np.all(np.abs(new) <= 1.0) and not np.array_equal(new, u)
    for j in range(moved.size):
        assert step[j] > 0.0
        assert own_share(j, new) < own_share(j, u)


def test_steps_taken_in_one_call_are_the_steps_of_as_many_calls():
    _, one_call, _, memory_one, own_share = one_outer_step(2, inner_steps=3)
    u, three_calls, _, memory_three, _ = one_outer_step(2, calls=3)
    np.testing.assert_array_equal(one_call, three_calls)
    for a, b in zip(memory_one, memory_three):
        np.testing.assert_array_equal(a, b)
    _, first, _, _, _ = one_outer_step(2)
    for j in range(memory_one[2].size):
        assert own_share(j, one_call) < own_share(j, first) < own_share(j, u)
