"""Bad study files: every problem reported as ``file: dotted.path: message (got value)``.

Each study is written to ``tmp_path``, next to a copy of the repository's
base file, so ``base:`` resolves the same way it does under ``studies/``.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
import yaml

from pipeline import cli
from pipeline.config import StudyError
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"

TRAIN_1 = "{name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0"
TRAIN_2 = "{name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 90.0"


@pytest.fixture
def write(tmp_path):
    """write(body) -> path of a study that takes everything else from the base file."""
    (tmp_path / "base").mkdir()
    shutil.copy(BASE, tmp_path / "base" / BASE.name)

    def _write(body: str, name: str = "study.yaml", base: bool = True) -> Path:
        path = tmp_path / name
        path.write_text((f"base: base/{BASE.name}\n" if base else "") + body)
        return path

    return _write


def two_trains(extra_1: str = "", extra_2: str = "") -> str:
    return f"trains:\n  - {overridden(TRAIN_1, extra_1)}\n  - {overridden(TRAIN_2, extra_2)}\n"


def overridden(train: str, extra: str) -> str:
    """A train's flow mapping (open, as TRAIN_1 is) with the keys of ``extra``
    (", key: value, ...") set in it: a key given twice is an error of its own."""
    keys = yaml.safe_load(train + "}") | (yaml.safe_load("{" + extra.lstrip(", ") + "}") or {})
    return yaml.safe_dump(keys, default_flow_style=True, sort_keys=False).strip()


def self_contained(tmp_path: Path, mutate) -> Path:
    """A study without ``base:``: the base file's content, a train list, then ``mutate``."""
    raw = yaml.safe_load(BASE.read_text())
    raw["trains"] = [{"name": "train_1", "origin_m": 0.0, "destination_m": 2180.0, "departure_s": 0.0}]
    mutate(raw)
    path = tmp_path / "self_contained.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def problems_of(path: Path, match: str) -> list[str]:
    with pytest.raises(StudyError, match=match) as info:
        study.load(path)
    return info.value.problems


# --- schema problems ---------------------------------------------------------

def test_negative_departure_reports_path_and_value(write):
    path = write(two_trains(extra_2=", departure_s: -5.0"))
    problems = problems_of(path, re.escape("trains[1].departure_s"))
    assert len(problems) == 1
    line = problems[0]
    assert line.startswith(f"{path}: trains[1].departure_s: ")
    assert "greater than or equal to 0" in line
    assert line.endswith("(got -5.0)")


@pytest.mark.parametrize(("key", "hint"), [
    ("squeeze_strat_V", "did you mean 'squeeze_start_V'?"),
    ("colour", "allowed: name, origin_m, destination_m, departure_s"),
])
def test_unknown_train_key_is_named_with_a_hint(write, key, hint):
    path = write(two_trains(extra_2=f", {key}: 1750.0"))
    problems = problems_of(path, f"unknown key; {re.escape(hint)}")
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: trains[1].{key}: unknown key; {hint}")


@pytest.mark.parametrize(("key", "hint"), [
    ("numerix", "did you mean 'numerics'?"),
    ("plots", "allowed: feeding, line, trains, numerics, baseline_driver, optimizer, timetable"),
])
def test_unknown_top_level_key(write, key, hint):
    path = write(two_trains() + f"{key}: {{time_step_s: 0.1}}\n")
    assert problems_of(path, "unknown key") == [f"{path}: {key}: unknown key; {hint}"]


@pytest.mark.parametrize("end_V", [1700.0, 1750.0])
def test_squeeze_end_must_exceed_squeeze_start(write, end_V):
    path = write(two_trains(extra_1=f", squeeze_end_V: {end_V}"))
    assert problems_of(path, "squeeze_end_V must be > squeeze_start_V") == [
        f"{path}: trains[0]: squeeze_end_V must be > squeeze_start_V (got {end_V} <= 1750.0)"]


