"""TTOBench journeys as trains with stops and passing points, and passing
points held by the optimiser."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline import config, optimize
from pipeline.importers import ttobench
from pipeline.model import baseline, passing
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
JOURNEY = ROOT / "data" / "ttobench" / "journeys" / "CH_StGallen_Wil_Journey_01.json"
BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"


def test_the_library_journey_converts():
    journey = ttobench.journey_to_train(JOURNEY)
    assert journey.track_id == "CH_StGallen_Wil"
    # Arrive at 15 km as late as allowed (680 s), leave as early (800 s); arrive at the end by 1450 s.
    assert journey.train == {
        "name": "CH_StGallen_Wil_Journey_01", "origin_m": 0.0, "destination_m": 29556.1, "departure_s": 0.0,
        "run_time_s": 1450.0, "stops": [{"position_m": 15000.0, "arrival_s": 680.0, "dwell_s": 120.0}],
        "passing_points": [
            {"position_m": 12500.0, "earliest_s": 480.0, "latest_s": 540.0, "min_speed_kmh": 10.0},
            {"position_m": 20000.0, "earliest_s": 1200.0, "latest_s": 1250.0}]}


def _journey(tmp_path: Path, values: list, units: dict | None = None) -> Path:
    units = units or {"position": "m", "lower time constraint": "s", "upper time constraint": "s",
                      "lower speed constraint": "km/h", "upper speed constraint": "km/h"}
    data = {"metadata": {"id": "T_01", "associated track": "T", "library version": "TTOBench v1.5"},
            "timing points": {"units": units, "values": values}}
    path = tmp_path / "journey.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("values, match", [
    ([[0, 0, 0, 0, 0]], r"timing points.values: must hold at least two timing points"),
    ([[0, 0, 0, 0, 0], [500, 10, 20, None, None], [400, 90, 100, 0, 0]],
     r"timing points.values\[2\]: positions must not decrease"),
    ([[0, 0, 0, 0, 0], [500, 10, 20, None, None], [500, 90, 100, None, None], [900, 200, 210, 0, 0]],
     r"positions must not decrease, and only a station's two stopping points may share one"),
    ([[0, 0, 0, 0, 0], [900, 200, 210, 5, None]], r"the first and last timing points must be stopping points"),
    ([[0, 0, 0, 0, 0], [500, None, None, 0, 0], [900, 200, 210, 0, 0]],
     r"timing points.values\[1\]: a stopping point needs a time constraint"),
    ([[0, 0, 0, 0, 0], [500, 30, 20, None, None], [900, 200, 210, 0, 0]],
     r"its upper time constraint is below its lower one"),
    ([[0, 0, 0, 0, 0], [500, "soon", 20, None, None], [900, 200, 210, 0, 0]],
     r"timing points.values\[1\]\[1\]: must be a finite number \(got 'soon'\)"),
])
def test_bad_journeys_are_refused_with_the_point(tmp_path, values, match):
    with pytest.raises(config.StudyError, match=match):
        ttobench.journey_to_train(_journey(tmp_path, values))


def test_journey_units_are_converted(tmp_path):
    units = {"position": "km", "lower time constraint": "min", "upper time constraint": "min",
             "lower speed constraint": "m/s", "upper speed constraint": "m/s"}
    train = ttobench.journey_to_train(_journey(tmp_path, [[0, 0, 0, 0, 0], [1.5, 1, 2, 10, None],
                                                          [3, 5, 6, 0, 0]], units)).train
    assert train["passing_points"] == [{"position_m": 1500.0, "earliest_s": 60.0, "latest_s": 120.0,
                                        "min_speed_kmh": 36.0}]
    assert (train["destination_m"], train["run_time_s"]) == (3000.0, 360.0)
    with pytest.raises(config.StudyError, match=r"timing points.units.position: unknown unit"):
        ttobench.journey_to_train(_journey(tmp_path, [[0, 0, 0, 0, 0], [3, 5, 6, 0, 0]], dict(units, position="mi")))


def test_the_library_journey_is_refused_where_its_track_cannot_keep_it(tmp_path):
    path = tmp_path / "journey.yaml"
    train = JOURNEY.parents[1] / "trains" / "CH_Stadler_KISS_SBB.json"
    path.write_text(f"base: {ROOT / 'studies' / 'base' / 'open_data_dc.yaml'}\n"
                    f"open_data: {{journey: {JOURNEY}, train: {train}}}\n"
                    "feeding: {substations: [{position_m: 0.0, emf_V: 1650.0, resistance_ohm: 0.02},"
                    " {position_m: 29556.1, emf_V: 1650.0, resistance_ohm: 0.02}]}\n")
    with pytest.raises(config.StudyError, match=r"trains\[0\].passing_points\[1\].earliest_s: 1200 s, but the "
                                                r"9556.1 m from 20000 m to the stop at 29556.1 m take at least "
                                                r"345.4 s at the speed limits, past its arrival at 1450 s"):
        study.load(path)


def test_the_shipped_journey_study_amends_the_window_by_the_train_name():
    (spec,) = study.load(ROOT / "studies" / "journey_stgallen_wil.yaml").scenarios
    (train,) = spec.resolved["trains"]
    assert train["name"] == "CH_StGallen_Wil_Journey_01" and train["stops"][0]["arrival_s"] == 680.0
    assert train["passing_points"][1] == {"position_m": 20000.0, "earliest_s": 1040.0, "latest_s": 1080.0}


# The paper's line, one train 0 -> 2180 m in 130 s; the baseline driver
# passes 1000 m at about 55 s.
HEAD = f"""base: {BASE}
numerics: {{time_step_s: 0.5}}
"""


def _case(tmp_path: Path, points: str, method: str = "lbfgsb"):
    path = tmp_path / "case.yaml"
    path.write_text(HEAD + f"optimizer: {{control_interval_s: 2.0, method: {method}}}\n"
                    f"trains: [{{name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0, "
                    f"passing_points: [{points}]}}]\n")
    return study.load(path).scenarios[0].case


def test_the_optimiser_holds_a_window_the_driver_misses(tmp_path):
    # It must hold back to pass 1000 m at 70-75 s, then make up the time;
    # the driver, who does not steer by it, passes some 8 s early.
    case = _case(tmp_path, "{position_m: 1000.0, earliest_s: 70.0, latest_s: 75.0}")
    bounds = passing.kernel_passing(case, 1e6)
    assert bounds.step.tolist() == [140, 150] and bounds.sense.tolist() == [1.0, -1.0]
    result = optimize.optimize(case)
    assert result.status == "converged", result.stop_reason
    assert passing.errors(case, baseline.tune(case).trajectory)[0] > 5.0
    time_error, _ = passing.errors(case, result.trajectory)
    assert time_error <= 0.5 / 10.0  # within half a metre at some 10 m/s
    distance = result.trajectory.distance_m[0]
    assert distance[140] <= 1000.0 + 0.5 and distance[150] >= 1000.0 - 0.5


def test_passing_errors_interpolate_the_passing_time_and_speed(tmp_path):
    case = _case(tmp_path, "{position_m: 1000.0, earliest_s: 40.0, latest_s: 45.0, max_speed_kmh: 30.0}")
    traj = case.empty_trajectory()
    # 20 m/s from 0 s: at 1000 m at 50 s, 5 s after its latest, 42 km/h over its 30.
    traj.distance_m[0, :] = np.minimum(20.0 * case.dt_s * np.arange(case.n_steps + 1), 2180.0)
    traj.speed_mps[0, :] = 20.0
    time_error, speed_error = passing.errors(case, traj)
    assert time_error == pytest.approx(5.0) and speed_error == pytest.approx(72.0 - 30.0)


@pytest.mark.parametrize("points, match", [
    ("{position_m: 2500.0, latest_s: 50.0}", r"passing_points\[0\].position_m: 2500.0 m is not strictly inside"),
    ("{position_m: 1000.0, earliest_s: 50.0, latest_s: 40.0}", r"latest_s must be >= earliest_s"),
    ("{position_m: 2000.0, latest_s: 60.0}", r"latest_s: 60 s, but from its departure at 0 s the 2000 m to "
                                             r"2000 m take at least 72.0 s at the speed limits"),
])
def test_bad_passing_points_are_refused(tmp_path, points, match):
    with pytest.raises(config.StudyError, match=match):
        _case(tmp_path, points)


def test_algorithm3_refuses_a_time_window(tmp_path):
    with pytest.raises(config.StudyError, match=r"passing_points: a time window needs an exact method"):
        _case(tmp_path, "{position_m: 1000.0, latest_s: 90.0}", method="algorithm3")
