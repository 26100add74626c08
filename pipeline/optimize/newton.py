"""``newton``: a projected Newton method on the exact Hessian-vector products.

Each iteration (Bertsekas 1982, in a trust region, Steihaug 1983):

- splits the commands into a free set and the rest. A command at a bound
  (within epsilon, Bertsekas's rule) whose gradient pushes it out is held,
  and sent to the bound within the trust radius. Each interval drives with
  one command at a time (the netting): while it powers, its brake command
  is held, and the other way round; at a = b = 0, the coasting kink, only
  the command whose gradient descends is freed (the steeper one if both
  do), so no free pair spans the netting's null direction a = b;
- minimises the quadratic model on the free set within the trust radius by
  truncated CG (to the boundary at negative curvature) with the exact
  products (Problem.hessian_vector);
- projects that step onto the bounds and takes the model's minimum along
  the projected step (one more product): projected, the CG step is no
  longer the model's minimiser, and often not a descent at full length;
- accepts it by the ratio of J''s gain to the model's, and sizes the trust
  radius by that ratio.

Where the radius has shrunk below 1e-6 with no gain, kink_descent looks
across J''s kinks, as for the other exact methods (exact._exact holds the
terminal conditions by its augmented Lagrangian around this inner solver).
The runs behind it: docs/optimiser_speed.md.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from kernels import layout
from pipeline import config
from pipeline.model.case import CaseModel
from pipeline.optimize.exact import _exact
from pipeline.optimize.kinks import AT_A_KINK, kink_descent, stationarity
from pipeline.optimize.problem import Problem, WarmStart
from pipeline.optimize.results import OptimizationResult

_LEAST_GAIN = 1e-8  # as exact._LEAST_GAIN: an iteration gaining less is no progress
_EPSILON = 1e-3     # Bertsekas's band: a command this near a bound, pushed out, is held [-]
_CG_MOST = 60       # products per Newton step at most
_TRUST_FIRST = 0.1  # first trust radius, in the commands' 2-norm [-]
_RELEASE = 1.0    # held commands are freed when the free ones gain less than this share of theirs


def free_commands(problem: Problem, x: np.ndarray, grad: np.ndarray, epsilon: float) -> np.ndarray:
    """The commands a Newton step moves (see the module's docstring)."""
    n = problem.size
    lower = x <= epsilon
    upper = x >= 1.0 - epsilon
    free = ~((lower & (grad > 0.0)) | (upper & (grad < 0.0)))
    a, b = x[:n], x[n:2 * n]
    ga, gb = grad[:n], grad[n:2 * n]
    free_a = free[:n] & (b == 0.0)
    free_b = free[n:2 * n] & (a == 0.0)
    both = free_a & free_b  # a = b = 0, both descending: the steeper one
    free_a &= ~both | (ga <= gb)
    free_b &= ~both | (gb < ga)
    free[:n], free[n:2 * n] = free_a, free_b
    return free


def steihaug_cg(product: Callable[[np.ndarray], np.ndarray], g: np.ndarray, radius: float, tolerance: float,
                most: int) -> tuple[np.ndarray, int]:
    """Approximately minimise g' d + d' H d / 2 within |d| <= radius by CG
    from d = 0 (Steihaug 1983): to the boundary along a direction of
    negative curvature or one that leaves the region. Returns (d, products)."""
    d = np.zeros_like(g)
    r = g.copy()
    p = -r
    rr = r @ r
    for used in range(1, most + 1):
        hp = product(p)
        curvature = p @ hp
        if curvature <= 0.0:
            return _to_boundary(d, p, radius), used
        alpha = rr / curvature
        if np.linalg.norm(d + alpha * p) >= radius:
            return _to_boundary(d, p, radius), used
        d = d + alpha * p
        r = r + alpha * hp
        rr_next = r @ r
        if np.sqrt(rr_next) <= tolerance:
            return d, used
        p = -r + (rr_next / rr) * p
        rr = rr_next
    return d, most


def _to_boundary(d: np.ndarray, p: np.ndarray, radius: float) -> np.ndarray:
    """The point d + tau p, tau >= 0, on the sphere |d + tau p| = radius."""
    dp, pp, dd = d @ p, p @ p, d @ d
    tau = (-dp + np.sqrt(dp * dp + pp * (radius * radius - dd))) / pp
    return d + tau * p


def newton_inner(problem: Problem, x: np.ndarray, terminal: layout.Terminal, settings: config.Optimizer,
                 budget: int, past_folds: bool) -> tuple:
    """The projected Newton method at fixed terminal terms.

    Returns (x, traj, value, grad, iterations, reason), as exact's inner solvers."""
    x = problem.net(x)
    traj = problem.run(x)
    value = problem.objective(traj, terminal)
    grad = problem.gradient(traj, terminal)
    radius = _TRUST_FIRST
    first_norm = None
    held = np.zeros(x.size, dtype=bool)
    last_good = radius
    for iteration in range(1, budget + 1):
        if stationarity(x, grad, value) <= settings.stationarity_rtol:
            return x, traj, value, grad, iteration - 1, "stationary"
        step_to_bounds = np.clip(x - grad, 0.0, 1.0) - x
        epsilon = min(_EPSILON, float(np.linalg.norm(step_to_bounds)))
        free = free_commands(problem, x, grad, epsilon)
        # A command that reached a bound stays held there while the others
        # still have more to gain: freed at once, it zig-zags on and off
        # the bound from one iteration to the next.
        at_bound = (x <= 0.0) | (x >= 1.0)
        release = free & held & at_bound
        if release.any() and np.linalg.norm(grad[free & ~release]) > _RELEASE * np.linalg.norm(grad[release]):
            free &= ~release
        d = np.zeros_like(x)
        lower = (x <= epsilon) & (grad > 0.0)
        upper = (x >= 1.0 - epsilon) & (grad < 0.0)
        d[lower] = -x[lower]
        d[upper] = 1.0 - x[upper]
        band = float(np.linalg.norm(d))
        if band > radius:  # the band's moves within the trust region too: J' can jump within 1e-3
            d *= radius / band
        g_free = grad[free]

        def product(v_free: np.ndarray, x: np.ndarray = x, free: np.ndarray = free) -> np.ndarray:
            v = np.zeros_like(x)
            v[free] = v_free
            return problem.hessian_vector(x, v, terminal)[free]
        if g_free.size:
            g_norm = float(np.linalg.norm(g_free))
            if first_norm is None:
                first_norm = g_norm
            forcing = min(0.1, np.sqrt(g_norm / first_norm))  # superlinear (Eisenstat and Walker)
            d[free], _ = steihaug_cg(product, g_free, radius, forcing * g_norm, _CG_MOST)
        # Projected onto the bounds, the step is no longer the model's
        # minimiser (its clipped commands were balancing the others): the
        # model's minimum along it, which the model finds exactly where no
        # kink lies between (a + b netted is the same point of J').
        s = problem.net(np.clip(x + d, 0.0, 1.0)) - x
        slope = float(grad @ s)
        curvature = float(s @ problem.hessian_vector(x, s, terminal))
        share = 1.0 if curvature <= 0.0 else min(1.0, max(0.0, -slope / curvature))
        s *= share
        s_free = s[free]
        predicted = -(share * slope + 0.5 * share * share * curvature)
        trial = problem.net(x + s)
        trial_traj = problem.run(trial)
        trial_value = problem.objective(trial_traj, terminal)
        actual = value - trial_value
        ratio = actual / predicted if predicted > 0.0 else -1.0
        length = float(np.linalg.norm(s_free))
        if ratio < 0.25:
            radius = 0.25 * max(length, 1e-12)
        elif ratio > 0.75 and length >= 0.9 * radius:
            radius = 2.0 * radius
        if ratio > 1e-4 and actual > _LEAST_GAIN * abs(trial_value):
            held = (free & ((trial <= 0.0) | (trial >= 1.0))) | (held & ~free)
            last_good = max(length, 1e-6)
            x, traj, value = trial, trial_traj, trial_value
            grad = problem.gradient(traj, terminal)
            continue
        if radius > 1e-6:
            continue
        better, _ = kink_descent(problem, x, terminal, value, grad, settings, past_folds)
        if better is None:
            return x, traj, value, grad, iteration, AT_A_KINK
        x = problem.net(better)
        traj = problem.run(x)
        value = problem.objective(traj, terminal)
        grad = problem.gradient(traj, terminal)
        radius = last_good
    return x, traj, value, grad, budget, "max_iterations"


def newton(case: CaseModel, start: WarmStart) -> OptimizationResult:
    return _exact(case, start, "newton", newton_inner)