@pytest.mark.parametrize(("key", "value"), [("departure_s", 90.05), ("run_time_s", 130.03)])
def test_schedule_off_the_time_grid(write, key, value):
    path = write(two_trains(extra_2=f", {key}: {value}"))
    assert problems_of(path, "multiple of numerics.time_step_s") == [
        f"{path}: trains[1].{key}: must be a multiple of numerics.time_step_s=0.1 (got {value})"]


def test_coarser_time_step_moves_the_grid(write):
    # 0 s and 130 s are on a 6.5 s grid, 90 s is not.
    path = write(two_trains() + "numerics: {time_step_s: 6.5}\n")
    assert problems_of(path, "multiple of") == [
        f"{path}: trains[1].departure_s: must be a multiple of numerics.time_step_s=6.5 (got 90.0)"]


def test_missing_required_key(write):
    path = write("trains:\n  - {name: train_1, origin_m: 0.0, departure_s: 0.0}\n")
    problems = problems_of(path, re.escape("trains[0].destination_m: Field required"))
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: trains[0].destination_m: Field required")


def test_missing_required_key_does_not_echo_the_parent_mapping(write):
    path = write("trains:\n  - {name: train_1, origin_m: 0.0, departure_s: 0.0}\n")
    assert problems_of(path, "Field required") == [f"{path}: trains[0].destination_m: Field required"]


def test_missing_top_level_section(tmp_path):
    path = self_contained(tmp_path, lambda raw: raw.pop("feeding"))
    problems = problems_of(path, "feeding: Field required")
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: feeding: Field required")


def test_two_problems_are_both_reported(write):
    path = write(two_trains(extra_1=", departure_s: -1.0", extra_2=", squeeze_strat_V: 1750.0"))
    problems = problems_of(path, "unknown key")
    assert len(problems) == 2
    assert problems[0].startswith(f"{path}: trains[0].departure_s: ")
    assert problems[0].endswith("(got -1.0)")
    assert problems[1] == f"{path}: trains[1].squeeze_strat_V: unknown key; did you mean 'squeeze_start_V'?"


def test_field_error_and_off_grid_departure_are_both_reported(write):
    path = write(two_trains(extra_1=", departure_s: -1.0", extra_2=", departure_s: 90.05"))
    problems = problems_of(path, "departure_s")
    assert len(problems) == 2
    assert problems[1] == (f"{path}: trains[1].departure_s: must be a multiple of "
                           f"numerics.time_step_s=0.1 (got 90.05)")


def test_two_off_grid_departures_are_two_lines(write):
    path = write(two_trains(extra_1=", departure_s: 0.05", extra_2=", departure_s: 90.05"))
    assert problems_of(path, "multiple of") == [
        f"{path}: trains[0].departure_s: must be a multiple of numerics.time_step_s=0.1 (got 0.05)",
        f"{path}: trains[1].departure_s: must be a multiple of numerics.time_step_s=0.1 (got 90.05)"]


def test_off_grid_departure_is_reported_beside_an_error_of_the_same_train(write):
    # A quoted number validates as a float, so the grid check must see it too.
    path = write(two_trains(extra_2=", departure_s: '90.05', colour: red"))
    problems = problems_of(path, "multiple of")
    assert problems[0].startswith(f"{path}: trains[1].colour: unknown key")
    assert problems[1:] == [
        f"{path}: trains[1].departure_s: must be a multiple of numerics.time_step_s=0.1 (got 90.05)"]


def test_invalid_departure_is_not_also_checked_against_the_grid(write):
    path = write(two_trains(extra_2=", departure_s: -1.05"))
    problems = problems_of(path, "greater than or equal to 0")
    assert len(problems) == 1 and problems[0].endswith("(got -1.05)")


def test_infinite_departure_is_refused_once(write):
    path = write(two_trains(extra_2=", departure_s: .inf"))
    assert problems_of(path, "finite") == [
        f"{path}: trains[1].departure_s: Input should be a finite number (got inf)"]


