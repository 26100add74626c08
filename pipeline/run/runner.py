"""Run a study's scenarios on any ``concurrent.futures.Executor``.

One task per scenario (:func:`run_warm`, a top-level function so it
pickles to processes and Dask workers); a study with ``sweep.warm_start``
runs its chains of scenarios in order, each from its neighbour's optimum,
then runs again what pipeline.run.retry picks. A failing scenario becomes a row with
status ``error`` and its message, never a crashed study. Each finished
scenario is written at once under ``<study dir>/scenarios/<id>/`` (its
summary last, as the completion mark), so a study killed half-way and run
again computes only what is missing and ends with the same tables.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import fcntl
import json
import logging
import multiprocessing
import os
import shutil
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import ParamSpec, TypeVar

import numba
import numpy as np
import pandas as pd
from tqdm import tqdm

from kernels import layout
from kernels.integrate import STEP_NO_SOLUTION
from pipeline import config, optimize
from pipeline.model import baseline, energy, passing
from pipeline.output import io, tables
from pipeline.run import retry
from pipeline.study import loading
from pipeline.study.sweep import ScenarioSpec

log = logging.getLogger(__name__)

PARTS = "scenarios"

_P = ParamSpec("_P")
_T = TypeVar("_T")


def _failure(spec: ScenarioSpec, status: str, message: str, started: float, **fields: object) -> dict:
    return tables.summary_row(spec, status, message, method=spec.case.optimizer.method,
                              wall_s=time.perf_counter() - started, **fields)


def first_nonfinite(traj: layout.Trajectory, dt_s: float) -> str | None:
    """Where the first NaN or infinity of a run is, or None: such a value must
    stop the scenario, never reach a table."""
    for name in traj._fields:
        values = np.asarray(getattr(traj, name))
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            k = int(np.argmax(~np.isfinite(values).reshape(-1, values.shape[-1]).all(axis=0)))
            return f"non-finite {name} at step {k} (t = {k * dt_s:g} s)"
    return None


# A neighbour's optimum to start from: (its scenario id, its optimum).
_Warm = tuple[str, optimize.WarmStart] | None
_Outcome = tuple[dict, dict[str, pd.DataFrame], optimize.WarmStart | None]


def run_scenario(spec: ScenarioSpec) -> tuple[dict, dict[str, pd.DataFrame]]:
    """Baseline driver, then the optimiser from it. Returns the summary row
    and the per-step tables of the optimal run by name (none for a scenario
    that failed or has no feasible schedule)."""
    row, frames, _ = run_warm(spec, None)
    return row, frames


def run_warm(spec: ScenarioSpec, warm: _Warm) -> _Outcome:
    """run_scenario, the optimiser started from ``warm`` where it fits (the
    baseline driver is still run: it is the summary's reference); also
    returns the optimum, the start of the next scenario of the chain."""
    started = time.perf_counter()
    try:
        # A copy, so that what the run caches on its case (its kernel arrays,
        # some 26 kB) goes with it: in this process (the serial executor)
        # the study's own case stayed, and the client's memory grew with
        # every scenario run.
        case = dataclasses.replace(spec.case)
        tuned = baseline.tune(case)
        start = energy.totals(case, tuned.trajectory)
        if tuned.status != "converged":
            return _failure(spec, "infeasible", tuned.message, started,
                            baseline_energy_MJ=start["energy_MJ"]), {}, None
        if warm is not None and not optimize.warm_start_fits(case, warm[1]):
            warm = None
        result = optimize.optimize(case, start=tuned.trajectory, warm=warm[1] if warm else None)
        # With free departures the optimum is of the case at the departures
        # chosen; the baseline driver's figures stay those of the given one.
        chosen = result.case or case
        traj = result.trajectory
        status = result.status
        message = result.stop_reason
        if np.any(traj.step_flags & STEP_NO_SOLUTION):
            status, message = "infeasible", "the circuit has no solution at some steps even without traction"
        bad = first_nonfinite(traj, chosen.dt_s)
        if bad:
            return _failure(spec, "error", bad, started, baseline_energy_MJ=start["energy_MJ"]), {}, None
        time_error, speed_error = passing.errors(chosen, traj)
        row = tables.summary_row(
            spec, status, message, method=result.method, **energy.totals(chosen, traj),
            passing_time_error_s=time_error, passing_speed_error_kmh=speed_error,
            baseline_passing_time_error_s=passing.errors(case, tuned.trajectory)[0],
            baseline_energy_MJ=start["energy_MJ"], iterations=result.iterations,
            function_evaluations=result.function_evaluations,
            gradient_evaluations=result.gradient_evaluations,
            terminal_position_error_m=result.terminal_position_error_m,
            terminal_speed_error_mps=result.terminal_speed_error_mps,
            max_voltage_change_V=result.max_voltage_change_V, stationarity=result.stationarity,
            least_curvature_J=result.least_curvature_J,
            rule_storage_energy_MJ=result.rule_storage_energy_MJ,
            warm_start_from=warm[0] if warm else "", wall_s=time.perf_counter() - started,
            **tables.timetable_columns(case, result.case, result.timetable_evaluations))
        # Only a converged optimum starts the next scenario: a stalled one's
        # multipliers can hold its neighbour far from feasible (paper t_s =
        # 40 s from a stalled coarse run: 354 MJ, against 318 MJ cold).
        optimum = result.warm_start() if result.converged else None
        frames = tables.step_frames(chosen, traj, spec.scenario_id)
        if result.objective_history_MJ:
            frames[tables.ITERATIONS.name] = tables.iteration_frame(
                result.objective_history_MJ, result.voltage_change_history_V, spec.scenario_id)
        return row, frames, optimum
    except Exception as error:  # a failed scenario is a row, not a crashed study
        return _failure(spec, "error", "".join(traceback.format_exception_only(error)).strip(), started), {}, None


class SerialExecutor(concurrent.futures.Executor):
    """Runs each task at submit time, in this process."""

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> concurrent.futures.Future[_T]:
        future: concurrent.futures.Future[_T] = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as error:
            future.set_exception(error)
        return future


def _end_with_parent(parent_pid: int) -> None:
    """A worker's initializer: end the worker once the run that spawned it
    is gone. Killed (SIGTERM, SIGKILL), the run left its workers computing
    their scenarios for no one, for up to an hour of CPU."""
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _start_worker(parent_pid: int, threads: int) -> None:
    """A worker's initializer: it ends with its parent (_end_with_parent),
    and its kernels' parallel loops (kernels.best_response) take its share
    of the cores, the scenarios being the parallel dimension already."""
    _end_with_parent(parent_pid)
    numba.set_num_threads(threads)


CONNECT_TIMEOUT_S = 30  # for a scheduler to answer at start-up (Dask's own default)
RESUBMISSIONS = 3  # runs again of a task whose result was lost while its scheduler answers


class ClusterExecutor(concurrent.futures.Executor):
    """A Dask client as an executor that says which scheduler it runs on,
    so that a run whose scheduler went away can name it (Lost). A task
    whose result cannot be fetched, or that was dropped, runs again while
    the scheduler answers (its worker was killed as it finished: the result
    went with it), and is a cancelled future once it does not: Dask's own
    executor (Client.get_executor) left such a future pending for ever and
    logged the fetch's traceback."""

    def __init__(self, client: object):
        self._client = client
        self.where = f"the Dask scheduler at {client.scheduler.address}"
        workers = len(client.scheduler_info().get("workers", {}))
        if not workers:
            log.warning("%s has no workers yet: the run waits for them", self.where)

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> concurrent.futures.Future[_T]:
        future: concurrent.futures.Future[_T] = concurrent.futures.Future()
        self._send(future, lambda: self._client.submit(fn, *args, pure=False, **kwargs), RESUBMISSIONS)
        return future

    def _send(self, future: concurrent.futures.Future, submit: Callable[[], object], again: int) -> None:
        task = submit()
        future.add_done_callback(lambda f: f.cancelled() and not task.done() and task.cancel())
        task.add_done_callback(lambda task: self._settle(task, future, submit, again))  # in Dask's callback thread

    def _settle(self, task: object, future: concurrent.futures.Future, submit: Callable[[], object],
                again: int) -> None:
        """Give a Dask task's outcome to its future: its result, the error it
        raised; else the task again, or cancelled once the scheduler is gone."""
        if future.done():  # cancelled here (Ctrl-C)
            return
        try:
            if task.status == "finished":
                future.set_result(task.result())
                return
            if task.status == "error":
                future.set_exception(task.exception())
                return
        except Exception:  # noqa: BLE001, S110 - the result went with its worker, or with the scheduler
            pass
        if again and self._client.status == "running":
            self._send(future, submit, again - 1)
            return
        if future.cancel():  # and the run's wait() told, as Dask's executor does
            future.set_running_or_notify_cancel()


def _close(client: object) -> None:
    """Close a Dask client. One still trying to reach its lost scheduler
    again logs the attempt that closing cancels as a traceback, above the
    run's own message that says so (Stopped); that log is left out."""
    logger = logging.getLogger("distributed.client")
    level = logger.level
    if client.status != "running":
        logger.setLevel(logging.CRITICAL)
    try:
        client.close()
    finally:
        logger.setLevel(level)


def _not_a_lost_connection(record: logging.LogRecord) -> bool:
    """False for a Dask log record that carries a closed connection's
    traceback: the one the client logs (even at INFO, "Batched Comm Closed")
    as its scheduler goes, above the run's own message that says so (Lost)."""
    from distributed.comm.core import CommClosedError
    from tornado.iostream import StreamClosedError
    error = record.exc_info[1] if record.exc_info else None
    return not isinstance(error, (CommClosedError, StreamClosedError))


@contextlib.contextmanager
def _without_lost_connection_logs() -> Iterator[None]:
    # distributed's own handler, if it made one (it does not where the root
    # logger had one first, as the CLI's), and those its records propagate to
    handlers = {*logging.getLogger("distributed").handlers, *logging.getLogger().handlers}
    for handler in handlers:
        handler.addFilter(_not_a_lost_connection)
    try:
        yield
    finally:
        for handler in handlers:
            handler.removeFilter(_not_a_lost_connection)


@contextlib.contextmanager
def make_executor(kind: str, workers: int, scheduler: str | None = None) -> Iterator[concurrent.futures.Executor]:
    """serial, processes (spawned, so numba and threads stay sane) or dask
    (the cluster at ``scheduler``, else a local one of ``workers`` processes)."""
    if kind == "serial":
        yield SerialExecutor()
    elif kind == "processes":
        threads = max(1, (os.cpu_count() or 1) // workers)
        with concurrent.futures.ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_worker, initargs=(os.getpid(), threads)) as executor:
            yield executor
    elif kind == "dask":
        from distributed import Client, LocalCluster
        if scheduler:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except OSError as error:
                raise config.StudyError([f"--scheduler {scheduler}: no Dask scheduler answers there ({error})"]) \
                    from None
            cluster = None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        try:
            with _without_lost_connection_logs():
                yield ClusterExecutor(client)
        finally:
            _close(client)
            if cluster is not None:
                cluster.close()
    else:
        raise ValueError(f"executor must be serial, processes or dask (got {kind!r})")


def warm_up(specs: list[ScenarioSpec]) -> None:
    """Compile (or load from the numba cache) every kernel once here, so
    workers find them cached instead of each compiling its own. On the
    first scenario's first train alone: the kernels' types do not depend on
    how many trains run, and on the whole case of the headway study's
    smoke form this took some 200 s of its 333 s (most of it Algorithm
    III's one iteration)."""
    case = specs[0].case
    case = dataclasses.replace(case, trains=case.trains[:1])
    quick = dataclasses.replace(case, driver=case.driver.model_copy(
        update={"speed_bisections": 1, "tuning_passes": 1}))
    tuned = baseline.tune(quick)
    for method in optimize.METHODS:
        optimize.optimize(case.with_optimizer(method=method, max_iterations=1), start=tuned.trajectory)


def scenario_dir(study_dir: Path, scenario_id: str) -> Path:
    return study_dir / PARTS / scenario_id


OPTIMUM = "optimum.npz"  # a part's interval commands and terminal terms: the next scenario of its chain starts there


# A scenario's run again in round r from a neighbour's run: <its part>/retry<r>_from_<that
# run's key>/, the key being the run's folder under scenarios/ with '+' for '/'.
RETRY = "retry*_from_*"


def retry_name(round_: int, key: str) -> str:
    """The folder of a run again of round ``round_`` from the run ``key`` (run_key), or cold (retry.COLD)."""
    return f"retry{round_}_from_{key or 'cold'}"


def retry_round(folder: Path) -> int:
    return int(folder.name.removeprefix("retry").split("_", 1)[0])


def run_key(study_dir: Path, folder: Path) -> str:
    """Which run a folder holds: '<id>' for a first run, '<id>+retry<r>_from_<key>' for a run again."""
    return folder.relative_to(study_dir / PARTS).as_posix().replace("/", "+")


def _write_parts(folder: Path, loaded: loading.Study, spec: ScenarioSpec, outcome: _Outcome) -> None:
    row, frames, optimum = outcome
    # Its completion mark first: a part rewritten (--force, a run again) and
    # stopped half-way must not pass as done with some of its old tables.
    (folder / tables.SUMMARY.file).unlink(missing_ok=True)
    record = io.provenance(loaded.name, {spec.scenario_id: spec.resolved}, parameters=loaded.parameters)
    for table in tables.STEP_TABLES:
        if table.name in frames:
            table.write(frames[table.name], folder, record)
    if optimum is not None:
        io.write_arrays(folder / OPTIMUM, commands=optimum.commands,
                        intervals_per_train=np.array(optimum.intervals_per_train),
                        **optimum.terminal._asdict())
    else:  # a forced rerun that did not converge must not leave the last run's optimum behind
        (folder / OPTIMUM).unlink(missing_ok=True)
    tables.SUMMARY.write(tables.summary_frame([row], list(spec.parameters)), folder, record)  # last: marks it done


def stored_optimum(folder: Path) -> optimize.WarmStart | None:
    """The optimum of the run stored in ``folder``, or None if it has none
    (it failed) or it cannot be read: the next scenario then starts cold."""
    try:
        with np.load(folder / OPTIMUM) as stored:
            terminal = layout.Terminal(*(stored[name] for name in layout.Terminal._fields))
            return optimize.WarmStart(stored["commands"], tuple(int(i) for i in stored["intervals_per_train"]),
                                      terminal)
    except (OSError, KeyError, ValueError):
        return None


OWNER = "study.json"  # which study file a results folder belongs to


def claim(study_dir: Path, loaded: loading.Study) -> None:
    """Record in ``study_dir`` the study file that fills it; refuse a folder
    another study file (of the same name) filled, so their tables never mix."""
    owner = {"study": loaded.name, "source": str(Path(loaded.source).resolve())}
    path = Path(study_dir) / OWNER
    if path.exists():
        try:
            recorded = json.loads(path.read_text())
        except (OSError, ValueError):
            recorded = {}
        if recorded.get("source") != owner["source"]:
            raise config.StudyError([
                f"{loaded.source}: name: {loaded.name!r} is taken: {study_dir} holds the results of "
                f"{recorded.get('source', 'an unreadable study record')}; rename this study or give another "
                f"--results-dir"])
        return
    try:
        io.write_text(path, json.dumps(owner, indent=2) + "\n")
    except OSError as error:
        raise config.StudyError([f"{study_dir}: cannot write the results folder ({error.strerror})"]) from None


def part_done(study_dir: Path, spec: ScenarioSpec) -> bool:
    """Whether a scenario's stored part can be trusted: every table it wrote
    reads whole, and says it holds this scenario. A truncated or foreign part
    is reported and will be computed again."""
    return folder_done(scenario_dir(study_dir, spec.scenario_id), spec)


def folder_done(folder: Path, spec: ScenarioSpec) -> bool:
    """part_done for the run stored in ``folder`` (a part, or a run again inside it)."""
    if not tables.SUMMARY.exists(folder):
        return False
    try:
        for table in (tables.SUMMARY, *tables.STEP_TABLES):
            path = folder / table.file
            if not path.exists():
                continue
            if io.read_record(path).get("scenario_ids") != [spec.scenario_id]:
                raise ValueError(f"{table.file} holds another scenario")
            ids = set(pd.read_parquet(path, columns=["scenario_id"])["scenario_id"])
            if ids - {spec.scenario_id}:  # none at all is a table with no rows (no storages)
                raise ValueError(f"{table.file} has rows of {sorted(ids)}")
    except Exception as error:  # noqa: BLE001 - any unreadable part is recomputed, never trusted
        log.warning("%s: stored part not trusted (%s); computing it again", folder, error)
        return False
    return True


class Interrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (SIGINT) after storing what had finished."""

    def __init__(self, stored: int, pending: int, study_dir: Path):
        super().__init__(f"interrupted: {stored} of {pending} scenario(s) to run are stored under {study_dir}; "
                         f"run the same command again to go on")


class Stopped(RuntimeError):
    """A run that could not go on, every scenario that had finished stored:
    the same command, run again once the cause is mended, goes on."""

    def __init__(self, cause: str, stored: int, pending: int, study_dir: Path):
        super().__init__(f"{cause}; {stored} of {pending} scenario(s) to run are stored under {study_dir}; "
                         f"run the same command again to go on")


class Lost(Exception):
    """The executor dropped a scenario it had taken: a Dask cluster whose
    scheduler went away cancels every task it held. Never a scenario's own
    failure, so never stored as one."""

    def __init__(self, executor: concurrent.futures.Executor):
        where = getattr(executor, "where", "the executor")
        super().__init__(f"{where} is gone (the run lost its connection to it)")


LOCK = ".lock"  # held (flock) by the one run writing a results folder


@contextlib.contextmanager
def exclusive(study_dir: Path) -> Iterator[None]:
    """Hold ``study_dir`` for this run alone; a second run of the same study
    is refused while the first one runs. The operating system drops the
    lock of a killed process, so a crash never leaves the folder locked."""
    try:
        study_dir.mkdir(parents=True, exist_ok=True)
        handle = open(study_dir / LOCK, "a+")  # noqa: SIM115 (held open for the whole run)
    except OSError as error:
        raise config.StudyError([f"{study_dir}: cannot write the results folder ({error.strerror})"]) from None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise config.StudyError([f"{study_dir}: another run of this study is writing it (pid {holder}); "
                                     f"wait for it to end or stop it"]) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        for stale in study_dir.rglob(".*.tmp"):  # what a killed run was writing (io.atomic_write)
            stale.unlink(missing_ok=True)
        yield


def _outcome(future: concurrent.futures.Future, spec: ScenarioSpec,
             executor: concurrent.futures.Executor) -> _Outcome:
    """A finished task's outcome; a task that raised is an error row (its
    worker died under it). Raises Lost for a task the executor cancelled:
    only the runner cancels on purpose, and never one it then reads."""
    if future.cancelled():
        raise Lost(executor)
    try:
        return future.result()
    except Exception as error:  # the worker itself died
        return _failure(spec, "error", repr(error), time.perf_counter()), {}, None


def _finished(executor: concurrent.futures.Executor, loaded: loading.Study, pending: list[ScenarioSpec],
              study_dir: Path, futures: dict) -> Iterator[tuple[ScenarioSpec, _Outcome]]:
    """(spec, outcome) of each pending scenario as it ends. Each chain of the
    study runs in order, a scenario submitted once the one it starts from
    has ended (its optimum read back from its part if that ended in an
    earlier run); the chains run side by side. The serial executor runs them
    one at a time here, so each is stored before the next starts; the others
    run what was submitted into ``futures`` (future -> spec), each future
    dropped from it once its scenario is stored."""
    by_id = {spec.scenario_id: spec for spec in pending}
    warm_from = loaded.warm_from()
    starts = set(warm_from.values())  # the scenarios a later one starts from
    # Of the scenarios run here that one starts from, until it does: memory
    # stays flat in the number of scenarios, as it does for what is stored.
    optima: dict[str, optimize.WarmStart | None] = {}

    def keep(spec: ScenarioSpec, outcome: _Outcome) -> None:
        if spec.scenario_id in starts:
            optima[spec.scenario_id] = outcome[2]

    def start_of(spec: ScenarioSpec) -> _Warm:
        earlier = warm_from.get(spec.scenario_id)
        if earlier is None:
            return None
        optimum = optima.pop(earlier) if earlier in optima else stored_optimum(scenario_dir(study_dir, earlier))
        return (earlier, optimum) if optimum is not None else None

    queues = [[by_id[i] for i in chain if i in by_id] for chain in loaded.chains]
    queues = [queue for queue in queues if queue]
    if isinstance(executor, SerialExecutor):
        for queue in queues:
            for spec in queue:
                outcome = run_warm(spec, start_of(spec))
                keep(spec, outcome)
                yield spec, outcome
        return
    rest: dict = {}  # future -> what is left of its chain

    def submit(queue: list[ScenarioSpec]) -> concurrent.futures.Future:
        spec = queue[0]
        future = executor.submit(run_warm, spec, start_of(spec))
        futures[future] = spec
        rest[future] = queue[1:]
        return future

    waiting = {submit(queue) for queue in queues}
    while waiting:
        done, waiting = concurrent.futures.wait(waiting, return_when=concurrent.futures.FIRST_COMPLETED)
        for future in done:
            spec = futures[future]
            outcome = _outcome(future, spec, executor)
            keep(spec, outcome)
            yield spec, outcome
            # Stored: its result need not be held here, nor (on a cluster)
            # kept in its worker's memory, which a future held does.
            del futures[future]
            following = rest.pop(future)
            if following:
                waiting.add(submit(following))


def _drain(futures: dict) -> Iterator[tuple[ScenarioSpec, _Outcome]]:
    """After Ctrl-C: cancel the scenarios not started, wait for those running
    (Ctrl-C again drops them) and give those that ended by themselves; one
    that the interruption ended is left out, so a rerun computes it."""
    running = [f for f in futures if not f.cancel() and not f.done()]
    finished = [f for f in futures if f.done() and not f.cancelled()]
    if running:
        log.warning("interrupted: storing the %d scenario(s) still running (Ctrl-C again to drop them)",
                    len(running))
    for future in [*finished, *concurrent.futures.as_completed(running)]:
        if future.exception() is None:
            yield futures[future], future.result()


def run_study(loaded: loading.Study, study_dir: Path, executor: concurrent.futures.Executor,
              force: bool = False, progress: bool = True) -> pd.DataFrame:
    """Run every scenario without a stored result (all with ``force``), then
    assemble the study's tables. Returns the summary table. Raises
    Interrupted on Ctrl-C, and Stopped where the executor was lost or a file
    could not be written (a full disk), each with every finished scenario
    stored and no file half-written."""
    study_dir = Path(study_dir)
    claim(study_dir, loaded)
    with exclusive(study_dir):
        if force:  # runs again rest on the first runs being recomputed
            for stale in study_dir.glob(f"{PARTS}/*/{RETRY}"):
                shutil.rmtree(stale)
        pending = [s for s in loaded.scenarios if force or not part_done(study_dir, s)]
        log.info("%s: %d scenario(s), %d to run", loaded.name, len(loaded.scenarios), len(pending))
        stored: set[str] = set()

        def store(spec: ScenarioSpec, outcome: _Outcome) -> None:
            if spec.scenario_id not in stored:
                _write_parts(scenario_dir(study_dir, spec.scenario_id), loaded, spec, outcome)
                stored.add(spec.scenario_id)

        futures: dict = {}
        try:
            if pending:
                _run_pending(executor, loaded, pending, study_dir, futures, store, progress)
            run_again(executor, loaded, study_dir, progress)
            return assemble(loaded, study_dir)
        except KeyboardInterrupt:
            for spec, outcome in _drain(futures):
                store(spec, outcome)
            raise Interrupted(len(stored), len(pending), study_dir) from None
        except Lost as lost:
            try:
                for future, spec in futures.items():  # what had reached this process before
                    if future.done() and not future.cancelled():
                        store(spec, _outcome(future, spec, executor))
            except io.WriteError as error:
                raise Stopped(f"{lost}; then {error}", len(stored), len(pending), study_dir) from None
            raise Stopped(str(lost), len(stored), len(pending), study_dir) from None
        except io.WriteError as error:
            raise Stopped(str(error), len(stored), len(pending), study_dir) from None


def _run_pending(executor: concurrent.futures.Executor, loaded: loading.Study, pending: list[ScenarioSpec],
                 study_dir: Path, futures: dict, store: Callable[[ScenarioSpec, _Outcome], None],
                 progress: bool) -> None:
    """Run the ``pending`` scenarios (their tasks into ``futures``), storing each as it ends."""
    warm_up(pending)
    failed = 0
    with tqdm(total=len(pending), desc=loaded.name, unit="scenario", disable=not progress) as bar:
        for spec, outcome in _finished(executor, loaded, pending, study_dir, futures):
            failed += outcome[0]["status"] == "error"
            store(spec, outcome)
            bar.set_postfix(failed=failed)
            bar.update()


# Of runs again: a run mended in one round can show its neighbour beatable in
# the next. On the phase sweep at paper grade the chain ran some 1 MJ above
# the cold runs over offsets 3-7 s, and each round mended one more of them:
# round 3 mended 7 s (456.13 MJ cold, 459.00 from the chain) and left 6 s
# 0.34 % above the new line. Rounds end early once none is asked for.
MAX_ROUNDS = 10


def run_again(executor: concurrent.futures.Executor, loaded: loading.Study, study_dir: Path,
              progress: bool = True) -> None:
    """Along a warm-started sweep, run again what pipeline.run.retry picks, in
    rounds: each from a converged neighbour's run (the one the tables hold)
    that the scenario has not started from yet, or cold if it has not
    started so, side by side, each stored
    in its part as it ends. Round r rests on the runs of the rounds before
    it alone (a run of round r is not seen until round r + 1, even where a
    resumed study finds it stored), so a rerun computes only what is
    missing and ends with the same tables."""
    if all(len(line) < 2 for line in loaded.lines):
        return
    by_id = {s.scenario_id: s for s in loaded.scenarios}
    # Each run's row read once over the rounds: every round read every
    # scenario's summary again, some 10 000 files a round on the largest study.
    read: dict[Path, dict] = {}
    first = {sid: chosen_run(study_dir, spec, before_round=0, rows=read)[1] for sid, spec in by_id.items()}
    tried = {(sid, row["warm_start_from"]) for sid, row in first.items()}  # "" (retry.COLD): started cold
    for round_ in range(1, MAX_ROUNDS + 1):
        runs = {sid: chosen_run(study_dir, spec, before_round=round_, rows=read) for sid, spec in by_id.items()}
        chosen = {sid: folder for sid, (folder, _) in runs.items()}
        rows = {sid: row for sid, (_, row) in runs.items()}
        todo, new = [], False
        for line in loaded.lines:
            for target, neighbour in retry.retries([rows[i] for i in line]):
                cold = neighbour == retry.COLD
                key = retry.COLD if cold else run_key(study_dir, chosen[neighbour])
                if (target, key) in tried:
                    continue
                tried.add((target, key))
                new = True
                folder = scenario_dir(study_dir, target) / retry_name(round_, key)
                optimum = None if cold else stored_optimum(chosen[neighbour])
                if (cold or optimum is not None) and not folder_done(folder, by_id[target]):
                    todo.append((by_id[target], None if cold else (neighbour, optimum), folder))
        if not new:
            return
        _run_all_again(executor, loaded, todo, first, progress)


def _run_all_again(executor: concurrent.futures.Executor, loaded: loading.Study, todo: list, first: dict,
                   progress: bool) -> None:
    """Run each (spec, start, folder) of ``todo`` from its start (run_warm's:
    a neighbour's id and optimum, or None for cold), storing each in its
    folder as it ends."""
    if not todo:
        return
    warm_up([spec for spec, _, _ in todo])
    futures: dict = {}  # future -> its entry of todo
    stored: set = set()

    def store(future: concurrent.futures.Future) -> None:
        spec, warm, folder = futures[future]
        row, frames, optimum = _outcome(future, spec, executor)
        was = first[spec.scenario_id]
        source = "cold" if warm is None else f"from neighbour {warm[0]}"
        row["message"] = (f"{row['message']} (run again {source}: the first run was "
                          f"{was['status']}, {was['energy_MJ']:.3f} MJ)")
        _write_parts(folder, loaded, spec, (row, frames, optimum))
        stored.add(future)

    try:
        for entry in todo:  # the serial executor runs each here
            spec, warm, _ = entry
            futures[executor.submit(run_warm, spec, warm)] = entry
        with tqdm(total=len(futures), desc=f"{loaded.name}: runs again", unit="scenario",
                  disable=not progress) as bar:
            for future in concurrent.futures.as_completed(futures):
                store(future)
                bar.update()
    except (KeyboardInterrupt, Lost):
        for future in futures:
            if not future.cancel() and future.done() and future not in stored and future.exception() is None:
                store(future)
        raise


def stored_row(folder: Path) -> dict:
    """The summary row of the run stored in ``folder``."""
    return tables.SUMMARY.read(folder).iloc[0].to_dict()


def chosen_run(study_dir: Path, spec: ScenarioSpec, before_round: int | None = None,
               rows: dict[Path, dict] | None = None) -> tuple[Path, dict]:
    """The folder and summary row of a scenario's run the tables hold: its
    first run, or a run again (of a round before ``before_round``) that is
    better (pipeline.run.retry.better; the first of equals in name order).
    ``rows``: the rows of done runs read before, by folder, added to here
    (run_again's rounds read each once: a stored run does not change)."""
    rows = {} if rows is None else rows
    part = folder = scenario_dir(study_dir, spec.scenario_id)
    if folder not in rows:
        rows[folder] = stored_row(folder)
    best = rows[folder]
    for again in sorted(part.glob(RETRY)):
        if before_round is not None and retry_round(again) >= before_round:
            continue
        if again not in rows and folder_done(again, spec):
            rows[again] = stored_row(again)
        if again in rows and retry.better(rows[again], best):
            folder, best = again, rows[again]
    return folder, best


def chosen_folder(study_dir: Path, spec: ScenarioSpec) -> Path:
    """chosen_run's folder alone, read only where there are runs again to choose from."""
    part = scenario_dir(study_dir, spec.scenario_id)
    return chosen_run(study_dir, spec)[0] if any(part.glob(RETRY)) else part


def assemble(loaded: loading.Study, study_dir: Path) -> pd.DataFrame:
    """The study's tables from its scenarios' parts, in the study's order."""
    parts = [chosen_folder(study_dir, s) for s in loaded.scenarios]
    record = io.provenance(loaded.name, {s.scenario_id: s.resolved for s in loaded.scenarios},
                           source=loaded.source, parameters=loaded.parameters,
                           reference=loaded.reference.model_dump() if loaded.reference else None)
    for table in (*tables.STEP_TABLES, tables.SUMMARY):  # the summary last, as in a part
        sources = [p / table.file for p in parts if table.exists(p)]
        if sources:
            io.concat_tables(sources, study_dir / table.file, record)
    summary = tables.SUMMARY.read(study_dir)
    io.write_yaml(study_dir / "resolved.yaml", [
        {"scenario_id": s.scenario_id, "parameters": s.parameters, "config": s.resolved}
        for s in loaded.scenarios])
    return summary
