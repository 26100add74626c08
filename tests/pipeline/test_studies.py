"""Every study under studies/ loads and validates (no compute)."""
from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.study import json_schema
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
STUDIES = sorted((ROOT / "studies").glob("*.yaml"))


def test_studies_are_found():
    # Guards the parametrized test below: an empty glob would only skip it.
    assert ROOT / "studies" / "paper_cases.yaml" in STUDIES


@pytest.mark.parametrize("path", STUDIES, ids=[p.stem for p in STUDIES])
def test_study_loads_and_validates(path):
    loaded = study.load(path)
    assert loaded.source == str(path)
    assert len(loaded.scenarios) >= 1
    ids = [spec.scenario_id for spec in loaded.scenarios]
    assert len(set(ids)) == len(ids), "two scenarios of one study resolve to the same config"
    for spec in loaded.scenarios:
        assert study.case_of(spec).trains


def test_paper_cases_merge_base_and_train_defaults():
    loaded = study.load(ROOT / "studies" / "paper_cases.yaml")
    assert loaded.name == "paper_cases"
    methods = ("algorithm3", "exact_cg", "lbfgsb")
    departures = [t for t in (90.0, 65.0, 40.0) for _ in methods]
    assert [spec.parameters for spec in loaded.scenarios] == [
        {"trains[1].departure_s": t, "optimizer.method": m} for t in (90.0, 65.0, 40.0) for m in methods]
    for spec, departure_s in zip(loaded.scenarios, departures):
        first, second = spec.resolved["trains"]
        assert (first["departure_s"], second["departure_s"]) == (0.0, departure_s)
        # train_defaults from the base file sit under every train; the study's own keys win
        assert first["run_time_s"] == second["run_time_s"] == 130.0
        assert (first["origin_m"], second["origin_m"]) == (0.0, 2180.0)
        assert spec.resolved["feeding"]["substations"][0]["emf_V"] == 1500.0
        assert "train_defaults" not in spec.resolved and "base" not in spec.resolved


def test_own_keys_win_over_base_and_train_defaults(tmp_path):
    (tmp_path / "base").mkdir()
    base = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"
    (tmp_path / "base" / "ko.yaml").write_text(base.read_text())
    path = tmp_path / "override.yaml"
    path.write_text(
        "base: base/ko.yaml\n"
        "numerics: {time_step_s: 0.5}\n"
        "train_defaults: {squeeze_end_V: 1900.0}\n"
        "trains:\n"
        "  - {name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0, squeeze_start_V: 1700.0}\n")
    (spec,) = study.load(path).scenarios
    (train,) = spec.resolved["trains"]
    assert (train["squeeze_start_V"], train["squeeze_end_V"]) == (1700.0, 1900.0)
    assert train["eta_motoring"] == 0.856                      # from the base's train_defaults
    assert spec.resolved["numerics"] == {"time_step_s": 0.5}
    assert spec.resolved["line"]["speed_limit_kmh"] == [{"start_m": 0.0, "value": 100.0}]


def test_schema_json_is_in_sync_with_the_schema():
    """studies/schema.json is generated: `python -m pipeline schema > studies/schema.json`."""
    import json

    generated = json.dumps(json_schema.study_json_schema(), indent=2, sort_keys=True) + "\n"
    assert (ROOT / "studies" / "schema.json").read_text() == generated
    schema = json.loads(generated)
    assert schema["$defs"]["Train"]["additionalProperties"] is False
    assert "squeeze_start_V" in schema["$defs"]["Train"]["properties"]


def test_smoke_form_keeps_two_trains_per_timetable_pattern_and_the_explicit_ones():
    full = study.load(ROOT / "studies" / "headway_sweep.yaml")
    smoke = study.load(ROOT / "studies" / "headway_sweep.yaml", smoke=True)
    assert [len(s.resolved["trains"]) for s in full.scenarios] == [30, 24, 20, 18, 16]
    assert [len(s.resolved["trains"]) for s in smoke.scenarios] == [2 * study.SMOKE_SERVICE_TRAINS] * 3
    paper = study.load(ROOT / "studies" / "paper_cases.yaml", smoke=True)
    assert all(len(s.resolved["trains"]) == 2 for s in paper.scenarios)
