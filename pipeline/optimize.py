"""Energy-optimal commands of all trains (MODEL.md sec. 4).

The controls are each train's traction command a and brake command b, held
over intervals of ``control_interval_s`` (the paper's u is a - b). Three
methods, chosen by ``optimizer.method``:

- ``lbfgsb`` (the default): scipy's L-BFGS-B on the exact gradient of J'
  through the circuit (Algorithm I, kernels.costate.sweep_adjoint), on a and
  b within [0, 1]. The trains apply the net u = a - b (Problem.expand), so
  the kink of the paper's u at coasting is two bounds at a = b = 0.
- ``exact_cg``: the paper's conjugate gradients with clipping-off on the same
  exact gradient and the same bounds.
- ``algorithm3``: the paper's simplified parallel method. Each outer
  iteration freezes the pantograph voltages and the KCL price of current at
  the last circuit solve; every train then solves its own share U_j of J'
  (eqn 18), costates (16) neglecting the circuit multipliers, by CG with
  clipping-off on u in [-1, 1], as far as pays; the circuit is then solved
  for the new controls, until the voltages stop changing (step (g)). The
  terminal conditions are the paper's penalty (eqn 11).

The exact methods meet the terminal conditions by an augmented Lagrangian
around that penalty. A result is ``converged`` only where it is on target,
below its start and stationary: its projected gradient below
``stationarity_rtol`` of J' per unit of a command ("stationary"), or, at a
kink of J' (diodes, squeezing, the brake blend), no probe step of
kink_descent lowering J' by that much ("stationary at a kink"; the summary's
``stationarity`` column then shows the one-sided gradient, which can be
large there). A run that stops improving short of that is ``stalled``.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import scipy.optimize
import threadpoolctl

from kernels import layout
from kernels.costate import integrate_train_frozen, objective_value, price_current, sweep_adjoint, sweep_costate_frozen
from kernels.intervals import gather, spread
from pipeline import baseline, config, energy, passing, simulation
from pipeline.model import CaseModel

MJ = 1e-6
_ARMIJO = 1e-4  # sufficient-decrease constant of the line searches


@dataclass(frozen=True)
class OptimizationResult:
    method: str
    traction: np.ndarray              # (N, K) traction commands a [-]
    brake: np.ndarray                 # (N, K) brake commands b [-]
    trajectory: layout.Trajectory     # forward run at them
    energy_MJ: float                  # J, eqn (1)
    start_energy_MJ: float            # J of the starting commands
    objective_MJ: float               # J' with the final terminal terms
    status: str                       # converged | stalled | max_iterations
    stop_reason: str
    iterations: int
    function_evaluations: int
    gradient_evaluations: int
    terminal_position_error_m: float  # worst train
    terminal_speed_error_mps: float
    stationarity: float               # max projected |dJ'/dcommand| / J' [-]
    max_voltage_change_V: float       # between the last two iterates
    wall_s: float
    terminal: layout.Terminal         # the terminal terms of J' at the end (multipliers, weights)
    commands: np.ndarray              # the interval commands x = (a, b) the run ended at [-]
    intervals_per_train: tuple        # how many control intervals each train has
    history_MJ: tuple = field(default_factory=tuple)  # J per iteration

    rule_storage_energy_MJ: float = float("nan")  # J of the first stage with storages on their voltage law

    def warm_start(self) -> WarmStart:
        """The optimum as the start of a neighbouring scenario's run: the
        trains' commands (a storage's schedule starts at 0, on its own
        voltage law: see joint)."""
        trains = 2 * sum(self.intervals_per_train)
        return WarmStart(self.commands[:trains].copy(), self.intervals_per_train, self.terminal)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def u(self) -> np.ndarray:
        """The paper's control u = a - b, (N, K). [-]"""
        return self.traction - self.brake


@dataclass(frozen=True)
class WarmStart:
    """A neighbouring scenario's optimum to start from: its interval commands
    (each train's counted from its own departure, so a shifted departure
    keeps them) and its terminal terms. The multipliers are what pays: the
    commands alone start the first subproblem at multipliers 0, whose optimum
    is far from feasible, and L-BFGS-B walks away from them (phase_sweep,
    t = 61 s from 60 s: 1279 iterations with the commands alone, 382 with the
    multipliers too, 1521 cold)."""
    commands: np.ndarray
    intervals_per_train: tuple
    terminal: layout.Terminal


