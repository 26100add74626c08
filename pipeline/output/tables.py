"""The result tables: their names, columns, dtypes and units, how each is
built, written and read. Every other module goes through here.

A study folder ``results/<study>/`` holds one Parquet file per table
(``summary.parquet``: a row per scenario; ``trains.parquet``,
``substations.parquet`` and ``storages.parquet``: a row per scenario, train,
substation or storage and time step; ``sections.parquet``: a row per scenario, train and section of its
route, with its energy terms; ``iterations.parquet``: a row per Algorithm III
scenario and outer iteration), each carrying its provenance record (:mod:`pipeline.output.io`). A column's
name is the upstream field's name, with its unit in it.

Adding a per-step table is one edit: a :class:`Table` with its builder,
listed in ``STEP_TABLES`` (the iterations table has no builder: the runner
fills it from the optimiser's result).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from kernels import layout
from pipeline.model import energy
from pipeline.model.case import CaseModel
from pipeline.output import io
from pipeline.study.sweep import ScenarioSpec, parameter_column

FLOAT, INT, TEXT = "float64", "Int64", "string"  # Int64: nullable, a failed row has no count


@dataclass(frozen=True)
class Table:
    """A result table: file name stem, column -> dtype, and (for the per-step
    tables) the builder from a case and its trajectory."""
    name: str
    columns: dict[str, str]
    build: Callable[[CaseModel, layout.Trajectory], pd.DataFrame] | None = None

    @property
    def file(self) -> str:
        return f"{self.name}.parquet"

    def frame(self, data: pd.DataFrame | list[dict] | dict, leading: tuple[str, ...] = ()) -> pd.DataFrame:
        """``data`` (rows or columns) as this table: its columns in order,
        missing ones empty, each in its dtype; ``leading`` columns (a sweep's
        parameters) kept as they are, after the first column. Unknown
        columns are an error, so a table cannot grow by accident."""
        frame = pd.DataFrame(data)
        unknown = set(frame.columns) - set(self.columns) - set(leading)
        if unknown:
            raise KeyError(f"{self.name}: columns not in the table: {sorted(unknown)}")
        first, *rest = self.columns
        order = [first, *leading, *rest]
        frame = frame.reindex(columns=order)
        # Only the columns not in their dtype yet: casting every column of
        # every part was a third of what a small scenario's tables cost.
        cast = {c: dtype for c, dtype in self.columns.items() if frame[c].dtype != dtype}
        return frame.astype(cast) if cast else frame

    def write(self, frame: pd.DataFrame, folder: Path, record: dict) -> None:
        io.write_table(frame, Path(folder) / self.file, record)

    def read(self, folder: Path) -> pd.DataFrame:
        """The table in ``folder``; empty, with its columns, where it was never written."""
        path = Path(folder) / self.file
        return pd.read_parquet(path) if path.exists() else self.frame([])

    def exists(self, folder: Path) -> bool:
        return (Path(folder) / self.file).exists()


def _section_steps(case: CaseModel) -> list[slice]:
    """The steps each section's rows cover: a train's sections share its
    time axis, each from its departure to the next's (the first from step 0,
    the last to the end), so every train has one row per step."""
    spans = []
    for j, train in enumerate(case.trains):
        first_of_train = j == 0 or case.trains[j - 1].name != train.name
        last_of_train = j == len(case.trains) - 1 or case.trains[j + 1].name != train.name
        start = 0 if first_of_train else case.step_of(train.departure_s)
        stop = case.n_steps if last_of_train else case.step_of(case.trains[j + 1].departure_s)
        spans.append(slice(start, stop))
    return spans


def _train_rows(case: CaseModel, traj: layout.Trajectory) -> pd.DataFrame:
    """Per train and step: states at the step's start, the step's commands,
    forces and power, and the section of its route the step belongs to."""
    frames = []
    for j, (train, steps) in enumerate(zip(case.trains, _section_steps(case))):
        distance = traj.distance_m[j, :-1]
        frames.append(pd.DataFrame({
            "train": train.name,
            "section": train.section,
            "time_s": case.time_s,
            "position_m": train.origin_m + train.direction * distance,
            "distance_m": distance,
            "speed_mps": traj.speed_mps[j, :-1],
            "traction_command": traj.traction_command[j],
            "brake_command": traj.brake_command[j],
            "u": traj.traction_command[j] - traj.brake_command[j],
            "voltage_V": traj.voltage_V[j],
            "current_A": traj.current_A[j],
            "power_W": traj.power_W[j],
            "tractive_force_N": traj.tractive_force_N[j],
            "electric_brake_force_N": traj.electric_brake_force_N[j],
            "mechanical_brake_force_N": traj.brake_force_N[j] - traj.electric_brake_force_N[j],
            "departure_s": train.departure_s,
            "run_time_s": train.run_time_s,
        }).iloc[steps])
    return TRAINS.frame(pd.concat(frames, ignore_index=True))


def _substation_rows(case: CaseModel, traj: layout.Trajectory) -> pd.DataFrame:
    """Per substation and step: its bus voltage, current into the line and power."""
    return SUBSTATIONS.frame(pd.concat([pd.DataFrame({
        "substation": m,
        "time_s": case.time_s,
        "position_m": case.substation_position_m[m],
        "voltage_V": traj.substation_voltage_V[m],
        "current_A": traj.substation_current_A[m],
        "power_W": case.substation_emf_V[m] * np.maximum(traj.substation_current_A[m], 0.0)
        - energy.inverter_power_W(traj)[m],
    }) for m in range(len(case.substation_emf_V))], ignore_index=True))


def _storage_rows(case: CaseModel, traj: layout.Trajectory) -> pd.DataFrame:
    """Per storage and step: its node voltage, the current and power it
    draws from the line (< 0 discharging), its SOC at the step's start, the
    energy it takes in from the line and gives out to it over the step, and
    its commands where its control is optimised."""
    power = energy.storage_power_W(traj)
    frames = [pd.DataFrame({
        "storage": s,
        "time_s": case.time_s,
        "position_m": case.storages.position_m[s],
        "voltage_V": traj.storage_voltage_V[s],
        "current_A": traj.storage_current_A[s],
        "power_W": power[s],
        "soc": traj.storage_soc[s, :-1],
        "held_MJ": energy.MJ * case.storages.capacity_J[s] * traj.storage_soc[s, :-1],
        "energy_in_MJ": energy.MJ * case.dt_s * traj.storage_charging_W[s],
        "energy_out_MJ": energy.MJ * case.dt_s * traj.storage_discharging_W[s],
        "charge_command": traj.storage_charge_command[s],
        "discharge_command": traj.storage_discharge_command[s],
    }) for s in range(len(case.storages.position_m))]
    return STORAGES.frame(pd.concat(frames, ignore_index=True) if frames else [])


def _section_rows(case: CaseModel, traj: layout.Trajectory) -> pd.DataFrame:
    """Per train and section of its route: where, when, and its energy terms."""
    rows = []
    for train, energies in zip(case.trains, energy.train_energies(case, traj)):
        rows.append({**energies, "origin_m": train.origin_m, "destination_m": train.destination_m,
                     "departure_s": train.departure_s, "run_time_s": train.run_time_s, "dwell_s": train.dwell_s,
                     "timetabled_departure_s": train.timetabled_departure_s,
                     "timetabled_run_time_s": train.timetabled_run_time_s})
    return SECTIONS.frame(rows)


# energy_MJ is J: drawn_MJ less the credit for returned_to_grid_MJ, plus
# storage_end_price_MJ (the storages' SOC change priced, pipeline.model.energy).
ENERGY_COLUMNS = ("energy_MJ", "drawn_MJ", "returned_to_grid_MJ", "inverter_loss_MJ", "substation_loss_MJ",
                  "line_loss_MJ", "storage_charged_MJ", "storage_discharged_MJ", "storage_loss_MJ",
                  "storage_held_change_MJ", "storage_end_price_MJ", "traction_energy_MJ", "aux_energy_MJ",
                  "regen_delivered_MJ", "regen_squeezed_MJ", "mechanical_brake_MJ", "traction_work_MJ",
                  "brake_work_MJ", "resistance_work_MJ", "grade_work_MJ", "kinetic_energy_change_MJ")

SUMMARY = Table("summary", {
    "scenario_id": TEXT,
    "status": TEXT,           # converged | stalled | max_iterations | infeasible | error
    "message": TEXT,
    "method": TEXT,
    **{c: FLOAT for c in ENERGY_COLUMNS},
    "flagged_steps": INT,
    "baseline_energy_MJ": FLOAT,
    "iterations": INT,
    "function_evaluations": INT,
    "gradient_evaluations": INT,
    "terminal_position_error_m": FLOAT,
    "terminal_speed_error_mps": FLOAT,
    # How far outside its windows the worst passing point was passed (0 inside
    # them, or without passing points), by the optimum and by the baseline driver.
    "passing_time_error_s": FLOAT,
    "passing_speed_error_kmh": FLOAT,
    "baseline_passing_time_error_s": FLOAT,
    "max_voltage_change_V": FLOAT,
    "stationarity": FLOAT,    # max projected |dJ'/dcommand| / J'; large at a kink, where the message says so
    # The exact methods' check for a local minimum (pipeline.optimize.curvature):
    # the least Ritz value of the reduced Hessian at the end [J]; empty where not checked.
    "least_curvature_J": FLOAT,
    "warm_start_from": TEXT,  # the scenario whose optimum this run started from (sweep.warm_start), "" if cold
    # With a storage whose control is optimised: J of the optimiser's first
    # stage, every storage on its voltage law (pipeline.optimize.joint); empty otherwise.
    "rule_storage_energy_MJ": FLOAT,
    # With free departures (pipeline.optimize.timetable): the departures chosen,
    # as JSON {train: departure [s]}, and how many inner optimisations the
    # search ran; empty otherwise.
    "departures_s": TEXT,
    "dwells_s": TEXT,         # the free dwells chosen, as JSON {"<train> dwell at stop <i>": dwell [s]}
    "run_times_s": TEXT,      # the free running times chosen, as JSON {"<train> run time to stop <i>": [s]}
    "timetable_evaluations": INT,
    "wall_s": FLOAT,
})
TRAINS = Table("trains", {
    "scenario_id": TEXT, "train": TEXT, "section": INT, "time_s": FLOAT, "position_m": FLOAT, "distance_m": FLOAT,
    "speed_mps": FLOAT, "traction_command": FLOAT, "brake_command": FLOAT, "u": FLOAT, "voltage_V": FLOAT,
    "current_A": FLOAT, "power_W": FLOAT, "tractive_force_N": FLOAT, "electric_brake_force_N": FLOAT,
    "mechanical_brake_force_N": FLOAT, "departure_s": FLOAT, "run_time_s": FLOAT,
}, _train_rows)
SUBSTATIONS = Table("substations", {
    "scenario_id": TEXT, "substation": INT, "time_s": FLOAT, "position_m": FLOAT, "voltage_V": FLOAT,
    # current_A < 0 and power_W < 0 where an inverter takes current: power_W is
    # E_m I_m drawn from the source, or minus the power e_m |I_m| the inverter takes.
    "current_A": FLOAT, "power_W": FLOAT,
}, _substation_rows)
STORAGES = Table("storages", {
    "scenario_id": TEXT, "storage": INT, "time_s": FLOAT, "position_m": FLOAT, "voltage_V": FLOAT,
    # current_A and power_W > 0 charging (drawn from the line), < 0 discharging.
    "current_A": FLOAT, "power_W": FLOAT, "soc": FLOAT, "held_MJ": FLOAT, "energy_in_MJ": FLOAT,
    "energy_out_MJ": FLOAT,
    # An optimised storage's schedule, shares of its tapered power limit; 0 on the voltage law.
    "charge_command": FLOAT, "discharge_command": FLOAT,
}, _storage_rows)
SECTIONS = Table("sections", {
    "scenario_id": TEXT, "train": TEXT, "section": INT, "origin_m": FLOAT, "destination_m": FLOAT,
    # departure_s and run_time_s as run (as a timetable search chose them);
    # timetabled_departure_s and timetabled_run_time_s as the study's
    # timetable gives them; dwell_s standing after its arrival.
    "departure_s": FLOAT, "run_time_s": FLOAT, "dwell_s": FLOAT, "timetabled_departure_s": FLOAT,
    "timetabled_run_time_s": FLOAT,
    "traction_energy_MJ": FLOAT, "aux_energy_MJ": FLOAT,
    "regen_delivered_MJ": FLOAT, "regen_squeezed_MJ": FLOAT, "mechanical_brake_MJ": FLOAT,
    "traction_work_MJ": FLOAT, "brake_work_MJ": FLOAT, "resistance_work_MJ": FLOAT, "grade_work_MJ": FLOAT,
    "kinetic_energy_change_MJ": FLOAT,
}, _section_rows)
# Algorithm III's stopping rule (g) at each outer iteration: J' and the
# largest voltage change since the iteration before (no rows for the exact methods).
ITERATIONS = Table("iterations", {
    "scenario_id": TEXT, "iteration": INT, "objective_MJ": FLOAT, "max_voltage_change_V": FLOAT,
})
STEP_TABLES = (TRAINS, SUBSTATIONS, STORAGES, SECTIONS, ITERATIONS)  # every table a run writes besides the summary

def parameter_columns(spec: ScenarioSpec) -> dict:
    """The swept values as summary columns; a swept block (a whole line, a
    list of trains) as its JSON text."""
    return {parameter_column(path): json.dumps(value, sort_keys=True) if isinstance(value, (dict, list))
            else value for path, value in spec.parameters.items()}


def summary_row(spec: ScenarioSpec, status: str, message: str, **fields: object) -> dict:
    """One scenario's summary row: its id, swept values, status and the given fields."""
    row = {"scenario_id": spec.scenario_id, **parameter_columns(spec), "status": status, "message": message,
           "method": spec.resolved.get("optimizer", {}).get("method")}
    row.update(fields)
    return row


