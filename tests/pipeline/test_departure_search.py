"""The outer search over free departures (pipeline.optimize.timetable).

On a made-up J of the departure first, whose answer is known, then on the
paper line at a coarse setting against the phase sweep run there.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from kernels import layout
from pipeline import optimize
from pipeline.model.case import FreeDwell, FreeRunTime
from pipeline.optimize import timetable
from pipeline.output import tables
from pipeline.run import runner
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
PHASE_SWEEP = ROOT / "studies" / "phase_sweep.yaml"


def paper_study(tmp_path: Path, departure: object, name: str = "free", **changes: dict) -> Path:
    """studies/phase_sweep.yaml without its sweep, train 2 departing at
    ``departure`` (a time or a window), the blocks of ``changes`` merged in."""
    raw = study.read_study(PHASE_SWEEP)
    raw.pop("sweep")
    raw["name"] = name
    raw["trains"][1]["departure_s"] = departure
    for block, values in changes.items():
        raw[block] = {**raw.get(block, {}), **values}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


# --- the search on a made-up J --------------------------------------------------------------

def made_up_inner(energy_of_departure, variable=lambda case: case.departures_s["train_2"]):
    """An inner optimiser whose J at the value d [s] that ``variable`` reads
    off a case (train 2's departure unless given) is
    ``energy_of_departure(d)``, converged, on target; it counts its calls."""
    calls = []

    def inner(case, start=None, warm=None):
        d = variable(case)
        calls.append((d, warm is not None))
        n = len(case.trains)
        terminal = layout.Terminal(*(np.zeros(n) for _ in layout.Terminal._fields))
        return optimize.OptimizationResult(
            method="made_up", traction=np.zeros((n, 1)), brake=np.zeros((n, 1)), trajectory=None,
            energy_MJ=float(energy_of_departure(d)), start_energy_MJ=math.inf, objective_MJ=0.0,
            status="converged", stop_reason="made up", iterations=1, function_evaluations=1,
            gradient_evaluations=1, terminal_position_error_m=0.0, terminal_speed_error_mps=0.0,
            stationarity=0.0, max_voltage_change_V=0.0, wall_s=0.0, terminal=terminal,
            commands=np.zeros(2 * n), intervals_per_train=(1,) * n)

    return inner, calls


@pytest.fixture(scope="module")
def free_case(tmp_path_factory):
    """The paper line, train 2 free in [0, 130] s from 20 s, dt 0.5 s (no optimisation is run on it)."""
    path = paper_study(tmp_path_factory.mktemp("free"), {"earliest_s": 0.0, "latest_s": 130.0, "start_s": 20.0},
                       numerics={"time_step_s": 0.5})
    return study.case_of(study.load(path).scenarios[0])


def two_valleys(d: float) -> float:
    """A wide valley at 30 s, a narrower and deeper one at 97 s, and a ripple. [MJ]"""
    return min(300.0 + 0.05 * (d - 30.0) ** 2, 250.0 + 0.4 * (d - 97.0) ** 2) + 0.3 * math.sin(d)


def test_the_scan_finds_the_deeper_valley_a_local_search_from_the_start_misses(free_case):
    inner, calls = made_up_inner(two_valleys)
    result = timetable.optimize_departures(free_case, inner)
    grid = np.arange(0.0, 130.5, 1.0)
    best = grid[np.argmin([two_valleys(d) for d in grid])]
    assert result.case.departures_s["train_2"] == best
    assert result.energy_MJ == pytest.approx(two_valleys(best))
    assert result.timetable_evaluations == len(calls)
    assert f"train_2 {best:g} s" in result.stop_reason
    # A pattern search from the start alone, the refine stage, ends in the valley the start is in.
    local = timetable.Search(free_case, made_up_inner(two_valleys)[0], None, None)
    local.evaluate(local.initial, "start")
    timetable.refine(local, "train_2", 0, free_case.step_of(130.0), free_case.step_of(16.0), 2)
    assert abs(local.seconds(local.best())["train_2"] - 30.0) <= 2.0


def test_the_search_costs_what_its_stages_add_up_to(free_case):
    inner, calls = made_up_inner(two_valleys)
    search = timetable.search_departures(free_case, inner)
    stages = [stage for stage, *_ in search.log]
    # The scan and the refine start each run from a neighbour's optimum, the start from the baseline driver.
    assert calls[0] == (20.0, False)
    assert all(warm for (_, warm), stage in zip(calls, stages) if stage in ("scan", "refine"))
    assert stages.count("start") == 1
    assert stages.count("scan") == 13    # from the start at 20 s, by 10 s: up to 130 s, then 10 and 0 s
    assert len(calls) == len(search.log) == len(stages)
    assert len(calls) < 60


def test_a_departure_never_breaks_a_headway(tmp_path):
    # Train 3 follows train 2 on its track, 100 s behind at the least: train 2
    # may not pass 40 s, where its made-up J would be lowest at 97 s.
    path = paper_study(tmp_path, {"earliest_s": 0.0, "latest_s": 130.0, "start_s": 20.0},
                       numerics={"time_step_s": 0.5}, timetable={"min_headway_s": 100.0})
    raw = yaml.safe_load(path.read_text())
    raw["trains"].append({"name": "train_3", "origin_m": 2180.0, "destination_m": 0.0, "departure_s": 140.0})
    path.write_text(yaml.safe_dump(raw))
    case = study.case_of(study.load(path).scenarios[0])
    assert timetable.feasible_steps(case, (("train_2", 40),), "train_2") == (0, case.step_of(40.0))
    inner, calls = made_up_inner(two_valleys)
    result = timetable.optimize_departures(case, inner)
    assert max(d for d, _ in calls) <= 40.0
    assert result.case.departures_s["train_2"] == 30.0


def first_case_at_half_a_second(tmp_path: Path, name: str):
    """The first scenario of studies/<name>.yaml, unswept, at dt 0.5 s."""
    raw = study.read_study(ROOT / "studies" / f"{name}.yaml")
    raw.pop("sweep")
    raw["numerics"] = {**raw.get("numerics", {}), "time_step_s": 0.5}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return study.case_of(study.load(path).scenarios[0])


def test_a_free_dwell_is_searched_in_its_range_each_other_dwell_from_cold(tmp_path):
    """studies/dwell_free.yaml at dt 0.5 s, train 2's dwell at its stop free
    in [10, 40] s: on a made-up J lowest at a 23 s dwell, the search ends
    there, runs no dwell outside the range, and starts runs from their
    neighbours' optima (stretched to the section after the stop, which runs
    longer or shorter: WarmStart.fitted)."""
    case = first_case_at_half_a_second(tmp_path, "dwell_free")
    name = "train_2 dwell at stop 0"
    assert timetable.feasible_steps(case, ((name, 20),), name) == (case.step_of(10.0), case.step_of(40.0))
    dwell = FreeDwell("train_2", 0, 10.0, 40.0)
    inner, calls = made_up_inner(lambda d: 300.0 + (d - 23.0) ** 2, variable=lambda case: case.dwell_of(dwell))
    result = timetable.optimize_departures(case, inner)
    assert result.case.timetable_s == {}
    assert result.case.dwell_of(dwell) == 23.0
    assert all(10.0 <= d <= 40.0 for d, _ in calls)
    assert any(warm for _, warm in calls)
    assert result.stop_reason.startswith(f"timetable chosen: {name} 23 s, the best of")


def test_a_free_split_is_searched_in_its_range_each_other_split_from_cold(tmp_path):
    """studies/run_time_split.yaml at dt 0.5 s, the running time of train
    2's first section free in [90, 130] s: on a made-up J lowest at 117 s,
    the search ends there with the journey's total and the dwell kept, runs
    no split outside the range, and starts runs from their neighbours'
    optima, stretched to both sections' new control intervals."""
    case = first_case_at_half_a_second(tmp_path, "run_time_split")
    split = FreeRunTime("train_2", 0, 90.0, 130.0)
    assert case.free_run_times == (split,)
    inner, calls = made_up_inner(lambda d: 300.0 + (d - 117.0) ** 2, variable=lambda case: case.run_time_of(split))
    result = timetable.optimize_departures(case, inner)
    first, second = [t for t in result.case.trains if t.name == "train_2"]
    assert (first.run_time_s, first.dwell_s, second.departure_s, second.arrival_s) == (117.0, 20.0, 157.0, 260.0)
    assert all(90.0 <= d <= 130.0 for d, _ in calls)
    assert any(warm for _, warm in calls)
    assert result.stop_reason.startswith(f"timetable chosen: {split.name} 117 s, the best of")


