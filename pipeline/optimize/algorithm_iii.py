"""The paper's Algorithm III: each train by CG with clipping-off on its own
share of J' at the circuit's frozen voltages and prices, all trains in one
compiled call (kernels.best_response), then the circuit, until the voltages
settle (``algorithm3``); ``_split`` maps u in [-1, 1] to the commands.

Named for the paper's algorithm, not ``algorithm3.py``: a submodule of that
name would be shadowed by the function the package re-exports.
"""
from __future__ import annotations

import time

import numpy as np

from kernels import layout
from kernels.best_response import best_responses
from kernels.costate import price_current
from pipeline.model import simulation
from pipeline.model.case import CaseModel
from pipeline.optimize.kinks import projected_steps, stationarity
from pipeline.optimize.problem import MJ, Problem, WarmStart
from pipeline.optimize.results import OptimizationResult, _result, energy_MJ, max_voltage_change


def algorithm3(case: CaseModel, start: WarmStart) -> OptimizationResult:
    """The paper's Algorithm III (see the module docstring): a CG step per
    train at the frozen voltages and prices (algorithm3_inner_steps of
    them), then the circuit, until the voltages, J' and the terminal errors
    settle (docs/model.md sec. 5)."""
    started = time.perf_counter()
    problem = Problem(case)
    if problem.storage_size:
        raise ValueError("algorithm3 cannot optimise storage commands (pipeline.config refuses it): "
                         "use lbfgsb or exact_cg")
    settings = problem.settings
    terminal = problem.penalty
    n, steps = problem.shape
    u = start.commands[:problem.size] - start.commands[problem.size:]  # the paper's penalty, not start's terms
    traj = problem.run(_split(u))
    start_energy = energy_MJ(problem, traj)
    start_traj = traj
    history = [start_energy]
    objective_history, voltage_history = [], []  # step (g), per outer iteration
    value_now = problem.objective(traj, terminal)
    g_previous, d_previous, step_previous = np.zeros(problem.size), np.zeros(problem.size), np.zeros(n)
    moved_by_train = np.zeros(n, dtype=bool)
    work = (np.zeros((n, steps)), np.zeros((n, steps)), np.zeros((n, steps)), np.zeros((n, steps)),
            np.zeros((n, steps + 1)), np.zeros((n, steps + 1)),
            *(np.zeros(problem.size) for _ in range(4)), np.zeros((n, steps)))
    dv = np.inf
    spare = None  # the last iteration's run, which the next writes over
    status, reason = "max_iterations", "max_iterations"
    iteration = 0
    for iteration in range(1, settings.max_iterations + 1):  # noqa: B007 (the count is reported)
        # (b)-(e): every train alone at the frozen voltages and prices, in parallel.
        u_next = np.empty_like(u)
        _respond(problem, u, traj, terminal, (g_previous, d_previous, step_previous), u_next, moved_by_train, work,
                 settings.algorithm3_inner_steps)
        moved = bool(moved_by_train.any())
        if settings.algorithm3_steps == "diminishing":
            # A fixed point at a fold of the circuit is cycled round by full steps.
            u_next = u + min(1.0, settings.algorithm3_step_scale / iteration) * (u_next - u)
        # (f): the circuit for the new controls.
        traj_next = problem.run(_split(u_next), reuse=spare)
        value_next = problem.objective(traj_next, terminal)
        dv = max_voltage_change(traj, traj_next, settings.voltage_check_min_current_A)
        settled = abs(value_now - value_next) <= settings.energy_rtol * abs(value_next)
        history.append(energy_MJ(problem, traj_next))
        objective_history.append(MJ * value_next)
        voltage_history.append(dv)
        spare = traj if traj is not start_traj else None  # the result keeps the start's run
        u, traj, value_now = u_next, traj_next, value_next
        # (g): voltages settled, J' no longer moving, terminal conditions met.
        if dv <= settings.voltage_tolerance_V and settled and problem.terminal_met(traj):
            status, reason = "converged", _step_g_reason(problem, u, traj, terminal, value_now, work)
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
            step_previous[:] = 0.0  # every train's CG restarts
            continue
        if not moved:
            status, reason = "stalled", "no train's line search found a decrease"
            break
    x = _split(u)
    grad = problem.gradient(traj, terminal)
    return _result(problem, "algorithm3", x, traj, terminal, status=status, reason=reason, iterations=iteration,
                   dv=dv, started=started, history=history,
                   start=start_traj,
                   stationary=stationarity(x, grad, value_now), objective_history=tuple(objective_history),
                   voltage_history=tuple(voltage_history))


def _respond(problem: Problem, u: np.ndarray, traj: layout.Trajectory, terminal: layout.Terminal,
             cg_state: tuple, out_u: np.ndarray, out_moved: np.ndarray, work: tuple, inner_steps: int = 1) -> None:
    """Steps (b)-(e) at traj's voltages and prices (kernels.best_response):
    each train's ``inner_steps`` CG steps from u into out_u; ``cg_state``
    (last gradients, directions and steps) carried on; work[6] left holding
    each interval's projected gradient at the last step's start (at u for
    one step), the last entry of ``work`` the prices."""
    *arrays, price = work
    price_current(problem.trains, problem.feeding, traj, price)
    best_responses(u, problem.train_begin, problem.interval_first, problem.interval_length, traj.voltage_V, price,
                   traj.traction_scale, problem.trains, problem.line, problem.numerics, terminal,
                   problem.settings.overspeed_penalty_J_per_mps2_s, inner_steps, *cg_state, out_u, out_moved, *arrays)


def _step_g_reason(problem: Problem, u: np.ndarray, traj: layout.Trajectory, terminal: layout.Terminal,
                   value: float, work: tuple) -> str:
    """The stop reason of a run that met step (g), the paper's rule and
    Algorithm III's ``converged``. Step (g) measures change: an iteration
    whose steps have become short meets it as well as one at its fixed
    point (docs/decisions.md, "Algorithm III's diminishing steps"). So the
    reason says which: whether every train, at the frozen voltages and
    prices, is stationary by the exact methods' measure (no command moved
    within [-1, 1] lowers its share by more than stationarity_rtol of J'
    per unit, to first order)."""
    rtol = problem.settings.stationarity_rtol
    n = len(problem.train_slices)
    restart = (np.zeros(problem.size), np.zeros(problem.size), np.zeros(n))
    _respond(problem, u, traj, terminal, restart, np.empty_like(u), np.zeros(n, dtype=bool), work)
    steps = projected_steps(u, work[6], value, -1.0, 1.0)
    by_train = [float(np.max(steps[part], initial=0.0)) for part in problem.train_slices]
    worst = int(np.argmax(by_train))
    if by_train[worst] <= rtol:
        return "voltages and J' settled (step (g)) at a fixed point: every train stationary at the frozen voltages"
    return (f"voltages and J' settled (step (g)), not at a fixed point: train {worst}'s projected gradient at the "
            f"frozen voltages is {by_train[worst]:.2g} of J' ({by_train[worst] / rtol:.0f} x stationarity_rtol)")


def _split(u: np.ndarray) -> np.ndarray:
    """Interval u in [-1, 1] -> interval commands x = (a, b)."""
    return np.concatenate(simulation.split_control(u))
