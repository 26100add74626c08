"""Benchmarks: ``make bench``. Medians of repeated runs, measured in one go.

Timing lives here, never in test assertions: the machines are shared.
"""
from __future__ import annotations

import concurrent.futures
import statistics
import time
from pathlib import Path

import numpy as np

from kernels.costate import integrate_train_frozen, price_current, sweep_costate_frozen
from pipeline import baseline, optimize, simulation, study

PAPER_CASES = Path(__file__).resolve().parent.parent / "studies" / "paper_cases.yaml"


def median_time(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def frozen_train_pass(problem, traj, price, j, out):
    """Algorithm III steps (b)-(d) for one train: forward at frozen voltages
    and its costate sweep (the line search repeats the forward part)."""
    distance, speed, plus, minus = out
    u = traj.u[j]
    integrate_train_frozen(j, u, traj.voltage_V[j], price[j], traj.traction_scale, problem.trains,
                           problem.line, problem.numerics, problem.penalty, 1e7, distance, speed)
    sweep_costate_frozen(j, u, traj.voltage_V[j], price[j], traj.traction_scale, distance, speed,
                         problem.trains, problem.line, problem.numerics, problem.penalty, 1e7,
                         plus, minus)


def main() -> None:
    spec = study.load(PAPER_CASES).scenarios[0]
    case = study.case_of(spec)
    tuned = baseline.tune(case)  # also compiles (or loads) the forward kernels
    u = tuned.trajectory.u.copy()
    steps, trains = case.n_steps, len(case.trains)
    problem = optimize.Problem(case, case.optimizer)
    traj = simulation.run(case, u=u)
    problem.exact_gradient(traj, problem.penalty)
    price = np.zeros_like(u)
    price_current(problem.trains, problem.feeding, traj, price)
    work = [tuple(np.zeros(steps + 1) if i < 2 else np.zeros(steps) for i in range(4))
            for _ in range(trains)]
    for j in range(trains):
        frozen_train_pass(problem, traj, price, j, work[j])

    print(f"case: paper_cases t_s = 90 s, {trains} trains, {steps} steps of {case.dt_s} s")
    simulate_s = median_time(lambda: simulation.run(case, u=u), 21)
    adjoint_s = median_time(lambda: problem.exact_gradient(traj, problem.penalty), 21)
    print(f"coupled simulation (circuit every step): median {simulate_s * 1e3:.2f} ms "
          f"({simulate_s / (steps * trains) * 1e9:.0f} ns per train-step)")
    print(f"exact adjoint (Algorithm I):             median {adjoint_s * 1e3:.2f} ms "
          f"({adjoint_s / simulate_s:.2f} x the simulation)")

    serial_s = median_time(lambda: [frozen_train_pass(problem, traj, price, j, work[j])
                                    for j in range(trains)], 51)
    with concurrent.futures.ThreadPoolExecutor(trains) as pool:
        threaded_s = median_time(lambda: list(pool.map(
            lambda j: frozen_train_pass(problem, traj, price, j, work[j]), range(trains))), 51)
    print(f"Algorithm III per-train pass, both trains: serial {serial_s * 1e3:.3f} ms, "
          f"{trains} threads {threaded_s * 1e3:.3f} ms (ratio {threaded_s / serial_s:.2f})")

    tune_s = median_time(lambda: baseline.tune(case), 3)
    print(f"baseline driver tuning: median {tune_s:.2f} s")
    for method in optimize.METHODS:
        settings = case.optimizer.model_copy(update={"method": method})
        results = []
        wall = median_time(lambda: results.append(optimize.optimize(case, settings, u0=u)), 3)
        r = results[-1]
        print(f"optimise with {method:10s}: median {wall:6.2f} s, {r.iterations} iterations, "
              f"J = {r.energy_MJ:.3f} MJ, converged={r.converged} ({r.stop_reason})")


if __name__ == "__main__":
    main()