def test_a_free_pattern_offset_moves_the_whole_pattern(tmp_path):
    """studies/service_offset.yaml at dt 0.5 s: the down pattern's first
    departure free in [0, 360] s, its second train 360 s behind it. On a
    made-up J lowest at 137 s the search ends there with down_02 at 497 s,
    the up trains where they were, and runs no offset outside the window."""
    case = first_case_at_half_a_second(tmp_path, "service_offset")
    inner, calls = made_up_inner(lambda d: 1500.0 + (d - 137.0) ** 2,
                                 variable=lambda case: case.departures_s["down_01"])
    result = timetable.optimize_departures(case, inner)
    assert result.case.departures_s == {"up_01": 0.0, "up_02": 360.0, "down_01": 137.0, "down_02": 497.0}
    assert all(0.0 <= d <= 360.0 for d, _ in calls)
    assert result.stop_reason.startswith("timetable chosen: down_01 137 s, the best of")
    # Cut to the pattern's first train (its followers gone), the search moves it alone.
    cut = dataclasses.replace(case, trains=tuple(t for t in case.trains if t.name == "down_01"))
    inner, _ = made_up_inner(lambda d: 1500.0 + (d - 137.0) ** 2, variable=lambda case: case.departures_s["down_01"])
    assert timetable.optimize_departures(cut, inner).case.departures_s == {"down_01": 137.0}


