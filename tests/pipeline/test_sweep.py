"""Sweep expansion: grid products, zipped axes, ranges, '[*]' paths, scenario ids."""
from __future__ import annotations

import copy
import re
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from pipeline import config
from pipeline.config import StudyError
from pipeline.run import retry
from pipeline.study import loading as study
from pipeline.study import sweep

SOURCE = "studies/test.yaml"
BASE = Path(__file__).resolve().parents[2] / "studies" / "base" / "ko_miyatake_2006.yaml"


def raw_study(**sweep_spec) -> dict:
    """A small unvalidated study mapping: expand() does not need a valid scenario."""
    raw = {
        "name": "test",
        "description": "sweep expansion",
        "numerics": {"time_step_s": 0.1},
        "trains": [{"name": "a", "departure_s": 0.0, "squeeze_start_V": 1750.0},
                   {"name": "b", "departure_s": 90.0, "squeeze_start_V": 1750.0}],
    }
    if sweep_spec:
        raw["sweep"] = sweep_spec
    return raw


def expand(raw: dict) -> list[SimpleNamespace]:
    """sweep.expand's (parameters, swept study) pairs, with names to read them by."""
    return [SimpleNamespace(parameters=p, resolved=r) for p, r in sweep.expand(raw, SOURCE)]


def test_no_sweep_is_one_scenario_without_name_or_description():
    raw = raw_study()
    (spec,) = expand(raw)
    assert spec.parameters == {}
    assert spec.resolved == {"numerics": raw["numerics"], "trains": raw["trains"]}


def test_grid_axes_combine_as_a_product():
    specs = expand(raw_study(grid={"trains[1].departure_s": [90.0, 65.0, 40.0],
                                   "numerics.time_step_s": [0.1, 0.05]}))
    assert [tuple(s.parameters.values()) for s in specs] == [
        (90.0, 0.1), (90.0, 0.05), (65.0, 0.1), (65.0, 0.05), (40.0, 0.1), (40.0, 0.05)]
    for spec in specs:
        assert list(spec.parameters) == ["trains[1].departure_s", "numerics.time_step_s"]
        assert spec.resolved["trains"][1]["departure_s"] == spec.parameters["trains[1].departure_s"]
        assert spec.resolved["numerics"]["time_step_s"] == spec.parameters["numerics.time_step_s"]
        assert spec.resolved["trains"][0]["departure_s"] == 0.0  # untouched


def test_zip_axes_advance_together():
    specs = expand(raw_study(zip={"trains[0].departure_s": [0.0, 10.0, 20.0],
                                  "trains[1].departure_s": [90.0, 80.0, 70.0]}))
    assert [(s.resolved["trains"][0]["departure_s"], s.resolved["trains"][1]["departure_s"])
            for s in specs] == [(0.0, 90.0), (10.0, 80.0), (20.0, 70.0)]


def test_grid_times_zip():
    specs = expand(raw_study(grid={"numerics.time_step_s": [0.1, 0.2]},
                             zip={"trains[0].departure_s": [0.0, 10.0, 20.0],
                                  "trains[1].departure_s": [90.0, 80.0, 70.0]}))
    rows = [(s.parameters["numerics.time_step_s"], s.parameters["trains[0].departure_s"],
             s.parameters["trains[1].departure_s"]) for s in specs]
    assert rows == [(dt, d0, d1) for dt in (0.1, 0.2) for d0, d1 in ((0.0, 90.0), (10.0, 80.0), (20.0, 70.0))]


@pytest.mark.parametrize(("spec", "values"), [
    ({"start": 40, "stop": 90, "step": 25}, [40, 65, 90]),
    ({"start": 0.0, "stop": 0.3, "step": 0.1}, [0.0, 0.1, 0.2, 0.3]),  # 0.3 / 0.1 < 3 in floats
    ({"start": 1750.0, "stop": 1750.0, "step": 10.0}, [1750.0]),
    ({"start": 0.0, "stop": 1.0, "step": 0.4}, [0.0, 0.4, 0.8]),      # stop off the grid: left out
    ([3.0, 1.0, 2.0], [3.0, 1.0, 2.0]),                                  # a list is kept as written
])
def test_axis_values(spec, values):
    assert sweep.axis_values(spec) == values