def timetable_columns(given: CaseModel, chosen: CaseModel | None, evaluations: int) -> dict:
    """The summary's departures_s, dwells_s, run_times_s and
    timetable_evaluations: the departures, dwells and running times the
    optimiser chose for ``given``'s free ones (in ``chosen``, the case its
    run is of), or none where nothing is free."""
    if not (given.free_departures or given.reshaping) or chosen is None:
        return {}
    at = chosen.departures_s
    return {"departures_s": json.dumps({f.train: at[f.train] for f in given.free_departures}),
            "dwells_s": json.dumps({f.name: chosen.dwell_of(f) for f in given.free_dwells}),
            "run_times_s": json.dumps({f.name: chosen.run_time_of(f) for f in given.free_run_times}),
            "timetable_evaluations": evaluations}


def summary_frame(rows: list[dict], parameters: list[str]) -> pd.DataFrame:
    """Summary rows as the summary table, ``parameters`` (dotted paths) after the id."""
    leading = tuple(c for c in map(parameter_column, parameters) if c not in SUMMARY.columns)
    return SUMMARY.frame(rows, leading)


def step_frames(case: CaseModel, traj: layout.Trajectory, scenario_id: str) -> dict[str, pd.DataFrame]:
    """Every per-step table of one run, by table name."""
    frames = {table.name: table.build(case, traj) for table in STEP_TABLES if table.build is not None}
    for frame in frames.values():  # each built here, so set in place rather than copied whole
        frame["scenario_id"] = pd.Series(scenario_id, index=frame.index, dtype=TEXT)
    return frames


def iteration_frame(objective_MJ: tuple, voltage_change_V: tuple, scenario_id: str) -> pd.DataFrame:
    """The iterations table of one run (OptimizationResult's step-(g) histories)."""
    return ITERATIONS.frame({"scenario_id": scenario_id, "iteration": range(1, len(objective_MJ) + 1),
                             "objective_MJ": objective_MJ, "max_voltage_change_V": voltage_change_V})

