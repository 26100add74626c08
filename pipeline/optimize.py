"""Energy-optimal controls of all trains (MODEL.md sec. 4).

Three methods, chosen by ``optimizer.method``:

- ``algorithm3``: the paper's simplified parallel method. Each outer
  iteration freezes the pantograph voltages and the KCL price of current at
  the last circuit solve; every train then takes one conjugate-gradient step
  with clipping-off on its own share U_j of J' (eqn 18), its costates (16)
  neglecting the circuit multipliers; the circuit is then solved for the new
  controls. The terminal conditions are the paper's penalty (eqn 11).
- ``exact_cg``: the same CG with clipping-off on the exact gradient of J'
  through the circuit (Algorithm I, kernels.costate.sweep_adjoint).
- ``lbfgsb``: scipy's L-BFGS-B on the exact gradient, the control split into
  traction and braking parts so the kink at u = 0 sits on a bound.

The exact methods meet the terminal conditions by an augmented Lagrangian
around the same penalty. Every result records how and why it stopped.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from kernels import layout
from kernels.costate import (integrate_train_frozen, objective_value, price_current,
                             sweep_adjoint, sweep_costate_frozen)
from pipeline import baseline, energy, simulation
from pipeline.config import Optimizer
from pipeline.model import CaseModel

MJ = 1e-6
_ARMIJO = 1e-4  # sufficient-decrease constant of the line searches


@dataclass(frozen=True)
class OptimizationResult:
    method: str
    u: np.ndarray                     # (N, K) optimal controls [-]
    trajectory: layout.Trajectory     # forward run at u
    energy_MJ: float                  # J, eqn (1)
    objective_MJ: float               # J' with the final terminal terms
    converged: bool
    stop_reason: str
    iterations: int
    function_evaluations: int
    gradient_evaluations: int
    terminal_position_error_m: float  # worst train
    terminal_speed_error_mps: float
    max_voltage_change_V: float       # between the last two iterates
    wall_s: float
    history_MJ: tuple = field(default_factory=tuple)  # J per iteration


class Problem:
    """J' of a case and its gradients, counting evaluations."""

    def __init__(self, case: CaseModel, settings: Optimizer):
        self.case = case
        self.settings = settings
        self.trains = case.kernel_trains()
        self.feeding = case.kernel_feeding()
        self.line = case.kernel_line()
        self.numerics = case.kernel_numerics()
        n = len(case.trains)
        self.active = np.zeros((n, case.n_steps), dtype=bool)
        # Controls are held over intervals of control_interval_s from each
        # departure: x holds one value per interval, trains end to end.
        per_interval = max(1, case.step_of(settings.control_interval_s))
        self.train_slices = []
        starts, owner = [], []
        for j, train in enumerate(case.trains):
            first, last = case.step_of(train.departure_s), case.step_of(train.arrival_s)
            self.active[j, first:last] = True
            begin = len(starts)
            starts += list(range(first, last, per_interval))
            owner += [j] * (len(starts) - begin)
            self.train_slices.append(slice(begin, len(starts)))
        self.interval_train = np.array(owner)
        self.interval_start = np.array(starts)
        self.interval_length = np.array([min(per_interval, case.step_of(case.trains[j].arrival_s) - k)
                                         for j, k in zip(owner, starts)])
        self._rows = np.repeat(self.interval_train, self.interval_length)
        self._cols = np.concatenate([np.arange(k, k + n) for k, n in zip(starts, self.interval_length)])
        self._offsets = np.concatenate([[0], np.cumsum(self.interval_length)[:-1]])
        self.penalty = layout.Terminal(
            np.zeros(n), np.full(n, 2.0 * settings.position_penalty_J_per_m2),
            np.zeros(n), np.full(n, 2.0 * settings.speed_penalty_J_per_mps2))
        self.function_evaluations = 0
        self.gradient_evaluations = 0

    def expand(self, x: np.ndarray) -> np.ndarray:
        """Per-interval controls x -> per-step controls u (N, K)."""
        u = np.zeros(self.active.shape)
        u[self._rows, self._cols] = np.repeat(x, self.interval_length)
        return u

    def reduce(self, g: np.ndarray) -> np.ndarray:
        """Per-step gradient (N, K) -> gradient by the interval controls."""
        return np.add.reduceat(g[self._rows, self._cols], self._offsets)

    def sample(self, u: np.ndarray) -> np.ndarray:
        """Interval controls of a per-step u: each interval's first step."""
        return u[self.interval_train, self.interval_start].copy()

    def run(self, u: np.ndarray) -> layout.Trajectory:
        self.function_evaluations += 1
        return simulation.run(self.case, u=u)

    def objective(self, traj, terminal) -> float:
        return objective_value(self.trains, self.feeding, self.line, self.numerics, traj, terminal,
                               self.settings.overspeed_penalty_J_per_mps2_s)

    def exact_gradient(self, traj, terminal):
        """dJ'/du from above and below, (N, K) each. [J]"""
        self.gradient_evaluations += 1
        plus = np.zeros_like(traj.u)
        minus = np.zeros_like(traj.u)
        sweep_adjoint(self.trains, self.feeding, self.line, self.numerics, traj, terminal,
                      self.settings.overspeed_penalty_J_per_mps2_s, plus, minus)
        return plus, minus

    def terminal_gaps(self, traj):
        """s - L [m] and v [m/s] of every train at its arrival, (N,) each."""
        return baseline.terminal_gaps(self.case, traj)

    def terminal_met(self, traj) -> bool:
        gap, speed = self.terminal_gaps(traj)
        return bool(np.all(np.abs(gap) <= self.settings.position_tolerance_m)
                    and np.all(speed <= self.settings.speed_tolerance_mps))