@pytest.mark.parametrize("spec", [
    {"start": 0, "stop": 10, "step": True},     # bool is an int to Python, not to us
    {"start": False, "stop": 1, "step": 1},
    {"start": 0.0, "stop": float("inf"), "step": 1.0},
    {"start": 0.0, "stop": 1.0, "step": float("nan")},
])
def test_axis_values_rejects_booleans_and_non_finite_numbers(spec):
    with pytest.raises(ValueError, match="range needs numbers"):
        sweep.axis_values(spec)


def test_range_axis_includes_stop_in_the_expansion():
    specs = expand(raw_study(grid={"trains[1].departure_s": {"start": 40.0, "stop": 90.0, "step": 25.0}}))
    assert [s.resolved["trains"][1]["departure_s"] for s in specs] == [40.0, 65.0, 90.0]


def test_star_sets_every_train():
    specs = expand(raw_study(grid={"trains[*].squeeze_start_V": [1700.0, 1800.0]}))
    assert [[t["squeeze_start_V"] for t in s.resolved["trains"]] for s in specs] == [
        [1700.0, 1700.0], [1800.0, 1800.0]]
    assert [s.parameters for s in specs] == [{"trains[*].squeeze_start_V": 1700.0},
                                             {"trains[*].squeeze_start_V": 1800.0}]


def test_star_gives_each_train_its_own_copy():
    (spec,) = expand(raw_study(grid={"trains[*].cars": [[{"count": 1}]]}))
    first, second = spec.resolved["trains"]
    assert first["cars"] == second["cars"] == [{"count": 1}]
    assert first["cars"] is not second["cars"]


def test_missing_keys_are_created_below_mappings():
    (spec,) = expand(raw_study(grid={"baseline_driver.brake_fraction": [0.8]}))
    assert spec.resolved["baseline_driver"] == {"brake_fraction": 0.8}


def test_expand_leaves_the_raw_study_alone():
    raw = raw_study(grid={"trains[*].squeeze_start_V": [1700.0, 1800.0]})
    before = copy.deepcopy(raw)
    expand(raw)
    assert raw == before


# --- scenario ids: a hash of the validated config ------------------------------

def valid_study() -> dict:
    """The base file's line and train_defaults with two trains: a raw study that validates."""
    raw = yaml.safe_load(BASE.read_text())
    raw["name"] = "ids"
    raw["trains"] = [{"name": "a", "origin_m": 0.0, "destination_m": 2180.0, "departure_s": 0.0},
                     {"name": "b", "origin_m": 2180.0, "destination_m": 0.0, "departure_s": 90.0}]
    return raw


def ids_of(raw: dict, tmp_path: Path) -> list[str]:
    path = tmp_path / "ids.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return [spec.scenario_id for spec in study.load(path).scenarios]


def test_scenario_ids_are_stable_and_distinct(tmp_path):
    raw = valid_study() | {"sweep": {"grid": {"trains[1].departure_s": [90.0, 65.0, 40.0]}}}
    first = ids_of(raw, tmp_path)
    assert ids_of(copy.deepcopy(raw), tmp_path) == first
    assert len(set(first)) == 3
    assert all(re.fullmatch("[0-9a-f]{12}", i) for i in first)


def test_scenario_id_is_the_resolved_config_not_the_sweep(tmp_path):
    # The same resolved config, reached with or without a sweep, gets the same id.
    (swept,) = ids_of(valid_study() | {"sweep": {"grid": {"trains[1].departure_s": [65.0]}}}, tmp_path)
    written = valid_study()
    written["trains"][1]["departure_s"] = 65.0
    assert ids_of(written, tmp_path) == [swept]
    assert ids_of(valid_study(), tmp_path) != [swept]


def test_scenario_id_ignores_key_order_name_and_description(tmp_path):
    raw = valid_study()
    reordered = {key: raw[key] for key in reversed(list(raw))}
    reordered["name"] = "renamed"
    reordered["description"] = "other words"
    assert ids_of(reordered, tmp_path) == ids_of(raw, tmp_path)


def test_scenario_id_ignores_number_spelling_and_written_defaults(tmp_path):
    # 90 and 90.0 validate to the same float; a default written out is the default.
    spelled = valid_study()
    spelled["trains"][1]["departure_s"] = 90
    spelled["train_defaults"]["run_time_s"] = 130
    spelled["numerics"]["newton_max_iterations"] = config.Numerics().newton_max_iterations
    assert ids_of(spelled, tmp_path) == ids_of(valid_study(), tmp_path)
    swept = valid_study() | {"sweep": {"grid": {"trains[1].departure_s": [90, 90.0]}}}
    first, second = ids_of(swept, tmp_path)
    assert first == second


