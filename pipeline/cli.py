"""Command line: ``python -m pipeline COMMAND studies/<name>.yaml``.

validate   check a study, run nothing
run        run every scenario (baseline driver, then the optimiser) into
           results/<study>/ as Parquet tables; resumes where it stopped
report     figures and report.md from a study's tables
simulate   the baseline driver only, energies printed
schema     the JSON Schema of study files (kept in studies/schema.json)

exit status: 0 done; 1 some scenario ended in error (its row says why);
2 the study or a setting is refused, nothing run; 75 the run stopped (its
Dask scheduler gone, a file that could not be written: a full disk) with
every finished scenario stored, or the report could not be written: run
the same command again once mended; 130 interrupted (Ctrl-C)
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from pipeline.config import StudyError
from pipeline.model import baseline, energy
from pipeline.output import io, report, tables
from pipeline.run import calibrate, runner
from pipeline.study import json_schema, loading
from pipeline.study.sweep import ScenarioSpec

log = logging.getLogger("runcurve")
RESULTS = Path("results")
STOPPED = 75  # EX_TEMPFAIL: the run can go on, once its cause is mended
# One run-curve figure a scenario: a report of 10 000 scenarios would draw
# 10 000 of them (some 0.2 s each), more than any reader looks through.
RUN_CURVES = 24


def simulate_scenario(spec: ScenarioSpec) -> dict:
    """Tune the baseline driver for one scenario and account its energy."""
    started = time.perf_counter()
    case = spec.case
    result = baseline.tune(case)
    position, speed = energy.terminal_errors(case, result.trajectory)
    return tables.summary_row(spec, result.status, result.message, method="baseline",
                              **energy.totals(case, result.trajectory),
                              terminal_position_error_m=float(position.max()),
                              terminal_speed_error_mps=float(speed.max()),
                              wall_s=time.perf_counter() - started)


def _print(title: str, table: pd.DataFrame, columns: list[str]) -> None:
    with pd.option_context("display.width", 240, "display.max_columns", None,
                           "display.max_rows", 500, "display.float_format", "{:.3f}".format):
        print(title)
        print(table[[c for c in columns if c in table]].to_string(index=False))


def _simulate(args: argparse.Namespace) -> int:
    loaded = loading.load(args.study, smoke=args.smoke)
    rows = [simulate_scenario(spec) for spec in tqdm(loaded.scenarios, desc=loaded.name, unit="scenario")]
    table = pd.DataFrame(rows)
    _print(f"{loaded.name}: baseline driver (full traction, coast, brake), energies in MJ", table,
           ["scenario_id", *loaded.parameters, "status", "energy_MJ",
            "traction_energy_MJ", "regen_delivered_MJ", "regen_squeezed_MJ", "mechanical_brake_MJ",
            "line_loss_MJ", "substation_loss_MJ", "resistance_work_MJ", "flagged_steps", "wall_s"])
    return 0 if (table["status"] == "converged").all() else 1


def study_dir(args: argparse.Namespace, loaded: loading.Study) -> Path:
    return Path(args.results_dir) / loaded.name


def _run(args: argparse.Namespace) -> int:
    if calibrate.is_calibration(args.study):
        return _calibrate(args)
    loaded = loading.load(args.study, smoke=args.smoke)
    started = time.perf_counter()
    with runner.make_executor(args.executor, args.workers, args.scheduler) as executor:
        summary = runner.run_study(loaded, study_dir(args, loaded), executor, force=args.force)
    _print(f"{loaded.name}: {len(summary)} scenario(s) in {time.perf_counter() - started:.1f} s, "
           f"energies in MJ -> {study_dir(args, loaded)}", summary,
           [*loaded.parameters, *(["method"] if "method" not in loaded.parameters else []), "status",
            "energy_MJ", "baseline_energy_MJ",
            "iterations", "terminal_position_error_m", "terminal_speed_error_mps", "wall_s"])
    errors = summary[summary["status"] == "error"]
    for _, row in errors.iterrows():
        print(f"error in scenario {row['scenario_id']}: {row['message']}", file=sys.stderr)
    return 1 if len(errors) else 0


def _calibrate(args: argparse.Namespace) -> int:
    name = calibrate.read(args.study)[0] + ("_smoke" if args.smoke else "")
    with runner.make_executor(args.executor, args.workers, args.scheduler) as executor:
        outcome = calibrate.run(args.study, Path(args.results_dir) / name, executor, smoke=args.smoke)
    table = pd.DataFrame(outcome.rows)
    fitted = ", ".join(f"{p} = {v:.5g}" for p, v in zip(outcome.jacobian.columns, outcome.fits[0].values))
    _print(f"{name}: {fitted} after {outcome.optimisations} optimisations ({outcome.wall_s:.0f} s)", table,
           ["fit", "role", "case", "status", "energy_MJ", "target_energy_MJ", "residual_percent",
            "iterations", "wall_s"])
    return 0


def _report(args: argparse.Namespace) -> int:
    if calibrate.is_calibration(args.study):
        name = calibrate.read(args.study)[0] + ("_smoke" if args.smoke else "")
        path = calibrate.write_report(Path(args.results_dir) / name)
        print(f"report at {path}")
        return 0
    loaded = loading.load(args.study, smoke=args.smoke)
    path = report.write_report(study_dir(args, loaded), max_run_curve_figures=args.run_curves)
    print(f"{loaded.name}: report at {path}")
    return 0


def _validate(args: argparse.Namespace) -> int:
    if calibrate.is_calibration(args.study):
        calibrate.read(args.study)
        print(f"{args.study}: calibration study, valid")
        return 0
    loaded = loading.load(args.study, smoke=args.smoke)
    for warning in loaded.warnings:
        print(f"warning: {warning}")
    print(f"{args.study}: {len(loaded.scenarios)} scenario(s), all valid")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    for name, handler in (("validate", _validate), ("run", _run), ("report", _report),
                          ("simulate", _simulate)):
        command = commands.add_parser(name)
        command.add_argument("study", help="path to studies/<name>.yaml")
        command.add_argument("--smoke", action="store_true",
                             help="coarse grid, short budget, a few scenarios")
        command.add_argument("--results-dir", default=str(RESULTS), help="default: results/")
        command.set_defaults(handler=handler)
        if name == "run":
            command.add_argument("--executor", choices=["serial", "processes", "dask"], default="processes")
            command.add_argument("--workers", type=int, default=2)
            command.add_argument("--scheduler", help="address of a running Dask scheduler")
            command.add_argument("--force", action="store_true", help="recompute every scenario")
        if name == "report":
            command.add_argument("--run-curves", type=int, default=RUN_CURVES, metavar="N",
                                 help=f"run-curve figures at most: the lowest- and highest-energy scenarios and "
                                      f"evenly spaced ones between (default {RUN_CURVES}; 0: none)")
    schema = commands.add_parser("schema", help="print the study files' JSON Schema")
    schema.set_defaults(handler=lambda args: print(json.dumps(json_schema.study_json_schema(), indent=2,
                                                              sort_keys=True)) or 0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.handler(args)
    except StudyError as error:
        for problem in error.problems:
            print(problem, file=sys.stderr)
        return 2
    except runner.Interrupted as interrupted:
        print(interrupted, file=sys.stderr)
        return 130
    except runner.Stopped as stopped:
        print(stopped, file=sys.stderr)
        return STOPPED
    except io.WriteError as error:  # the report's: the study's tables are whole, only it is to write again
        print(f"{error}; nothing half-written is left: run the same command again once it can be written",
              file=sys.stderr)
        return STOPPED
