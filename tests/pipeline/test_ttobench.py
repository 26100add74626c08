"""TTOBench files (data/ttobench) converted to study keys, and open_data in study files."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline import config
from pipeline.importers import ttobench
from pipeline.model import case as model
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data" / "ttobench"
TRACK = DATA / "tracks" / "CN_Songjiazhuang_Yizhuang.json"
TRAIN = DATA / "trains" / "CN_Beijing_Subway.json"
HAS_STATIONS = "stations" in config.Line.model_fields
ROUTE = {"name": "b1", "origin_m": 0.0, "destination_m": 2631.0, "departure_s": 0.0, "run_time_s": 180.0}


def _without_stations(line: dict) -> dict:
    """``line`` as the schema takes it: Line.stations is being added in parallel."""
    return line if HAS_STATIONS else {k: v for k, v in line.items() if k != "stations"}


def test_yizhuang_track_converts():
    track = ttobench.track_to_line(TRACK)
    assert track.length_m == pytest.approx(22728.0)
    assert track.voltage_V is None  # TTOBench gives none
    stations = track.line["stations"]
    assert [s["name"] for s in stations] == [f"S{k}" for k in range(1, 15)]
    positions = [s["position_m"] for s in stations]
    assert positions[0] == 0.0 and positions[-1] == track.length_m
    assert positions[1:4] == [2631.0, 3906.0, 6272.0]
    assert all(b > a for a, b in zip(positions, positions[1:]))
    grades = [p["value"] for p in track.line["grade_permille"]]
    assert len(grades) == 56
    assert (min(grades), max(grades)) == (-24.0, 24.0)  # permil in the file, kept as permille
    # uphill positive in the direction of increasing position, as ours
    assert track.line["grade_permille"][2] == {"start_m": 470.0, "value": 10.4}
    limits = [p["value"] for p in track.line["speed_limit_kmh"]]
    assert len(limits) == 34 and min(limits) == 50.0 and max(limits) == 84.0
    assert all(v > 0 for v in limits)
    for name in ("grade_permille", "speed_limit_kmh"):
        starts = [p["start_m"] for p in track.line[name]]
        assert starts[0] == 0.0 and all(b > a for a, b in zip(starts, starts[1:])) and starts[-1] < 22728.0
    config.Line.model_validate(_without_stations(track.line))


def test_beijing_train_converts_and_validates():
    train = ttobench.train_to_keys(TRAIN, base_voltage_V=750.0)
    keys = train.keys
    assert keys["cars"] == [{"count": 1, "empty_mass_kg": 278000.0, "rotary_allowance": 0.0, "motored": True}]
    assert keys["passenger_load_kg_per_car"] == 0.0
    # no max deceleration in the file: (260 kN regenerative + 0 kN pneumatic) / 278 t
    assert keys["max_decel_kmh_per_s"] == pytest.approx(260e3 / 278e3 * 3.6)
    assert keys["running_resistance"] == pytest.approx(
        {"model": "davis", "a_N": 3947.6, "b_N_per_mps": 0.0, "c_N_per_mps2": 0.0022294e3 * 3.6**2})
    assert (keys["eta_motoring"], keys["eta_braking"]) == (0.7, 0.8)
    assert (keys["base_voltage_V"], keys["squeeze_start_V"], keys["squeeze_end_V"]) == (750.0, 862.5, 937.5)
    assert train.max_speed_kmh == 80.0
    assert keys["max_speed_kmh"] == 80.0  # the driver and the optimiser hold it
    assert "max_accel_kmh_per_s" not in keys and "tunnel_resistance" not in keys  # not in the file
    assert keys["traction"] == {"model": "power_limited", "max_force_N": 310e3, "max_power_W": 3100e3}
    assert keys["electric_brake"] == {"model": "power_limited", "max_force_N": 260e3, "max_power_W": 4333e3}
    validated = config.Train.model_validate({**keys, **ROUTE})
    assert validated.traction.model == "power_limited" and validated.running_resistance.model == "davis"
    # Tabulated as far as the run needs: min(F, P / v) at its knots, the corner one of them.
    trained = model.train_model(validated, top_speed_mps=200.0, where="trains[0]")
    speed, force = trained.traction_speed_mps, trained.traction_force_N
    assert speed[-1] >= 200.0 and force[0] == 310e3
    np.testing.assert_allclose(force, np.minimum(310e3, 3100e3 / np.maximum(speed, 1e-9)), rtol=1e-12)
    assert 10.0 in speed  # 3100 kW / 310 kN = 10 m/s
    assert trained.max_speed_mps == pytest.approx(80.0 / 3.6)


def test_train_voltage_needs_a_source():
    with pytest.raises(config.StudyError, match=r"CN_Beijing_Subway\.json: voltage: no base voltage"):
        ttobench.train_to_keys(TRAIN)
    assert ttobench.train_to_keys(TRAIN, fallback_voltage_V=1500.0).keys["squeeze_end_V"] == 1875.0


def _write(tmp_path: Path, name: str, data: object) -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _track() -> dict:
    return json.loads(TRACK.read_text())


def _train() -> dict:
    return json.loads(TRAIN.read_text())


def _problems(call, path: Path) -> list[str]:
    with pytest.raises(config.StudyError) as caught:
        call(path)
    assert all(p.startswith(f"{path}: ") for p in caught.value.problems), caught.value.problems
    return caught.value.problems


def test_missing_track_key(tmp_path):
    data = _track()
    del data["speed limits"]
    path = _write(tmp_path, "t.json", data)
    assert _problems(ttobench.track_to_line, path) == [f"{path}: speed limits: missing key"]


def test_missing_train_keys_are_all_reported(tmp_path):
    data = _train()
    del data["mass"], data["rolling resistance r2"]["unit"]
    path = _write(tmp_path, "b.json", data)
    assert _problems(lambda p: ttobench.train_to_keys(p, 750.0), path) == [
        f"{path}: mass: missing key", f"{path}: rolling resistance r2.unit: missing key"]


def test_bad_json(tmp_path):
    path = _write(tmp_path, "t.json", '{"stops": [0.0, ')
    (problem,) = _problems(ttobench.track_to_line, path)
    assert problem.startswith(f"{path}: not valid JSON")


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.json"
    assert _problems(ttobench.track_to_line, path) == [f"{path}: no such TTOBench file"]


def test_decreasing_positions(tmp_path):
    data = _track()
    values = data["gradients"]["values"]
    values[3][0], values[4][0] = values[4][0], values[3][0]
    path = _write(tmp_path, "t.json", data)
    assert _problems(ttobench.track_to_line, path) == [
        f"{path}: gradients.values[4]: positions must increase (got 970.0 m after 1370.0 m)"]


def test_wrong_types_and_non_positive_limits(tmp_path):
    data = _track()
    data["stops"]["values"][2] = "3906"
    data["speed limits"]["values"][1][1] = 0
    data["gradients"]["units"]["slope"] = "degrees"
    path = _write(tmp_path, "t.json", data)
    assert _problems(ttobench.track_to_line, path) == [
        f"{path}: stops.values[2]: must be a finite number (got '3906')",
        f"{path}: gradients.units.slope: unknown unit; allowed: permil, permille, %, - (got 'degrees')"]
    data = _track()
    data["speed limits"]["values"][1][1] = 0
    path = _write(tmp_path, "t.json", data)
    assert _problems(ttobench.track_to_line, path) == [f"{path}: speed limits.values[1][1]: must be > 0 (got 0.0)"]
    data = _train()
    data["max traction force"]["value"] = -310.0
    data["efficiency traction"]["value"] = 0.7  # a share with unit %, as TTOBench's FLIRT file has it
    path = _write(tmp_path, "b.json", data)
    assert _problems(lambda p: ttobench.train_to_keys(p, 750.0), path) == [
        f"{path}: max traction force.value: must be > 0 (got -310.0)",
        f"{path}: efficiency traction.value: at most 1 %: a share written with unit '%'? Use unit '-' (got 0.7)"]


def test_named_timing_points_and_other_units(tmp_path):
    # later TTOBench: named timing points, a length; km and m/s allowed
    data = {"metadata": {"id": "x", "library version": "TTOBench v1.6"},
            "length": {"unit": "km", "value": 3.0},
            "timing points": {"units": {"position": "km"},
                              "values": [{"position": 0.0, "name": "A"}, {"position": 2.5, "name": "B"}]},
            "speed limits": {"units": {"position": "km", "velocity": "m/s"}, "values": [[0.0, 20.0], [1.2, 25.0]]}}
    track = ttobench.track_to_line(_write(tmp_path, "x.json", data))
    assert track.length_m == 3000.0
    assert track.line == {"grade_permille": [{"start_m": 0.0, "value": 0.0}],
                          "speed_limit_kmh": [{"start_m": 0.0, "value": 72.0}, {"start_m": 1200.0, "value": 90.0}],
                          "stations": [{"name": "A", "position_m": 0.0}, {"name": "B", "position_m": 2500.0}]}


def _open_data_study(tmp_path: Path, extra: str = "") -> Path:
    shutil.copytree(DATA, tmp_path / "open")
    path = tmp_path / "yizhuang.yaml"
    path.write_text(
        "open_data:\n"
        "  track: open/tracks/CN_Songjiazhuang_Yizhuang.json\n"
        "  train: open/trains/CN_Beijing_Subway.json\n"
        "feeding:\n"
        "  line_resistance_ohm_per_m: 4.0e-5\n"
        "  min_voltage_V: 500.0\n"
        "  substations: [{position_m: 0.0, emf_V: 825.0, resistance_ohm: 0.02},\n"
        "                {position_m: 2631.0, emf_V: 825.0, resistance_ohm: 0.02}]\n"
        "train_defaults: {base_voltage_V: 750.0, run_time_s: 180.0, squeeze_end_V: 950.0}\n"
        "trains:\n"
        "  - {name: b1, origin_m: 0.0, destination_m: 2631.0, departure_s: 0.0}\n" + extra)
    return path


def test_open_data_study_reads_and_validates(tmp_path):
    raw = study.read_study(_open_data_study(tmp_path))
    assert "open_data" not in raw
    assert raw["line"] == ttobench.track_to_line(TRACK).line
    defaults = raw["train_defaults"]
    # the study's own keys win; squeeze_start_V follows the study's base voltage
    assert (defaults["base_voltage_V"], defaults["squeeze_start_V"], defaults["squeeze_end_V"]) == (
        750.0, 862.5, 950.0)
    assert defaults["run_time_s"] == 180.0 and defaults["cars"][0]["empty_mass_kg"] == 278000.0
    resolved = config.apply_train_defaults({**raw, "line": _without_stations(raw["line"])})
    scenario = config.validate_scenario(resolved)
    case = model.case_model(scenario)  # the force tables reach far enough
    assert case.trains[0].mass_kg == 278000.0


def test_study_line_keys_win(tmp_path):
    raw = study.read_study(_open_data_study(tmp_path, "line: {speed_limit_kmh: [{start_m: 0.0, value: 70.0}]}\n"))
    assert raw["line"]["speed_limit_kmh"] == [{"start_m": 0.0, "value": 70.0}]
    assert len(raw["line"]["grade_permille"]) == 56


def test_bad_open_data_block(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("open_data: {trak: x.json}\n")
    with pytest.raises(config.StudyError,
                       match=r"s\.yaml: open_data: must be a mapping of track, train and/or journey"):
        study.read_study(path)
    path.write_text("open_data: {track: missing.json}\n")
    with pytest.raises(config.StudyError, match=r"open_data.track: no such file: .missing\.json."):
        study.read_study(path)


@pytest.mark.skipif(not HAS_STATIONS, reason="config.Line has no stations yet (being added in parallel)")
def test_open_data_study_loads(tmp_path):
    (spec,) = study.load(_open_data_study(tmp_path)).scenarios
    assert spec.resolved["line"]["stations"][1] == {"name": "S2", "position_m": 2631.0}