def test_scenario_id_sees_nested_changes():
    resolved = config.apply_train_defaults(sweep.expand(valid_study(), SOURCE)[0][1])
    changed = copy.deepcopy(resolved)
    changed["trains"][0]["squeeze_start_V"] = 1751.0
    assert (sweep.scenario_id(config.validate_scenario(changed))
            != sweep.scenario_id(config.validate_scenario(resolved)))


def test_scenario_spec_carries_the_resolved_raw_mapping(tmp_path):
    raw = valid_study()
    raw["trains"][1]["departure_s"] = 90  # an int stays an int in the stored config
    path = tmp_path / "raw.yaml"
    path.write_text(yaml.safe_dump(raw))
    (spec,) = study.load(path).scenarios
    assert spec.resolved == config.apply_train_defaults({k: v for k, v in raw.items() if k != "name"})
    assert spec.resolved["trains"][1]["departure_s"] == 90
    assert isinstance(spec.resolved["trains"][1]["departure_s"], int)


# --- train_defaults: merged after the sweep ------------------------------------

def test_train_defaults_are_sweepable(tmp_path):
    raw = valid_study() | {"sweep": {"grid": {"train_defaults.passenger_load_kg_per_car": [0.0, 8800.0]}}}
    path = tmp_path / "load.yaml"
    path.write_text(yaml.safe_dump(raw))
    scenarios = study.load(path).scenarios
    assert [s.parameters for s in scenarios] == [{"train_defaults.passenger_load_kg_per_car": v}
                                                 for v in (0.0, 8800.0)]
    assert [[t["passenger_load_kg_per_car"] for t in s.resolved["trains"]] for s in scenarios] == [
        [0.0, 0.0], [8800.0, 8800.0]]
    assert len({s.scenario_id for s in scenarios}) == 2


def test_a_train_key_beats_a_swept_default(tmp_path):
    raw = valid_study() | {"sweep": {"grid": {"train_defaults.passenger_load_kg_per_car": [0.0]}}}
    raw["trains"][1]["passenger_load_kg_per_car"] = 4000.0
    path = tmp_path / "load.yaml"
    path.write_text(yaml.safe_dump(raw))
    (spec,) = study.load(path).scenarios
    assert [t["passenger_load_kg_per_car"] for t in spec.resolved["trains"]] == [0.0, 4000.0]


def test_star_axis_sets_a_key_the_trains_take_from_defaults(tmp_path):
    raw = valid_study() | {"sweep": {"grid": {"trains[*].passenger_load_kg_per_car": [0.0, 4000.0]}}}
    path = tmp_path / "load.yaml"
    path.write_text(yaml.safe_dump(raw))
    scenarios = study.load(path).scenarios
    assert [[t["passenger_load_kg_per_car"] for t in s.resolved["trains"]] for s in scenarios] == [
        [0.0, 0.0], [4000.0, 4000.0]]
    assert "train_defaults" not in scenarios[0].resolved


def test_swept_key_below_a_default_mapping_merges_into_it(tmp_path):
    # trains[0] has no traction of its own: the axis makes a partial mapping,
    # which then merges into the default's.
    raw = valid_study() | {"sweep": {"grid": {"trains[0].traction.max_accel_kmh_per_s": [2.5]}}}
    path = tmp_path / "accel.yaml"
    path.write_text(yaml.safe_dump(raw))
    (spec,) = study.load(path).scenarios
    first, second = (t["traction"] for t in spec.resolved["trains"])
    assert first == second | {"max_accel_kmh_per_s": 2.5}


# --- train_defaults: a mapping naming another model replaces the default's -------

def test_train_mapping_with_another_model_replaces_the_default():
    table = {"model": "table", "speed_kmh": [0.0, 400.0], "force_N": [3.0e5, 1.0e5]}
    raw = valid_study()
    raw["trains"][1]["traction"] = table
    raw["trains"][1]["running_resistance"] = {"model": "davis", "a_N": 1.0e3, "b_N_per_mps": 0.0,
                                              "c_N_per_mps2": 5.0}
    resolved = config.apply_train_defaults(raw)
    assert resolved["trains"][1]["traction"] == table
    assert resolved["trains"][0]["traction"] == raw["train_defaults"]["traction"]
    scenario = config.validate_scenario({k: v for k, v in resolved.items() if k != "name"})
    assert (scenario.trains[1].traction.model, scenario.trains[1].running_resistance.model) == ("table", "davis")