def test_train_defaults_not_a_mapping(write):
    path = write(two_trains() + "train_defaults: 3\n")
    assert problems_of(path, "train_defaults") == [
        f"{path}: train_defaults: must be a mapping of train keys (got 3)"]


def test_swept_value_is_reported_with_its_scenario(write):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[1].departure_s: [40.0, -5.0]\n")
    problems = problems_of(path, re.escape("scenario trains[1].departure_s=-5.0"))
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: scenario trains[1].departure_s=-5.0: trains[1].departure_s: ")
    assert problems[0].endswith("(got -5.0)")


@pytest.mark.parametrize(("section", "typo", "hint"), [
    ("traction", "forse_N", "did you mean 'force_N'?"),
    ("electric_brake", "speed_kph", "did you mean 'speed_kmh'?"),
    ("running_resistance", "c_N_per_mps", "did you mean 'c_N_per_mps2'?"),
])
def test_unknown_key_hint_follows_the_model_tag(tmp_path, section, typo, hint):
    tables = {
        "traction": {"model": "table", "speed_kmh": [0.0, 400.0], "force_N": [3.0e5, 3.0e5]},
        "electric_brake": {"model": "table", "speed_kmh": [0.0, 400.0], "force_N": [3.0e5, 3.0e5]},
        "running_resistance": {"model": "davis", "a_N": 1.0e3, "b_N_per_mps": 0.0, "c_N_per_mps2": 5.0},
    }

    def mutate(raw):
        raw["train_defaults"][section] = {**tables[section], typo: 1.0}

    path = self_contained(tmp_path, mutate)
    assert problems_of(path, "unknown key") == [f"{path}: trains[0].{section}.{typo}: unknown key; {hint}"]


def test_typo_in_a_reference_block_is_answered_with_its_keys(write):
    path = write(two_trains() + 'reference: {sourc: x, parameter: "trains[1].departure_s", energy_MJ: {90.0: 1.0}}\n')
    problems = problems_of(path, "sourc")
    assert any(p.endswith("reference.sourc: unknown key; did you mean 'source'?") for p in problems), problems


def test_typo_in_a_calibration_block_is_answered_with_its_keys(write, capsys):
    path = write(two_trains() + "calibration: {paramters: x}\n")
    assert cli.main(["validate", str(path)]) == 2
    assert "calibration: paramters: unknown key; did you mean 'parameters'?" in capsys.readouterr().err


def test_short_force_table_names_the_file(tmp_path):
    def mutate(raw):
        raw["train_defaults"]["traction"] = {"model": "table", "speed_kmh": [0.0, 100.0],
                                             "force_N": [3.0e5, 1.0e5]}

    path = self_contained(tmp_path, mutate)
    problems = problems_of(path, re.escape("trains[0].traction.speed_kmh: the table must reach"))
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: trains[0].traction.speed_kmh: ")


# --- sweep problems ----------------------------------------------------------