def descent_gradient(plus, minus, u):
    """The gradient a projected descent method should follow.

    At u = 0 the smaller one-sided slope in the direction of descent (the
    minimum-norm subgradient), zero if both sides rise; at a bound, zero where
    descent would leave [-1, 1] (clipping-off).
    """
    g = np.where(u == 0.0, np.where(plus < 0.0, plus, np.where(minus > 0.0, minus, 0.0)), plus)
    both = (u == 0.0) & (plus < 0.0) & (minus > 0.0)
    g = np.where(both & (-minus < plus), minus, g)
    g = np.where((u >= 1.0) & (g < 0.0), 0.0, g)
    return np.where((u <= -1.0) & (g > 0.0), 0.0, g)


def conjugate_direction(g, g_previous, d_previous):
    """Polak-Ribiere+ direction, restarted to steepest descent when it does not descend."""
    if g_previous is None:
        return -g
    denominator = float(np.dot(g_previous, g_previous))
    beta = max(0.0, float(np.dot(g, g - g_previous)) / denominator) if denominator > 0 else 0.0
    d = -g + beta * d_previous
    if np.dot(d, g) >= 0.0:
        return -g
    return d


def clipped_line_search(phi, u, d, g, value, first_step, max_halvings=40):
    """Backtracking Armijo search on phi(clip(u + a d, -1, 1)), then one
    step to the minimum of the parabola through phi(0), phi'(0), phi(a):
    conjugate directions need near-exact line minima to stay conjugate.

    Returns (step, new u, new value, extra) where extra is phi's second
    return; step 0 when no decrease was found.
    """
    step = first_step
    slope = float(np.dot(g, d))
    for _ in range(max_halvings):
        trial = np.clip(u + step * d, -1.0, 1.0)
        trial_value, extra = phi(trial)
        if trial_value <= value + _ARMIJO * float(np.dot(g, trial - u)):
            curvature = trial_value - value - slope * step
            if curvature > 0.0:
                better = -0.5 * slope * step * step / curvature
                if 0.1 * step < better < 10.0 * step and abs(better - step) > 0.05 * step:
                    refined = np.clip(u + better * d, -1.0, 1.0)
                    refined_value, refined_extra = phi(refined)
                    if refined_value < trial_value:
                        return better, refined, refined_value, refined_extra
            return step, trial, trial_value, extra
        step *= 0.5
    return 0.0, u, value, None