def test_train_mapping_with_the_same_or_no_model_merges_into_the_default():
    raw = valid_study()
    raw["trains"][0]["traction"] = {"model": "parametric", "max_accel_kmh_per_s": 2.5}
    raw["trains"][1]["traction"] = {"max_accel_kmh_per_s": 2.0}
    first, second = (t["traction"] for t in config.apply_train_defaults(raw)["trains"])
    assert first == raw["train_defaults"]["traction"] | {"max_accel_kmh_per_s": 2.5}
    assert second == raw["train_defaults"]["traction"] | {"max_accel_kmh_per_s": 2.0}


def test_study_overriding_a_base_mapping_with_another_model_replaces_it(tmp_path):
    (tmp_path / "base").mkdir()
    (tmp_path / "base" / "ko.yaml").write_text(BASE.read_text())
    path = tmp_path / "davis.yaml"
    path.write_text(
        "base: base/ko.yaml\n"
        "train_defaults:\n"
        "  traction: {model: table, speed_kmh: [0.0, 400.0], force_N: [300000.0, 100000.0]}\n"
        "trains:\n"
        "  - {name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}\n")
    (spec,) = study.load(path).scenarios
    # none of the base's parametric keys leak into the table
    assert spec.resolved["trains"][0]["traction"] == {
        "model": "table", "speed_kmh": [0.0, 400.0], "force_N": [3.0e5, 1.0e5]}


@pytest.mark.parametrize(("path", "parts"), [
    ("trains", ["trains"]),
    ("numerics.time_step_s", ["numerics", "time_step_s"]),
    ("trains[1].departure_s", ["trains", 1, "departure_s"]),
    ("trains[*].squeeze_start_V", ["trains", "*", "squeeze_start_V"]),
    ("feeding.substations[0].emf_V", ["feeding", "substations", 0, "emf_V"]),
    ("trains[0].cars[1].count", ["trains", 0, "cars", 1, "count"]),
    ("line.speed_limit_kmh[12].value", ["line", "speed_limit_kmh", 12, "value"]),
])
def test_parse_path(path, parts):
    assert sweep.parse_path(path) == parts


@pytest.mark.parametrize("path", [
    "", "[0].departure_s", "trains[1.departure_s", "trains[-1].departure_s", "trains[a].x",
    "trains.1.departure_s", "1trains", "trains departure_s", "trains[1]]", "trains/x",
])
def test_parse_path_rejects(path):
    with pytest.raises(ValueError, match=r"not a dotted path \(got .*\)"):
        sweep.parse_path(path)


@pytest.mark.parametrize("path", [
    "trains[0]..departure_s", ".trains", "trains.", "trains[0]departure_s",
])
def test_parse_path_rejects_misplaced_dots(path):
    with pytest.raises(ValueError, match="not a dotted path"):
        sweep.parse_path(path)


@pytest.mark.parametrize(("axis", "message"), [
    ("trains[5].departure_s", "sweep: trains[5].departure_s: index 5 out of range (have 2)"),
    ("trains[2]", "sweep: trains[2]: index 2 out of range"),
    ("trains[*]", "sweep: trains[*]: cannot end in '[*]'"),
    ("trains.departure_s", "sweep: trains.departure_s: 'departure_s' is not inside a mapping"),
    ("name[0]", "sweep: name[0]: no key 'name'"),
])
def test_set_path_problems(axis, message):
    with pytest.raises(StudyError) as info:
        expand(raw_study(grid={axis: [1.0]}))
    assert info.value.problems == [f"{SOURCE}: {message}"]


def test_set_path_problem_is_reported_once_for_many_scenarios():
    with pytest.raises(StudyError) as info:
        expand(raw_study(grid={"trains[5].departure_s": [1.0, 2.0, 3.0]}))
    assert len(info.value.problems) == 1


