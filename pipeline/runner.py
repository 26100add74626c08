"""Run a study's scenarios on any ``concurrent.futures.Executor``.

One task per scenario (:func:`run_scenario`, a top-level function so it
pickles to processes and Dask workers). A failing scenario becomes a row with
status ``error`` and its message, never a crashed study. Each finished
scenario is written at once under ``<study dir>/scenarios/<id>/`` (its
summary last, as the completion mark), so a study killed half-way and run
again computes only what is missing and ends with the same tables.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import json
import logging
import multiprocessing
import time
import traceback
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from kernels.integrate import STEP_NO_SOLUTION
from pipeline import baseline, energy, io, optimize, study
from pipeline.sweep import ScenarioSpec

log = logging.getLogger(__name__)

SUMMARY = "summary.parquet"
TRAINS = "trains.parquet"
SUBSTATIONS = "substations.parquet"
PARTS = "scenarios"


def train_table(case, traj) -> pd.DataFrame:
    """Per train and step: states at the step's start, the step's forces and power."""
    time_s = case.time_s
    frames = []
    for j, train in enumerate(case.trains):
        distance = traj.distance_m[j, :-1]
        frames.append(pd.DataFrame({
            "train": train.name,
            "t_s": time_s,
            "x_m": train.origin_m + train.direction * distance,
            "s_m": distance,
            "v_mps": traj.speed_mps[j, :-1],
            "u": traj.traction_command[j] - traj.brake_command[j],
            "voltage_V": traj.voltage_V[j],
            "current_A": traj.current_A[j],
            "power_W": traj.power_W[j],
            "tractive_force_N": traj.tractive_force_N[j],
            "electric_brake_force_N": traj.electric_brake_force_N[j],
            "mechanical_brake_force_N": traj.brake_force_N[j] - traj.electric_brake_force_N[j],
            "departure_s": train.departure_s,
            "run_time_s": train.run_time_s,
        }))
    return pd.concat(frames, ignore_index=True)


def substation_table(case, traj) -> pd.DataFrame:
    frames = [pd.DataFrame({
        "substation": m,
        "t_s": case.time_s,
        "x_m": case.substation_position_m[m],
        "voltage_V": traj.substation_voltage_V[m],
        "current_A": traj.substation_current_A[m],
    }) for m in range(len(case.substation_emf_V))]
    return pd.concat(frames, ignore_index=True)


def parameter_columns(spec: ScenarioSpec) -> dict:
    """The swept values as summary columns; a swept block (a whole line, a
    list of trains) as its JSON text."""
    return {path: json.dumps(value, sort_keys=True) if isinstance(value, (dict, list)) else value
            for path, value in spec.parameters.items()}


def _empty_summary(spec: ScenarioSpec, status: str, message: str) -> dict:
    return {"scenario_id": spec.scenario_id, **parameter_columns(spec), "status": status, "message": message,
            "method": spec.resolved.get("optimizer", {}).get("method", "lbfgsb"),
            "energy_MJ": np.nan, "baseline_energy_MJ": np.nan}


def run_scenario(spec: ScenarioSpec) -> tuple[dict, pd.DataFrame | None, pd.DataFrame | None]:
    """Baseline driver, then the optimiser from it. Returns the summary row
    and the per-train and per-substation tables of the optimal run (None for
    a scenario that failed or has no feasible schedule)."""
    started = time.perf_counter()
    try:
        case = study.case_of(spec)
        tuned = baseline.tune(case)
        start = energy.totals(case, tuned.trajectory)
        if tuned.status != "converged":
            row = _empty_summary(spec, "infeasible", tuned.message)
            row["baseline_energy_MJ"] = start["energy_MJ"]
            row["wall_s"] = time.perf_counter() - started
            return row, None, None
        result = optimize.optimize(case, case.optimizer, start=tuned.trajectory)
        traj = result.trajectory
        status = result.status
        message = result.stop_reason
        if np.any(traj.step_flags & STEP_NO_SOLUTION):
            status, message = "infeasible", "the circuit has no solution at some steps even without traction"
        row = {"scenario_id": spec.scenario_id, **parameter_columns(spec), "status": status, "message": message,
               "method": result.method, **energy.totals(case, traj),
               "baseline_energy_MJ": start["energy_MJ"], "iterations": result.iterations,
               "function_evaluations": result.function_evaluations,
               "gradient_evaluations": result.gradient_evaluations, "stop_reason": result.stop_reason,
               "terminal_position_error_m": result.terminal_position_error_m,
               "terminal_speed_error_mps": result.terminal_speed_error_mps,
               "max_voltage_change_V": result.max_voltage_change_V,
               "stationarity": result.stationarity,
               "wall_s": time.perf_counter() - started}
        return row, train_table(case, traj), substation_table(case, traj)
    except Exception as error:  # a failed scenario is a row, not a crashed study
        row = _empty_summary(spec, "error", "".join(traceback.format_exception_only(error)).strip())
        row["wall_s"] = time.perf_counter() - started
        return row, None, None


class SerialExecutor(concurrent.futures.Executor):
    """Runs each task at submit time, in this process."""

    def submit(self, fn, /, *args, **kwargs):
        future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as error:
            future.set_exception(error)
        return future


@contextlib.contextmanager
def make_executor(kind: str, workers: int, scheduler: str | None = None):
    """serial, processes (spawned, so numba and threads stay sane) or dask
    (the cluster at ``scheduler``, else a local one of ``workers`` processes)."""
    if kind == "serial":
        yield SerialExecutor()
    elif kind == "processes":
        with concurrent.futures.ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn")) as executor:
            yield executor
    elif kind == "dask":
        from distributed import Client, LocalCluster
        if scheduler:
            client = Client(scheduler)
            cluster = None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        try:
            yield client.get_executor()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        raise ValueError(f"executor must be serial, processes or dask (got {kind!r})")


def warm_up(specs) -> None:
    """Compile (or load from the numba cache) every kernel once here, so
    workers find them cached instead of each compiling its own."""
    spec = specs[0]
    case = study.case_of(spec)
    quick = dataclasses.replace(case, driver=case.driver.model_copy(
        update={"speed_bisections": 1, "tuning_passes": 1}))
    tuned = baseline.tune(quick)
    for method in optimize.METHODS:
        settings = case.optimizer.model_copy(update={"method": method, "max_iterations": 1})
        optimize.optimize(case, settings, start=tuned.trajectory)


def scenario_dir(study_dir: Path, scenario_id: str) -> Path:
    return study_dir / PARTS / scenario_id


def _write_parts(study_dir, loaded, spec, row, trains, substations):
    folder = scenario_dir(study_dir, spec.scenario_id)
    record = io.provenance(loaded.name, {spec.scenario_id: spec.resolved}, parameters=list(spec.parameters))
    if trains is not None:
        io.write_table(trains.assign(scenario_id=spec.scenario_id), folder / TRAINS, record)
        io.write_table(substations.assign(scenario_id=spec.scenario_id), folder / SUBSTATIONS, record)
    io.write_table(pd.DataFrame([row]), folder / SUMMARY, record)  # last: marks it done


def run_study(loaded: study.Study, study_dir: Path, executor: concurrent.futures.Executor,
              force: bool = False, progress: bool = True) -> pd.DataFrame:
    """Run every scenario without a stored result (all with ``force``), then
    assemble the study's tables. Returns the summary table."""
    study_dir = Path(study_dir)
    pending = [s for s in loaded.scenarios
               if force or not (scenario_dir(study_dir, s.scenario_id) / SUMMARY).exists()]
    log.info("%s: %d scenario(s), %d to run", loaded.name, len(loaded.scenarios), len(pending))
    if pending:
        warm_up(pending)
        futures = {executor.submit(run_scenario, spec): spec for spec in pending}
        failed = 0
        with tqdm(total=len(pending), desc=loaded.name, unit="scenario", disable=not progress) as bar:
            for future in concurrent.futures.as_completed(futures):
                spec = futures[future]
                try:
                    row, trains, substations = future.result()
                except Exception as error:  # the worker itself died
                    row, trains, substations = _empty_summary(spec, "error", repr(error)), None, None
                failed += row["status"] == "error"
                _write_parts(study_dir, loaded, spec, row, trains, substations)
                bar.set_postfix(failed=failed)
                bar.update()
    return assemble(loaded, study_dir)


def assemble(loaded: study.Study, study_dir: Path) -> pd.DataFrame:
    """The study's tables from its scenarios' parts, in the study's order."""
    parts = [scenario_dir(study_dir, s.scenario_id) for s in loaded.scenarios]
    summary = pd.concat([pd.read_parquet(p / SUMMARY) for p in parts], ignore_index=True)
    record = io.provenance(loaded.name, {s.scenario_id: s.resolved for s in loaded.scenarios},
                           source=loaded.source, parameters=list(loaded.scenarios[0].parameters),
                           reference=loaded.reference.model_dump() if loaded.reference else None)
    for name in (TRAINS, SUBSTATIONS):
        frames = [pd.read_parquet(p / name) for p in parts if (p / name).exists()]
        if frames:
            io.write_table(pd.concat(frames, ignore_index=True), study_dir / name, record)
    io.write_table(summary, study_dir / SUMMARY, record)
    io.write_yaml(study_dir / "resolved.yaml", [
        {"scenario_id": s.scenario_id, "parameters": s.parameters, "config": s.resolved}
        for s in loaded.scenarios])
    return summary
