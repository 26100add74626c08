"""The runner's own cost on a big sweep (issue 37):
``make bench BENCH_ARGS=--runner-overhead``.

A study of N small scenarios, the runner tests' own (the paper's line, two
trains, dt = 0.5 s, 2 s controls, at most 40 iterations: some 0.06-0.1 s
each), swept over train 2's departure and the line resistance, for N in
:data:`SIZES` up to a study's largest (pipeline.study.sweep.MAX_SCENARIOS).
Each N runs serially, in a fresh process, so that every second of it is in
one process's wall time and its peak memory is the client's alone:

- ``overhead_ms_per_scenario``: the run's wall time (``run_study``: checking
  the parts, compiling, building and writing each part's tables, assembling
  the study's) less the scenarios' own compute (the sum of their ``wall_s``:
  baseline driver and optimisation), per scenario; ``overhead_percent`` the
  same against the compute;
- ``assemble_s``: the study's tables assembled once more from its parts;
- ``report_s``: ``python -m pipeline report``'s work (its default run curves);
- ``peak_MiB_loaded``, ``peak_MiB_run``, ``peak_MiB_report``: the process's
  peak resident memory after loading the study, after the run, after the
  report.

On a cluster the client does the same work while the workers compute, so
this is the cost the client adds, measured where nothing hides it.
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SIZES = (1000, 3000, 10_000)
DEPARTURES = 100  # train 2's departures, 40.5 to 90 s; the line resistance takes the rest of N

# The study of tests/pipeline/test_runner.py too: the paper's line on a
# coarse grid, a short optimiser budget.
SMALL = """\
name: {name}
base: {base}
trains:
  - {{name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}}
  - {{name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 90.0}}
numerics: {{time_step_s: 0.5}}
optimizer: {{method: lbfgsb, control_interval_s: 2.0, max_iterations: 40}}
baseline_driver: {{speed_bisections: 14, tuning_passes: 1}}
sweep:
  grid:
{grid}"""


def small_study(name: str, grid: dict[str, str]) -> str:
    """The small study's text, named ``name``, swept over ``grid`` (dotted
    path -> its values as YAML)."""
    axes = "".join(f"    {path}: {values}\n" for path, values in grid.items())
    return SMALL.format(name=name, base=ROOT / "studies" / "base" / "ko_miyatake_2006.yaml", grid=axes)


def study_text(n: int) -> str:
    """The small study of ``n`` scenarios (a multiple of DEPARTURES)."""
    resistances = ", ".join(f"{3e-5 + i * 1e-8:.8e}" for i in range(n // DEPARTURES))
    return small_study(f"runner_overhead_{n}", {"trains[1].departure_s": "{start: 40.5, stop: 90.0, step: 0.5}",
                                                "feeding.line_resistance_ohm_per_m": f"[{resistances}]"})


def _peak_MiB() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def measure(n: int, folder: Path) -> dict:
    """One size, in this process: see the module's docstring."""
    from pipeline.output import report
    from pipeline.run import runner
    from pipeline.study import loading

    path = folder / f"runner_overhead_{n}.yaml"
    path.write_text(study_text(n))
    started = time.perf_counter()
    loaded = loading.load(path)
    load_s = time.perf_counter() - started
    peak_loaded = _peak_MiB()
    study_dir = folder / loaded.name
    with runner.make_executor("serial", 1) as executor:
        started = time.perf_counter()
        summary = runner.run_study(loaded, study_dir, executor, progress=False)
        run_s = time.perf_counter() - started
    peak_run = _peak_MiB()
    compute_s = float(summary["wall_s"].sum())
    started = time.perf_counter()
    runner.assemble(loaded, study_dir)
    assemble_s = time.perf_counter() - started
    from pipeline.cli import RUN_CURVES
    started = time.perf_counter()
    report.write_report(study_dir, max_run_curve_figures=RUN_CURVES)
    report_s = time.perf_counter() - started
    overhead_s = run_s - compute_s
    return {"case": f"runner overhead: {n} scenarios, serial", "method": "-", "scenarios": len(summary),
            "wall_s": run_s, "load_s": load_s, "compute_s": compute_s,
            "overhead_ms_per_scenario": 1e3 * overhead_s / len(summary),
            "overhead_percent": 100.0 * overhead_s / compute_s, "assemble_s": assemble_s, "report_s": report_s,
            "peak_MiB_loaded": peak_loaded, "peak_MiB_run": peak_run, "peak_MiB_report": _peak_MiB(),
            "converged": bool((summary["status"] != "error").all())}


def bench(records: list, sizes: tuple[int, ...] = SIZES) -> None:
    """Each size in a fresh process (its own peak memory), one after the other."""
    for n in sizes:
        with tempfile.TemporaryDirectory() as folder:
            done = subprocess.run([sys.executable, "-m", "pipeline.tools.runner_overhead", str(n), folder],
                                  cwd=ROOT, check=True, capture_output=True, text=True)
        record = json.loads(done.stdout.strip().splitlines()[-1])
        records.append(record)
        print(f"  {record['case']}: {record['overhead_ms_per_scenario']:.1f} ms a scenario beyond its "
              f"{1e3 * record['compute_s'] / n:.1f} ms of compute ({record['overhead_percent']:.1f} %); "
              f"load {record['load_s']:.1f} s, assemble {record['assemble_s']:.1f} s, "
              f"report {record['report_s']:.1f} s; peak {record['peak_MiB_loaded']:.0f} MiB loaded, "
              f"{record['peak_MiB_run']:.0f} run, {record['peak_MiB_report']:.0f} report", flush=True)


if __name__ == "__main__":
    print(json.dumps(measure(int(sys.argv[1]), Path(sys.argv[2]))))
