"""The exact methods: ``lbfgsb`` and ``exact_cg``.

Both are ``_exact``, an augmented Lagrangian on the terminal conditions
around an inner solver at fixed terminal terms (``_lbfgsb_inner``,
``_cg_inner``), each on the exact gradient within [0, 1] and restarted
across kinks by kink_descent. Its first weights are ``scaled_penalty``'s:
the paper's, softened by how sensitive each train's arrival is to its
commands (``arrival_gradients``, one adjoint per group of
``running_together``).
"""
from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import scipy.optimize

from kernels import layout
from pipeline import config
from pipeline.model import passing
from pipeline.model.case import CaseModel
from pipeline.optimize.curvature import PROBED_DIRECTIONS, Curvature, curvature_check
from pipeline.optimize.kinks import AT_A_KINK, STATIONARY, kink_descent, projected_gradient, stationarity
from pipeline.optimize.line_search import clipped_line_search, conjugate_direction, first_step
from pipeline.optimize.problem import Problem, WarmStart
from pipeline.optimize.results import OptimizationResult, _result, energy_MJ, max_voltage_change

# An iteration of the exact methods that lowers J' by less than this share of
# it is no progress: L-BFGS-B's ftol, and CG's restart. Their stationarity
# test seldom fires on J''s kinks, so this is where most runs end, at
# kink_descent; 1e-8 halves the iterations of 1e-12 for the same J, where
# 1e-7 costs J (the runs: docs/optimiser_speed.md).
_LEAST_GAIN = 1e-8

# What an inner solver of the exact methods returns: (x, traj, value, grad, iterations, reason).
_InnerResult = tuple[np.ndarray, layout.Trajectory, float, np.ndarray, int, str]
_InnerSolver = Callable[[Problem, np.ndarray, layout.Terminal, config.Optimizer, int, bool], _InnerResult]


def _cg_inner(problem: Problem, x: np.ndarray, terminal: layout.Terminal, settings: config.Optimizer,
              budget: int, past_folds: bool) -> _InnerResult:
    """Projected CG with clipping-off on the exact gradient, at fixed terminal terms.

    Returns (x, traj, value, grad, iterations, reason)."""
    traj = problem.run(x)
    value = problem.objective(traj, terminal)
    g_previous = d_previous = None
    step_previous = 0.0

    def phi(trial: np.ndarray) -> tuple[float, layout.Trajectory]:
        trial_traj = problem.run(trial)
        return problem.objective(trial_traj, terminal), trial_traj

    grad = problem.gradient(traj, terminal)
    for iteration in range(1, budget + 1):
        g = projected_gradient(x, grad)
        if stationarity(x, grad, value) <= settings.stationarity_rtol:
            return x, traj, value, grad, iteration - 1, "stationary"
        d = conjugate_direction(g, g_previous, d_previous)
        step, x_next, value_next, traj_next = clipped_line_search(
            phi, x, d, g, value, first_step(d, step_previous), 0.0, 1.0)
        progress = step > 0.0 and value - value_next > _LEAST_GAIN * abs(value_next)
        if step > 0.0:
            # Netted (the same J'), so CG meets the coasting kink at the bounds a = b = 0:
            # left free on the diagonal a = b, it ends higher (docs/optimiser_speed.md).
            x, traj, value = problem.net(x_next), traj_next, value_next
            grad = problem.gradient(traj, terminal)
        if progress:
            g_previous, d_previous, step_previous = g, d, step
        elif g_previous is not None:
            g_previous, step_previous = None, 0.0  # restart with steepest descent
        else:
            better, _ = kink_descent(problem, x, terminal, value, grad, settings, past_folds)
            if better is None:
                return x, traj, value, grad, iteration, AT_A_KINK
            x = better  # across the kink, then CG again
            value, traj = phi(x)
            grad = problem.gradient(traj, terminal)
    return x, traj, value, grad, budget, "max_iterations"


