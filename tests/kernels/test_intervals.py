"""Interval commands <-> per-step arrays, against numpy's fancy indexing."""
import numpy as np

from kernels.intervals import gather, spread


def intervals():
    """Two trains on 12 steps: train 0 steps 2-8 in intervals of 3, 3, 1; train 1 steps 0-3 in one."""
    return (np.array([0, 0, 0, 1]), np.array([2, 5, 8, 0]), np.array([3, 3, 1, 4]))


def test_spread_writes_each_intervals_value_over_its_steps_and_nothing_else():
    train, first, length = intervals()
    out = np.full((2, 12), -1.0)
    spread(np.array([0.1, 0.2, 0.3, 0.4]), train, first, length, out)
    expected = np.full((2, 12), -1.0)
    expected[0, 2:5], expected[0, 5:8], expected[0, 8] = 0.1, 0.2, 0.3
    expected[1, 0:4] = 0.4
    np.testing.assert_array_equal(out, expected)


def test_gather_lists_every_intervals_steps_in_order():
    train, first, length = intervals()
    per_step = np.random.default_rng(0).random((2, 12))
    out = np.empty(length.sum())
    gather(per_step, train, first, length, out)
    rows = np.repeat(train, length)
    cols = np.concatenate([np.arange(k0, k0 + m) for k0, m in zip(first, length)])
    np.testing.assert_array_equal(out, per_step[rows, cols])