def test_sweep_bad_path(write):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[1.departure_s: [40.0]\n")
    problems = problems_of(path, "not a dotted path")
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: sweep.grid")
    assert problems[0].endswith("not a dotted path (got 'trains[1.departure_s')")


def test_sweep_bad_path_message_is_well_formed(write):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[1.departure_s: [40.0]\n")
    problems = problems_of(path, "not a dotted path")
    assert re.fullmatch(re.escape(f"{path}: sweep.grid") + r"(\.trains\[1\.departure_s)?: "
                        + re.escape("not a dotted path (got 'trains[1.departure_s')"), problems[0])


def test_sweep_path_with_misplaced_dot(write):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[1]..departure_s: [40.0]\n")
    assert problems_of(path, "not a dotted path") == [
        f"{path}: sweep.grid: not a dotted path (got 'trains[1]..departure_s')"]


def test_sweep_path_not_a_string(write):
    path = write(two_trains() + "sweep:\n  grid:\n    1: [40.0]\n")
    assert problems_of(path, "not a dotted path") == [f"{path}: sweep.grid: not a dotted path (got 1)"]


def test_sweep_index_out_of_range(write):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[3].departure_s: [40.0, 65.0]\n")
    assert problems_of(path, "out of range") == [
        f"{path}: sweep: trains[3].departure_s: index 3 out of range (have 2)"]


def test_sweep_zip_axes_of_unequal_length(write):
    path = write(two_trains() + "sweep:\n  zip:\n    trains[1].departure_s: [40.0, 65.0]\n"
                 "    trains[1].run_time_s: [120.0, 130.0, 140.0]\n")
    assert problems_of(path, "equal lengths") == [
        f"{path}: sweep.zip: axes must have equal lengths "
        f"(got trains[1].departure_s: 2, trains[1].run_time_s: 3)"]


@pytest.mark.parametrize("spec", [
    "{start: 0.0, stop: 10.0, step: 0}",
    "{start: 0.0, stop: 10.0, step: -1.0}",
    "{start: 10.0, stop: 0.0, step: 1.0}",
    "{start: a, stop: 10.0, step: 1.0}",
])
def test_sweep_bad_range(write, spec):
    path = write(two_trains() + f"sweep:\n  grid:\n    trains[1].departure_s: {spec}\n")
    problems = problems_of(path, re.escape("range needs numbers with step > 0 and stop >= start"))
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: sweep.grid.trains[1].departure_s: range needs")
    assert problems[0].endswith(f"(got {yaml.safe_load(spec)})")


@pytest.mark.parametrize("spec", ["[]", "{start: 0.0, stop: 10.0}", "40.0"])
def test_sweep_values_neither_list_nor_range(write, spec):
    path = write(two_trains() + f"sweep:\n  zip:\n    trains[1].departure_s: {spec}\n")
    assert problems_of(path, "must be a non-empty list") == [
        f"{path}: sweep.zip.trains[1].departure_s: values must be a non-empty list or "
        f"{{start, stop, step}} (got {yaml.safe_load(spec)!r})"]


def test_sweep_unknown_kind(write):
    path = write(two_trains() + "sweep:\n  grdi:\n    trains[1].departure_s: [40.0]\n")
    assert problems_of(path, "allowed keys are grid, zip and warm_start") == [
        f"{path}: sweep: allowed keys are grid, zip and warm_start "
        f"(got {{'grdi': {{'trains[1].departure_s': [40.0]}}}})"]


def test_sweep_all_problems_collected(write):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[1.departure_s: [40.0]\n"
                 "    trains[1].run_time_s: {start: 1.0, stop: 2.0, step: 0}\n")
    problems = problems_of(path, "not a dotted path")
    assert len(problems) == 2
    assert "range needs numbers" in problems[1]


@pytest.mark.parametrize("body", ["  grid: ['trains[1].departure_s']\n", "  zip: departure_s\n"])
def test_sweep_axes_not_a_mapping(write, body):
    path = write(two_trains() + "sweep:\n" + body)
    problems = problems_of(path, "sweep")
    assert len(problems) == 1 and problems[0].startswith(f"{path}: sweep")


# --- file problems -----------------------------------------------------------

def test_missing_file(tmp_path):
    path = tmp_path / "nope.yaml"
    assert problems_of(path, "no such study file") == [f"{path}: no such study file"]


def test_missing_base_file(write, tmp_path):
    path = write(two_trains(), base=False)
    path.write_text("base: base/nope.yaml\n" + path.read_text())
    assert problems_of(path, "no such file") == [
        f"{path}: base: no such file: 'base/nope.yaml' (looked for {path.parent / 'base' / 'nope.yaml'})"]


def test_invalid_yaml(write):
    path = write("trains: [\n  - {name: train_1\n")
    problems = problems_of(path, "not valid YAML")
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: not valid YAML: ")
    assert "line 3" in problems[0]


@pytest.mark.parametrize(("text", "kind"), [("", "NoneType"), ("- 1\n", "list")])
def test_not_a_mapping(tmp_path, text, kind):
    path = tmp_path / "study.yaml"
    path.write_text(text)
    assert problems_of(path, "must be a mapping") == [f"{path}: must be a mapping of keys (got {kind})"]


@pytest.mark.parametrize("base", ["3", "study.yaml", "[base/ko_miyatake_2006.yaml, 4]"])
def test_bad_base_entry(write, base):
    path = write(f"base: {base}\n" + two_trains(), base=False)
    problems = problems_of(path, "base")
    assert len(problems) == 1 and problems[0].startswith(f"{path}: ")


def test_cycle_of_two_base_files(write, tmp_path):
    path = write("base: base/middle.yaml\n" + two_trains(), base=False)
    middle = tmp_path / "base" / "middle.yaml"
    middle.write_text("base: ../study.yaml\n")
    assert problems_of(path, "cycle") == [
        f"{middle}: base: '../study.yaml' makes a cycle of base files "
        f"(study.yaml -> middle.yaml -> ../study.yaml)"]


def test_a_base_file_may_be_reached_twice_without_a_cycle(write):
    path = write(f"base: [base/{BASE.name}, base/{BASE.name}]\n" + two_trains(), base=False)
    assert len(study.load(path).scenarios) == 1


# --- the command line --------------------------------------------------------

def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): (p.read_bytes() if p.is_file() else None) for p in folder.rglob("*")}


