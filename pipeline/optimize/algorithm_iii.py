"""The paper's Algorithm III: each train by CG with clipping-off on its own
share of J' at the circuit's frozen voltages and prices, then the circuit,
until the voltages settle (``algorithm3``); ``_split`` and
``descent_gradient`` handle u in [-1, 1] and its kink at coasting.

Named for the paper's algorithm, not ``algorithm3.py``: a submodule of that
name would be shadowed by the function the package re-exports.
"""
from __future__ import annotations

import time

import numpy as np

from kernels import layout
from kernels.costate import integrate_train_frozen, price_current, sweep_costate_frozen
from pipeline.model import simulation
from pipeline.model.case import CaseModel
from pipeline.optimize.kinks import stationarity
from pipeline.optimize.line_search import clipped_line_search, conjugate_direction, first_step
from pipeline.optimize.problem import Problem, WarmStart
from pipeline.optimize.results import OptimizationResult, _result, energy_MJ, max_voltage_change


def algorithm3(case: CaseModel, start: WarmStart) -> OptimizationResult:
    """The paper's Algorithm III (see the module docstring): one CG step per
    train at the frozen voltages and prices, then the circuit, until the
    voltages, J' and the terminal errors settle (docs/model.md sec. 5)."""
    started = time.perf_counter()
    problem = Problem(case)
    if problem.storage_size:
        raise ValueError("algorithm3 cannot optimise storage commands (pipeline.config refuses it): "
                         "use lbfgsb or exact_cg")
    settings = problem.settings
    terminal = problem.penalty
    penalty = settings.overspeed_penalty_J_per_mps2_s
    n, steps = problem.shape
    u = start.commands[:problem.size] - start.commands[problem.size:]  # the paper's penalty, not start's terms
    traj = problem.run(_split(u))
    start_energy = energy_MJ(problem, traj)
    start_traj = traj
    history = [start_energy]
    value_now = problem.objective(traj, terminal)
    distance = np.zeros(steps + 1)
    speed = np.zeros(steps + 1)
    grad_a = np.zeros((n, steps))
    grad_b = np.zeros((n, steps))
    price = np.zeros((n, steps))
    g_previous, d_previous, step_previous = [None] * n, [None] * n, np.zeros(n)
    dv = np.inf
    status, reason = "max_iterations", "max_iterations"
    iteration = 0
    for iteration in range(1, settings.max_iterations + 1):  # noqa: B007 (the count is reported)
        # (b)-(e): every train alone at the frozen voltages and prices.
        price_current(problem.trains, problem.feeding, traj, price)
        a, b = problem.expand(_split(u))
        u_next = u.copy()
        moved = False
        for j, part in enumerate(problem.train_slices):
            # Train j's own rows only: with all trains' per trial, an outer
            # iteration costs N^2 K (docs/optimiser_speed.md).
            def train_cost(u_train: np.ndarray, j: int = j, traj: layout.Trajectory = traj,
                           terminal: layout.Terminal = terminal) -> tuple[float, None]:
                ta, tb = problem.train_steps(j, u_train)
                return integrate_train_frozen(
                    j, ta, tb, traj.voltage_V[j], price[j], traj.traction_scale, problem.trains,
                    problem.line, problem.numerics, terminal, penalty, distance, speed), None

            value, _ = train_cost(u[part])
            sweep_costate_frozen(j, a[j], b[j], traj.voltage_V[j], price[j], traj.traction_scale,
                                 distance, speed, problem.trains, problem.line, problem.numerics,
                                 terminal, penalty, grad_a[j], grad_b[j])
            by_a, by_b = problem.reduce_train(j, grad_a[j], grad_b[j])
            g = descent_gradient(by_a, -by_b, u[part])
            d = conjugate_direction(g, g_previous[j], d_previous[j])
            step, u_next[part], _, _ = clipped_line_search(
                train_cost, u[part], d, g, value, first_step(d, step_previous[j]), -1.0, 1.0)
            if step > 0.0:
                g_previous[j], d_previous[j], step_previous[j] = g, d, step
                moved = True
            else:
                g_previous[j], step_previous[j] = None, 0.0  # restart CG next time
        if settings.algorithm3_steps == "diminishing":
            # A fixed point at a fold of the circuit is cycled round by full steps.
            u_next = u + min(1.0, settings.algorithm3_step_scale / iteration) * (u_next - u)
        # (f): the circuit for the new controls.
        traj_next = problem.run(_split(u_next))
        value_next = problem.objective(traj_next, terminal)
        dv = max_voltage_change(traj, traj_next, settings.voltage_check_min_current_A)
        settled = abs(value_now - value_next) <= settings.energy_rtol * abs(value_next)
        history.append(energy_MJ(problem, traj_next))
        u, traj, value_now = u_next, traj_next, value_next
        # (g): voltages settled, J' no longer moving, terminal conditions met.
        if dv <= settings.voltage_tolerance_V and settled and problem.terminal_met(traj):
            status, reason = "converged", "voltages and J' settled"
            break
        if settings.algorithm3_steps == "diminishing" and dv <= settings.voltage_tolerance_V and settled:
            # Settled off target: the penalty's residual; move its multipliers.
            gap, speed_end = problem.terminal_gaps(traj)
            terminal = terminal._replace(
                position_multiplier_J_per_m=terminal.position_multiplier_J_per_m
                + terminal.position_weight_J_per_m2 * gap,
                speed_multiplier_J_per_mps=terminal.speed_multiplier_J_per_mps
                + terminal.speed_weight_J_per_mps2 * speed_end)
            value_now = problem.objective(traj, terminal)
            g_previous, step_previous = [None] * n, np.zeros(n)
            continue
        if not moved:
            status, reason = "stalled", "no train's line search found a decrease"
            break
    x = _split(u)
    grad = problem.gradient(traj, terminal)
    return _result(problem, "algorithm3", x, traj, terminal, status=status, reason=reason, iterations=iteration,
                   dv=dv, started=started, history=history,
                   start=start_traj,
                   stationary=stationarity(x, grad, value_now))


def _split(u: np.ndarray) -> np.ndarray:
    """Interval u in [-1, 1] -> interval commands x = (a, b)."""
    return np.concatenate(simulation.split_control(u))


def descent_gradient(plus: np.ndarray, minus: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The gradient in u a projected descent method should follow.

    At u = 0 the smaller one-sided slope in the direction of descent (the
    minimum-norm subgradient), zero if both sides rise; at a bound, zero where
    descent would leave [-1, 1] (clipping-off).
    """
    g = np.where(u == 0.0, np.where(plus < 0.0, plus, np.where(minus > 0.0, minus, 0.0)),
                 np.where(u > 0.0, plus, minus))
    both = (u == 0.0) & (plus < 0.0) & (minus > 0.0)
    g = np.where(both & (-minus < plus), minus, g)
    g = np.where((u >= 1.0) & (g < 0.0), 0.0, g)
    return np.where((u <= -1.0) & (g > 0.0), 0.0, g)
