"""J' of a case as a function of the interval commands, and what starts a run.

``Problem`` maps the commands x = (a, b, c, d) to the per-step arrays the
kernels take and back (expand, reduce, average), runs the case, and gives
J', its exact gradient through the netting u = a - b and the terminal
conditions; ``WarmStart`` is a neighbour's optimum to start from; ``MJ``
is joules to megajoules.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels import layout
from kernels.costate import objective_value, sweep_adjoint
from kernels.intervals import gather, spread
from pipeline.model import energy, passing, simulation
from pipeline.model.case import CaseModel

MJ = 1e-6

# The imaginary step of hessian_vector over the direction's largest entry:
# small enough that its square is lost below round-off of any real part, large
# enough that no tangent underflows.
_TANGENT_STEP = 1e-20


@dataclass(frozen=True)
class WarmStart:
    """A neighbouring scenario's optimum to start from: its interval commands
    (each train's counted from its own departure, so a shifted departure
    keeps them) and its terminal terms. The multipliers are what pays: the
    commands alone start the first subproblem at multipliers 0, whose optimum
    is far from feasible, and L-BFGS-B walks away from them
    (the runs: docs/optimiser_speed.md)."""
    commands: np.ndarray
    intervals_per_train: tuple
    terminal: layout.Terminal

    def fitted(self, intervals_per_train: tuple) -> WarmStart:
        """The same start for trains with ``intervals_per_train`` control
        intervals: each train's traction and brake commands stretched or
        shrunk over its new count, as functions of the share of its run
        gone (linear between interval centres), so that a run whose running
        time moved starts from a neighbour's run curve. Where the counts
        agree, the commands as they are."""
        if tuple(intervals_per_train) == tuple(self.intervals_per_train):
            return self
        old = np.concatenate([[0], np.cumsum(self.intervals_per_train)])
        half = old[-1]
        parts = []
        for kind in (self.commands[:half], self.commands[half:2 * half]):
            for j, count in enumerate(intervals_per_train):
                own = kind[old[j]:old[j + 1]]
                parts.append(np.interp((np.arange(count) + 0.5) / count,
                                       (np.arange(own.size) + 0.5) / own.size, own))
        return WarmStart(np.concatenate(parts), tuple(intervals_per_train), self.terminal)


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
        # Train j's intervals are [train_begin[j], train_begin[j + 1]) (kernels.best_response).
        self.train_begin = np.array([part.start for part in self.train_slices] + [self.size], dtype=np.int64)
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
        self.hessian_evaluations = 0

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
        intervals, at points far above the netted optimum."""
        a = np.zeros(self.shape)
        b = np.zeros(self.shape)
        self._expand_into(x, a, b)
        return a, b

    def _expand_into(self, x: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """expand, into per-step arrays of zeros."""
        z = self.net(x)
        self._spread_into(z[:self.size], z[self.size:2 * self.size], a, b)

    def _spread_into(self, by_a: np.ndarray, by_b: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """Per-interval values of the traction and brake commands over their steps of a and b (N, K)."""
        intervals = self.interval_train, self.interval_first, self.interval_length
        spread(by_a, *intervals, a)
        spread(by_b, *intervals, b)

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

    def average(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Per-step commands -> interval commands, each interval's mean."""
        return self.reduce(a, b) / np.tile(self.interval_length, 2)

    def run(self, x: np.ndarray, reuse: layout.Trajectory | None = None) -> layout.Trajectory:
        """The run at commands x; into ``reuse`` if given, a run of this
        problem that nothing holds any more. Its commands are cleared, and
        the forward sweep writes every other array over: on a whole line a
        run's arrays are hundreds of MB, and fresh ones cost their pages'
        first touch, a quarter of a forward run (docs/optimiser_speed.md)."""
        self.function_evaluations += 1
        if reuse is None:
            traj = self.case.empty_trajectory()
        else:
            traj = reuse
            for commands in (traj.traction_command, traj.brake_command, traj.storage_charge_command,
                             traj.storage_discharge_command):
                commands.fill(0.0)
        # Written straight into the run's own arrays, not copied there.
        self._expand_into(x, traj.traction_command, traj.brake_command)
        self._storage_commands_into(x, traj.storage_charge_command, traj.storage_discharge_command)
        return simulation.replay(self.case, traj)

    def objective_args(self, traj: layout.Trajectory, terminal: layout.Terminal) -> tuple:
        """What objective_value takes; sweep_adjoint takes these and four gradient arrays (adjoint_args)."""
        return (self.trains, self.feeding, self.line, self.numerics, traj, terminal,
                self.settings.overspeed_penalty_J_per_mps2_s, self.passing)

    def adjoint_args(self, traj: layout.Trajectory, terminal: layout.Terminal) -> tuple:
        """objective_args and zeroed dJ'/d(a, b) by step and dJ'/d(charge, discharge) by step,
        of the run's number type."""
        number = traj.speed_mps.dtype
        return (*self.objective_args(traj, terminal), np.zeros(self.shape, number), np.zeros(self.shape, number),
                np.zeros_like(traj.storage_charge_command), np.zeros_like(traj.storage_charge_command))

    def objective(self, traj: layout.Trajectory, terminal: layout.Terminal) -> float:
        return objective_value(*self.objective_args(traj, terminal))

    def gradient(self, traj: layout.Trajectory, terminal: layout.Terminal) -> np.ndarray:
        """dJ'/dx by the interval commands. [J]"""
        self.gradient_evaluations += 1
        args = self.adjoint_args(traj, terminal)
        sweep_adjoint(*args)
        return self._by_commands(traj, *args[-4:])

    def _by_commands(self, traj: layout.Trajectory, grad_a: np.ndarray, grad_b: np.ndarray,
                     grad_charge: np.ndarray, grad_discharge: np.ndarray) -> np.ndarray:
        """Per-step derivatives by the applied commands -> by x, through the
        netting at traj's applied commands."""
        return np.concatenate([self.through_net(traj, self.reduce(grad_a, grad_b)),
                               grad_charge[self.storage_rows].ravel(), grad_discharge[self.storage_rows].ravel()])

    def hessian_vector(self, x: np.ndarray, direction: np.ndarray, terminal: layout.Terminal) -> np.ndarray:
        """d(dJ'/dx)/dx times ``direction``, exact to round-off: the forward
        run and the adjoint on complex commands x + i h direction, whose
        gradient's imaginary part over h is the product (a tangent carried
        through every step, the circuit's Newton solve included; no
        difference is taken, so h can be tiny: docs/model.md, "Hessian-vector
        products"). The netting's pattern at x is held, as the gradient holds
        it (through_net). A step whose traction the simulator cut holds its
        kept share in the tangent. [J]"""
        self.hessian_evaluations += 1
        size = float(np.max(np.abs(direction), initial=0.0))
        if size == 0.0:
            return np.zeros_like(x)
        h = _TANGENT_STEP / size
        traj = self.case.empty_trajectory(np.complex128)
        applied_a, applied_b = self.expand(x)
        tangent_a, tangent_b = self._net_tangent(x, direction)
        traj.traction_command[:] = applied_a + 1j * h * tangent_a
        traj.brake_command[:] = applied_b + 1j * h * tangent_b
        self._storage_commands_into(x + 1j * h * direction, traj.storage_charge_command,
                                    traj.storage_discharge_command)
        simulation.replay(self.case, traj)
        args = self.adjoint_args(traj, terminal)
        sweep_adjoint(*args)
        pattern = traj._replace(traction_command=applied_a, brake_command=applied_b)
        return self._by_commands(pattern, *(g.imag / h for g in args[-4:]))

    def _net_tangent(self, x: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What ``direction`` in x moves the applied per-step (a, b) by, the
        netting's pattern at x held: the transpose of through_net."""
        n = self.size
        u = x[:n] - x[n:2 * n]
        da, db = direction[:n], direction[n:2 * n]
        idle = u == 0.0
        on_a = np.where(u > 0.0, da - db, np.where(idle, da, 0.0))
        on_b = np.where(u < 0.0, db - da, np.where(idle, db, 0.0))
        a = np.zeros(self.shape)
        b = np.zeros(self.shape)
        self._spread_into(on_a, on_b, a, b)
        return a, b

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