def test_cli_validate_reports_problems_and_writes_nothing(write, tmp_path, capsys, monkeypatch):
    path = write(two_trains(extra_1=", departure_s: -1.0", extra_2=", squeeze_strat_V: 1750.0"))
    monkeypatch.chdir(tmp_path)  # anything written relative to the working folder lands here
    before = _snapshot(tmp_path)
    assert cli.main(["validate", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"{path}: trains[0].departure_s: ") and lines[0].endswith("(got -1.0)")
    assert lines[1] == f"{path}: trains[1].squeeze_strat_V: unknown key; did you mean 'squeeze_start_V'?"
    assert _snapshot(tmp_path) == before


def test_cli_validate_good_study(write, tmp_path, capsys, monkeypatch):
    path = write(two_trains() + "sweep:\n  grid:\n    trains[1].departure_s: [90.0, 65.0]\n")
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    assert cli.main(["validate", str(path)]) == 0
    captured = capsys.readouterr()
    assert captured.out == f"{path}: 2 scenario(s), all valid\n"
    assert captured.err == ""
    assert _snapshot(tmp_path) == before


def test_cli_simulate_stops_before_compute_on_a_bad_study(write, tmp_path, capsys, monkeypatch):
    path = write(two_trains(extra_2=", departure_s: -5.0"))
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    ran = []
    monkeypatch.setattr(cli, "simulate_scenario", lambda spec: ran.append(spec))
    assert cli.main(["simulate", str(path)]) == 2
    assert ran == []
    assert capsys.readouterr().err.startswith(f"{path}: trains[1].departure_s: ")
    assert _snapshot(tmp_path) == before


# --- stations, stops and services ---------------------------------------------

STATIONS = ("line:\n  stations: [{name: A, position_m: 0.0}, {name: B, position_m: 1200.0}, "
            "{name: C, position_m: 2180.0}]\n")


def one_stop(stop: str) -> str:
    return "trains:\n  - " + TRAIN_1 + ", stops: [" + stop + "]}\n"


@pytest.mark.parametrize("stop, expected", [
    ("{station: Bx, run_time_s: 60.0}", "stops[0].station: no such station 'Bx'; did you mean 'B'?"),
    ("{position_m: 2500.0, run_time_s: 60.0}", "stops[0]: at 2500.0 m, not between the previous stop"),
    ("{station: B, run_time_s: 130.0}", "run_time_s: section 1 from 1200.0 m to 2180.0 m has 0 s to run"),
    ("{station: B}", "give exactly one of run_time_s and arrival_s"),
    ("{station: B, position_m: 5.0, run_time_s: 60.0}", "give exactly one of station and position_m"),
    ("{station: B, run_time_s: 60.0, dwell_s: 0.05}", "stops[0].dwell_s: must be a multiple of numerics.time_step_s"),
])
def test_bad_stops_are_named(write, stop, expected):
    problems = problems_of(write(STATIONS + one_stop(stop)), "trains|stops")
    assert any(expected in p for p in problems), problems


SERVICE = ("services:\n  - {{name: up, stations: {stations}, first_departure_s: 0.0, headway_s: 120.0, count: 3, "
           "dwell_s: 20.0, section_run_times_s: {times}}}\n")


def test_a_service_generates_its_trains(write):
    loaded = study.load(write(STATIONS + "trains: []\n" + SERVICE.format(stations="[A, B, C]", times="[90.0, 80.0]")))
    trains = loaded.scenarios[0].resolved["trains"]
    assert [t["name"] for t in trains] == ["up_01", "up_02", "up_03"]
    assert [t["departure_s"] for t in trains] == [0.0, 120.0, 240.0]
    assert trains[0]["run_time_s"] == 90.0 + 20.0 + 80.0
    assert trains[0]["stops"] == [{"station": "B", "run_time_s": 90.0, "dwell_s": 20.0}]
    sections = [(t.name, t.section, t.departure_s, t.run_time_s) for t in loaded.scenarios[0].case.trains][:2]
    assert sections == [("up_01", 0, 0.0, 90.0), ("up_01", 1, 110.0, 80.0)]


@pytest.mark.parametrize("stations, times, expected", [
    ("[A, Bx, C]", "[90.0, 80.0]", "services[0].stations[1]: no such station 'Bx'; did you mean 'B'?"),
    ("[A, B, C]", "[90.0]", "services[0].section_run_times_s: needs one time per section, 2 for 3 stations"),
])
def test_bad_services_are_named(write, stations, times, expected):
    body = STATIONS + "trains: []\n" + SERVICE.format(stations=stations, times=times)
    problems = problems_of(write(body), "services")
    assert any(expected in p for p in problems), problems


def test_a_service_headway_is_sweepable(write):
    body = STATIONS + "trains: []\n" + SERVICE.format(stations="[A, C]", times="[170.0]")
    loaded = study.load(write(body + "sweep:\n  grid:\n    services[0].headway_s: [100.0, 200.0]\n"))
    assert [s.resolved["trains"][1]["departure_s"] for s in loaded.scenarios] == [100.0, 200.0]


# --- where files go, and numbers that are no numbers ------------------------

@pytest.mark.parametrize("name", ["../../zz_escape", "a/b", ".hidden", "", "white space", 7])
def test_a_study_name_must_be_plain(write, tmp_path, capsys, name):
    path = write(f"name: {name!r}\n" + two_trains())
    results = tmp_path / "results"
    assert cli.main(["run", str(path), "--smoke", "--results-dir", str(results)]) == 2
    assert "name: must be a plain name" in capsys.readouterr().err
    assert not results.exists() and not (tmp_path.parent / "zz_escape").exists()


@pytest.mark.parametrize("extra_1, where", [
    (", origin_m: .nan", "trains[0].origin_m"),
    (", departure_s: .inf", "trains[0].departure_s"),
    (", passenger_load_kg_per_car: -.inf", "trains[0].passenger_load_kg_per_car"),
])
def test_nan_and_inf_are_refused_where_they_are(write, tmp_path, capsys, extra_1, where):
    path = write(two_trains(extra_1=extra_1))
    assert cli.main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{where}: Input should be a finite number" in err, err
    assert "Traceback" not in err


def test_a_second_study_of_the_same_name_is_refused(write, tmp_path, capsys):
    results = tmp_path / "results"
    first = write("name: shared\n" + two_trains(), name="first.yaml")
    second = write("name: shared\n" + two_trains(extra_2=", departure_s: 60.0"), name="second.yaml")
    assert cli.main(["run", str(first), "--smoke", "--executor", "serial", "--results-dir", str(results)]) == 0
    before = sorted(p.name for p in (results / "shared_smoke" / "scenarios").iterdir())
    capsys.readouterr()
    assert cli.main(["run", str(second), "--smoke", "--executor", "serial", "--results-dir", str(results)]) == 2
    err = capsys.readouterr().err
    assert "'shared_smoke' is taken" in err and "first.yaml" in err
    assert sorted(p.name for p in (results / "shared_smoke" / "scenarios").iterdir()) == before


def test_a_schedule_shorter_than_the_minimum_running_time_is_refused_with_it(write):
    problems = problems_of(write(two_trains(extra_1=", run_time_s: 5.0")), "flat out")
    assert len(problems) == 1
    assert re.search(r"trains\[0\]: 2180 m from 0 m scheduled in 5 s; alone, flat out, on any supply "
                     r"it needs at least 1\d\d\.\d s", problems[0]), problems


def test_the_minimum_running_time_is_the_lines_own_though_a_process_checks_many(write):
    """study.schedule_too_short keeps each section's least time for the next
    scenario: a climb on the same section, or a coarser step, is its own run."""
    def least_s(prefix="", name="level.yaml"):
        problems = problems_of(write(prefix + two_trains(extra_1=", run_time_s: 5.0"), name=name), "flat out")
        return float(re.search(r"needs at least ([\d.]+) s", problems[0]).group(1))

    level = least_s()
    climb = least_s("line:\n  grade_permille: [{start_m: 0.0, value: 20.0}]\n", "climb.yaml")
    coarse = least_s("numerics:\n  time_step_s: 0.5\n", "coarse.yaml")
    assert climb > level + 1.0 and coarse != level
    assert least_s() == level


def test_a_grade_no_train_can_climb_is_refused(write):
    wall = "line:\n  grade_permille: [{start_m: 0.0, value: 0.0}, {start_m: 500.0, value: 300.0}]\n"
    problems = problems_of(write(wall + two_trains()), "flat out")
    assert any("trains[0]" in p and "if it gets there at all" in p for p in problems), problems


def test_a_horizon_beyond_any_memory_is_refused(write):
    problems = problems_of(write(two_trains(extra_2=", departure_s: 1.0e9")), "GiB")
    assert any("per run (limit 8)" in p for p in problems), problems


def test_train_names_must_be_unique(write):
    body = f"trains:\n  - {TRAIN_1}}}\n  - {TRAIN_1.replace('departure_s: 0.0', 'departure_s: 10.0')}}}\n"
    problems = problems_of(write(body), "unique")
    assert any("trains[1].name: 'train_1' is also trains[0]'s" in p for p in problems), problems


def test_a_sweep_of_too_many_scenarios_is_refused_before_it_is_built(write):
    body = two_trains() + "sweep:\n  grid:\n    trains[1].departure_s: {start: 0.0, stop: 130.0, step: 1.0e-6}\n"
    problems = problems_of(write(body), "more than a study's 10000 scenarios")
    assert any("range gives 130000001 values" in p for p in problems), problems
    body = two_trains() + ("sweep:\n  grid:\n    trains[1].departure_s: {start: 0.0, stop: 130.0, step: 0.1}\n"
                           "    trains[0].departure_s: {start: 0.0, stop: 10.0, step: 0.1}\n")
    assert any("sweep: 131401 scenarios" in p for p in problems_of(write(body), "split it"))


def test_a_base_that_is_a_directory_is_refused(write, tmp_path):
    problems = problems_of(write("base: .\n" + two_trains(), base=False), "base: is not a file: '.'")
    assert len(problems) == 1, problems


def test_a_service_of_absurd_count_is_refused(write):
    body = STATIONS + "trains: []\n" + SERVICE.format(stations="[A, C]", times="[170.0]").replace(
        "count: 3", "count: 1000000000000")
    assert any("services[0].count: Input should be less than or equal to 1000" in p
               for p in problems_of(write(body), "services"))