def test_warm_chains_follow_one_axis_within_each_line_of_the_others(monkeypatch):
    """Scenarios equal but for the warm-start axis form a line ordered by
    it, cut into chains of CHAIN_LENGTH; without the axis each is alone."""
    monkeypatch.setattr(sweep, "CHAIN_LENGTH", 2)
    parameters = [{"d": d, "r": r} for r in (1.0, 2.0) for d in (30.0, 10.0, 20.0)]
    lines = sweep.warm_lines(parameters, "d")
    assert lines == [[1, 2, 0], [4, 5, 3]]
    assert sweep.warm_chains(lines) == [[1, 2], [0], [4, 5], [3]]
    assert sweep.warm_lines(parameters, None) == [[i] for i in range(6)]
    assert sweep.warm_chains(sweep.warm_lines(parameters, None)) == [[i] for i in range(6)]


@pytest.mark.parametrize(("warm_start", "message"), [
    ("numerics.time_step_s", "sweep.warm_start: must be one of the swept paths (trains[1].departure_s)"),
    (["trains[1].departure_s"], "sweep.warm_start: must be one of the swept paths"),
])
def test_warm_start_must_name_a_swept_path(warm_start, message):
    with pytest.raises(StudyError) as caught:
        sweep.expand(raw_study(grid={"trains[1].departure_s": [90.0, 40.0]}, warm_start=warm_start), SOURCE)
    assert message in caught.value.problems[0]


def test_warm_start_needs_a_numeric_axis():
    with pytest.raises(StudyError, match="must sweep numbers"):
        sweep.expand(raw_study(grid={"optimizer.method": ["lbfgsb", "algorithm3"]},
                               warm_start="optimizer.method"), SOURCE)


def test_the_points_above_their_neighbours_line_are_found():
    energies = [100.0, 101.0, 102.0, 103.5, 104.5, 105.5, 106.5]
    # 103.5 lies 0.24 % above (102 + 104.5) / 2 = 103.25; the rest are on or below their lines
    assert retry.above_neighbours(energies).tolist() == [3]
    assert retry.above_neighbours(energies, rtol=0.01).tolist() == []


def _line(*runs: tuple[str, float, str]) -> list[dict]:
    """First-run rows of a line in axis order: (status, energy, started from) each, ids a, b, c, ..."""
    return [{"scenario_id": chr(97 + i), "status": status, "energy_MJ": energy, "warm_start_from": start}
            for i, (status, energy, start) in enumerate(runs)]


def test_a_run_that_did_not_converge_is_run_again_from_each_converged_neighbour_and_cold():
    line = _line(("stalled", 10.0, ""), ("max_iterations", 9.0, ""), ("converged", 8.0, ""),
                 ("stalled", 7.0, "c"), ("converged", 6.0, ""), ("error", 0.0, ""), ("converged", 5.0, ""))
    # a's neighbour did not converge, so a is run again cold alone; an error
    # stays one (no start mends it); the runner skips a cold retry of a run
    # that started cold (a and b)
    assert retry.retries(line) == [("a", retry.COLD), ("b", "c"), ("b", retry.COLD),
                                   ("d", "c"), ("d", "e"), ("d", retry.COLD)]


def test_an_optimum_above_its_converged_neighbours_line_is_run_again_from_both_and_cold():
    line = _line(("converged", 100.0, ""), ("converged", 100.5, "a"), ("converged", 100.0, "b"),
                 ("converged", 100.1, "c"), ("converged", 100.0, "d"))
    # b lies 0.5 % above its neighbours' line, d 0.1 % (within 0.2 %)
    assert retry.retries(line) == [("b", "a"), ("b", "c"), ("b", retry.COLD)]
    assert retry.retries(_line(("converged", 100.0, ""), ("converged", 101.0, ""), ("stalled", 50.0, ""))) \
        == [("c", "b"), ("c", retry.COLD)]  # b is no outlier beside a run that did not converge


def test_a_run_again_replaces_the_first_only_when_it_converged_and_is_better():
    stalled, converged = {"status": "stalled", "energy_MJ": 90.0}, {"status": "converged", "energy_MJ": 100.0}
    assert retry.better(converged, stalled)
    assert not retry.better(stalled, converged)
    assert not retry.better({"status": "stalled", "energy_MJ": 80.0}, stalled)
    assert retry.better({"status": "converged", "energy_MJ": 99.0}, converged)
    assert not retry.better({"status": "converged", "energy_MJ": 100.0}, converged)
