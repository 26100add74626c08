"""A real Dask cluster: ``dask scheduler`` and two single-threaded ``dask
worker`` processes, each in a process group of its own, on loopback
ephemeral ports; a 24-scenario study runs on it through ``--scheduler``
while one worker is killed (SIGKILL), or the scheduler is."""
import contextlib
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from pipeline import cli
from pipeline.run import runner
from pipeline.study import loading as study
from tests.pipeline.test_runner import ROOT, _run_command, _wait_for_parts, assert_same_tables, serial_24, tables

pytestmark = pytest.mark.cluster

BIN = Path(sys.executable).parent
STARTUP_S = 90.0  # for the scheduler and its workers to be up, on a loaded 2-core machine


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]


def _kill(process: subprocess.Popen) -> None:
    """SIGKILL to a process and what it started (a worker's nanny and its worker process)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait()


def _wait_for(what: str, ready: callable, processes: list[subprocess.Popen]) -> None:
    deadline = time.monotonic() + STARTUP_S
    while not ready():
        assert all(p.poll() is None for p in processes), f"a cluster process ended before {what}"
        assert time.monotonic() < deadline, f"no {what} after {STARTUP_S:g} s"
        time.sleep(0.1)


@contextlib.contextmanager
def dask_cluster(folder: Path, workers: int = 2) -> Iterator[Cluster]:
    """A scheduler and ``workers`` single-threaded worker processes, as
    ``docs/howto/dask.md`` starts them; every process group killed at the end."""
    folder.mkdir(parents=True, exist_ok=True)
    address_file = folder / "scheduler.json"
    loopback = ["--dashboard-address", "127.0.0.1:0"]
    started: list[subprocess.Popen] = []

    def start(command: list[str], log: Path) -> subprocess.Popen:
        with open(log, "w") as out:
            started.append(subprocess.Popen(command, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
                                            start_new_session=True))
        return started[-1]

    try:
        scheduler = start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", *loopback,
                           "--scheduler-file", str(address_file)], folder / "scheduler.log")
        _wait_for("scheduler file", address_file.exists, started)
        _wait_for("scheduler address", lambda: address_file.stat().st_size > 0, started)
        address = json.loads(address_file.read_text())["address"]
        logs = [folder / f"worker{i}.log" for i in range(workers)]
        pool = [start([str(BIN / "dask"), "worker", address, "--host", "127.0.0.1", "--nworkers", "1",
                       "--nthreads", "1", *loopback, "--death-timeout", "60"], log) for log in logs]
        _wait_for("registered workers", lambda: all("Registered to:" in log.read_text() for log in logs), started)
        yield Cluster(address, scheduler, pool)
    finally:
        for process in started:
            _kill(process)


def _cluster_run(path: Path, results: Path, address: str) -> list[str]:
    command = _run_command(path, results)
    command[command.index("serial")] = "dask"
    return [*command, "--scheduler", address]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The 24-scenario study of the SIGKILL test, and its tables from a serial run."""
    return serial_24(tmp_path_factory.mktemp("cluster"))


