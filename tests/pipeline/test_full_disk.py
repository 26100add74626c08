"""A full disk: a part, the study's tables, its summary or a figure that
cannot be written ends the run (or the report) with the file named, leaves
no half-written file, and the same command with room finishes the study.

The runs are real processes under a file-size limit (RLIMIT_FSIZE, with
SIGXFSZ ignored so that the write fails with EFBIG instead of killing the
process); the summary's case is ENOSPC put into the write itself, since the
summary is not the largest file of the study."""
import errno
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.output import io
from pipeline.output.tables import SUMMARY, TRAINS
from pipeline.run import runner
from pipeline.study import loading as study
from tests.pipeline.test_runner import ROOT, _run_command, assert_same_tables, small_study, tables

pytestmark = pytest.mark.skipif(not hasattr(resource, "RLIMIT_FSIZE"), reason="needs RLIMIT_FSIZE")


def _limited(limit_bytes: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return apply


def _run(command: list[str], limit_bytes: int | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300,
                          preexec_fn=_limited(limit_bytes) if limit_bytes else None)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    """The six-scenario study and its tables, run serially."""
    tmp = tmp_path_factory.mktemp("disk")
    path = small_study(tmp)
    loaded = study.load(path)
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, tmp / "serial", executor, progress=False)
    return path, loaded, tmp / "serial"


def _no_temporaries(folder: Path) -> None:
    assert not list(folder.rglob("*.tmp")), "a half-written file is left"


def _rerun_finishes(path: Path, results: Path, reference: Path, to_run: int) -> None:
    """The same command with room: it computes ``to_run`` scenarios and ends with the serial run's tables."""
    loaded = study.load(path)
    rerun = _run(_run_command(path, results))
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(loaded.scenarios)} scenario(s), {to_run} to run" in rerun.stderr
    assert_same_tables(tables(reference), tables(results / loaded.name))


def _part_sizes(folder: Path, loaded: study.Study) -> tuple[list[int], int]:
    """The trains table's size in each part, in study order, and the largest of every other file of the parts."""
    parts = [runner.scenario_dir(folder, s.scenario_id) for s in loaded.scenarios]
    trains = [(p / TRAINS.file).stat().st_size for p in parts]
    others = max(f.stat().st_size for p in parts for f in p.iterdir() if f.name != TRAINS.file)
    return trains, others


def test_a_part_that_does_not_fit_stops_the_run_and_a_rerun_with_room_finishes(serial_run, tmp_path):
    """The limit set just under the first part (in the order the serial run
    stores them) whose trains table is larger than every one before it:
    the parts before it are stored, it is not, and nothing half-written is
    left that a rerun would take as done."""
    path, loaded, reference = serial_run
    trains, others = _part_sizes(reference, loaded)
    first = next(k for k in range(1, len(trains)) if trains[k] > max(trains[:k]))
    limit = max(trains[:first])
    assert limit > others, "the limit must leave room for every other file of a part"
    results = tmp_path / "results"
    folder = results / loaded.name
    full = _run(_run_command(path, results), limit)
    failed = runner.scenario_dir(folder, loaded.scenarios[first].scenario_id)
    assert full.returncode == 75, full.stderr
    assert full.stderr.strip().splitlines()[-1] == (
        f"{failed / TRAINS.file}: cannot write (File too large); {first} of {len(loaded.scenarios)} scenario(s) "
        f"to run are stored under {folder}; run the same command again to go on")
    assert [runner.part_done(folder, s) for s in loaded.scenarios] == [True] * first + [False] * (len(trains) - first)
    assert not (failed / TRAINS.file).exists() and not (failed / SUMMARY.file).exists()
    _no_temporaries(folder)
    _rerun_finishes(path, results, reference, len(trains) - first)


def test_study_tables_that_do_not_fit_stop_the_run_with_every_part_stored(serial_run, tmp_path):
    """Room for every part but not for the study's trains table (the first
    the assembly writes): the run says so, and a rerun with room computes
    nothing and writes the tables."""
    path, loaded, reference = serial_run
    trains, others = _part_sizes(reference, loaded)
    limit = max(*trains, others) + 1
    assert (reference / TRAINS.file).stat().st_size > limit
    results = tmp_path / "results"
    folder = results / loaded.name
    full = _run(_run_command(path, results), limit)
    assert full.returncode == 75, full.stderr
    assert full.stderr.strip().splitlines()[-1] == (
        f"{folder / TRAINS.file}: cannot write (File too large); {len(trains)} of {len(trains)} scenario(s) "
        f"to run are stored under {folder}; run the same command again to go on")
    assert all(runner.part_done(folder, s) for s in loaded.scenarios)
    assert not (folder / TRAINS.file).exists() and not (folder / SUMMARY.file).exists()
    _no_temporaries(folder)
    _rerun_finishes(path, results, reference, 0)


def test_a_summary_the_disk_has_no_room_for_is_not_left_half_written(serial_run, tmp_path, monkeypatch):
    """ENOSPC half-way through the study's summary: the run stops naming
    it, no summary (whole or half) is left, and a rerun with room writes it."""
    path, loaded, reference = serial_run
    folder = tmp_path / "out"
    atomic_write = io.atomic_write

    def full_disk(path, write):
        if Path(path) != folder / SUMMARY.file:
            return atomic_write(path, write)

        def half(temporary):
            write(temporary)
            Path(temporary).write_bytes(Path(temporary).read_bytes()[:1000])
            raise OSError(errno.ENOSPC, "Error writing bytes to file. Detail: [errno 28] No space left on device")
        return atomic_write(path, half)

    monkeypatch.setattr(io, "atomic_write", full_disk)
    with runner.make_executor("serial", 1) as executor, pytest.raises(runner.Stopped) as stopped:
        runner.run_study(loaded, folder, executor, progress=False)
    assert str(stopped.value) == (
        f"{folder / SUMMARY.file}: cannot write (No space left on device); {len(loaded.scenarios)} of "
        f"{len(loaded.scenarios)} scenario(s) to run are stored under {folder}; run the same command again to go on")
    assert not (folder / SUMMARY.file).exists()
    _no_temporaries(folder)
    monkeypatch.setattr(io, "atomic_write", atomic_write)
    with runner.make_executor("serial", 1) as executor:
        runner.run_study(loaded, folder, executor, progress=False)
    assert_same_tables(tables(reference), tables(folder))


def test_a_figure_that_does_not_fit_stops_the_report_and_a_rerun_writes_it(serial_run, tmp_path):
    """A file-size limit under every figure's size: the report ends (exit 75)
    naming the figure, leaves neither it nor report.md nor a temporary file,
    and the same command with room writes the whole report."""
    path, loaded, reference = serial_run
    results = tmp_path / "results"
    folder = results / loaded.name
    assert _run(_run_command(path, results)).returncode == 0
    report = [sys.executable, "-m", "pipeline", "report", str(path), "--results-dir", str(results)]
    full = _run(report, 2000)
    assert full.returncode == 75, full.stderr
    message = full.stderr.strip().splitlines()[-1]
    figure = Path(message.split(": cannot write", 1)[0])
    assert figure.parent == folder / "figures" and figure.suffix == ".png", message
    assert message == (f"{figure}: cannot write (File too large); nothing half-written is left: run the same "
                       f"command again once it can be written")
    assert not figure.exists() and not (folder / "report.md").exists()
    _no_temporaries(folder)
    rerun = _run(report)
    assert rerun.returncode == 0, rerun.stderr
    assert figure.stat().st_size > 2000 and (folder / "report.md").exists()
