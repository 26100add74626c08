"""The exact methods' check for a local minimum (pipeline.optimize.curvature):
Lanczos finds a negative curvature far below a spectrum that spans 1e11, a
saddle is left along it, and a kink along it is told from a saddle."""
import numpy as np
import pytest

from pipeline import config
from pipeline.optimize import curvature


def spread_spectrum(size, negative, seed=0):
    """A symmetric matrix with the paper case's spectrum (docs/optimiser_speed.md:
    eigenvalues 1 to 1e11, the bulk within 1e5-1.2e7, two outliers at 4e10
    and 1e11) and, if given, one ``negative``, in a random basis; and that
    eigenvalue's unit eigenvector."""
    rng = np.random.default_rng(seed)
    tenth = size // 10
    values = np.concatenate([np.logspace(0.0, 5.0, tenth), np.logspace(5.0, np.log10(1.2e7), size - 2 * tenth),
                             np.logspace(np.log10(1.2e7), np.log10(5e8), tenth - 2), [4e10, 1e11]])
    if negative is not None:
        values[0] = negative
    basis, _ = np.linalg.qr(rng.standard_normal((size, size)))
    return (basis * values) @ basis.T, basis[:, 0]


@pytest.mark.parametrize("negative", [-1e6, -2e5])
def test_lanczos_finds_a_negative_curvature_below_a_spread_spectrum(negative):
    matrix, _ = spread_spectrum(200, negative)
    # In the steps the optimiser takes: Lanczos finds the ends of the spectrum
    # first, and -2e5 is near enough to the positive 1..1e5 to need 40 of them.
    theta, vectors = curvature.least_curvatures(lambda v: matrix @ v, 200, config.Optimizer().lanczos_steps)
    assert theta[0] == pytest.approx(negative, rel=1e-2)
    y = vectors[:, 0]
    assert np.linalg.norm(y) == pytest.approx(1.0)
    assert y @ matrix @ y == pytest.approx(theta[0], rel=1e-6)


def test_lanczos_sees_no_negative_curvature_where_there_is_none():
    matrix, _ = spread_spectrum(200, None)
    theta, _ = curvature.least_curvatures(lambda v: matrix @ v, 200, 30)
    assert theta[0] >= 1.0 - 1e-6


class Closed:
    """J'(x) = J0 + (x - c)' A (x - c) / 2 + kink |e'(x - c)|, with c inside
    [0, 1] and J0 the paper case's 2.5e8 J: a Problem's interface (run,
    objective, hessian_vector) in closed form. With kink = 0, c is a saddle along A's negative eigenvector e;
    with a kink steep enough, J' rises both ways along e there."""

    def __init__(self, size, negative, kink):
        self.matrix, self.e = spread_spectrum(size, negative, seed=1)
        self.centre = np.full(size, 0.5)
        self.kink = kink

    def run(self, x):
        return x

    def objective(self, x, terminal):
        d = x - self.centre
        return 2.5e8 + 0.5 * d @ self.matrix @ d + self.kink * abs(self.e @ d)

    def hessian_vector(self, x, v, terminal):
        return self.matrix @ v


def test_a_saddle_is_left_along_its_negative_curvature():
    problem = Closed(120, -1e6, kink=0.0)
    x = problem.centre
    value = problem.objective(x, None)
    found = curvature.curvature_check(problem, x, None, value, config.Optimizer())
    assert found.negative >= 1 and found.least_J == pytest.approx(-1e6, rel=1e-3)
    assert found.better is not None
    assert problem.objective(found.better, None) < value * (1.0 - config.Optimizer().energy_rtol)
    assert found.kinks == 0


def test_a_kink_along_the_negative_curvature_is_a_minimum():
    # The kink's slope beats the curvature's fall, 1e6 s / 2, over every probe step s <= 0.3.
    problem = Closed(120, -1e6, kink=3e5)
    x = problem.centre
    found = curvature.curvature_check(problem, x, None, problem.objective(x, None), config.Optimizer())
    assert found.better is None
    assert found.negative == 1 and found.kinks == 1


def test_commands_on_their_bounds_are_not_free():
    x = np.array([0.0, 1e-12, 0.3, 1.0 - 1e-12, 1.0])
    assert curvature.free_commands(x).tolist() == [False, False, True, False, False]