def _run_and_kill(path: Path, results: Path, address: str, victim: subprocess.Popen) -> tuple[int, str, int]:
    """The study run on the cluster at ``address``, ``victim`` killed once
    six parts are stored: the run's exit code, its stderr, and the parts
    stored at the kill."""
    folder = results / study.load(path).name
    run = subprocess.Popen(_cluster_run(path, results, address), cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_parts(folder / runner.PARTS, 6, run)
        _kill(victim)
        at_kill = len(list((folder / runner.PARTS).glob("*/summary.parquet")))
        _, err = run.communicate(timeout=300)
    finally:
        run.kill()
    return run.returncode, err, at_kill


def test_a_worker_killed_mid_study_loses_nothing(sweep, tmp_path):
    """SIGKILL to one worker (its nanny and its worker process) once six
    parts are stored: the scheduler gives its tasks to the other worker and
    the study ends with the serial run's tables, no scenario in error."""
    path, loaded, expected = sweep
    folder = tmp_path / "results" / loaded.name
    with dask_cluster(tmp_path / "cluster") as cluster:
        code, err, at_kill = _run_and_kill(path, tmp_path / "results", cluster.address, cluster.workers[0])
        assert cluster.workers[1].poll() is None, "the other worker must have lived through the study"
    assert at_kill < len(loaded.scenarios), "the worker must be killed mid-study"
    assert code == 0, err
    assert_same_tables(expected, tables(folder))


def test_a_lost_scheduler_stops_the_run_clearly_and_a_new_cluster_finishes_it(sweep, tmp_path):
    """SIGKILL to the scheduler once six parts are stored: the run ends
    (exit 75) saying which scheduler it lost and how many scenarios are
    stored; every stored part is a finished scenario (none an error row made
    of a cancelled task, which a rerun would have kept); the same command on
    a new cluster computes the rest and ends with the serial run's tables."""
    path, loaded, expected = sweep
    folder = tmp_path / "results" / loaded.name
    with dask_cluster(tmp_path / "first") as cluster:
        code, err, _ = _run_and_kill(path, tmp_path / "results", cluster.address, cluster.scheduler)
    assert code == 75, err
    stored = [s for s in loaded.scenarios if runner.part_done(folder, s)]
    assert 6 <= len(stored) < len(loaded.scenarios)
    assert err.strip().splitlines()[-1] == (
        f"the Dask scheduler at {cluster.address} is gone (the run lost its connection to it); "
        f"{len(stored)} of {len(loaded.scenarios)} scenario(s) to run are stored under {folder}; "
        f"run the same command again to go on")
    assert "Traceback" not in err
    assert all(runner.stored_row(runner.scenario_dir(folder, s.scenario_id))["status"] != "error" for s in stored)
    assert not (folder / "summary.parquet").exists()
    with dask_cluster(tmp_path / "second") as cluster:
        rerun = subprocess.run(_cluster_run(path, tmp_path / "results", cluster.address), cwd=ROOT,
                               capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(loaded.scenarios)} scenario(s), {len(loaded.scenarios) - len(stored)} to run" in rerun.stderr
    assert_same_tables(expected, tables(folder))


def test_a_scheduler_that_does_not_answer_is_refused_before_compute(sweep, monkeypatch, capsys):
    """No scheduler at the address: the run is refused in one line, exit 2,
    before it claims a results folder or compiles a kernel."""
    path, _, _ = sweep
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{probe.getsockname()[1]}"
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1)
    monkeypatch.setattr(runner, "run_study", lambda *args, **kwargs: pytest.fail("the run went on"))
    assert cli.main(["run", str(path), "--executor", "dask", "--scheduler", address]) == 2
    assert capsys.readouterr().err.startswith(f"--scheduler {address}: no Dask scheduler answers there (")


def test_a_lost_connections_traceback_is_left_out_and_other_dask_logs_are_not(caplog):
    """The client logs a closed connection's traceback (even at INFO) when
    its scheduler goes, sometimes, by the timing of its background send: the
    lost-scheduler run above printed it now and then. It is dropped while a
    run uses Dask; any other record of Dask's goes on being printed."""
    from distributed.comm.core import CommClosedError
    caplog.set_level(logging.INFO, "distributed")
    batched = logging.getLogger("distributed.batched")
    closed = (CommClosedError, CommClosedError("in <TCP (closed) Client->Scheduler>: Stream is closed"), None)
    with runner._without_lost_connection_logs():
        batched.info("Batched Comm Closed", exc_info=closed)
        batched.warning("a worker is slow")
    batched.info("after the run", exc_info=closed)
    assert [record.getMessage() for record in caplog.records] == ["a worker is slow", "after the run"]


class _Task:
    """A Dask future as ClusterExecutor sees it: finished, its result gone
    with its worker (fetching raises) unless it has one."""

    def __init__(self, result=None):
        self.status, self._result = "finished", result

    def result(self):
        if self._result is None:
            raise OSError("the worker holding it is gone")
        return self._result

    def done(self):
        return True

    def add_done_callback(self, callback):
        callback(self)


class _Client:
    """Hands out the tasks it is given, in order; ``status`` as Dask's."""

    class scheduler:  # noqa: N801 - as Dask's client.scheduler
        address = "tcp://127.0.0.1:1"

    def __init__(self, tasks, status="running"):
        self.tasks, self.status, self.submitted = list(tasks), status, 0

    def scheduler_info(self):
        return {"workers": {"w": {}}}

    def submit(self, fn, *args, pure=True, **kwargs):
        self.submitted += 1
        return self.tasks.pop(0)


def test_a_result_lost_with_its_worker_runs_again_while_the_scheduler_answers():
    """A worker killed as its task finished takes the result with it:
    fetching it fails. While the scheduler answers, the task runs again (up
    to RESUBMISSIONS times); once it does not, the future is cancelled,
    which the run reports as the scheduler lost. A full-suite run saw the
    first as 'the Dask scheduler ... is gone' with only a worker killed."""
    client = _Client([_Task(), _Task(), _Task("outcome")])
    assert runner.ClusterExecutor(client).submit(print).result(timeout=1) == "outcome"
    assert client.submitted == 3
    client = _Client([_Task()] * (runner.RESUBMISSIONS + 2))
    assert runner.ClusterExecutor(client).submit(print).cancelled()
    assert client.submitted == runner.RESUBMISSIONS + 1
    client = _Client([_Task(), _Task("outcome")], status="connecting")
    assert runner.ClusterExecutor(client).submit(print).cancelled() and client.submitted == 1