def _lbfgsb_inner(problem: Problem, x: np.ndarray, terminal: layout.Terminal, settings: config.Optimizer,
                  budget: int, past_folds: bool) -> _InnerResult:
    """L-BFGS-B on the exact gradient within [0, 1], at fixed terminal terms.

    Returns (x, traj, value, grad, iterations, reason). J' has kinks (diodes,
    squeezing, the B_max corner) where the curvature memory goes stale and
    L-BFGS-B stops short; it is restarted from there while a restart pays,
    and from the point kink_descent finds across the kink when one does not.
    """
    cache = {}
    # J' is handed over relative to its value where each L-BFGS-B run starts,
    # so its gtol is stationarity_rtol there (see the loop).
    scale = [1.0]

    def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
        traj = problem.run(z, reuse=cache.pop("traj", None))  # the last point's: only the cache held it
        value = problem.objective(traj, terminal)
        grad = problem.gradient(traj, terminal)
        cache.update(z=z.copy(), traj=traj, value=value, grad=grad)
        return value / scale[0], grad / scale[0]

    fun(x)
    used = 0
    reason = "max_iterations"
    low, high = np.zeros(x.size), np.ones(x.size)  # arrays: a list of pairs takes seconds on many trains
    held = np.zeros(x.size, dtype=bool)
    while used < budget:
        before = cache["value"]
        # Commands kink_descent held (those before a jump it stepped past)
        # stay where they are for this run: L-BFGS-B's first step along the
        # whole gradient would cross the jump again, and the restart gain nothing.
        bounds = scipy.optimize.Bounds(np.where(held, cache["z"], low), np.where(held, cache["z"], high))
        held[:] = False
        # Rescaled at every restart: a start far off target has a J' many
        # times its optimum's, and a gtol relative to that start lets
        # L-BFGS-B stop far from stationary (then misread as a kink).
        scale[0] = max(abs(before), 1e-300)
        outcome = scipy.optimize.minimize(
            fun, cache["z"], jac=True, method="L-BFGS-B", bounds=bounds,
            options={"maxiter": budget - used, "ftol": _LEAST_GAIN, "gtol": settings.stationarity_rtol,
                     "maxcor": 30})
        used += max(int(outcome.nit), 1)
        if not np.array_equal(cache["z"], outcome.x):
            fun(outcome.x)
        if stationarity(cache["z"], cache["grad"], cache["value"]) <= settings.stationarity_rtol:
            reason = "stationary"
            break
        if before - cache["value"] <= settings.energy_rtol * abs(cache["value"]):
            better, held = kink_descent(problem, cache["z"], terminal, cache["value"], cache["grad"], settings,
                                        past_folds)
            if better is None:
                reason = AT_A_KINK
                break
            fun(better)  # across the kink, then L-BFGS-B afresh from there
            used += 1
            reason = f"stalled: {outcome.message}"
    return cache["z"], cache["traj"], cache["value"], cache["grad"], used, reason


