"""Scale, measured (issue 10): one optimisation iteration's cost and peak
memory against n_trains x n_steps, on programmatically built cases.

The cases: a 20 km level line, speed limit 80 km/h, substations every 4 km
(1500 V, 0.03 ohm), line resistance 4e-5 ohm/m; N trains, half each way, the
paper's train (``studies/base/ko_miyatake_2006.yaml``'s train_defaults), each
running the whole line in 1.25 x its flat-out time, departures spread evenly
over the horizon minus that run time; controls held over 2 s.

The commands are the baseline driver's: its set points (cruise speed or
coasting point per train) are tuned once per n_trains x horizon at dt = 1 s,
where tuning's hundred-odd simulations are cheap, and the driver's rule is
replayed at each dt to give per-step commands. Tuning at every dt would
repeat those simulations at dt = 0.1 s; the replay can leave a train a few
seconds late, which does not matter here, since only cost is measured. Not
the simpler full traction / coast / brake by the clock: those runs coast at
zero current most of the time, and in a case of 8 trains (1800 s, dt 0.5 s)
the circuit's Newton solve took 1.4 iterations a step instead of the
driver's 2.3, and the forward simulation a quarter less time.

``python -m pipeline.tools.bench --scale`` runs the grid (:data:`TRAIN_COUNTS` x
:data:`HORIZONS_S` x :data:`TIME_STEPS_S`), fits the exponents and draws
``results/bench/scale.png``.
"""
from __future__ import annotations

import functools
import math
import statistics
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from kernels import layout  # noqa: E402
from pipeline import optimize  # noqa: E402
from pipeline.model import baseline, simulation
from pipeline.model.case import CaseModel
from pipeline.study import loading

ROOT = Path(__file__).resolve().parents[2]
PAPER_BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"
FIGURE = ROOT / "results" / "bench" / "scale.png"

LINE_LENGTH_M = 20000.0
SPEED_LIMIT_KMH = 80.0
SUBSTATION_SPACING_M = 4000.0
SUBSTATION_EMF_V = 1500.0
SUBSTATION_RESISTANCE_OHM = 0.03
LINE_RESISTANCE_OHM_PER_M = 4e-5
RUN_TIME_MARGIN = 1.25
CONTROL_INTERVAL_S = 2.0
TUNING_STEP_S = 1.0

TRAIN_COUNTS = (2, 4, 8, 16, 32)
HORIZONS_S = (600.0, 1800.0, 3600.0)
TIME_STEPS_S = (0.1, 0.5, 1.0)
REPEATS = 3
MIB = 2.0 ** 20


@dataclass(frozen=True)
class Point:
    """One grid point's measurement."""
    n_trains: int
    horizon_s: float
    dt_s: float
    n_steps: int
    running_train_steps: int  # steps in which a train is on the line, summed over trains [-]
    forward_s: float      # median wall time of one forward simulation [s]
    gradient_s: float     # median wall time of one exact gradient [s]
    peak_MiB: float       # peak traced memory of one forward + gradient [MiB]

    @property
    def train_steps(self) -> int:
        return self.n_trains * self.n_steps

    @property
    def wall_s(self) -> float:
        """One iteration: a forward simulation and a gradient. [s]"""
        return self.forward_s + self.gradient_s


def feeding_and_line(min_voltage_V: float) -> tuple[dict, dict]:
    """The study mappings of the line's feeding circuit and profiles.

    Parameters
    ----------
    min_voltage_V : float
        Lowest allowed train voltage. [V]

    Returns
    -------
    feeding, line : dict
        The ``feeding`` and ``line`` blocks of a scenario.
    """
    count = int(round(LINE_LENGTH_M / SUBSTATION_SPACING_M)) + 1
    substations = [{"position_m": i * SUBSTATION_SPACING_M, "emf_V": SUBSTATION_EMF_V,
                    "resistance_ohm": SUBSTATION_RESISTANCE_OHM} for i in range(count)]
    feeding = {"line_resistance_ohm_per_m": LINE_RESISTANCE_OHM_PER_M, "min_voltage_V": min_voltage_V,
               "substations": substations}
    line = {"grade_permille": [{"start_m": 0.0, "value": 0.0}],
            "speed_limit_kmh": [{"start_m": 0.0, "value": SPEED_LIMIT_KMH}]}
    return feeding, line


