"""Second-order check of a stationary point: is it a local minimum?

``least_curvatures`` runs Lanczos on the reduced Hessian (the exact
Hessian-vector products of Problem.hessian_vector restricted to the free
commands) and returns its most negative Ritz pairs; ``curvature_check``
probes J' both ways along each of them. A stationary point is a local
minimum only where no such probe lowers J'. J' has kinks (the diodes, the
netting, table knots: docs/optimiser_speed.md): there the Hessian of one
side can have negative curvature along a direction in which J' still
rises both ways, to first order; such a direction is a kink's, and counted.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kernels import layout
from pipeline import config
from pipeline.optimize.kinks import _AT_BOUND
from pipeline.optimize.problem import Problem

# Probe steps along a unit Ritz vector: the largest moves its commands by a
# few hundredths, where a negative curvature of the reduced Hessian's size
# (1e6 J on the paper case, against a J' of 2.5e8 J) lowers a smooth J' by
# well over energy_rtol; the smallest sees a saddle close by.
_PROBE_STEPS = (0.3, 0.1, 0.03, 0.01)
PROBED_DIRECTIONS = 3  # the most negative Ritz pairs probed


@dataclass(frozen=True)
class Curvature:
    """What ``curvature_check`` found at a stationary point."""
    least_J: float       # smallest Ritz value of the reduced Hessian [J per unit command^2]; nan: none free
    negative: int        # Ritz values below -tolerance
    kinks: int           # of the probed negative ones, along which J' rises both ways
    better: np.ndarray | None  # a point that lowers J' (then not a minimum), else None


def free_commands(x: np.ndarray) -> np.ndarray:
    """The commands strictly inside [0, 1]: those the reduced Hessian acts on.
    A command on a bound is held there by its gradient (or sits at the
    netting's kink a = b = 0, where no Hessian exists)."""
    return (x > _AT_BOUND) & (x < 1.0 - _AT_BOUND)


def least_curvatures(product: Callable[[np.ndarray], np.ndarray], size: int, steps: int,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Ritz values (ascending) and unit Ritz vectors (columns) of the
    symmetric operator ``product`` on vectors of ``size``, after ``steps``
    Lanczos steps with full reorthogonalisation (steps of a few tens: the
    cost is the products, not the basis). Lanczos finds the ends of the
    spectrum first, so a negative end well apart from zero shows in a few
    tens of steps even where the positive end is at 1e11."""
    rng = np.random.default_rng(seed)
    basis = np.empty((min(steps, size), size))
    q = rng.standard_normal(size)
    q /= np.linalg.norm(q)
    diagonal, off = [], []
    for k in range(basis.shape[0]):
        basis[k] = q
        w = product(q)
        diagonal.append(float(q @ w))
        w -= basis[:k + 1].T @ (basis[:k + 1] @ w)
        w -= basis[:k + 1].T @ (basis[:k + 1] @ w)  # twice is enough (Kahan, Parlett)
        beta = float(np.linalg.norm(w))
        if beta <= 1e-12 * max(abs(d) for d in diagonal):
            break  # an invariant subspace: its Ritz values are eigenvalues
        off.append(beta)
        q = w / beta
    m = len(diagonal)
    tridiagonal = np.diag(diagonal) + np.diag(off[:m - 1], 1) + np.diag(off[:m - 1], -1)
    theta, s = np.linalg.eigh(tridiagonal)
    return theta, basis[:m].T @ s


def curvature_check(problem: Problem, x: np.ndarray, terminal: layout.Terminal, value: float,
                    settings: config.Optimizer) -> Curvature:
    """Lanczos on the reduced Hessian at a stationary x (``lanczos_steps``
    products), then J' at x +- step * y along its ``PROBED_DIRECTIONS`` most
    negative Ritz vectors y below -curvature_rtol |J'|. The best probe that
    lowers J' by more than energy_rtol |J'| is returned as ``better``: x is
    then a saddle, not a minimum. ``value``: J' at x."""
    free = free_commands(x)
    size = int(free.sum())
    if size == 0:
        return Curvature(float("nan"), 0, 0, None)

    def product(v: np.ndarray) -> np.ndarray:
        full = np.zeros_like(x)
        full[free] = v
        return problem.hessian_vector(x, full, terminal)[free]

    theta, vectors = least_curvatures(product, size, settings.lanczos_steps)
    tolerance = settings.curvature_rtol * abs(value)
    negative = np.nonzero(theta < -tolerance)[0]
    best, best_value, kinks = None, value - settings.energy_rtol * abs(value), 0
    for i in negative[:PROBED_DIRECTIONS]:
        direction = np.zeros_like(x)
        direction[free] = vectors[:, i]
        rises = True
        for step in _PROBE_STEPS:
            for sign in (1.0, -1.0):
                trial = np.clip(x + sign * step * direction, 0.0, 1.0)
                trial_value = problem.objective(problem.run(trial), terminal)
                rises = rises and trial_value > value
                if trial_value < best_value:
                    best, best_value = trial, trial_value
        kinks += rises
    return Curvature(float(theta[0]), int(negative.size), int(kinks), best)
