"""Benchmarks: ``make bench [BENCH_ARGS=...]``. Medians of repeated runs, measured in one go.

Prints a table and writes ``results/bench/bench.json``: one record per case
and method with wall_s (median, min, max over the repeats), iterations,
evaluations, energy_MJ and converged. Timing lives here, never in test
assertions: the machines are shared.

Cases: one coupled simulation, one exact gradient and one Hessian-vector
product (paper case t_s = 90 s, dt = 0.1 s); the cold start of a fresh process with the numba cache warm; the
three paper cases with every method, each scenario whole (model, baseline
driver, optimisation); the robustness study (``--robustness``, its full
form) and phase_sweep at paper-grade settings (``--phase-sweep``), end to
end on two worker processes; the users' lines (``--lines``): the graded
line of docs/graded_line.yaml, every TTOBench track (open_data_library)
and the peak hour with no iteration cap; one iteration's cost and peak memory against
n_trains x n_steps (``--scale``, see :mod:`pipeline.tools.scale`), which also
draws ``results/bench/scale.png``; whole L-BFGS-B optimisations against the
same size, and the memory of 40 trains over 2 h (``--scale-optimisation``,
see :mod:`pipeline.tools.scale_optimisation`, some 5 minutes).
``--timetable``: each shipped study with a free timetable (departure_free,
dwell_free, run_time_split, service_offset), its first start searched in
one process, against one optimisation at that start's timetable held
fixed: the search's cost in fixed optimisations (some 25 minutes).
``--algorithm3``: Algorithm III with its convergence aids
(ALGORITHM3_AIDS) on the three paper cases and the peak hour, each from the
baseline driver in this process, against L-BFGS-B cold on the peak hour
(some 20 minutes).
``--runner-overhead [N ...]``: the runner's own cost per scenario, its
memory, and the time to assemble the tables and write the report, on
studies of 1000, 3000 and 10 000 small scenarios (or of each N given), each
run serially (:mod:`pipeline.tools.runner_overhead`, some 40 minutes).
``--only-scale`` runs the scale grids alone (both with
``--scale-optimisation``) and replaces only the scale records of an
existing bench.json.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pipeline import optimize
from pipeline.model import baseline, simulation
from pipeline.run import runner
from pipeline.run.retry import NEIGHBOUR_RTOL, above_neighbours
from pipeline.study import loading
from pipeline.tools import runner_overhead, scale, scale_optimisation

ROOT = Path(__file__).resolve().parents[2]
PAPER_CASES = ROOT / "studies" / "paper_cases.yaml"
OUT = ROOT / "results" / "bench" / "bench.json"


def timed(function: Callable[[], object], repeats: int) -> tuple[dict, object]:
    """wall_s median, min and max over ``repeats`` calls, and the last result."""
    times, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
    return {"wall_s": statistics.median(times), "wall_min_s": min(times), "wall_max_s": max(times),
            "repeats": repeats}, result


def kernels(records: list) -> None:
    spec = loading.load(PAPER_CASES).scenarios[0]
    case = loading.case_of(spec)
    tuned = baseline.tune(case)
    a, b = tuned.trajectory.traction_command, tuned.trajectory.brake_command
    problem = optimize.Problem(case)
    traj = simulation.run(case, a, b)
    problem.gradient(traj, problem.penalty)
    train_steps = case.n_steps * len(case.trains)
    stats, _ = timed(lambda: simulation.run(case, a, b), 21)
    records.append({"case": "simulation, paper t_s = 90 s", "method": "forward", **stats,
                    "ns_per_train_step": 1e9 * stats["wall_s"] / train_steps})
    stats, _ = timed(lambda: problem.gradient(traj, problem.penalty), 21)
    records.append({"case": "gradient, paper t_s = 90 s", "method": "adjoint", **stats,
                    "ns_per_train_step": 1e9 * stats["wall_s"] / train_steps})
    # Forward and adjoint on complex commands: against the two above, what a product costs.
    x = problem.average(a, b)
    direction = np.random.default_rng(0).standard_normal(x.size)
    problem.hessian_vector(x, direction, problem.penalty)
    stats, _ = timed(lambda: problem.hessian_vector(x, direction, problem.penalty), 21)
    records.append({"case": "Hessian-vector product, paper t_s = 90 s", "method": "tangent over adjoint", **stats,
                    "ns_per_train_step": 1e9 * stats["wall_s"] / train_steps})


def cold_start(records: list) -> None:
    """A new process importing everything and running one simulation, the
    numba cache warm (this process has filled it)."""
    code = ("from pipeline.model import baseline; from pipeline.study import loading; "
            f"case = loading.case_of(loading.load({str(PAPER_CASES)!r}).scenarios[0]); baseline.tune(case)")
    stats, _ = timed(lambda: subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT), 3)
    records.append({"case": "cold start: import, model, baseline driver", "method": "-", **stats})


def paper_cases(records: list, repeats: int) -> None:
    loaded = loading.load(PAPER_CASES)
    for spec in loaded.scenarios:
        stats, row = timed(lambda spec=spec: runner.run_scenario(spec)[0], repeats)
        records.append({"case": f"paper t_s = {spec.parameters['trains[1].departure_s']:g} s",
                        "method": spec.parameters["optimizer.method"], **stats,
                        "scenario_wall_s": row["wall_s"], "iterations": row.get("iterations"),
                        "evaluations": row.get("function_evaluations"), "energy_MJ": row["energy_MJ"],
                        "baseline_energy_MJ": row["baseline_energy_MJ"],
                        "converged": row["status"] == "converged", "status": row["status"]})


def whole_study(records: list, path: Path, name: str, along: str | None = None) -> None:
    """A whole study end to end on two workers; with ``along`` (a 1-D
    sweep's axis) also the points above the line through their neighbours."""
    loaded = loading.load(path)
    with tempfile.TemporaryDirectory() as folder, runner.make_executor("processes", 2) as executor:
        stats, summary = timed(lambda: runner.run_study(loaded, Path(folder), executor, progress=False), 1)
    converged = summary["status"] == "converged"
    below = summary["energy_MJ"] < summary["baseline_energy_MJ"]
    records.append({"case": name, "method": str(summary["method"].iloc[0]), **stats,
                    "scenarios": len(summary), "converged_count": int(converged.sum()),
                    "below_baseline_count": int(below.sum()),
                    "iterations": int(summary["iterations"].sum()),
                    "evaluations": int(summary["function_evaluations"].sum()),
                    "energy_MJ": float(summary["energy_MJ"].sum()), "converged": bool(converged.all())})
    if along is not None:
        ordered = summary.sort_values(along)
        rising = above_neighbours(ordered["energy_MJ"].to_numpy())
        records[-1]["above_neighbour_line_count"] = len(rising)
        for i in rising:
            print(f"  {name}: {along} = {ordered[along].iloc[i]:g}: {ordered['energy_MJ'].iloc[i]:.3f} MJ, more than "
                  f"{100 * NEIGHBOUR_RTOL:g} % above its neighbours' mean")
    failures = summary[~(converged & below)]
    for _, row in failures.iterrows():
        print(f"  {name}: {row['scenario_id']} {row['status']} ({row['message']}): "
              f"{row['energy_MJ']:.3f} MJ against the baseline's {row['baseline_energy_MJ']:.3f}")


def phase_sweep_paper_grade() -> Path:
    """studies/phase_sweep.yaml at paper-grade settings: dt 0.1 s, 1 s
    controls, the default optimiser budget and tolerances."""
    raw = loading.read_study(ROOT / "studies" / "phase_sweep.yaml")
    raw["numerics"] = {"time_step_s": 0.1}
    raw["optimizer"] = {"method": raw["optimizer"]["method"]}
    path = Path(tempfile.mkdtemp()) / "phase_sweep_paper_grade.yaml"
    path.write_text(json.dumps(raw))
    return path


def uncapped(path: Path) -> Path:
    """A study with its optimiser's iteration budget raised to 20 000, so that
    what is timed is a run to its end, not to a cap (line_peak_hour ships
    capped at 300)."""
    raw = loading.read_study(path)
    raw.setdefault("optimizer", {})["max_iterations"] = 20000
    out = Path(tempfile.mkdtemp()) / f"{path.stem}_uncapped.yaml"
    out.write_text(json.dumps(raw))
    return out


def users_lines(records: list) -> None:
    """The lines issue 33's table names, each a whole study on two workers."""
    whole_study(records, ROOT / "docs" / "graded_line.yaml", "graded_line (docs/)")
    whole_study(records, ROOT / "studies" / "open_data_library.yaml", "open_data_library")
    whole_study(records, uncapped(ROOT / "studies" / "line_peak_hour.yaml"), "line_peak_hour, no iteration cap")


# Three CG steps per train at each frozen circuit, diminishing shares: the
# setting that meets step (g) on every paper case (docs/decisions.md).
ALGORITHM3_AIDS = {"method": "algorithm3", "algorithm3_inner_steps": 3, "algorithm3_steps": "diminishing"}


def algorithm3_aided(records: list) -> None:
    """Algorithm III with ALGORITHM3_AIDS on the paper cases and the peak
    hour, and L-BFGS-B cold on the peak hour, each optimisation timed alone
    (the driver tuned first); the stop reason says whether step (g) held at
    a fixed point."""
    paper = [s.case for s in loading.load(PAPER_CASES).scenarios if s.parameters["optimizer.method"] == "lbfgsb"]
    peak = loading.load(ROOT / "studies" / "line_peak_hour.yaml").scenarios[0].case.with_optimizer(
        max_iterations=20000)
    runs = [(f"paper t_s = {c.trains[1].departure_s:g} s", c.with_optimizer(**ALGORITHM3_AIDS)) for c in paper]
    runs += [("line_peak_hour", peak.with_optimizer(**ALGORITHM3_AIDS, max_iterations=3000)),
             ("line_peak_hour", peak)]
    for name, case in runs:
        start = baseline.tune(case).trajectory
        stats, result = timed(lambda case=case, start=start: optimize.optimize(case, start=start), 1)
        method = "algorithm3, 3 steps, diminishing" if case.optimizer.method == "algorithm3" else case.optimizer.method
        records.append({"case": name, "method": method, **stats, "iterations": result.iterations,
                        "evaluations": result.function_evaluations, "energy_MJ": result.energy_MJ,
                        "converged": result.converged, "stop_reason": result.stop_reason})


TIMETABLE_STUDIES = ("departure_free", "dwell_free", "run_time_split", "service_offset")


def timetable_searches(records: list) -> None:
    """Each study of TIMETABLE_STUDIES: its first scenario's search, and the
    run curves optimised at the timetable the search starts from, held
    fixed, both from the baseline driver in this process, one after the
    other."""
    for name in TIMETABLE_STUDIES:
        case = loading.load(ROOT / "studies" / f"{name}.yaml").scenarios[0].case
        start = case.timetable_s
        fixed_stats, fixed = timed(lambda case=case, start=start: optimize.optimize(case.with_timetable(start)), 1)
        stats, searched = timed(lambda case=case: optimize.optimize(case), 1)
        chosen = ", ".join(f"{k} {v:g} s" for k, v in searched.case.timetable_s.items()) or searched.stop_reason[:80]
        records.append({
            "case": f"{name}: search from {', '.join(f'{v:g} s' for v in start.values())}",
            "method": str(case.optimizer.method), **stats, "iterations": searched.iterations,
            "evaluations": searched.function_evaluations, "energy_MJ": searched.energy_MJ,
            "converged": searched.converged, "inner_optimisations": searched.timetable_evaluations,
            "fixed_wall_s": fixed_stats["wall_s"], "fixed_iterations": fixed.iterations,
            "fixed_energy_MJ": fixed.energy_MJ, "fixed_converged": fixed.converged,
            "wall_ratio": stats["wall_s"] / fixed_stats["wall_s"],
            "iteration_ratio": searched.iterations / max(fixed.iterations, 1), "chosen": chosen})


def print_table(records: list) -> None:
    columns = ("case", "method", "wall_s", "wall_min_s", "wall_max_s", "iterations", "evaluations",
               "energy_MJ", "converged")
    print(" | ".join(columns))
    for r in records:
        cells = []
        for c in columns:
            value = r.get(c, "")
            cells.append(f"{value:.4g}" if isinstance(value, float) and not np.isnan(value) else str(value))
        print(" | ".join(cells))
        if "ns_per_train_step" in r:
            running = (f", {r['ns_per_running_train_step']:.0f} per train-step on the line"
                       if "ns_per_running_train_step" in r else "")
            print(f"    {r['ns_per_train_step']:.0f} ns per train-step{running}")
        if "peak_MiB" in r:
            print(f"    peak {r['peak_MiB']:.1f} MiB; forward {r['forward_s']:.4g} s, gradient {r['gradient_s']:.4g} s")
        if "exponent_all" in r:
            print(f"    p = {r['exponent_all']:.3f} (all {r['points']} points), {r['exponent_dt_0.1']:.3f} "
                  f"(dt = 0.1 s); memory ~ size^{r['memory_exponent_all']:.3f}")
            for reason in r["skipped"]:
                print(f"    skipped {reason}")
        if "wall_exponent" in r:
            print(f"    wall ~ size^{r['wall_exponent']:.3f}, forward runs ~ size^{r['evaluations_exponent']:.3f} "
                  f"({r['points']} points)")
        if "traced_GiB" in r:
            print(f"    {r['n_trains']} trains, {r['horizon_s']:g} s, dt {r['dt_s']:g} s: traced "
                  f"{r['traced_GiB']:.2f} GiB, resident high-water {r['resident_high_water_GiB']:.2f} GiB")
        if "wall_ratio" in r:
            print(f"    {r['inner_optimisations']} inner optimisations; the fixed start: {r['fixed_wall_s']:.4g} s, "
                  f"{r['fixed_iterations']} iterations, {r['fixed_energy_MJ']:.4g} MJ "
                  f"({'converged' if r['fixed_converged'] else 'not converged'}); search / fixed: "
                  f"wall x{r['wall_ratio']:.1f}, iterations x{r['iteration_ratio']:.1f}")
        if "forward_share" in r:
            print(f"    forward {100 * r['forward_share']:.1f} %, gradient {100 * r['gradient_share']:.1f} %")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m pipeline.tools.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=1, help="repeats of each whole paper scenario")
    parser.add_argument("--robustness", action="store_true", help="also the full robustness study")
    parser.add_argument("--phase-sweep", action="store_true", help="also phase_sweep at paper grade")
    parser.add_argument("--lines", action="store_true",
                        help="also the graded line, every TTOBench track and the peak hour uncapped")
    parser.add_argument("--timetable", action="store_true",
                        help="also each free-timetable study's search against one fixed optimisation")
    parser.add_argument("--algorithm3", action="store_true",
                        help="also Algorithm III with its aids on the paper cases and the peak hour")
    parser.add_argument("--scale", action="store_true", help="also cost and memory against n_trains x n_steps")
    parser.add_argument("--scale-optimisation", action="store_true",
                        help="also whole optimisations against n_trains x n_steps, and the largest case's memory")
    parser.add_argument("--only-scale", action="store_true", help="the scale grid(s) alone, no other case")
    parser.add_argument("--runner-overhead", type=int, nargs="*", metavar="N",
                        help="also the runner's cost on studies of N small scenarios (default 1000 3000 10000)")
    args = parser.parse_args(argv)
    records: list = []
    if not args.only_scale:
        kernels(records)
        cold_start(records)
        paper_cases(records, args.repeats)
    if args.robustness:
        whole_study(records, ROOT / "studies" / "robustness.yaml", "robustness study")
    if args.phase_sweep:
        whole_study(records, phase_sweep_paper_grade(), "phase_sweep, paper grade", along="trains[1].departure_s")
    if args.lines:
        users_lines(records)
    if args.timetable:
        timetable_searches(records)
    if args.algorithm3:
        algorithm3_aided(records)
    if args.scale or (args.only_scale and not args.scale_optimisation):
        scale.bench(records)
    if args.scale_optimisation:
        scale_optimisation.bench(records)
    if args.runner_overhead is not None:
        runner_overhead.bench(records, tuple(args.runner_overhead) or runner_overhead.SIZES)
    print_table(records)
    if args.only_scale and OUT.exists():
        kept = [r for r in json.loads(OUT.read_text())["records"] if not str(r["case"]).startswith("scale")]
        records = kept + records
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"records": records}, indent=2, default=str))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