def first_step(d, previous_step):
    """Twice the last accepted step, or one that moves the largest control by 1."""
    if previous_step > 0.0:
        return 2.0 * previous_step
    largest = float(np.max(np.abs(d)))
    return 1.0 / largest if largest > 0 else 0.0


def max_voltage_change(a: layout.Trajectory, b: layout.Trajectory, min_current_A: float) -> float:
    """Largest change of a train's voltage between two iterates, where the
    train exchanges at least min_current_A with the line in either. Where no
    current flows the voltage is not determined by the energy (a lone
    coasting train floats between E and the squeeze end), so it is left out."""
    exchanging = (np.abs(a.current_A) >= min_current_A) | (np.abs(b.current_A) >= min_current_A)
    if not exchanging.any():
        return 0.0
    return float(np.max(np.abs(a.voltage_V - b.voltage_V)[exchanging]))


def settled(history, settings: Optimizer) -> bool:
    """J moved less than energy_rtol (relative) over the last
    energy_window_iterations iterations: one slow step is not convergence."""
    window = settings.energy_window_iterations
    if len(history) <= window:
        return False
    recent = history[-window - 1:]
    return (max(recent) - min(recent)) <= settings.energy_rtol * abs(recent[-1])


def energy_MJ(problem: Problem, traj) -> float:
    return energy.substation_energy_MJ(problem.case, traj)


def _result(problem, method, x, traj, terminal, converged, reason, iterations, dv, started, history):
    gap, speed = problem.terminal_gaps(traj)
    return OptimizationResult(
        method=method, u=problem.expand(x), trajectory=traj, energy_MJ=energy_MJ(problem, traj),
        objective_MJ=MJ * problem.objective(traj, terminal), converged=converged, stop_reason=reason,
        iterations=iterations, function_evaluations=problem.function_evaluations,
        gradient_evaluations=problem.gradient_evaluations,
        terminal_position_error_m=float(np.max(np.abs(gap))),
        terminal_speed_error_mps=float(np.max(speed)), max_voltage_change_V=dv,
        wall_s=time.perf_counter() - started, history_MJ=tuple(history))


def algorithm3(case: CaseModel, u0: np.ndarray, settings: Optimizer) -> OptimizationResult:
    """The paper's Algorithm III (see the module docstring)."""
    started = time.perf_counter()
    problem = Problem(case, settings)
    terminal = problem.penalty
    penalty = settings.overspeed_penalty_J_per_mps2_s
    n, steps = u0.shape
    x = problem.sample(u0)
    traj = problem.run(problem.expand(x))
    history = [energy_MJ(problem, traj)]
    g_previous = [None] * n
    d_previous = [None] * n
    step_previous = np.zeros(n)
    distance = np.zeros(steps + 1)
    speed = np.zeros(steps + 1)
    plus = np.zeros((n, steps))
    minus = np.zeros((n, steps))
    price = np.zeros((n, steps))
    dv = np.inf
    reason = "max_iterations"
    converged = False
    iteration = 0
    for iteration in range(1, settings.max_iterations + 1):
        # (b)-(e): every train alone at the frozen voltages and prices.
        price_current(problem.trains, problem.feeding, traj, price)
        x_next = x.copy()
        moved = False
        for j, part in enumerate(problem.train_slices):
            def train_cost(x_train, j=j, part=part):
                trial = x.copy()
                trial[part] = x_train
                value = integrate_train_frozen(
                    j, problem.expand(trial)[j], traj.voltage_V[j], price[j], traj.traction_scale,
                    problem.trains, problem.line, problem.numerics, terminal, penalty, distance, speed)
                return value, None

            value, _ = train_cost(x[part])
            sweep_costate_frozen(j, problem.expand(x)[j], traj.voltage_V[j], price[j],
                                 traj.traction_scale, distance, speed, problem.trains, problem.line,
                                 problem.numerics, terminal, penalty, plus[j], minus[j])
            g = descent_gradient(problem.reduce(plus)[part], problem.reduce(minus)[part], x[part])
            d = conjugate_direction(g, g_previous[j], d_previous[j])
            step, x_next[part], _, _ = clipped_line_search(
                train_cost, x[part], d, g, value, first_step(d, step_previous[j]))
            if step > 0.0:
                g_previous[j], d_previous[j], step_previous[j] = g, d, step
                moved = True
            else:
                g_previous[j], step_previous[j] = None, 0.0  # restart CG next time
        # (f): the circuit for the new controls.
        traj_next = problem.run(problem.expand(x_next))
        dv = max_voltage_change(traj, traj_next, settings.voltage_check_min_current_A)
        history.append(energy_MJ(problem, traj_next))
        x, traj = x_next, traj_next
        # (g): voltages settled, terminal conditions met, J no longer moving.
        if dv <= settings.voltage_tolerance_V and problem.terminal_met(traj) and settled(history, settings):
            converged, reason = True, "converged"
            break
        if not moved:
            reason = "line_search_failed"
            converged = problem.terminal_met(traj) and dv <= settings.voltage_tolerance_V
            break
    return _result(problem, "algorithm3", x, traj, terminal, converged, reason, iteration, dv,
                   started, history)


