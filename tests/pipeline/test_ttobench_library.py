"""The whole TTOBench library (data/ttobench): every track and train imports,
and every (track, train) pair validates as a study."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline import config
from pipeline.importers import ttobench
from pipeline.study import loading as study
from pipeline.tools import open_data_library

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data" / "ttobench"
TRACKS = sorted((DATA / "tracks").glob("*.json"))
TRAINS = sorted((DATA / "trains").glob("*.json"))
JOURNEYS = sorted((DATA / "journeys").glob("*.json"))


def test_the_library_is_all_there():
    # nuorail/ttobench at 419fc08: 16 tracks, 4 trains, 1 journey, each in the provenance table.
    assert (len(TRACKS), len(TRAINS), len(JOURNEYS)) == (16, 4, 1)
    provenance = (DATA / "README.md").read_text()
    for path in (*TRACKS, *TRAINS, *JOURNEYS):
        assert f"`{path.parent.name}/{path.name}`" in provenance
    assert {p.stem for p in TRACKS} == set(open_data_library.TRAIN_FOR_TRACK)


@pytest.mark.parametrize("path", TRACKS, ids=lambda p: p.stem)
def test_every_track_imports(path):
    track = ttobench.track_to_line(path)
    line = config.Line.model_validate(track.line)
    data = json.loads(path.read_text())
    assert line.stations[0].position_m == 0.0 and line.stations[-1].position_m <= track.length_m
    assert bool(line.curves) == ("curvatures" in data) or all(
        value[1] == value[2] == "infinity" for value in data["curvatures"]["values"])
    assert len(line.tunnels) == len(data.get("tunnels", {}).get("values", []))
    assert max(p.value for p in line.speed_limit_kmh) <= 200.0


@pytest.mark.parametrize("path", TRAINS, ids=lambda p: p.stem)
def test_every_train_imports_with_its_top_speed(path):
    train = ttobench.train_to_keys(path, base_voltage_V=1500.0)
    assert train.keys["max_speed_kmh"] == train.max_speed_kmh > 0
    assert train.keys["traction"]["model"] == train.keys["electric_brake"]["model"] == "power_limited"


def _pair_study(tmp_path: Path, track: Path, train: Path) -> Path:
    """One train each way over the whole track, no stops, schedules generous
    enough for any train of the library: three times the track at the lower
    of its top limit and the train's top speed, plus ten minutes."""
    line = ttobench.track_to_line(track)
    top_kmh = min(max(p["value"] for p in line.line["speed_limit_kmh"]),
                  ttobench.train_to_keys(train, base_voltage_V=1500.0).max_speed_kmh)
    run = 2.0 * round((3.0 * line.length_m / (top_kmh / 3.6) + 600.0) / 2.0)
    end = line.line["stations"][-1]["position_m"]
    body = {
        "base": str(ROOT / "studies" / "base" / "open_data_dc.yaml"),
        "open_data": {"track": str(track), "train": str(train)},
        "feeding": {"substations": open_data_library.substations(line.length_m, 1650.0, 0.02)},
        "numerics": {"time_step_s": 0.5},
        "trains": [{"name": "up", "origin_m": 0.0, "destination_m": end, "departure_s": 0.0, "run_time_s": run},
                   {"name": "down", "origin_m": end, "destination_m": 0.0, "departure_s": 0.0, "run_time_s": run}],
    }
    path = tmp_path / "pair.yaml"
    path.write_text(json.dumps(body))  # JSON is YAML
    return path


@pytest.mark.parametrize("train", TRAINS, ids=lambda p: p.stem)
@pytest.mark.parametrize("track", TRACKS, ids=lambda p: p.stem)
def test_every_pair_validates(tmp_path, track, train):
    loaded = study.load(_pair_study(tmp_path, track, train))
    (spec,) = loaded.scenarios
    top = min(spec.case.speed_limit_mps.max(), spec.case.trains[0].max_speed_mps)
    # The tables reach the top speed at the lowest voltage (1500 / 1000 V), and twice that.
    assert spec.case.trains[0].traction_speed_mps[-1] >= 2.0 * top * 1.5


def test_the_committed_library_study_is_what_its_generator_writes():
    committed = study.read_study(ROOT / "studies" / "open_data_library.yaml")
    generated = open_data_library.build()
    for key in ("open_data", "feeding", "trains", "numerics", "optimizer", "sweep"):
        assert committed[key] == generated[key], key