def test_a_case_cut_to_fixed_trains_is_optimised_as_it_is(free_case):
    # The runner warms its kernels up on the first train alone, whose departure is fixed.
    cut = dataclasses.replace(free_case, trains=free_case.trains[:1])
    inner_calls = []
    result = timetable.optimize_departures(cut, lambda case, **kw: inner_calls.append(case) or "as it is")
    assert result == "as it is" and inner_calls[0].free_departures == ()


def test_spacings_are_whole_steps(free_case):
    case = free_case.with_optimizer(departure_scan_s=7.0, departure_resolution_s=1.2)
    assert timetable.spacing_steps(case) == (14, 2)  # the resolution 2 steps (1 s), the scan 7 resolutions
    assert timetable.spacing_steps(free_case.with_optimizer(departure_resolution_s=0.1)) == (20, 1)


def test_the_summary_names_the_chosen_departures(free_case):
    inner, _ = made_up_inner(two_valleys)
    result = timetable.optimize_departures(free_case, inner)
    columns = tables.timetable_columns(free_case, result.case, result.timetable_evaluations)
    assert columns["departures_s"] == '{"train_2": 97.0}'
    assert columns["timetable_evaluations"] == result.timetable_evaluations
    assert tables.timetable_columns(result.case, result.case, 0) == {}


# --- the paper line, against the phase sweep ------------------------------------------------

# A coarse setting, and the half of the phase sweep's range that holds its
# best, at 2 s: the sweep is 36 optimisations, each search about 30.
COARSE = {"numerics": {"time_step_s": 1.0},
          "optimizer": {"control_interval_s": 2.0, "max_iterations": 400, "departure_scan_s": 20.0,
                        "departure_resolution_s": 2.0}}
EARLIEST_S, LATEST_S, STEP_S = 80.0, 120.0, 2.0
STARTS_S = (84.0, 100.0, 118.0)


@pytest.fixture(scope="module")
def coarse_sweep(tmp_path_factory):
    """The phase sweep at the coarse setting over [EARLIEST_S, LATEST_S] by
    STEP_S, run by the runner (its warm-started chains and runs again):
    (the departure it names best, its J there) [s], [MJ]."""
    tmp = tmp_path_factory.mktemp("sweep")
    raw = study.read_study(PHASE_SWEEP)
    raw["name"] = "coarse_phase_sweep"
    for block, values in COARSE.items():
        raw[block] = {**raw.get(block, {}), **values}
    raw["sweep"]["grid"] = {"trains[1].departure_s": {"start": EARLIEST_S, "stop": LATEST_S, "step": STEP_S}}
    path = tmp / "coarse_phase_sweep.yaml"
    path.write_text(yaml.safe_dump(raw))
    with runner.make_executor("serial", 1) as executor:
        summary = runner.run_study(study.load(path), tmp / "out", executor, progress=False)
    converged = summary[summary["status"] == "converged"]
    best = converged.loc[converged["energy_MJ"].idxmin()]
    return float(best["trains[1].departure_s"]), float(best["energy_MJ"])


@pytest.mark.parametrize("start_s", STARTS_S)
def test_the_free_departure_finds_the_sweeps_best(tmp_path, coarse_sweep, start_s):
    best_s, least_MJ = coarse_sweep
    window = {"earliest_s": EARLIEST_S, "latest_s": LATEST_S, "start_s": start_s}
    case = study.case_of(study.load(paper_study(tmp_path, window, **COARSE)).scenarios[0])
    result = optimize.optimize(case)
    chosen_s = result.case.departures_s["train_2"]
    assert result.converged, result.stop_reason
    assert abs(chosen_s - best_s) <= STEP_S, (chosen_s, best_s, result.stop_reason)
    assert result.energy_MJ <= least_MJ * 1.0005, (result.energy_MJ, least_MJ, result.stop_reason)
