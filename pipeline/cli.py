"""Command line: ``python -m pipeline {validate,simulate,optimize} studies/<name>.yaml``."""
from __future__ import annotations

import argparse
import logging
import sys
import time

import pandas as pd
from tqdm import tqdm

from pipeline import baseline, energy, optimize, study
from pipeline.config import StudyError

log = logging.getLogger("runcurve")


def simulate_scenario(spec) -> dict:
    """Tune the baseline driver for one scenario and account its energy."""
    started = time.perf_counter()
    case = study.case_of(spec)
    result = baseline.tune(case)
    position, speed = baseline.terminal_errors(case, result.trajectory)
    row = {"scenario_id": spec.scenario_id, **spec.parameters, "status": result.status,
           "message": result.message}
    row.update(energy.totals(case, result.trajectory))
    row["terminal_position_error_m"] = float(position.max())
    row["terminal_speed_error_mps"] = float(speed.max())
    row["wall_s"] = time.perf_counter() - started
    return row


def _simulate(args) -> int:
    loaded = study.load(args.study)
    rows = [simulate_scenario(spec) for spec in tqdm(loaded.scenarios, desc=loaded.name, unit="scenario")]
    table = pd.DataFrame(rows)
    shown = ["scenario_id", *loaded.scenarios[0].parameters, "status", "energy_MJ",
             "traction_energy_MJ", "regen_delivered_MJ", "regen_squeezed_MJ",
             "mechanical_brake_MJ", "line_loss_MJ", "substation_loss_MJ", "resistance_work_MJ",
             "flagged_steps", "wall_s"]
    with pd.option_context("display.width", 200, "display.max_columns", None,
                           "display.float_format", "{:.2f}".format):
        print(f"{loaded.name}: baseline driver (full traction, coast, brake), energies in MJ")
        print(table[shown].to_string(index=False))
    return 0 if (table["status"] == "converged").all() else 1


def optimize_scenario(spec, method: str | None = None) -> dict:
    """Baseline, then the optimiser from it; one row with both energies."""
    case = study.case_of(spec)
    settings = case.optimizer if method is None else case.optimizer.model_copy(update={"method": method})
    tuned = baseline.tune(case)
    result = optimize.optimize(case, settings, u0=tuned.trajectory.u)
    return {"scenario_id": spec.scenario_id, **spec.parameters, "method": result.method,
            "status": "converged" if result.converged else "not_converged",
            "stop_reason": result.stop_reason,
            "baseline_energy_MJ": energy.totals(case, tuned.trajectory)["energy_MJ"],
            "energy_MJ": result.energy_MJ, "iterations": result.iterations,
            "function_evaluations": result.function_evaluations,
            "gradient_evaluations": result.gradient_evaluations,
            "terminal_position_error_m": result.terminal_position_error_m,
            "terminal_speed_error_mps": result.terminal_speed_error_mps,
            "max_voltage_change_V": result.max_voltage_change_V, "wall_s": result.wall_s}


def _optimize(args) -> int:
    loaded = study.load(args.study)
    rows = [optimize_scenario(spec, args.method)
            for spec in tqdm(loaded.scenarios, desc=loaded.name, unit="scenario")]
    table = pd.DataFrame(rows)
    with pd.option_context("display.width", 220, "display.max_columns", None,
                           "display.float_format", "{:.3f}".format):
        print(f"{loaded.name}: optimal energies beside the baseline driver's, in MJ")
        print(table.drop(columns=["scenario_id"]).to_string(index=False))
    return 0 if (table["status"] == "converged").all() else 1


def _validate(args) -> int:
    loaded = study.load(args.study)
    print(f"{args.study}: {len(loaded.scenarios)} scenario(s), all valid")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    for name, handler, text in (("validate", _validate, "check a study file, run nothing"),
                                ("simulate", _simulate, "run the baseline driver, print energies")):
        command = commands.add_parser(name, help=text)
        command.add_argument("study", help="path to studies/<name>.yaml")
        command.set_defaults(handler=handler)
    command = commands.add_parser("optimize", help="optimise every scenario, print energies")
    command.add_argument("study", help="path to studies/<name>.yaml")
    command.add_argument("--method", choices=sorted(optimize.METHODS),
                         help="override the study's optimizer.method")
    command.set_defaults(handler=_optimize)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.handler(args)
    except StudyError as error:
        for problem in error.problems:
            print(problem, file=sys.stderr)
        return 2