class Problem:
    """J' of a case as a function of interval commands x = (a, b, c, d), and
    its gradients, counting evaluations: each train's traction and brake
    commands per control interval, then each optimised storage's charge
    commands c and discharge commands d, one per time step (its converter
    takes a set-point each step; kernels.circuit.storage_exchange)."""

    def __init__(self, case: CaseModel):
        self.case = case
        self.settings = settings = case.optimizer
        k = case.kernels
        self.trains, self.feeding, self.line, self.numerics = k.trains, k.feeding, k.line, k.numerics
        n = len(case.trains)
        per_interval = max(1, case.step_of(settings.control_interval_s))
        starts, owner, lengths = [], [], []
        self.train_slices = []
        for j, train in enumerate(case.trains):
            first, last = case.step_of(train.departure_s), case.step_of(train.arrival_s)
            begin = len(starts)
            for k0 in range(first, last, per_interval):
                starts.append(k0)
                owner.append(j)
                lengths.append(min(per_interval, last - k0))
            self.train_slices.append(slice(begin, len(starts)))
        self.size = len(starts)  # intervals; x holds a then b for each
        self.intervals_per_train = tuple(part.stop - part.start for part in self.train_slices)
        self.interval_train = np.array(owner)
        self.interval_length = np.array(lengths)
        self.interval_first = np.array(starts, dtype=np.int64)  # first step of each interval
        self._offsets = np.concatenate([[0], np.cumsum(self.interval_length)[:-1]]).astype(np.int64)
        self._gathered = np.empty(int(self.interval_length.sum()))
        self.shape = (n, case.n_steps)
        self.storage_rows = case.commanded_storages
        self.storage_size = len(self.storage_rows) * case.n_steps  # commands of each kind
        self.penalty = layout.Terminal(
            np.zeros(n), np.full(n, 2.0 * settings.position_penalty_J_per_m2),
            np.zeros(n), np.full(n, 2.0 * settings.speed_penalty_J_per_mps2))
        self.passing = passing.kernel_passing(case, settings.passing_penalty_J_per_m2)
        self.function_evaluations = 0
        self.gradient_evaluations = 0

    def net(self, x: np.ndarray) -> np.ndarray:
        """Commands x with each interval's traction and brake netted into
        one of them, u = a - b: the same point of J', since a train applies
        only the net command (expand)."""
        u = x[:self.size] - x[self.size:2 * self.size]
        return np.concatenate([np.maximum(u, 0.0), np.maximum(-u, 0.0), x[2 * self.size:]])

    def expand(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commands x -> the trains' per-step (a, b), (N, K) each, netted:
        a driver's one lever never powers and brakes at once. Left free to
        do both, L-BFGS-B ended its graded lines with both on in most
        intervals, at points far above the netted optimum (robustness line
        14, then 97b4f0657fce: 135 against 107 MJ at a 10 000 cap)."""
        a = np.zeros(self.shape)
        b = np.zeros(self.shape)
        self._expand_into(x, a, b)
        return a, b

    def _expand_into(self, x: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """expand, into per-step arrays of zeros."""
        z = self.net(x)
        intervals = self.interval_train, self.interval_first, self.interval_length
        spread(z[:self.size], *intervals, a)
        spread(z[self.size:2 * self.size], *intervals, b)

    def train_steps(self, j: int, u_train: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Train j's interval u in [-1, 1] -> its per-step (a, b), (K,) each:
        its rows of expand, without the other trains' work."""
        part, first, last = self._train_span(j)
        rows = np.zeros((2, self.shape[1]))
        for row, command in zip(rows, simulation.split_control(u_train)):
            row[first:last] = np.repeat(command, self.interval_length[part])
        return rows[0], rows[1]

    def _train_span(self, j: int) -> tuple[slice, int, int]:
        """Train j's slice of the intervals, and the steps [first, last) they tile."""
        part = self.train_slices[j]
        if part.stop == part.start:
            return part, 0, 0
        first = int(self.interval_first[part.start])
        return part, first, first + int(self.interval_length[part].sum())

    def command_steps(self) -> np.ndarray:
        """The first step each command of x acts on."""
        storage = np.tile(np.arange(self.shape[1]), 2 * len(self.storage_rows))
        return np.concatenate([np.tile(self.interval_first, 2), storage])

    def blocks(self) -> list[np.ndarray]:
        """The indices into x of each train's commands (a and b), then of
        each optimised storage's (charge and discharge)."""
        trains = [np.r_[part, self.size + np.arange(part.start, part.stop)] for part in self.train_slices]
        steps = self.shape[1]
        storages = [2 * self.size + np.r_[np.arange(r * steps, (r + 1) * steps),
                                          self.storage_size + np.arange(r * steps, (r + 1) * steps)]
                    for r in range(len(self.storage_rows))]
        return trains + storages

    def _storage_commands_into(self, x: np.ndarray, charge: np.ndarray, discharge: np.ndarray) -> None:
        """Commands x -> the storages' per-step (charge, discharge) commands, (S, K) each, into
        arrays of zeros (left zero for storages on their voltage law)."""
        own = x[2 * self.size:]
        charge[self.storage_rows] = own[:self.storage_size].reshape(-1, self.shape[1])
        discharge[self.storage_rows] = own[self.storage_size:].reshape(-1, self.shape[1])

    def reduce(self, grad_a: np.ndarray, grad_b: np.ndarray) -> np.ndarray:
        """Per-step gradients (N, K) -> the gradient by the interval commands."""
        intervals = self.interval_train, self.interval_first, self.interval_length
        sums = []
        for g in (grad_a, grad_b):
            gather(g, *intervals, self._gathered)
            sums.append(np.add.reduceat(self._gathered, self._offsets) if self.size else self._gathered[:0])
        return np.concatenate(sums)

    def reduce_train(self, j: int, grad_a: np.ndarray, grad_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Train j's per-step gradients (K,) -> by its interval commands (a, b),
        the same sums as its entries of reduce."""
        part, first, last = self._train_span(j)
        if part.stop == part.start:
            return np.zeros(0), np.zeros(0)
        offsets = self._offsets[part] - self._offsets[part.start]
        return np.add.reduceat(grad_a[first:last], offsets), np.add.reduceat(grad_b[first:last], offsets)

    def average(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Per-step commands -> interval commands, each interval's mean."""
        return self.reduce(a, b) / np.tile(self.interval_length, 2)

    def run(self, x: np.ndarray) -> layout.Trajectory:
        self.function_evaluations += 1
        # Written straight into the run's own arrays, not copied there.
        traj = self.case.empty_trajectory()
        self._expand_into(x, traj.traction_command, traj.brake_command)
        self._storage_commands_into(x, traj.storage_charge_command, traj.storage_discharge_command)
        return simulation.replay(self.case, traj)

    def objective_args(self, traj: layout.Trajectory, terminal: layout.Terminal) -> tuple:
        """What objective_value takes; sweep_adjoint takes these and four gradient arrays (adjoint_args)."""
        return (self.trains, self.feeding, self.line, self.numerics, traj, terminal,
                self.settings.overspeed_penalty_J_per_mps2_s, self.passing)

    def adjoint_args(self, traj: layout.Trajectory, terminal: layout.Terminal) -> tuple:
        """objective_args and zeroed dJ'/d(a, b) by step and dJ'/d(charge, discharge) by step."""
        return (*self.objective_args(traj, terminal), np.zeros(self.shape), np.zeros(self.shape),
                np.zeros_like(traj.storage_charge_command), np.zeros_like(traj.storage_charge_command))

    def objective(self, traj: layout.Trajectory, terminal: layout.Terminal) -> float:
        return objective_value(*self.objective_args(traj, terminal))

    def gradient(self, traj: layout.Trajectory, terminal: layout.Terminal) -> np.ndarray:
        """dJ'/dx by the interval commands. [J]"""
        self.gradient_evaluations += 1
        args = self.adjoint_args(traj, terminal)
        sweep_adjoint(*args)
        grad_a, grad_b, grad_charge, grad_discharge = args[-4:]
        return np.concatenate([self.through_net(traj, self.reduce(grad_a, grad_b)),
                               grad_charge[self.storage_rows].ravel(), grad_discharge[self.storage_rows].ravel()])

    def through_net(self, traj: layout.Trajectory, by_applied: np.ndarray) -> np.ndarray:
        """dJ'/d(applied a, b) -> dJ'/dx through the netting, u = a - b.
        While an interval powers, x's a and b move J' by +-its applied
        traction's slope; while it brakes, by -+its brake's; at u = 0 each
        by its own (the one-sided slopes into powering and braking)."""
        n = self.size
        applied = self.reduce(traj.traction_command, traj.brake_command)  # sums: the signs are the means'
        powering, braking = applied[:n] > 0.0, applied[n:] > 0.0
        by_a, by_b = by_applied[:n], by_applied[n:]
        return np.concatenate([np.where(braking, -by_b, by_a), np.where(powering, -by_a, by_b)])

    def terminal_gaps(self, traj: layout.Trajectory) -> tuple[np.ndarray, np.ndarray]:
        """S - L [m] and v [m/s] of every train at its arrival, (N,) each."""
        return energy.terminal_gaps(self.case, traj)

    def terminal_met(self, traj: layout.Trajectory) -> bool:
        gap, speed = self.terminal_gaps(traj)
        return bool(np.all(np.abs(gap) <= self.settings.position_tolerance_m)
                    and np.all(speed <= self.settings.speed_tolerance_mps))


_AT_BOUND = 1e-9  # a command this close to a bound is on it (solvers leave round-off)

# An iteration of the exact methods that lowers J' by less than this share of
# it is no progress: L-BFGS-B's ftol, and CG's restart. Their stationarity
# test seldom fires on J''s kinks (the paper cases end at projected gradients
# of 0.02-0.05 of J'), so this is where most runs end, at kink_descent. At
# 1e-12 the paper cases took 2207 / 2020 / 2812 L-BFGS-B iterations; at 1e-8,
# 1222 / 1295 / 1287 to within 0.04 % of the same energies; at 1e-7 the
# t_s = 65 s case ended 0.6 % higher. CG's evaluations: 8028 / 7381 / 6104
# with no such test, 5771 / 4744 / 4657 with it, at the same or lower J.
_LEAST_GAIN = 1e-8

# The two ways a run is stationary: its projected gradient is below
# stationarity_rtol, or it sits at a kink of J' where the gradient from one
# side promises a decrease that no probe step finds (kink_descent).
AT_A_KINK = "stationary at a kink (no probe step lowers J')"
STATIONARY = ("stationary", AT_A_KINK)


def projected_gradient(x: np.ndarray, g: np.ndarray, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """The gradient with the parts that would push x out of [low, high] removed."""
    return np.where(((x <= low + _AT_BOUND) & (g > 0.0)) | ((x >= high - _AT_BOUND) & (g < 0.0)), 0.0, g)


def projected_steps(x: np.ndarray, g: np.ndarray, value: float) -> np.ndarray:
    """|clip(x - g / |J'|, 0, 1) - x| per command: the projected gradient of
    J' relative to |J'| (L-BFGS-B's own measure). Commands a hair off a
    bound count by that hair. [-]"""
    return np.abs(np.clip(x - g / max(abs(value), 1e-300), 0.0, 1.0) - x)


def stationarity(x: np.ndarray, g: np.ndarray, value: float) -> float:
    """The largest projected step: no command moved within its range could
    lower J' by more than this share of J', to first order. [-]"""
    return float(np.max(projected_steps(x, g, value), initial=0.0))


def kink_descent(problem: Problem, x: np.ndarray, terminal: layout.Terminal, value: float, grad: np.ndarray,
                 settings: config.Optimizer, past_folds: bool = False, probes: int = 16,
                 steps: tuple[float, ...] = (1e-2, 1e-3, 1e-4)) -> tuple[np.ndarray | None, np.ndarray]:
    """A point that lowers J' where the gradient's solver found none, or
    None if J' is stationary there; and which commands the solver's next
    run should hold (those before a jump of J' it stepped past, which that
    run's first step would cross again).

    Stationary means: neither the projected steepest-descent direction nor
    its part for each train or storage alone (moving the largest command by
    each of ``steps``), nor each of the ``probes`` commands with the largest
    projected gradient (moved by 1e-3), nor (with ``past_folds``) the
    direction's part past the circuit's jumps (past_the_jumps, moved down
    to 1e-6) lowers J' by more than stationarity_rtol of itself per unit
    of command moved. Optima sit
    on kinks of J' (a substation's current just at zero while another train
    takes all of the regeneration, a train just at the squeezing band),
    where the gradient from one side is not the slope the other side sees,
    and at the circuit's folds, where J' jumps. This is local: other runs
    can end at other such points."""
    tolerance = settings.stationarity_rtol * abs(value)

    def lowers(trial: np.ndarray) -> bool:
        moved = float(np.max(np.abs(trial - x)))
        return moved > 0.0 and value - problem.objective(problem.run(trial), terminal) > tolerance * moved

    descent = -projected_gradient(x, grad)
    free = np.zeros(x.size, dtype=bool)
    # The whole direction, then each train's and each storage's part of it
    # alone: a kink in one train's commands stops the whole direction, not
    # another's descent (the storage schedule of test_storage_joint, whose
    # projected gradient is 8e-4 of J', behind a train's kink at 0.054).
    blocks = problem.blocks()
    for block in (slice(None), *(blocks if len(blocks) > 1 else ())):  # one train alone is the whole
        part = np.zeros_like(descent)
        part[block] = descent[block]
        largest = float(np.max(np.abs(part), initial=0.0))
        if largest <= 0.0:
            continue
        for step in steps:
            trial = np.clip(x + step * part / largest, 0.0, 1.0)
            if lowers(trial):
                return trial, free
    measure = projected_steps(x, grad, value)
    for i in np.argsort(-measure)[:probes]:
        if measure[i] <= settings.stationarity_rtol:
            break
        trial = x.copy()
        trial[i] = np.clip(x[i] - 1e-3 * np.sign(grad[i]), 0.0, 1.0)
        if lowers(trial):
            return trial, free
    # Past the jumps, each train's part alone: the jumps one train's commands
    # reach are not all of the others' (robustness line 19: the whole
    # direction jumped up to step 2390, each train's up to 1322). A step
    # along the sum of the parts crosses none of them either, to first order.
    # Looked for at each step's own size: a fold 1e-7 away is no jump at 1e-8.
    # Some 200 runs each time, so only where the caller asks: always on, a
    # run that crawled along folds where it was on target took 3307
    # iterations against 1838, and over ten times the time, for 0.06 % of J
    # (robustness line 1).
    if not past_folds:
        return None, free
    voltage = problem.run(x).voltage_V
    for step in (*steps, 1e-5, 1e-6):
        past = np.zeros_like(descent)
        held = np.ones(x.size, dtype=bool)
        jumped = False
        for block in blocks:
            part = np.zeros_like(descent)
            part[block] = descent[block]
            part, before = past_the_jumps(problem, x, voltage, part, step)
            jumped = jumped or bool(before.any())
            past += part
            held[block] = before[block]
        largest = float(np.max(np.abs(past), initial=0.0))
        if jumped and largest > 0.0:  # with no jump, probed above
            trial = np.clip(x + step * past / largest, 0.0, 1.0)
            if lowers(trial):
                return trial, held
    return None, free


# A train's voltage moved this much by a probe step of kink_descent has
# jumped branch. On robustness line 19 the jumps were 260-350 V (from E
# into the squeezing band), and a move of 1e-8 that changed no branch moved
# the voltages by 0.002 V: by some 20 V at 1e-4, if that held.
_JUMP_V = 50.0


def past_the_jumps(problem: Problem, x: np.ndarray, voltage: np.ndarray, direction: np.ndarray,
                   move: float, tries: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """``direction`` at commands x (whose run has the trains' voltages
    ``voltage``) with the commands up to the last step where a move along
    it (its largest command by ``move``) jumps the circuit to another branch
    removed, so that J' is smooth along what is left (zero if no such part
    is found in ``tries`` runs); and which commands were removed.

    Where the regeneration of some trains just matches the draw of others,
    the line has two solutions: the substations feeding just below E, or
    all of them blocked and the surplus holding the line in the squeezing
    band. At the fold where the first disappears the voltage jumps 250 V,
    and the trains' traction with it: J' jumps by kilojoules, and an
    optimum sits at the edge (robustness line 19: every step along any
    train's descent, down to 1e-8, raised J' by 6.6 kJ). The commands after
    the jump do not reach it."""
    step_of = problem.command_steps()
    after = -1
    for _ in range(tries):
        held = step_of <= after
        part = np.where(held, 0.0, direction)
        largest = float(np.max(np.abs(part), initial=0.0))
        if largest <= 0.0:
            break
        moved = problem.run(np.clip(x + move * part / largest, 0.0, 1.0)).voltage_V
        jumped = np.nonzero(np.max(np.abs(moved - voltage), axis=0) > _JUMP_V)[0]
        if jumped.size == 0:
            return part, held
        after = int(jumped[0])
    return np.zeros_like(direction), np.ones(x.size, dtype=bool)


def conjugate_direction(g: np.ndarray, g_previous: np.ndarray | None, d_previous: np.ndarray | None) -> np.ndarray:
    """Polak-Ribiere+ direction, restarted to steepest descent when it does not descend."""
    if g_previous is None:
        return -g
    denominator = float(np.dot(g_previous, g_previous))
    beta = max(0.0, float(np.dot(g, g - g_previous)) / denominator) if denominator > 0 else 0.0
    d = -g + beta * d_previous
    if np.dot(d, g) >= 0.0:
        return -g
    return d


_Extra = TypeVar("_Extra")


def clipped_line_search(phi: Callable[[np.ndarray], tuple[float, _Extra]], x: np.ndarray, d: np.ndarray,
                        g: np.ndarray, value: float, first_step: float, low: float, high: float,
                        max_halvings: int = 40) -> tuple[float, np.ndarray, float, _Extra | None]:
    """Backtracking Armijo search on phi(clip(x + s d, low, high)), then one
    step to the minimum of the parabola through phi(0), phi'(0), phi(s):
    conjugate directions need near-exact line minima to stay conjugate.

    Returns (step, new x, new value, extra) where extra is phi's second
    return; step 0 when no decrease was found.
    """
    step = first_step
    slope = float(np.dot(g, d))
    for _ in range(max_halvings):
        trial = np.clip(x + step * d, low, high)
        trial_value, extra = phi(trial)
        if trial_value <= value + _ARMIJO * float(np.dot(g, trial - x)):
            curvature = trial_value - value - slope * step
            if curvature > 0.0:
                better = -0.5 * slope * step * step / curvature
                if 0.1 * step < better < 10.0 * step and abs(better - step) > 0.05 * step:
                    refined = np.clip(x + better * d, low, high)
                    refined_value, refined_extra = phi(refined)
                    if refined_value < trial_value:
                        return better, refined, refined_value, refined_extra
            return step, trial, trial_value, extra
        step *= 0.5
    return 0.0, x, value, None


def first_step(d: np.ndarray, previous_step: float) -> float:
    """Twice the last accepted step, or one that moves the largest command by 1."""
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


def energy_MJ(problem: Problem, traj: layout.Trajectory) -> float:
    return energy.substation_energy_MJ(problem.case, traj)


def above_the_start(problem: Problem, start: layout.Trajectory, end: layout.Trajectory,
                    terminal: layout.Terminal) -> bool:
    """Whether ``end`` draws more than an on-target ``start``, beyond what
    the change of the terminal errors between them can be worth at the
    multipliers' prices (dJ per metre and per m/s at the optimum): two
    points on target are only comparable in J up to that. Restarted at its
    own optimum (paper case, dt 0.5 s), L-BFGS-B lowered J' by 0.05 J in
    one iteration while J rose 4.6 J, the gaps moving by 3e-5 m, a trade
    worth up to 10.4 J. A start off target (a neighbour's optimum,
    warm_start) is no bound: meeting the terminal conditions from there can
    cost energy; nor is one outside a passing point's window (the baseline
    driver does not steer by them)."""
    if not problem.terminal_met(start) or (passing.window_excess_m(problem.passing, start)
                                           > problem.settings.position_tolerance_m):
        return False
    gap0, speed0 = problem.terminal_gaps(start)
    gap1, speed1 = problem.terminal_gaps(end)
    worth_J = (np.abs(terminal.position_multiplier_J_per_m * (gap1 - gap0)).sum()
               + np.abs(terminal.speed_multiplier_J_per_mps * (speed1 - speed0)).sum())
    return energy_MJ(problem, end) > energy_MJ(problem, start) + MJ * float(worth_J)


def _result(problem: Problem, method: str, x: np.ndarray, traj: layout.Trajectory, terminal: layout.Terminal, *,
            status: str, reason: str, iterations: int, dv: float, started: float, history: list[float],
            start: layout.Trajectory, stationary: float) -> OptimizationResult:
    gap, speed = problem.terminal_gaps(traj)
    x = problem.net(x)
    a, b = problem.expand(x)
    value = energy_MJ(problem, traj)
    start_energy = energy_MJ(problem, start)
    if status == "converged" and above_the_start(problem, start, traj, terminal):
        status, reason = "stalled", f"stationary but above the start ({value:.6f} > {start_energy:.6f} MJ)"
    missed_m = passing.window_excess_m(problem.passing, traj)
    if status == "converged" and missed_m > problem.settings.position_tolerance_m:
        status, reason = "stalled", (f"stationary, but a passing point's time window is missed by {missed_m:.3g} m "
                                     f"(more than position_tolerance_m)")
    return OptimizationResult(
        method=method, traction=a, brake=b, trajectory=traj, energy_MJ=value,
        start_energy_MJ=start_energy, objective_MJ=MJ * problem.objective(traj, terminal),
        status=status, stop_reason=reason, iterations=iterations,
        function_evaluations=problem.function_evaluations,
        gradient_evaluations=problem.gradient_evaluations,
        terminal_position_error_m=float(np.max(np.abs(gap))),
        terminal_speed_error_mps=float(np.max(speed)), stationarity=stationary,
        max_voltage_change_V=dv, wall_s=time.perf_counter() - started, terminal=terminal,
        commands=x.copy(), intervals_per_train=problem.intervals_per_train, history_MJ=tuple(history))


# ---------------------------------------------------------------- Algorithm III

def algorithm3(case: CaseModel, start: WarmStart) -> OptimizationResult:
    """The paper's Algorithm III (see the module docstring): one CG step per
    train at the frozen voltages and prices, then the circuit, until the
    voltages, J' and the terminal errors settle (MODEL.md sec. 4)."""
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
            # iteration cost N^2 K (headway smoke, 390 trains: minutes).
            def train_cost(u_train: np.ndarray, j: int = j, traj: layout.Trajectory = traj) -> tuple[float, None]:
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


# ---------------------------------------------------------------- exact methods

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
            # Netted (the same J'), so CG meets the coasting kink at the bounds a = b = 0
            # (paper t_s = 90 s: 249.0 MJ, against 251.3 MJ left free on the diagonal a = b).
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
        traj = problem.run(z)
        value = problem.objective(traj, terminal)
        grad = problem.gradient(traj, terminal)
        cache.update(z=z.copy(), traj=traj, value=value, grad=grad)
        return value / scale[0], grad / scale[0]

    fun(x)
    used = 0
    reason = "max_iterations"
    low, high = np.zeros(x.size), np.ones(x.size)  # arrays: a list of pairs took 3 s on 390 trains
    held = np.zeros(x.size, dtype=bool)
    while used < budget:
        before = cache["value"]
        # Commands kink_descent held (those before a jump it stepped past)
        # stay where they are for this run: L-BFGS-B's first step along the
        # whole gradient would cross the jump again (robustness line 19:
        # 3 kJ a restart, the terminal speeds not moving).
        bounds = scipy.optimize.Bounds(np.where(held, cache["z"], low), np.where(held, cache["z"], high))
        held[:] = False
        # Rescaled at every restart: a start far off target has a J' many
        # times its optimum's, and a gtol relative to that start let
        # L-BFGS-B stop at a projected gradient of 0.14 of J' (robustness
        # line 14 from a perturbed start, then misread as a kink).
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
            status = "converged" if reason in STATIONARY else "stalled"
            if reason in STATIONARY:
                break
            continue  # on target but not stationary: spend more iterations
        at_a_stop = reason in STATIONARY
        status, reason = "stalled", f"terminal conditions not met ({reason})"
        if softened and at_a_stop and violation > 0.9 * previous_violation:
            # New multipliers, and the subproblem ends at a "kink" hardly
            # nearer the target: a jump of J' (robustness line 19: a train
            # crests a hump at walking pace, and 1e-6 of command less
            # leaves it standing before the crest, 900 m short, at a
            # 2000-iteration cap). Start again from the first commands with
            # the multipliers learned (line 5: then converged at 590.7 MJ);
            # trapped again, with the paper's weights and none (at once to
            # those, line 5 ended at 671.6 MJ). A tenth, not half: under a
            # 10 000 cap and weights in the plain Euclidean norm, line 19's
            # second subproblem got only 0.58 as near, and the run still
            # converged from there, at 761.7 MJ. From here on kink_descent
            # also steps past the circuit's folds: at the end of line 19's
            # second subproblem every step along any train's descent, down
            # to 1e-8, raised J' by 6.6 kJ (kink_descent, past_the_jumps).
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
        # Graded lines with several trains can need 10^4 iterations and more
        # (robustness lines: up to 37 207), so say which budget to raise.
        status = "max_iterations"
        reason = (f"{iterations} of {settings.max_iterations} iterations used, J' still falling"
                  f"{'' if violation <= 1.0 else ' and the terminal conditions not met'}: "
                  "raise optimizer.max_iterations")
    dv = max_voltage_change(previous, traj, settings.voltage_check_min_current_A)
    return _result(problem, method, x, traj, terminal, status=status, reason=reason, iterations=iterations,
                   dv=dv, started=started, history=history,
                   start=start_traj,
                   stationary=stationarity(x, grad, value))


def exact_cg(case: CaseModel, start: WarmStart) -> OptimizationResult:
    return _exact(case, start, "exact_cg", _cg_inner)


def lbfgsb(case: CaseModel, start: WarmStart) -> OptimizationResult:
    return _exact(case, start, "lbfgsb", _lbfgsb_inner)


METHODS = {"lbfgsb": lbfgsb, "exact_cg": exact_cg, "algorithm3": algorithm3}


def optimize(case: CaseModel, start: layout.Trajectory | None = None,
             warm: WarmStart | None = None) -> OptimizationResult:
    """Optimise by ``case.optimizer`` from ``warm`` (a neighbour's optimum,
    which must fit: warm_start_fits), else from the commands of ``start`` (by
    default the tuned baseline driver's) with the paper's penalty and no
    multipliers."""
    problem = Problem(case)
    if warm is not None and warm.intervals_per_train != problem.intervals_per_train:
        raise ValueError(f"the warm start does not fit: its trains have {warm.intervals_per_train} control "
                         f"intervals, this case's {problem.intervals_per_train}")
    if warm is None:
        if start is None:
            start = baseline.tune(case).trajectory
        x = problem.average(start.traction_command, start.brake_command)
        warm = WarmStart(x, problem.intervals_per_train, scaled_penalty(problem, x))
    # L-BFGS-B's BLAS calls are on vectors of a few hundred entries, where
    # OpenBLAS's threads only spin: one thread halves the CPU time and cuts
    # the paper case's wall time by a quarter (more with two workers).
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
        if problem.storage_size:
            return joint(case, warm)
        return METHODS[case.optimizer.method](case, warm)


# What the paper's weights were tuned on: its trains' arrivals move by at
# most 620 m and 12 m/s per unit of a change of all their commands, in the
# norm sqrt(sum over intervals of (d/dx_i)^2 / interval length), which
# does not change with the control interval (616 m and 11.7 m/s over the
# three paper cases, at the baseline driver, 1 s intervals).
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
    penalty's stiffness, not the kinks, made L-BFGS-B crawl: robustness
    line 7 needed 38 090 iterations to converge at 307.3 MJ, and at 1500
    stopped at 515 MJ; with these weights it converges in 1500 at 308.2 MJ.
    The multiplier updates meet the terminal conditions. A train that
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


def joint(case: CaseModel, warm: WarmStart) -> OptimizationResult:
    """The trains and the optimised storages' schedules together, in two
    stages by the case's method: first the trains with every storage on its
    voltage law (from ``warm``); then everything at once, from that optimum
    and idle schedules, where a commanded storage is its voltage law
    exactly (kernels.circuit.storage_exchange). The second stage starts at
    the voltage law's optimum and only descends, so its J is that optimum's
    or below (a result above its start is not converged: _result).
    Iterations, evaluations and wall time count both stages."""
    started = time.perf_counter()
    method = METHODS[case.optimizer.method]
    rule = method(case.with_rule_storages(), warm)
    both = method(case, WarmStart(rule.commands, rule.intervals_per_train, rule.terminal))
    return dataclasses.replace(
        both, iterations=rule.iterations + both.iterations,
        function_evaluations=rule.function_evaluations + both.function_evaluations,
        gradient_evaluations=rule.gradient_evaluations + both.gradient_evaluations,
        wall_s=time.perf_counter() - started, history_MJ=rule.history_MJ + both.history_MJ,
        stop_reason=f"{both.stop_reason} (voltage law first: {rule.status}, {rule.iterations} iterations, "
                    f"J {rule.energy_MJ:.3f} MJ)",
        rule_storage_energy_MJ=rule.energy_MJ)


def warm_start_fits(case: CaseModel, warm: WarmStart) -> bool:
    """Whether ``warm``'s commands can start ``case``: each train has as many
    control intervals (a chain along a time step or a control interval
    starts cold)."""
    return warm.intervals_per_train == Problem(case).intervals_per_train
