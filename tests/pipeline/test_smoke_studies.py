"""Every shipped study, run end to end in its smoke form and reported.

Its own file, so that make test's two workers (one file each) share the load.
"""
import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline import cli
from pipeline.output.tables import SUMMARY
from pipeline.run import calibrate
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
STUDIES = sorted((ROOT / "studies").glob("*.yaml"))


@pytest.mark.parametrize("path", STUDIES, ids=[p.stem for p in STUDIES])
def test_every_study_runs_end_to_end_in_smoke_mode(path, tmp_path, capsys):
    assert cli.main(["run", str(path), "--smoke", "--executor", "serial",
                     "--results-dir", str(tmp_path)]) == 0
    assert cli.main(["report", str(path), "--smoke", "--results-dir", str(tmp_path)]) == 0
    folder = tmp_path / f"{path.stem}_smoke"
    assert (folder / "report.md").stat().st_size > 0
    if calibrate.is_calibration(path):
        fitted = pd.read_parquet(folder / "calibration.parquet")
        fits = fitted.groupby("fit", sort=False)["role"].apply(list).to_dict()
        cases = len(calibrate.read(path)[2].fit)
        assert fits.pop("all") == ["fitted"] * cases
        assert len(fits) == cases and all(roles == ["fitted"] * (cases - 1) + ["predicted"]
                                          for roles in fits.values())  # leave-one-out
        assert set(pd.read_parquet(folder / "sensitivity.parquet")["parameter"]) == {
            p.path for p in calibrate.read(path)[2].parameters}
        return
    summary = pd.read_parquet(folder / SUMMARY.file)
    assert len(summary) == min(study.SMOKE_SCENARIOS, len(study.load(path).scenarios))
    assert set(summary["status"]) <= {"converged", "stalled", "max_iterations"}
    free = study.load(path).scenarios[0].case.free_departures
    if free:  # the departures chosen reach the summary, the trains table and, beside the given ones, the sections
        trains = pd.read_parquet(folder / "trains.parquet")
        sections = pd.read_parquet(folder / "sections.parquet")
        cases = {spec.scenario_id: spec.case for spec in study.load(path, smoke=True).scenarios}
        for row in summary.itertuples():
            chosen = json.loads(row.departures_s)
            assert set(chosen) == {f.train for f in free} and row.timetable_evaluations > 0
            expected = cases[row.scenario_id].with_timetable(chosen).departures_s  # followers moved too
            ran = trains[trains["scenario_id"] == row.scenario_id].groupby("train")["departure_s"].first()
            assert ran.to_dict() == expected
            first = sections[(sections["scenario_id"] == row.scenario_id) & (sections["section"] == 0)]
            assert dict(zip(first["train"], first["departure_s"])) == expected
            assert dict(zip(first["train"], first["timetabled_departure_s"])) == cases[row.scenario_id].departures_s
    given = study.load(path).scenarios[0].case
    # The dwells and running times chosen reach the summary and the sections, inside their ranges.
    for frees, column, kept in ((given.free_dwells, "dwells_s", "dwell_s"),
                                (given.free_run_times, "run_times_s", "run_time_s")):
        if not frees:
            continue
        sections = pd.read_parquet(folder / "sections.parquet").set_index(["scenario_id", "train", "section"])
        for row in summary.itertuples():
            chosen = json.loads(getattr(row, column))
            assert set(chosen) == {f.name for f in frees} and row.timetable_evaluations > 0
            for f in frees:
                assert f.min_s <= chosen[f.name] <= f.max_s
                assert sections.loc[(row.scenario_id, f.train, f.stop), kept] == chosen[f.name]
    assert (folder / "report.md").stat().st_size > 0
    assert list((folder / "figures").glob("*.png"))
