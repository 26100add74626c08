"""The runner: tables, provenance, executors, failures as rows, resuming."""
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline import cli
from pipeline.output import io
from pipeline.output.tables import STEP_TABLES, SUBSTATIONS, SUMMARY, TRAINS
from pipeline.run import retry, runner
from pipeline.study import loading as study
from pipeline.tools import runner_overhead

ROOT = Path(__file__).resolve().parents[2]

# A small real study: the paper's line on a coarse grid, six departures, a
# short optimiser budget (each scenario well under a second).
DEPARTURES = {"trains[1].departure_s": "[90.0, 80.0, 70.0, 60.0, 50.0, 40.0]"}


def small_study(tmp_path: Path) -> Path:
    path = tmp_path / "small.yaml"
    path.write_text(runner_overhead.small_study("small", DEPARTURES))
    return path


def tables(folder: Path) -> dict:
    """Every table of the study, whole, but for the wall-clock column, which no two runs share."""
    found = {table.file: pd.read_parquet(folder / table.file).drop(columns=["wall_s"], errors="ignore")
             for table in (SUMMARY, *STEP_TABLES) if table.exists(folder)}
    assert set(found) >= {SUMMARY.file, TRAINS.file, SUBSTATIONS.file}
    return found


def assert_same_tables(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for name in a:
        pd.testing.assert_frame_equal(a[name], b[name], check_exact=True)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serial")
    loaded = study.load(small_study(tmp))
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, tmp / "out", executor, progress=False)
    return tmp, loaded, tables(tmp / "out")


def test_tables_are_typed_and_carry_their_provenance(serial_run):
    tmp, loaded, result = serial_run
    summary, trains = result[SUMMARY.file], result[TRAINS.file]
    assert list(summary["scenario_id"]) == [s.scenario_id for s in loaded.scenarios]
    assert list(summary.columns) == ["scenario_id", "trains[1].departure_s",
                                     *[c for c in SUMMARY.columns if c not in ("scenario_id", "wall_s")]]
    assert summary["energy_MJ"].dtype == "float64" and summary["iterations"].dtype == "Int64"
    assert summary["trains[1].departure_s"].tolist() == [90.0, 80.0, 70.0, 60.0, 50.0, 40.0]
    assert list(trains.columns) == list(TRAINS.columns)
    assert trains["speed_mps"].dtype == "float64" and pd.api.types.is_string_dtype(trains["train"])
    for table in (SUMMARY, TRAINS, SUBSTATIONS):
        record = io.read_record(tmp / "out" / table.file)
        assert record["scenario_ids"] == [s.scenario_id for s in loaded.scenarios]
        assert record["resolved"][loaded.scenarios[2].scenario_id] == json.loads(
            json.dumps(loaded.scenarios[2].resolved))
        assert record["git_revision"] and record["package_versions"]["numba"] != "not installed"
    # The same study read again gives the same ids.
    assert [s.scenario_id for s in study.load(small_study(tmp)).scenarios] == list(summary["scenario_id"])


@pytest.mark.parametrize("kind", ["processes", "dask"])
def test_processes_and_a_local_dask_cluster_give_the_serial_tables(serial_run, tmp_path, kind):
    _, loaded, expected = serial_run
    with runner.make_executor(kind, 2) as executor:
        runner.run_study(loaded, tmp_path / "out", executor, progress=False)
    assert_same_tables(expected, tables(tmp_path / "out"))


def test_a_rerun_computes_nothing_and_force_recomputes(serial_run):
    tmp, loaded, expected = serial_run
    marks = {p: p.stat().st_mtime_ns for p in (tmp / "out" / runner.PARTS).glob("*/summary.parquet")}
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, tmp / "out", executor, progress=False)
        assert {p: p.stat().st_mtime_ns for p in marks} == marks
        runner.run_study(loaded, tmp / "out", executor, force=True, progress=False)
    assert all(p.stat().st_mtime_ns > marks[p] for p in marks)
    assert_same_tables(expected, tables(tmp / "out"))