def _cg_inner(problem, x, terminal, settings, budget, history):
    """Projected CG with clipping-off on the exact gradient of J' at fixed
    terminal terms. Returns (x, traj, iterations, reason, last voltage change)."""
    traj = problem.run(problem.expand(x))
    value = problem.objective(traj, terminal)
    g_previous = d_previous = None
    step_previous = 0.0
    dv = np.inf
    values = [MJ * value]  # J' at fixed terminal terms, for the stopping test

    def phi(trial):
        trial_traj = problem.run(problem.expand(trial))
        return problem.objective(trial_traj, terminal), trial_traj

    for iteration in range(1, budget + 1):
        plus, minus = problem.exact_gradient(traj, terminal)
        g = descent_gradient(problem.reduce(plus), problem.reduce(minus), x)
        d = conjugate_direction(g, g_previous, d_previous)
        step, x_next, value_next, traj_next = clipped_line_search(
            phi, x, d, g, value, first_step(d, step_previous))
        if step == 0.0:
            if g_previous is None:
                return x, traj, iteration, "line_search_failed", dv
            g_previous, step_previous = None, 0.0  # restart with steepest descent
            continue
        dv = max_voltage_change(traj, traj_next, settings.voltage_check_min_current_A)
        x, traj, value = x_next, traj_next, value_next
        values.append(MJ * value)
        history.append(energy_MJ(problem, traj))
        g_previous, d_previous, step_previous = g, d, step
        if settled(values, settings) and dv <= settings.voltage_tolerance_V:
            return x, traj, iteration, "converged", dv
    return x, traj, budget, "max_iterations", dv


def _lbfgsb_inner(problem, x, terminal, settings, budget, history):
    """L-BFGS-B on the exact gradient, x = traction - braking, both in [0, 1].

    J' has kinks (diodes, squeezing, u = 0) where L-BFGS-B's curvature
    memory goes stale and it stops early; it is restarted from where it
    stopped until a whole run improves J' by less than energy_rtol.
    """
    size = x.size
    cache = {}

    def fun(z):
        traj = problem.run(problem.expand(z[:size] - z[size:]))
        value = problem.objective(traj, terminal)
        plus, minus = problem.exact_gradient(traj, terminal)
        # d/d(traction) takes the slope from above at u = 0, d/d(braking) from below.
        grad = np.concatenate([problem.reduce(plus), -problem.reduce(minus)])
        cache["z"], cache["traj"], cache["value"] = z.copy(), traj, value
        return value * MJ, grad * MJ

    z = np.concatenate([np.maximum(x, 0.0), np.maximum(-x, 0.0)])
    value, _ = fun(z)
    previous_traj = cache["traj"]
    used = 0
    reason = "max_iterations"
    dv = np.inf
    while used < budget:
        outcome = scipy.optimize.minimize(
            fun, z, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * z.size,
            options={"maxiter": budget - used, "ftol": 1e-3 * settings.energy_rtol, "gtol": 1e-12,
                     "maxcor": 20})
        used += max(int(outcome.nit), 1)
        if not np.array_equal(cache["z"], outcome.x):
            fun(outcome.x)
        z = outcome.x
        history.append(energy_MJ(problem, cache["traj"]))
        dv = max_voltage_change(previous_traj, cache["traj"], settings.voltage_check_min_current_A)
        previous_traj = cache["traj"]
        improvement = (value - outcome.fun) / max(abs(outcome.fun), 1e-12)
        value = outcome.fun
        if improvement <= settings.energy_rtol:
            reason = "converged"
            break
    return z[:size] - z[size:], cache["traj"], used, reason, dv


