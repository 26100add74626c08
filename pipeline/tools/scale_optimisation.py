"""Scale of a whole optimisation (issue 33): wall time, iterations and
evaluations of L-BFGS-B from the baseline driver to its end, against
n_trains x n_steps, on the cases of :mod:`pipeline.tools.scale`; and the
peak memory of the largest case the project aims at (40 trains, 2 h,
dt 0.5 s), one forward run and one gradient.

``python -m pipeline.tools.bench --scale-optimisation`` runs the grid
(:data:`TRAIN_COUNTS` x :data:`HORIZONS_S` at :data:`TIME_STEP_S`), fits the
exponents of the wall time and of the evaluations and draws
``results/bench/scale_optimisation.png``. The grid is far smaller than the
per-iteration one: its largest point runs for minutes.
"""
from __future__ import annotations

import resource
import time
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

from pipeline import optimize
from pipeline.model import energy, simulation
from pipeline.tools import scale

FIGURE = scale.ROOT / "results" / "bench" / "scale_optimisation.png"
# Small: the iterations grow fast with the trains (2 trains over 30 min: 2488
# iterations, 9 s; 4 trains: 19 849, 141 s), so 8 and 16 trains would take
# most of an hour each (docs/optimiser_speed.md).
TRAIN_COUNTS = (2, 3, 4)
HORIZONS_S = (1800.0,)
TIME_STEP_S = 1.0
MAX_ITERATIONS = 20000
LARGEST = (40, 7200.0, 0.5)  # n_trains, horizon [s], dt [s]: the memory guard's case
GIB = 2.0 ** 30


@dataclass(frozen=True)
class Run:
    """One grid point's optimisation."""
    n_trains: int
    horizon_s: float
    n_steps: int
    wall_s: float
    iterations: int
    function_evaluations: int
    gradient_evaluations: int
    status: str
    energy_MJ: float
    baseline_energy_MJ: float

    @property
    def train_steps(self) -> int:
        return self.n_trains * self.n_steps


def optimise(n_trains: int, horizon_s: float) -> Run:
    """L-BFGS-B on one grid point, from the baseline driver's commands
    replayed at :data:`TIME_STEP_S` (scale.baseline_commands)."""
    case = scale.build_case(n_trains, horizon_s, TIME_STEP_S).with_optimizer(max_iterations=MAX_ITERATIONS)
    start = simulation.run(case, *scale.baseline_commands(case))
    started = time.perf_counter()
    result = optimize.optimize(case, start=start)
    wall = time.perf_counter() - started
    return Run(n_trains, horizon_s, case.n_steps, wall, result.iterations, result.function_evaluations,
               result.gradient_evaluations, result.status, result.energy_MJ,
               energy.totals(case, start)["energy_MJ"])


def largest_memory_GiB() -> dict:
    """Peak memory of one forward run and one gradient of :data:`LARGEST`:
    the traced allocations (scale.peak_memory_MiB) and this process's
    resident high-water mark after them."""
    n, horizon, dt = LARGEST
    case = scale.build_case(n, horizon, dt)
    problem = optimize.Problem(case)
    a, b = scale.baseline_commands(case)
    traced = scale.peak_memory_MiB(problem, problem.average(a, b)) / 1024.0
    resident = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0 / GIB  # Linux: KiB
    return {"n_trains": n, "horizon_s": horizon, "dt_s": dt, "n_steps": case.n_steps,
            "traced_GiB": traced, "resident_high_water_GiB": resident}


def _wall(run: Run) -> float:
    return run.wall_s


def _forward_runs(run: Run) -> float:
    return run.function_evaluations


def plot(runs: list[Run], path: Path) -> None:
    figure = Figure(figsize=(11.0, 4.5), dpi=110)
    wall, evaluations = figure.subplots(1, 2)
    for horizon, marker in zip(HORIZONS_S, "os"):
        chosen = [r for r in runs if r.horizon_s == horizon]
        size = [r.train_steps for r in chosen]
        wall.loglog(size, [r.wall_s for r in chosen], marker, linestyle="none", label=f"{horizon / 60:g} min")
        evaluations.loglog(size, [r.function_evaluations for r in chosen], marker, linestyle="none",
                           label=f"{horizon / 60:g} min")
    for axis, value, label in ((wall, _wall, "wall time [s]"), (evaluations, _forward_runs, "forward runs [-]")):
        scale._fitted_line(axis, runs, value, "-", "fit")
        axis.set(xlabel="n_trains x n_steps [-]", ylabel=label)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    wall.set_title(f"Whole L-BFGS-B optimisation, dt = {TIME_STEP_S:g} s")
    evaluations.set_title("Its forward runs")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)


def bench(into: list, figure: Path = FIGURE) -> None:
    """Optimise the grid, measure the largest case's memory, draw the figure
    and append the records to ``into``."""
    runs = []
    for horizon in HORIZONS_S:
        for n in TRAIN_COUNTS:
            runs.append(optimise(n, horizon))
            r = runs[-1]
            print(f"  scale, whole optimisation: {n} trains, {horizon:g} s: {r.status}, {r.wall_s:.1f} s, "
                  f"{r.iterations} iterations, {r.energy_MJ:.2f} MJ (baseline {r.baseline_energy_MJ:.2f})")
    plot(runs, figure)
    into.extend({"case": f"scale, whole optimisation: {r.n_trains} trains, {r.horizon_s:g} s, dt {TIME_STEP_S:g} s",
                 "method": "lbfgsb", "wall_s": r.wall_s, "iterations": r.iterations,
                 "evaluations": r.function_evaluations, "gradient_evaluations": r.gradient_evaluations,
                 "energy_MJ": r.energy_MJ, "baseline_energy_MJ": r.baseline_energy_MJ,
                 "converged": r.status == "converged", "status": r.status, "n_trains": r.n_trains,
                 "n_steps": r.n_steps} for r in runs)
    into.append({"case": "scale, whole optimisation: fit, ~ (n_trains x n_steps)^p", "method": "least squares, log-log",
                 "wall_exponent": scale.fit_exponent(runs, _wall),
                 "evaluations_exponent": scale.fit_exponent(runs, _forward_runs),
                 "points": len(runs)})
    into.append({"case": "scale: memory of the largest case, one forward + gradient", "method": "-",
                 **largest_memory_GiB()})
    print(f"wrote {figure}")
