"""Benchmarks: ``make bench``. Medians of repeated runs, measured in one go.

Timing lives here, never in test assertions: the machines are shared.
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path

from pipeline import baseline, simulation, study

PAPER_CASES = Path(__file__).resolve().parent.parent / "studies" / "paper_cases.yaml"


def median_time(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def main() -> None:
    spec = study.load(PAPER_CASES).scenarios[0]
    case = study.case_of(spec)
    tuned = baseline.tune(case)  # also compiles (or loads) every kernel
    u = tuned.trajectory.u.copy()
    steps = case.n_steps
    simulate_s = median_time(lambda: simulation.run(case, u=u), 21)
    tune_s = median_time(lambda: baseline.tune(case), 3)
    print(f"case: paper_cases {spec.parameters}, {len(case.trains)} trains, {steps} steps of "
          f"{case.dt_s} s")
    print(f"coupled simulation (circuit every step): median {simulate_s * 1e3:.2f} ms "
          f"({simulate_s / (steps * len(case.trains)) * 1e9:.0f} ns per train-step)")
    print(f"baseline driver tuning: median {tune_s:.2f} s")


if __name__ == "__main__":
    main()