def departures_s(n_trains: int, horizon_s: float, run_time_s: float) -> list[float]:
    """Departures spread evenly over [0, horizon - run time], on whole seconds.

    Parameters
    ----------
    n_trains : int
        How many trains. [-]
    horizon_s : float
        Time by which the last train arrives. [s]
    run_time_s : float
        Every train's run time, whole seconds. [s]

    Returns
    -------
    list of float
        (n_trains,) departures, the first at 0 and the last at horizon - run time. [s]
    """
    spread = horizon_s - run_time_s
    if spread < 0.0:
        raise ValueError(f"horizon {horizon_s:g} s is shorter than the run time {run_time_s:g} s")
    return [float(round(i * spread / max(n_trains - 1, 1))) for i in range(n_trains)]


def scenario_mapping(n_trains: int, horizon_s: float, dt_s: float, run_time_s: float) -> dict:
    """The raw scenario mapping of one grid point (train_defaults still in it).

    Parameters
    ----------
    n_trains : int
        How many trains; even ones run from 0 m, odd ones back from the far end. [-]
    horizon_s : float
        Time by which the last train arrives. [s]
    dt_s : float
        Simulation time step. [s]
    run_time_s : float
        Every train's run time, whole seconds. [s]

    Returns
    -------
    dict
        A mapping for :func:`pipeline.study.loading.spec_of`.
    """
    base = loading.read_study(PAPER_BASE)
    feeding, line = feeding_and_line(base["feeding"]["min_voltage_V"])
    ends = (0.0, LINE_LENGTH_M)
    trains = [{"name": f"train_{i + 1:02d}", "origin_m": ends[i % 2], "destination_m": ends[1 - i % 2],
               "departure_s": departure, "run_time_s": run_time_s}
              for i, departure in enumerate(departures_s(n_trains, horizon_s, run_time_s))]
    return {"feeding": feeding, "line": line, "train_defaults": base["train_defaults"], "trains": trains,
            "numerics": {"time_step_s": dt_s}, "optimizer": {"control_interval_s": CONTROL_INTERVAL_S}}


@functools.cache
def run_time_s(dt_s: float = 0.1) -> float:
    """The paper train's 20 km run time: 1.25 x its flat-out time, up to whole seconds.

    Parameters
    ----------
    dt_s : float
        Time step of the flat-out simulation. [s]

    Returns
    -------
    float
        The run time, a multiple of every time step of the grid. [s]
    """
    # Any run time will do to build the one-train case; the flat-out run ignores it.
    solo = loading.spec_of("scale", {}, scenario_mapping(1, 3600.0, dt_s, 3600.0)).case
    return float(math.ceil(RUN_TIME_MARGIN * baseline.minimum_running_time_s(solo, 0)))


def build_case(n_trains: int, horizon_s: float, dt_s: float) -> CaseModel:
    """One grid point's case, validated like any study's scenario.

    Parameters
    ----------
    n_trains : int
        How many trains, half each way. [-]
    horizon_s : float
        Time by which the last train arrives. [s]
    dt_s : float
        Simulation time step. [s]

    Returns
    -------
    CaseModel
    """
    raw = scenario_mapping(n_trains, horizon_s, dt_s, run_time_s())
    return loading.spec_of(f"scale_{n_trains}_{horizon_s:g}_{dt_s:g}", {}, raw).case


@functools.cache
def driver_set_points(n_trains: int, horizon_s: float) -> layout.Driver:
    """The baseline driver tuned at dt = :data:`TUNING_STEP_S` for one train count and horizon.

    Parameters
    ----------
    n_trains : int
        How many trains. [-]
    horizon_s : float
        Time by which the last train arrives. [s]

    Returns
    -------
    kernels.layout.Driver
        Set points, which hold at any dt (they are speeds and positions).
    """
    return baseline.tune(build_case(n_trains, horizon_s, TUNING_STEP_S)).driver