def _augmented_lagrangian(case, u0, settings, method, inner):
    """Outer loop: multipliers on s(t_f) - L and v(t_f), penalty raised when
    the terminal errors do not shrink fast enough."""
    started = time.perf_counter()
    problem = Problem(case, settings)
    n = len(case.trains)
    mu_s = np.zeros(n)
    mu_v = np.zeros(n)
    rho_s = problem.penalty.position_weight_J_per_m2.copy()
    rho_v = problem.penalty.speed_weight_J_per_mps2.copy()
    x = problem.sample(u0)
    history = [energy_MJ(problem, problem.run(problem.expand(x)))]
    iterations = 0
    previous_violation = np.inf
    reason = "max_iterations"
    traj, dv, terminal = None, np.inf, problem.penalty
    for _ in range(settings.max_outer_iterations):
        # Each subproblem gets half of what is left: long enough for
        # L-BFGS-B's memory to pay (budget/8 chunks cost up to 11 % of J at
        # 400 iterations), and the multipliers still get their turn (with the
        # whole budget at once the terminal speed ended 0.2-0.6 m/s off).
        remaining = settings.max_iterations - iterations
        if remaining <= 0:
            reason = "max_iterations"
            break
        terminal = layout.Terminal(mu_s.copy(), rho_s.copy(), mu_v.copy(), rho_v.copy())
        x, traj, used, reason, dv = inner(problem, x, terminal, settings, max(1, remaining // 2), history)
        iterations += used
        if problem.terminal_met(traj):
            if reason == "converged":
                break
            continue  # on target: keep the terms, spend more iterations
        gap, speed = problem.terminal_gaps(traj)
        violation = max(np.max(np.abs(gap)) / settings.position_tolerance_m,
                        np.max(speed) / settings.speed_tolerance_mps)
        mu_s += rho_s * gap
        mu_v += rho_v * speed
        if violation > 0.25 * previous_violation:
            rho_s *= 10.0
            rho_v *= 10.0
        previous_violation = violation
        if reason == "converged":
            reason = "terminal_conditions_not_met"
    converged = reason == "converged" and problem.terminal_met(traj)
    return _result(problem, method, x, traj, terminal, converged, reason, iterations, dv, started, history)


def exact_cg(case: CaseModel, u0: np.ndarray, settings: Optimizer) -> OptimizationResult:
    return _augmented_lagrangian(case, u0, settings, "exact_cg", _cg_inner)


def lbfgsb(case: CaseModel, u0: np.ndarray, settings: Optimizer) -> OptimizationResult:
    return _augmented_lagrangian(case, u0, settings, "lbfgsb", _lbfgsb_inner)


METHODS = {"algorithm3": algorithm3, "exact_cg": exact_cg, "lbfgsb": lbfgsb}


def optimize(case: CaseModel, settings: Optimizer, u0: np.ndarray | None = None) -> OptimizationResult:
    """Optimise from u0, by default the tuned baseline driver's controls."""
    if u0 is None:
        u0 = baseline.tune(case).trajectory.u
    return METHODS[settings.method](case, u0, settings)
