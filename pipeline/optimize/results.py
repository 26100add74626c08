"""What a run returns, and the measures it is judged by.

``OptimizationResult`` and ``_result``, which builds it and decides whether
a stationary run is also below its start (``above_the_start``) and inside
its passing windows; ``energy_MJ`` (J, eqn 1) and ``max_voltage_change``
(Algorithm III's step (g) and the exact methods' last check).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from kernels import layout
from pipeline.model import energy, passing
from pipeline.model.case import CaseModel
from pipeline.optimize.problem import MJ, Problem, WarmStart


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
    # Algorithm III's stopping rule (g) per outer iteration: J' [MJ] and the
    # largest voltage change since the last [V]; empty for the exact methods.
    objective_history_MJ: tuple = field(default_factory=tuple)
    voltage_change_history_V: tuple = field(default_factory=tuple)

    rule_storage_energy_MJ: float = float("nan")  # J of the first stage with storages on their voltage law
    # The least Ritz value of the reduced Hessian where the exact methods
    # checked for a local minimum (optimize.curvature) [J per unit command^2].
    least_curvature_J: float = float("nan")
    # Where the optimiser chose the departures (pipeline.optimize.timetable):
    # the case the run is of, at the chosen departures, and how many inner
    # optimisations its search ran; None and 0 for a case run as given.
    case: CaseModel | None = None
    timetable_evaluations: int = 0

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
    points on target are only comparable in J up to that: a restart at an
    optimum can lower J' while J rises by a trade of terminal error
    (docs/optimiser_speed.md). A start off target (a neighbour's optimum,
    warm_start) is no bound: meeting the terminal conditions from there can
    cost energy; nor is one outside a passing point's window (the baseline
    driver keeps their latest times only)."""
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
            start: layout.Trajectory, stationary: float, objective_history: tuple = (),
            voltage_history: tuple = (), least_curvature: float = float("nan")) -> OptimizationResult:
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
        commands=x.copy(), intervals_per_train=problem.intervals_per_train, history_MJ=tuple(history),
        objective_history_MJ=tuple(objective_history), voltage_change_history_V=tuple(voltage_history),
        least_curvature_J=least_curvature)