def baseline_commands(case: CaseModel) -> tuple[np.ndarray, np.ndarray]:
    """Per-step commands of the baseline driver's rule, replayed at the case's dt.

    Parameters
    ----------
    case : CaseModel
        A case of :func:`build_case`.

    Returns
    -------
    traction, brake : (N, K) arrays
        Commands in [0, 1]. [-]
    """
    horizon_s = max(train.arrival_s for train in case.trains)
    traj = simulation.run(case, driver=driver_set_points(len(case.trains), horizon_s))
    return traj.traction_command, traj.brake_command


def median_wall_s(function: Callable[[], object], repeats: int = REPEATS) -> float:
    """Median wall time of ``repeats`` calls after one warm-up call. [s]"""
    function()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def peak_memory_MiB(problem: optimize.Problem, x: np.ndarray) -> float:
    """Peak memory traced over one iteration: commands expanded, forward, gradient.

    Parameters
    ----------
    problem : optimize.Problem
    x : (2 * intervals,) array
        Interval commands. [-]

    Returns
    -------
    float
        Peak of the numpy and Python allocations made meanwhile (tracemalloc;
        numba's own temporaries inside the kernels are not traced). [MiB]
    """
    tracemalloc.start()
    try:
        traj = problem.run(x)
        problem.gradient(traj, problem.penalty)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / MIB


def measure(n_trains: int, horizon_s: float, dt_s: float) -> Point:
    """Time one forward simulation and one exact gradient, and trace their memory.

    Parameters
    ----------
    n_trains : int
        How many trains. [-]
    horizon_s : float
        Time by which the last train arrives. [s]
    dt_s : float
        Simulation time step. [s]

    Returns
    -------
    Point
    """
    case = build_case(n_trains, horizon_s, dt_s)
    problem = optimize.Problem(case)
    a, b = baseline_commands(case)
    traj = simulation.run(case, a, b)
    forward_s = median_wall_s(lambda: simulation.run(case, a, b))
    gradient_s = median_wall_s(lambda: problem.gradient(traj, problem.penalty))
    peak = peak_memory_MiB(problem, problem.average(a, b))
    running = sum(case.step_of(t.present_until_s) - case.step_of(t.present_from_s) for t in case.trains)
    return Point(n_trains, horizon_s, dt_s, case.n_steps, running, forward_s, gradient_s, peak)


def fit_exponent(points: list[Point], value: Callable[[Point], float] = lambda p: p.wall_s) -> float:
    """The exponent p of value ~ (n_trains x n_steps)^p, by least squares in log-log.

    Parameters
    ----------
    points : list of Point
        At least two, of different sizes.
    value : callable
        The measured quantity of a point, > 0 (the cost per iteration by default).

    Returns
    -------
    float
        The exponent p. [-]
    """
    size = np.log([p.train_steps for p in points])
    slope, _ = np.polyfit(size, np.log([value(p) for p in points]), 1)
    return float(slope)


def _fitted_line(axis: object, points: list[Point], value: Callable[[Point], float], style: str, label: str) -> None:
    size = np.array([p.train_steps for p in points], dtype=float)
    slope, intercept = np.polyfit(np.log(size), np.log([value(p) for p in points]), 1)
    span = np.geomspace(size.min(), size.max(), 2)
    axis.plot(span, np.exp(intercept) * span ** slope, style, color="0.3", label=f"{label}: p = {slope:.2f}")