def test_a_failing_scenario_is_a_row_not_a_crash(tmp_path, monkeypatch):
    loaded = study.load(small_study(tmp_path))
    original = runner.optimize.optimize

    def broken(case, start=None, warm=None):
        if len(case.trains) > 1 and case.trains[1].departure_s == 70.0:  # warm_up runs one train
            raise RuntimeError("injected failure")
        return original(case, start=start, warm=warm)

    monkeypatch.setattr(runner.optimize, "optimize", broken)
    with runner.make_executor("serial", 1) as executor:
        summary = runner.run_study(loaded, tmp_path / "out", executor, progress=False)
    failed = summary[summary["status"] == "error"]
    assert failed["trains[1].departure_s"].tolist() == [70.0]
    assert "injected failure" in failed["message"].iloc[0]
    assert (summary["status"] != "error").sum() == len(loaded.scenarios) - 1
    trains = pd.read_parquet(tmp_path / "out" / TRAINS.file)
    assert failed["scenario_id"].iloc[0] not in set(trains["scenario_id"])


def test_a_non_finite_value_stops_the_scenario_with_its_step(tmp_path, monkeypatch):
    """A NaN anywhere in a run is an error row naming where it appeared, and
    no table of that scenario is written."""
    loaded = study.load(small_study(tmp_path))
    original = runner.optimize.optimize

    def poisoned(case, start=None, warm=None):
        result = original(case, start=start, warm=warm)
        result.trajectory.voltage_V[1, 37] = float("nan")
        return result

    monkeypatch.setattr(runner.optimize, "optimize", poisoned)
    row, frames = runner.run_scenario(loaded.scenarios[0])
    assert row["status"] == "error" and frames == {}
    assert row["message"] == f"non-finite voltage_V at step 37 (t = {37 * 0.5:g} s)"


