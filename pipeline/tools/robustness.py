"""Writes studies/robustness.yaml: random lines the optimiser was not tuned on.

``python -m pipeline.tools.robustness [count] [seed] [--out PATH]``; another
seed to another file gives lines for an out-of-sample check. Each scenario draws a line
of 3-7 km with grades up to +-35 permille changing every 200-900 m, speed
limits of 50-100 km/h changing every 0.8-3 km, 1-4 substations anywhere on
it, and 1-6 trains in both directions between its ends and its middle, each
with a schedule of 3-40 % slack over its minimum running time. The minimum
running time is the baseline driver's flat-out run (full traction up to the
limits, braking at brake_fraction of b_max for the stop) with all the
scenario's trains on the circuit; the slack is then rounded up to the
control interval. A draw whose baseline driver cannot keep the timetable
(a feeding too weak for it) is drawn again, and counted in the description. The file is committed: the
study is declared in YAML like any other, and reruns are reproducible.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import yaml

from kernels import layout
from pipeline import config
from pipeline.model import baseline, simulation
from pipeline.model.case import case_model
from pipeline.study import loading

ROOT = Path(__file__).resolve().parents[2]
TARGET = ROOT / "studies" / "robustness.yaml"
TIME_STEP_S = 0.2
CONTROL_INTERVAL_S = 2.0
# Enough for every line drawn to converge (the most any took is in
# docs/decisions.md, "Iteration budgets").
MAX_ITERATIONS = 40000


def draw_line(rng: np.random.Generator, length_m: float) -> dict:
    grade_starts = [0.0]
    while grade_starts[-1] < length_m:
        grade_starts.append(grade_starts[-1] + float(rng.uniform(200.0, 900.0)))
    limit_starts = [0.0]
    while limit_starts[-1] < length_m:
        limit_starts.append(limit_starts[-1] + float(rng.uniform(800.0, 3000.0)))
    return {
        "grade_permille": [{"start_m": round(s, 1), "value": round(float(rng.uniform(-35.0, 35.0)), 1)}
                           for s in grade_starts[:-1]],
        "speed_limit_kmh": [{"start_m": round(s, 1), "value": float(rng.choice([50.0, 60.0, 70.0, 80.0, 90.0, 100.0]))}
                            for s in limit_starts[:-1]],
    }


def draw_feeding(rng: np.random.Generator, length_m: float) -> list[dict]:
    count = int(rng.integers(1, 5))
    return [{"position_m": round(float(x), 1), "emf_V": 1500.0,
             "resistance_ohm": round(float(rng.uniform(0.03, 0.08)), 3)}
            for x in np.sort(rng.uniform(0.0, length_m, count))]


def draw_trains(rng: np.random.Generator, length_m: float) -> list[dict]:
    count = int(rng.integers(1, 7))
    stations = [0.0, round(length_m / 2.0, 1), round(length_m, 1)]
    trains = []
    for j in range(count):
        a, b = rng.choice(3, size=2, replace=False)
        trains.append({"name": f"train_{j + 1}", "origin_m": stations[a], "destination_m": stations[b],
                       "departure_s": float(CONTROL_INTERVAL_S * rng.integers(0, 90))})
    return trains


def minimum_running_times(resolved: dict) -> np.ndarray:
    """Each train's flat-out running time with every train of the scenario
    on the circuit, from a run with generous schedules. [s]"""
    case = case_model(config.validate_scenario(resolved))
    n = len(case.trains)
    driver = layout.Driver(np.ones(n, dtype=bool), np.full(n, float(case.speed_limit_mps.max())),
                           np.full(n, 1e9), np.full(n, case.driver.brake_fraction))
    traj = simulation.run(case, driver=driver)
    times = np.empty(n)
    for j, train in enumerate(case.trains):
        first = case.step_of(train.departure_s)
        arrived = np.flatnonzero((traj.distance_m[j, first:] >= train.route_length_m - 0.5)
                                 & (traj.speed_mps[j, first:] == 0.0))
        if len(arrived) == 0:
            raise RuntimeError(f"{train.name} does not reach its destination flat out")
        times[j] = arrived[0] * case.dt_s
    return times


def scenario(rng: np.random.Generator, base: dict) -> tuple[dict, dict, list[dict]]:
    length = float(rng.uniform(3000.0, 7000.0))
    line = draw_line(rng, length)
    substations = draw_feeding(rng, length)
    trains = draw_trains(rng, length)
    generous = [dict(t, run_time_s=round(400.0 + 0.2 * abs(t["destination_m"] - t["origin_m"]))) for t in trains]
    resolved = config.apply_train_defaults(config.deep_merge(
        base, {"line": line, "feeding": {"substations": substations}, "trains": generous,
               "numerics": {"time_step_s": TIME_STEP_S}}))
    fastest = minimum_running_times(resolved)
    for train, t_min in zip(trains, fastest):
        slack = float(rng.uniform(0.03, 0.40))
        train["run_time_s"] = float(CONTROL_INTERVAL_S * np.ceil(t_min * (1.0 + slack) / CONTROL_INTERVAL_S))
    return line, substations, trains


def build(count: int, seed: int) -> dict:
    base_path = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"
    base = loading.read_study(base_path)
    rng = np.random.default_rng(seed)
    lines, feedings, trains = [], [], []
    rejected = 0
    while len(lines) < count:
        line, substations, scenario_trains = scenario(rng, base)
        resolved = config.apply_train_defaults(config.deep_merge(
            base, {"line": line, "feeding": {"substations": substations}, "trains": scenario_trains,
                   "numerics": {"time_step_s": TIME_STEP_S}}))
        if baseline.tune(case_model(config.validate_scenario(resolved))).status != "converged":
            # Mostly a feeding too weak for the timetable (traction cut to hold
            # min_voltage_V): a line the optimiser cannot be asked to improve.
            rejected += 1
            continue
        lines.append(line)
        feedings.append(substations)
        trains.append(scenario_trains)
    return {
        "name": "robustness",
        "description": f"{count} random lines (seed {seed}, pipeline/tools/robustness.py, {rejected} draws "
                       "rejected where the baseline driver could not keep the timetable): grades to +-35 "
                       "permille, speed-limit steps, 1-4 substations anywhere, 1-6 trains both ways, "
                       "3-40 % slack over the minimum running time. Every scenario should converge, "
                       "meet the terminal tolerances and draw less than the baseline driver.",
        "base": "base/ko_miyatake_2006.yaml",
        "trains": trains[0],
        "numerics": {"time_step_s": TIME_STEP_S},
        "optimizer": {"method": "lbfgsb", "control_interval_s": CONTROL_INTERVAL_S, "max_iterations": MAX_ITERATIONS},
        "sweep": {"zip": {"line": lines, "feeding.substations": feedings, "trains": trains}},
    }


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(prog="python -m pipeline.tools.robustness", description=__doc__.split("\n")[0])
    parser.add_argument("count", type=int, nargs="?", default=24, help="lines to draw (default 24)")
    parser.add_argument("seed", type=int, nargs="?", default=2026, help="random seed (default 2026)")
    parser.add_argument("--out", type=Path, default=TARGET, help=f"study file to write (default {TARGET})")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error(f"count must be at least 1 (got {args.count})")
    generated = build(args.count, args.seed)
    out = args.out.resolve()
    if out != TARGET:
        generated["name"] = out.stem
        generated["base"] = os.path.relpath(ROOT / "studies" / generated["base"], out.parent)
    header = ("# yaml-language-server: $schema=./schema.json\n" if out.parent == TARGET.parent else "") + (
        f"# Generated by `python -m pipeline.tools.robustness {args.count} {args.seed}`; edit that, not this file.\n")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + yaml.safe_dump(generated, sort_keys=False, width=120))
    print(f"wrote {out} with {args.count} scenarios")


if __name__ == "__main__":
    main(sys.argv[1:])
