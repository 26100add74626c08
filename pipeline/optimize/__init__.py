"""Energy-optimal commands of all trains (docs/model.md sec. 5).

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
large there). The exact methods' converged run is also a local minimum by
its curvature (``curvature``): J' rises both ways along every direction of
negative curvature of the reduced Hessian that Lanczos finds, where a saddle
would let it fall. A run that stops improving short of that is ``stalled``.

The package's modules, one job each:

- ``problem``: ``Problem`` (J' and its gradient as functions of the
  interval commands, commands <-> per-step arrays, the terminal
  conditions), ``WarmStart`` and ``MJ``;
- ``results``: ``OptimizationResult``, ``_result`` (which builds one and
  judges it against its start), ``above_the_start``, ``energy_MJ`` and
  ``max_voltage_change``;
- ``kinks``: the projected gradient and ``stationarity``; ``kink_descent``
  and ``past_the_jumps``, which look for a decrease across J''s kinks and
  short of the circuit's jumps; ``STATIONARY`` and ``AT_A_KINK``;
- ``curvature``: ``curvature_check`` (Lanczos on the reduced Hessian,
  ``least_curvatures``, and probes along its negative curvatures), which
  tells a local minimum from a saddle;
- ``line_search``: ``conjugate_direction``, ``clipped_line_search`` and
  ``first_step`` of the paper's CG (Algorithm III's, compiled, are
  kernels.best_response's);
- ``exact``: ``lbfgsb`` and ``exact_cg``, the augmented Lagrangian ``_exact``
  around their inner solvers, and its first weights (``scaled_penalty``,
  ``arrival_gradients``, ``running_together``);
- ``algorithm_iii``: ``algorithm3`` and its helpers;
- ``timetable``: ``optimize_departures``, the outer search over free
  departures and dwells around this module's ``optimize``;
- this module: ``optimize``, ``METHODS``, ``joint`` (the storages' schedules
  with the trains', by the case's method) and ``warm_start_fits``, and the
  names above that callers and tests reach as ``optimize.<name>``.
"""
from __future__ import annotations

import dataclasses
import time

import threadpoolctl

from kernels import layout
from pipeline.model import baseline
from pipeline.model.case import CaseModel
from pipeline.optimize import timetable
from pipeline.optimize.algorithm_iii import algorithm3
from pipeline.optimize.exact import _PAPER_SENSITIVITY as _PAPER_SENSITIVITY  # private: for tests
from pipeline.optimize.exact import _exact as _exact  # private: for tests
from pipeline.optimize.exact import arrival_gradients, exact_cg, lbfgsb, running_together, scaled_penalty
from pipeline.optimize.kinks import (
    AT_A_KINK,
    STATIONARY,
    kink_descent,
    past_the_jumps,
    projected_gradient,
    projected_steps,
    stationarity,
)
from pipeline.optimize.line_search import clipped_line_search, conjugate_direction, first_step
from pipeline.optimize.problem import MJ, Problem, WarmStart
from pipeline.optimize.results import OptimizationResult, above_the_start, energy_MJ, max_voltage_change

__all__ = [
    "AT_A_KINK", "METHODS", "MJ", "STATIONARY", "OptimizationResult", "Problem", "WarmStart", "above_the_start",
    "algorithm3", "arrival_gradients", "clipped_line_search", "conjugate_direction",
    "energy_MJ", "exact_cg", "first_step", "joint", "kink_descent", "lbfgsb", "max_voltage_change", "optimize",
    "past_the_jumps", "projected_gradient", "projected_steps", "running_together", "scaled_penalty",
    "stationarity", "warm_start_fits",
]

METHODS = {"lbfgsb": lbfgsb, "exact_cg": exact_cg, "algorithm3": algorithm3}


def optimize(case: CaseModel, start: layout.Trajectory | None = None,
             warm: WarmStart | None = None) -> OptimizationResult:
    """Optimise by ``case.optimizer`` from ``warm`` (a neighbour's optimum,
    which must fit: warm_start_fits), else from the commands of ``start`` (by
    default the tuned baseline driver's) with the paper's penalty and no
    multipliers. A case with free departures, dwells or running times is
    searched over them, each timetable's run curves optimised here
    (timetable.optimize_departures)."""
    if case.free_departures or case.reshaping:
        return timetable.optimize_departures(case, optimize, start, warm)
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
    # OpenBLAS's threads only spin: one thread is faster (docs/optimiser_speed.md).
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
        if problem.storage_size:
            return joint(case, warm)
        return METHODS[case.optimizer.method](case, warm)


# Here rather than in exact.py: it runs whichever of METHODS the case names.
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