@pytest.mark.parametrize("damage", ["truncated", "foreign", "trains truncated"])
def test_a_damaged_or_foreign_part_is_computed_again(serial_run, tmp_path, damage):
    """A part whose file is cut short or holds another scenario is reported
    and recomputed, and the study's tables come out as from a clean run."""
    tmp, loaded, expected = serial_run
    out = tmp_path / "out"
    shutil.copytree(tmp / "out", out)
    first, second = (runner.scenario_dir(out, s.scenario_id) for s in loaded.scenarios[:2])
    if damage == "truncated":
        data = (first / SUMMARY.file).read_bytes()
        (first / SUMMARY.file).write_bytes(data[: len(data) // 2])
    elif damage == "foreign":
        shutil.copy(second / SUMMARY.file, first / SUMMARY.file)
    else:
        (first / TRAINS.file).write_bytes(b"PAR1 not really")
    mark = (second / SUMMARY.file).stat().st_mtime_ns
    assert not runner.part_done(out, loaded.scenarios[0]) and runner.part_done(out, loaded.scenarios[1])
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, out, executor, progress=False)
    assert (second / SUMMARY.file).stat().st_mtime_ns == mark  # the sound part was kept
    assert_same_tables(expected, tables(out))


# --- interruption, concurrency, unwritable folders ------------------------------

def _run_command(path: Path, results: Path) -> list[str]:
    return [sys.executable, "-m", "pipeline", "run", str(path), "--executor", "serial",
            "--results-dir", str(results)]


def _wait_for_parts(parts: Path, count: int, process: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(list(parts.glob("*/summary.parquet"))) < count:
        assert process.poll() is None, "the run ended before the point of the test"
        assert time.monotonic() < deadline
        time.sleep(0.01)


def _sleep_within_a_scenario(parts: Path, stored: int, seconds: float) -> None:
    """Sleep ``seconds``, or less: until a part beyond ``stored`` lands, so
    a kill that follows falls within one scenario however fast they run (on
    a fast machine one took 0.15 s, and a fixed sleep let a run finish the
    study before its last kill)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and len(list(parts.glob("*/summary.parquet"))) <= stored:
        time.sleep(0.005)


def serial_24(tmp_path: Path) -> tuple[Path, study.Study, dict]:
    """The small study over 24 departures, loaded, and its tables from a serial run."""
    path = tmp_path / "small.yaml"
    path.write_text(runner_overhead.small_study("small", {"trains[1].departure_s":
                                                          "{start: 32.5, stop: 90.0, step: 2.5}"}))
    loaded = study.load(path)
    assert len(loaded.scenarios) == 24
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, tmp_path / "uninterrupted", executor, progress=False)
    return path, loaded, tables(tmp_path / "uninterrupted")


def test_sigkill_at_ten_random_points_then_a_rerun_gives_the_same_tables(tmp_path):
    """Ten runs in a row of a 24-scenario study, each killed (SIGKILL) at a
    random moment: three in start-up (imports, claim, lock, compiling), the
    others at a random time after their next scenario is stored, so within
    a scenario's compute or write. Each resumes what the last left; then a
    rerun. Its tables are those of a run never interrupted, and no
    half-written file is left."""
    path, loaded, expected = serial_24(tmp_path)
    folder = tmp_path / "results" / "small"
    rng = random.Random(2026)
    landed = []
    for kill in range(10):
        process = subprocess.Popen(_run_command(path, tmp_path / "results"), cwd=ROOT,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        stored = landed[-1] if landed else 0
        if kill % 3 == 0:
            _sleep_within_a_scenario(folder / runner.PARTS, stored, rng.uniform(0.0, 2.0))
        else:
            _wait_for_parts(folder / runner.PARTS, stored + 1, process)
            _sleep_within_a_scenario(folder / runner.PARTS, stored + 1, rng.uniform(0.0, 0.3))
        process.send_signal(signal.SIGKILL)
        process.wait()
        landed.append(len(list((folder / runner.PARTS).glob("*/summary.parquet"))))
    print(f"parts stored at each kill: {landed}")
    assert landed[-1] < len(loaded.scenarios), f"the kills must land mid-study (parts at each kill: {landed})"
    assert subprocess.run(_run_command(path, tmp_path / "results"), cwd=ROOT, capture_output=True).returncode == 0
    assert_same_tables(expected, tables(folder))
    assert not list(folder.rglob("*.tmp"))


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (not gone, not a zombie), from /proc."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _workers(pid: int) -> list[int]:
    """The live worker processes that ``pid`` spawned, from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            spawned = b"spawn_main" in (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue  # ended while read
        if parent == pid and spawned and _alive(int(stat.parent.name)):
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_killed_run_takes_its_worker_processes_with_it(tmp_path):
    """SIGKILL to a run on two worker processes as they start their first
    scenarios (some 15 s each, at the paper's dt): the workers end within
    seconds. They used to compute their scenarios for no one (found an hour
    after their run was killed)."""
    path = small_study(tmp_path)
    path.write_text(path.read_text().replace("time_step_s: 0.5", "time_step_s: 0.1").replace(
        "control_interval_s: 2.0, max_iterations: 40", "control_interval_s: 1.0, max_iterations: 2000"))
    command = _run_command(path, tmp_path / "results")
    command[command.index("serial")] = "processes"
    process = subprocess.Popen([*command, "--workers", "2"], cwd=ROOT,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120.0
    while len(workers := _workers(process.pid)) < 2:
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(1.0)  # into their start-up or first scenarios
    process.send_signal(signal.SIGKILL)
    process.wait()
    deadline = time.monotonic() + 5.0
    while any(_alive(pid) for pid in workers):
        assert time.monotonic() < deadline, "the workers outlived their run"
        time.sleep(0.1)


def test_sigint_stops_cleanly_with_the_finished_scenarios_stored(serial_run, tmp_path):
    _, loaded, expected = serial_run
    path = small_study(tmp_path)
    folder = tmp_path / "results" / "small"
    # SIGINT as at a terminal: make test run from a background job of a
    # non-interactive shell inherits it ignored, and the run then finished
    # every scenario and ended 0.
    process = subprocess.Popen(_run_command(path, tmp_path / "results"), cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for_parts(folder / runner.PARTS, 2, process)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    stored = [s for s in loaded.scenarios if runner.part_done(folder, s)]
    assert 2 <= len(stored) < len(loaded.scenarios)
    assert f"interrupted: {len(stored)} of {len(loaded.scenarios)} scenario(s) to run are stored" in err
    assert not (folder / SUMMARY.file).exists()
    assert subprocess.run(_run_command(path, tmp_path / "results"), cwd=ROOT, capture_output=True).returncode == 0
    assert_same_tables(expected, tables(folder))


def test_a_second_run_of_a_study_being_run_is_refused_and_nothing_is_lost(serial_run, tmp_path, capsys):
    """While one run holds a study's folder (here this test, as a run would:
    runner.exclusive), another run of it is refused before it touches a
    file; once the first is done, runs go on as usual."""
    tmp, loaded, expected = serial_run
    path = small_study(tmp_path)
    folder = tmp_path / "results" / "small"
    shutil.copytree(tmp / "out", folder)
    shutil.rmtree(runner.scenario_dir(folder, loaded.scenarios[-1].scenario_id))  # one still to run
    (folder / runner.OWNER).write_text(json.dumps({"study": "small", "source": str(path.resolve())}))
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != runner.LOCK}
    with runner.exclusive(folder):
        assert cli.main(["run", str(path), "--executor", "serial", "--results-dir", str(tmp_path / "results")]) == 2
        assert capsys.readouterr().err.strip() == (
            f"{folder}: another run of this study is writing it (pid {os.getpid()}); wait for it to end or stop it")
        assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != runner.LOCK} == before
    assert cli.main(["run", str(path), "--executor", "serial", "--results-dir", str(tmp_path / "results")]) == 0
    assert_same_tables(expected, tables(folder))


def test_a_results_folder_that_cannot_be_written_is_refused_before_compute(tmp_path, capsys, monkeypatch):
    path = small_study(tmp_path)
    (tmp_path / "not_a_folder").write_text("a file where the results folder should be\n")
    computed = []
    monkeypatch.setattr(runner, "warm_up", lambda specs: computed.append(specs))
    assert cli.main(["run", str(path), "--executor", "serial",
                     "--results-dir", str(tmp_path / "not_a_folder")]) == 2
    assert capsys.readouterr().err.startswith(f"{tmp_path / 'not_a_folder' / 'small'}: cannot write the results folder")
    assert computed == []


# A chain along the line resistance: one train, coarse controls, so that each
# run converges (only a converged optimum starts its neighbour) in a second or two.
WARM_SMALL = """\
name: warm_small
base: {base}
trains:
  - {{name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}}
numerics: {{time_step_s: 0.5}}
optimizer: {{method: lbfgsb, control_interval_s: 10.0}}
baseline_driver: {{speed_bisections: 14, tuning_passes: 1}}
sweep:
  grid:
    feeding.line_resistance_ohm_per_m: [4.0e-5, 3.0e-5, 2.0e-5, 1.0e-5]
  warm_start: feeding.line_resistance_ohm_per_m
"""
AXIS = "feeding.line_resistance_ohm_per_m"


@pytest.fixture(scope="module")
def warm_run(tmp_path_factory):
    """WARM_SMALL, each resistance started from the optimum at the one below
    it, run serially."""
    tmp = tmp_path_factory.mktemp("warm")
    path = tmp / "warm_small.yaml"
    path.write_text(WARM_SMALL.format(base=ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"))
    loaded = study.load(path)
    with runner.make_executor("serial", 1) as executor:
        summary = runner.run_study(loaded, tmp / "out", executor, progress=False)
    return tmp, loaded, summary


def test_a_warm_chain_starts_each_scenario_from_its_neighbour(warm_run):
    _, loaded, summary = warm_run
    ordered = summary.sort_values(AXIS)
    converged = (ordered["status"] == "converged").tolist()
    assert sum(converged[:-1]) >= 2, ordered[["status", "message"]]
    assert ordered["warm_start_from"].tolist() == [
        "", *[earlier if ok else "" for earlier, ok in zip(ordered["scenario_id"].iloc[:-1], converged[:-1])]]
    assert (summary["status"] != "error").all()
    assert loaded.chains == [list(ordered["scenario_id"])]


def test_a_warm_chain_gives_the_same_tables_on_processes_and_after_a_resume(warm_run):
    """Which optimum a scenario starts from depends on the study alone: two
    worker processes give the serial run's tables, and so does a rerun after
    the middle of the chain was lost (it starts from the stored optimum)."""
    tmp, loaded, _ = warm_run
    expected = tables(tmp / "out")
    with runner.make_executor("processes", 2) as executor:
        runner.run_study(loaded, tmp / "parallel", executor, progress=False)
    assert_same_tables(expected, tables(tmp / "parallel"))
    middle = [s for s in loaded.scenarios if s.parameters[AXIS] in (2.0e-5, 3.0e-5)]
    for spec in middle:
        shutil.rmtree(runner.scenario_dir(tmp / "out", spec.scenario_id))
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, tmp / "out", executor, progress=False)
    assert_same_tables(expected, tables(tmp / "out"))


def test_a_scenario_whose_first_run_stalled_is_run_again_from_its_other_neighbour_and_cold(warm_run, tmp_path):
    """pipeline.run.retry along a chain: a first run marked stalled (its stored
    summary edited, so that the chain's real optima are its neighbours') is
    run again from the converged neighbour it did not start from, and cold;
    the tables hold the lower of those runs, a rerun computes nothing, and
    --force starts over."""
    tmp, loaded, summary = warm_run
    ordered = summary.sort_values(AXIS).reset_index(drop=True)
    assert (ordered["status"] == "converged").all(), ordered[["status", "message"]]
    out = tmp_path / "out"
    shutil.copytree(tmp / "out", out)
    target, after = ordered["scenario_id"].iloc[1], ordered["scenario_id"].iloc[2]
    part = runner.scenario_dir(out, target)
    first = SUMMARY.read(part).assign(status="stalled", energy_MJ=lambda f: f["energy_MJ"] + 1.0)
    SUMMARY.write(first, part, io.read_record(part / SUMMARY.file))
    with runner.make_executor("serial", 1) as executor:
        again = runner.run_study(loaded, out, executor, progress=False).set_index("scenario_id")
    runs = {source: SUMMARY.read(runner.scenario_dir(out, target) / runner.retry_name(1, source)).iloc[0]
            for source in (after, retry.COLD)}
    kept = min(runs, key=lambda source: runs[source]["energy_MJ"])
    assert all(run["status"] == "converged" for run in runs.values())
    assert again.loc[target, "status"] == "converged"
    assert again.loc[target, "energy_MJ"] == runs[kept]["energy_MJ"]
    assert again.loc[target, "warm_start_from"] == (after if kept == after else "")
    source = f"from neighbour {after}" if kept == after else "cold"
    assert f"run again {source}: the first run was stalled" in again.loc[target, "message"]
    assert again.loc[target, "energy_MJ"] == pytest.approx(ordered["energy_MJ"].iloc[1], rel=1e-3)
    trains = pd.read_parquet(out / TRAINS.file)
    assert (trains["scenario_id"] == target).any()
    others = again.drop(index=target)
    pd.testing.assert_frame_equal(others.drop(columns="wall_s"),
                                  summary.set_index("scenario_id").loc[others.index].drop(columns="wall_s"))
    stored = [runner.scenario_dir(out, target) / runner.retry_name(1, source) / SUMMARY.file
              for source in (after, retry.COLD)]
    marks = [path.stat().st_mtime_ns for path in stored]
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, out, executor, progress=False)
    assert [path.stat().st_mtime_ns for path in stored] == marks
    with runner.make_executor("serial", 1) as executor:
        forced = runner.run_study(loaded, out, executor, force=True, progress=False)
    assert not any(path.exists() for path in stored)
    pd.testing.assert_frame_equal(forced.drop(columns="wall_s"), summary.drop(columns="wall_s"))