def plot_scale(points: list[Point], *, path: Path | None = None) -> Figure:
    """Cost per iteration and peak memory against n_trains x n_steps, log-log.

    Parameters
    ----------
    points : list of Point
        The measured grid.
    path : Path, optional
        Where to save the figure as a PNG.

    Returns
    -------
    Figure
    """
    figure = Figure(figsize=(11.0, 4.5), dpi=110)
    cost, memory = figure.subplots(1, 2)
    markers = dict(zip(TIME_STEPS_S, "os^"))
    for dt in sorted({p.dt_s for p in points}):
        chosen = [p for p in points if p.dt_s == dt]
        size = [p.train_steps for p in chosen]
        marker = markers.get(dt, "D")
        cost.loglog(size, [p.wall_s for p in chosen], marker, linestyle="none", label=f"dt = {dt:g} s")
        memory.loglog(size, [p.peak_MiB for p in chosen], marker, linestyle="none", label=f"dt = {dt:g} s")
    _fitted_line(cost, points, lambda p: p.wall_s, "-", "fit, all points")
    fine = [p for p in points if p.dt_s == min(TIME_STEPS_S)]
    if len({p.train_steps for p in fine}) > 1:
        _fitted_line(cost, fine, lambda p: p.wall_s, "--", f"fit, dt = {min(TIME_STEPS_S):g} s")
    _fitted_line(memory, points, lambda p: p.peak_MiB, "-", "fit, all points")
    cost.set(xlabel="n_trains x n_steps [-]", ylabel="forward + gradient, one iteration [s]",
             title="Cost per iteration")
    memory.set(xlabel="n_trains x n_steps [-]", ylabel="peak traced memory [MiB]",
               title="Peak memory of one forward + gradient")
    for axis in (cost, memory):
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    figure.tight_layout()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path)
    return figure


def measure_grid(progress: Callable[[str], None] = print) -> tuple[list[Point], list[str]]:
    """Every grid point that fits its horizon, smallest first.

    Parameters
    ----------
    progress : callable
        Called with one line per point measured or skipped.

    Returns
    -------
    points : list of Point
    skipped : list of str
        Why each grid point left out was (a horizon shorter than the run time).
    """
    points, skipped = [], []
    run = run_time_s()
    for horizon in HORIZONS_S:
        if horizon < run:
            skipped.append(f"horizon {horizon:g} s: shorter than the {run:g} s run, no train fits")
            progress(f"  scale: skipped {skipped[-1]}")
            continue
        for dt in sorted(TIME_STEPS_S, reverse=True):
            for n in TRAIN_COUNTS:
                points.append(measure(n, horizon, dt))
                p = points[-1]
                progress(f"  scale: {n} trains, {horizon:g} s, dt {dt:g} s: {p.wall_s:.4g} s, "
                         f"{p.peak_MiB:.1f} MiB")
    return points, skipped


def records(points: list[Point], skipped: list[str]) -> list[dict]:
    """Bench records: one per point, the fitted exponents, the largest case's split.

    Parameters
    ----------
    points : list of Point
    skipped : list of str
        Grid points left out, and why.

    Returns
    -------
    list of dict
        Records for ``results/bench/bench.json``.
    """
    rows = [{"case": f"scale: {p.n_trains} trains, {p.horizon_s:g} s, dt {p.dt_s:g} s",
             "method": "forward+gradient", "wall_s": p.wall_s, "forward_s": p.forward_s,
             "gradient_s": p.gradient_s, "repeats": REPEATS, "n_trains": p.n_trains, "n_steps": p.n_steps,
             "ns_per_train_step": 1e9 * p.wall_s / p.train_steps,
             "ns_per_running_train_step": 1e9 * p.wall_s / p.running_train_steps, "peak_MiB": p.peak_MiB}
            for p in points]
    fine = [p for p in points if p.dt_s == min(TIME_STEPS_S)]
    rows.append({"case": "scale: fit, cost ~ (n_trains x n_steps)^p", "method": "least squares, log-log",
                 "exponent_all": fit_exponent(points), "exponent_dt_0.1": fit_exponent(fine),
                 "memory_exponent_all": fit_exponent(points, lambda p: p.peak_MiB),
                 "points": len(points), "skipped": skipped})
    largest = max(points, key=lambda p: (p.train_steps, p.n_trains))
    rows.append({"case": f"scale: split at the largest, {largest.n_trains} trains, {largest.horizon_s:g} s, "
                         f"dt {largest.dt_s:g} s", "method": "forward / gradient", "wall_s": largest.wall_s,
                 "forward_share": largest.forward_s / largest.wall_s,
                 "gradient_share": largest.gradient_s / largest.wall_s})
    return rows


def bench(into: list, figure: Path = FIGURE) -> None:
    """Measure the grid, draw the figure and append the records to ``into``.

    Parameters
    ----------
    into : list
        The bench records list.
    figure : Path
        Where the PNG goes.
    """
    points, skipped = measure_grid()
    plot_scale(points, path=figure)
    into.extend(records(points, skipped))
    print(f"wrote {figure}")