def _exact(case: CaseModel, start: WarmStart, method: str, inner: _InnerSolver) -> OptimizationResult:
    """An augmented Lagrangian around the inner solver: multipliers on
    s(t_f) - L and v(t_f) (from ``start``'s terminal terms), the penalty
    raised when the terminal errors do not shrink fast enough. Each
    subproblem gets half of the iterations left."""
    started = time.perf_counter()
    problem = Problem(case)
    settings = problem.settings
    mu_s = start.terminal.position_multiplier_J_per_m.copy()
    mu_v = start.terminal.speed_multiplier_J_per_mps.copy()
    rho_s = start.terminal.position_weight_J_per_m2.copy()
    rho_v = start.terminal.speed_weight_J_per_mps2.copy()
    # A commanded storage's schedule starts at 0: on its voltage law alone (joint).
    x = np.clip(np.concatenate([start.commands, np.zeros(2 * problem.storage_size)]), 0.0, 1.0)
    traj = problem.run(x)
    start_energy = energy_MJ(problem, traj)
    start_traj = traj
    history = [start_energy]
    iterations = 0
    previous_violation = np.inf
    ran_out = False
    status, reason = "max_iterations", "max_iterations"
    least_curvature = float("nan")
    saddles = 0
    previous = None
    terminal = problem.penalty
    first = x
    retried = False
    past_folds = False
    softened = bool(np.any(rho_s < problem.penalty.position_weight_J_per_m2)
                    or np.any(rho_v < problem.penalty.speed_weight_J_per_mps2))
    for _ in range(settings.max_outer_iterations):
        remaining = settings.max_iterations - iterations
        if remaining <= 0:
            status, reason = "max_iterations", "max_iterations"
            break
        terminal = layout.Terminal(mu_s.copy(), rho_s.copy(), mu_v.copy(), rho_v.copy())
        previous = traj
        budget = max(1, remaining // 2)
        x, traj, value, grad, used, reason = inner(problem, x, terminal, settings, budget, past_folds)
        iterations += used
        ran_out = used >= budget
        history.append(energy_MJ(problem, traj))
        gap, speed = problem.terminal_gaps(traj)
        bound = passing.bound_values(problem.passing, traj)
        violation = max(np.max(np.abs(gap)) / settings.position_tolerance_m,
                        np.max(speed) / settings.speed_tolerance_mps,
                        np.max(bound, initial=0.0) / settings.position_tolerance_m)
        if violation <= 1.0:
            if reason not in STATIONARY:
                status = "stalled"
                continue  # on target but not stationary: spend more iterations
            x = problem.net(x)  # the same J'; the Hessian then has no null pairs a = b
            curvature = curvature_check(problem, x, terminal, value, settings)
            least_curvature = curvature.least_J
            if curvature.better is None:
                status = "converged"
                reason = f"{reason}; a local minimum: {_minimum_kind(curvature, settings)}"
                if saddles:
                    reason += f", after leaving {saddles} saddle{'s' if saddles > 1 else ''}"
                break
            # A saddle: descend again from the lower side.
            saddles += 1
            x, traj = curvature.better, problem.run(curvature.better)
            value, grad = problem.objective(traj, terminal), problem.gradient(traj, terminal)
            status, reason = "stalled", "a saddle (J' falls along negative curvature), outer iterations used up"
            continue
        at_a_stop = reason in STATIONARY
        status, reason = "stalled", f"terminal conditions not met ({reason})"
        if softened and at_a_stop and violation > 0.9 * previous_violation:
            # New multipliers, and the subproblem ends at a "kink" not a tenth
            # nearer the target: a jump of J' (soft weights let a train crest a
            # hump at walking pace, a hair less command leaves it short). Start
            # again from the first commands with the multipliers learned; trapped
            # again, with the paper's weights and none. From here on kink_descent
            # also steps past the circuit's folds (the runs: docs/optimiser_speed.md).
            x = first
            past_folds = True
            if retried:
                softened = False
                mu_s, mu_v = np.zeros_like(mu_s), np.zeros_like(mu_v)
                rho_s = problem.penalty.position_weight_J_per_m2.copy()
                rho_v = problem.penalty.speed_weight_J_per_mps2.copy()
            retried = True
            previous_violation = np.inf
            traj = problem.run(x)  # what the run returns if no outer iteration is left
            value, grad = problem.objective(traj, terminal), problem.gradient(traj, terminal)
            continue
        mu_s += rho_s * gap
        mu_v += rho_v * speed
        grown = violation > 0.25 * previous_violation
        problem.passing = problem.passing._replace(
            multiplier_J_per_m=np.maximum(0.0, problem.passing.multiplier_J_per_m
                                          + problem.passing.weight_J_per_m2 * bound),
            weight_J_per_m2=problem.passing.weight_J_per_m2 * (10.0 if grown else 1.0))
        if grown:
            rho_s *= 10.0
            rho_v *= 10.0
        previous_violation = violation
    if status != "converged" and ran_out:
        # Graded lines with several trains can need 10^4 iterations and more,
        # so say which budget to raise.
        status = "max_iterations"
        reason = (f"{iterations} of {settings.max_iterations} iterations used, J' still falling"
                  f"{'' if violation <= 1.0 else ' and the terminal conditions not met'}: "
                  "raise optimizer.max_iterations")
    dv = max_voltage_change(previous, traj, settings.voltage_check_min_current_A)
    return _result(problem, method, x, traj, terminal, status=status, reason=reason, iterations=iterations,
                   dv=dv, started=started, history=history,
                   start=start_traj, stationary=stationarity(x, grad, value), least_curvature=least_curvature)


def _minimum_kind(curvature: Curvature, settings: config.Optimizer) -> str:
    """Why the curvature check found a local minimum, for the stop reason."""
    if curvature.negative == 0:
        return f"no negative curvature in {settings.lanczos_steps} Lanczos steps"
    return (f"J' rises both ways along {curvature.kinks} of the {min(curvature.negative, PROBED_DIRECTIONS)} most "
            f"negative of {curvature.negative} negative curvatures (kinks; least {curvature.least_J:.3g} J)")


def exact_cg(case: CaseModel, start: WarmStart) -> OptimizationResult:
    return _exact(case, start, "exact_cg", _cg_inner)


def lbfgsb(case: CaseModel, start: WarmStart) -> OptimizationResult:
    return _exact(case, start, "lbfgsb", _lbfgsb_inner)


# What the paper's weights were tuned on: its trains' arrivals move by at
# most 620 m and 12 m/s per unit of a change of all their commands, in the
# norm sqrt(sum over intervals of (d/dx_i)^2 / interval length), which
# does not change with the control interval (measured: docs/optimiser_speed.md).
_PAPER_SENSITIVITY = (620.0, 12.0)  # [m / s^0.5], [(m/s) / s^0.5]
_SOFTEST = 1e-3  # no weight below this share of the configured one [-]


def running_together(case: CaseModel) -> list[list[int]]:
    """The trains in groups of which no two run at the same time, as few
    groups as that allows (by departure, each into the first group it
    fits). One adjoint serves a whole group: a train's commands move the
    arrival of another only through the line's voltage while both run (or
    through a third train that overlaps both, which the groups ignore)."""
    groups, ends = [], []
    for j in sorted(range(len(case.trains)), key=lambda j: case.trains[j].departure_s):
        train = case.trains[j]
        free = next((g for g, end in enumerate(ends) if end <= train.departure_s), None)
        if free is None:
            groups.append([])
            ends.append(0.0)
            free = len(groups) - 1
        groups[free].append(j)
        ends[free] = train.arrival_s
    return groups


def arrival_gradients(problem: Problem, x: np.ndarray) -> list[tuple[list[int], np.ndarray, np.ndarray]]:
    """Per group of running_together: its trains, and d(sum of their s_j(t_f))/dx
    [m] and d(sum of their v_j(t_f))/dx [m/s] at commands x, (x.size,) each:
    the adjoint of J' with unit multipliers on the group's terminal terms,
    less that of J alone (J' is linear in the multipliers). For a group of
    one, those are its train's. 2G + 1 adjoints for G groups, however many
    trains run in a day."""
    traj = problem.run(x)
    n = len(problem.case.trains)
    none = np.zeros(n)
    energy_only = problem.gradient(traj, layout.Terminal(none, none, none, none))
    out = []
    for group in running_together(problem.case):
        unit = np.zeros(n)
        unit[group] = 1.0
        out.append((group, problem.gradient(traj, layout.Terminal(unit, none, none, none)) - energy_only,
                    problem.gradient(traj, layout.Terminal(none, none, unit, none)) - energy_only))
    return out


def scaled_penalty(problem: Problem, x: np.ndarray) -> layout.Terminal:
    """The augmented Lagrangian's first weights: the paper's, softened for
    each train whose arrival is more sensitive to its commands at x than the
    paper's trains' (arrival_gradients, in _PAPER_SENSITIVITY's norm), so
    that the penalty's curvature along its own steepest direction,
    rho_j |ds_j/dx|^2, is at most what the paper's weights give there. A
    long run on a grade is up to 50 times as sensitive, and there the
    penalty's stiffness, not the kinks, made L-BFGS-B crawl (the runs:
    docs/optimiser_speed.md). The multiplier updates meet the terminal conditions. A train that
    stands still before its arrival time (sensitivity 0) keeps the paper's
    weight. ``x``: the trains' commands (storages start idle). Its cost:
    2G + 1 adjoints and one forward run (arrival_gradients)."""
    n = len(problem.case.trains)
    full = np.clip(np.concatenate([x, np.zeros(2 * problem.storage_size)]), 0.0, 1.0)
    held_s = np.concatenate([np.tile(problem.interval_length, 2), np.ones(2 * problem.storage_size)]
                            ) * problem.case.dt_s
    # A train's sensitivity counts every command but its group-mates' own
    # (where two of a group share a neighbour, its share counts for both).
    blocks = problem.blocks()
    sensitivity = np.zeros((2, n))
    for group, *by_kind in arrival_gradients(problem, full):
        for j in group:
            counted = np.ones(full.size, bool)
            for mate in group:
                counted[blocks[mate]] = mate == j
            for kind, g in enumerate(by_kind):
                sensitivity[kind, j] = np.sqrt((g[counted] ** 2 / held_s[counted]).sum())
    weights = []
    for paper_weight, reference, own in zip(
            (problem.penalty.position_weight_J_per_m2, problem.penalty.speed_weight_J_per_mps2),
            _PAPER_SENSITIVITY, sensitivity):
        share = np.clip((reference / np.where(own > 0.0, own, np.inf)) ** 2, _SOFTEST, 1.0)
        weights.append(paper_weight * np.where(own > 0.0, share, 1.0))
    none = np.zeros(n)
    return layout.Terminal(none, weights[0], none.copy(), weights[1])
