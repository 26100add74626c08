"""A study file in, validated scenarios out: every problem found before compute."""
from __future__ import annotations

import collections.abc
import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydantic import ValidationError

from pipeline import config
from pipeline.importers import line_csv, ttobench
from pipeline.model import baseline
from pipeline.model.case import CaseModel, TrainModel, case_model
from pipeline.study import sweep

# --smoke: the whole pipeline on a coarse grid with a short optimiser budget
# and a few scenarios spread over the sweep; for checking that a study runs
# end to end, not for its numbers.
SMOKE_OVERRIDES = {
    "numerics": {"time_step_s": 0.5},
    "optimizer": {"max_iterations": 6, "control_interval_s": 2.0},
    "baseline_driver": {"speed_bisections": 12, "tuning_passes": 1},
}
SMOKE_SCENARIOS = 3
# Trains per timetable pattern in smoke form: a peak hour's 10-15 trains each
# way made the headway study's smoke run take two minutes of make test. Two
# each way still meet on the line and share its substations.
SMOKE_SERVICE_TRAINS = 2


def smoke_form(raw: dict) -> dict:
    """A scenario's raw config in smoke form: SMOKE_OVERRIDES merged in and
    each timetable pattern cut to its first SMOKE_SERVICE_TRAINS trains."""
    smoke = config.deep_merge(raw, SMOKE_OVERRIDES)
    services = smoke.get("services")
    if isinstance(services, list):  # anything else is for validation to refuse
        smoke["services"] = [dict(s, count=min(s["count"], SMOKE_SERVICE_TRAINS))
                             if isinstance(s, dict) and isinstance(s.get("count"), int) else s
                             for s in services]
    return smoke


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    scenarios: tuple[sweep.ScenarioSpec, ...]
    reference: config.Reference | None = None
    # Scenario ids along ``sweep.warm_start``, each line ordered by it
    # (sweep.warm_lines); one line per scenario without it.
    lines: tuple[tuple[str, ...], ...] = ()
    # What the study's open data hold that the model does not use, one line each.
    warnings: tuple[str, ...] = ()

    @property
    def chains(self) -> list[list[str]]:
        """Scenario ids in the order they run, each warm-started from the one before it."""
        return sweep.warm_chains([list(line) for line in self.lines])

    def warm_from(self) -> dict[str, str]:
        """The scenario each warm-started scenario starts from, by id."""
        return {later: earlier for chain in self.chains for earlier, later in zip(chain, chain[1:])}

    @property
    def parameters(self) -> list[str]:
        """The summary columns of the swept values."""
        return [sweep.parameter_column(p) for p in self.scenarios[0].parameters] if self.scenarios else []


# libyaml's parser where PyYAML was built with it: the pure-Python one took
# 0.9 of the 1.0 s that loading the robustness study takes.
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_SAFE_LOADER):
    """YAML as the safe loader reads it, but a key given twice in one
    mapping is an error: plain YAML keeps the last silently."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, collections.abc.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice in one mapping", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def _read_with_bases(path: Path, reading: tuple[Path, ...] = ()) -> dict:
    """``reading``: the files that include this one, to catch cycles."""
    try:
        raw = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)  # noqa: S506 (a safe loader)
    except FileNotFoundError:
        raise config.StudyError([f"{path}: no such study file"]) from None
    except yaml.YAMLError as error:
        raise config.StudyError([f"{path}: not valid YAML: {_yaml_problem(error)}"]) from None
    except (OSError, UnicodeDecodeError) as error:
        raise config.StudyError([f"{path}: cannot read the study file ({error})"]) from None
    if not isinstance(raw, dict):
        raise config.StudyError([f"{path}: must be a mapping of keys (got {type(raw).__name__})"])
    # each file's CSV tables before its bases: its paths are relative to it, its lists override theirs
    raw = line_csv.apply_line_csv(raw, path)
    bases = raw.pop("base", [])
    bases = [bases] if isinstance(bases, str) else bases
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise config.StudyError([f"{path}: base: must be a file name or a list of file names (got {bases!r})"])
    reading = (*reading, path.resolve())
    for base in bases:
        if (path.parent / base).resolve() in reading:
            cycle = " -> ".join(p.name for p in reading)
            raise config.StudyError([f"{path}: base: {base!r} makes a cycle of base files ({cycle} -> {base})"])
        if not (path.parent / base).is_file():
            what = "is not a file" if (path.parent / base).exists() else "no such file"
            raise config.StudyError([f"{path}: base: {what}: {base!r} (looked for {path.parent / base})"])
        raw = config.deep_merge(_read_with_bases(path.parent / base, reading), raw)
    return raw


def _yaml_problem(error: yaml.YAMLError) -> str:
    """A YAML error on one line: where, and what the parser expected."""
    mark = getattr(error, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    what = " ".join(str(part) for part in (getattr(error, "context", None), getattr(error, "problem", None)) if part)
    return where + (what or str(error).replace("\n", " "))


def read_study(path: str | Path) -> dict:
    """A study file with its ``base`` files merged in (the study's own keys
    win). Returns the raw mapping, ``train_defaults`` and ``sweep`` still in
    it, so a sweep can vary train_defaults too (:func:`apply_train_defaults`).
    An ``open_data`` block is replaced by the TTOBench files it names, merged
    under ``line`` and ``train_defaults`` (:func:`ttobench.apply_open_data`);
    CSV tables (``line.grades_csv``, ...) are read into the lists they replace
    in each file before its bases are merged (:func:`line_csv.apply_line_csv`)."""
    return read_study_warnings(path)[0]


def read_study_warnings(path: str | Path) -> tuple[dict, list[str]]:
    """:func:`read_study`, and a warning for each key of its open data the model
    does not use; a study whose sweep varies its ``open_data`` keeps the block
    (each scenario reads its own files, :func:`load`)."""
    raw = _read_with_bases(Path(path))
    return (raw, []) if sweeps_open_data(raw) else ttobench.resolve_open_data(raw, path)


def sweeps_open_data(raw: dict) -> bool:
    """Whether a sweep axis varies the ``open_data`` files (then each scenario
    reads its own, after the sweep; else the study reads them once, before)."""
    axes = raw.get("sweep") if isinstance(raw.get("sweep"), dict) else {}
    return any(isinstance(block, dict) and any(isinstance(path, str) and path.split(".")[0] == "open_data"
                                               for path in block)
               for block in (axes.get("grid"), axes.get("zip")))


_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


def study_name(raw: dict, path: str | Path) -> str:
    """The study's ``name`` (its file's stem if absent): a plain name, since
    it names the study's folder under the results directory."""
    name = raw.get("name", Path(path).stem)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise config.StudyError([f"{path}: name: must be a plain name of letters, digits, '_' and '-', "
                                 f"starting with a letter or digit (got {name!r})"])
    return name


def load(path: str | Path, smoke: bool = False) -> Study:
    """Read, expand and validate a study; raise config.StudyError listing
    every problem of every scenario (each reported once). ``smoke`` keeps
    SMOKE_SCENARIOS scenarios, each in :func:`smoke_form`.

    Order matters: the sweep applies to the raw study, so it can vary
    ``train_defaults`` (and the ``open_data`` files, then read per scenario);
    then those are merged under the trains; then each scenario is validated
    and gets its id from the validated config.
    """
    source = str(path)
    raw, warnings = read_study_warnings(path)
    per_scenario = sweeps_open_data(raw)
    name = study_name(raw, path)
    specs: list[sweep.ScenarioSpec] = []
    problems: list[str] = []
    expanded = sweep.expand(raw, source)
    if smoke:
        keep = sorted(set(round(i * (len(expanded) - 1) / max(SMOKE_SCENARIOS - 1, 1))
                          for i in range(SMOKE_SCENARIOS)))
        expanded = [(p, smoke_form(r)) for i, (p, r) in enumerate(expanded)
                    if i in keep]
        name += "_smoke"
    for parameters, swept in expanded:
        label = ", ".join(f"{k}={v}" for k, v in parameters.items())
        where = f"{source}: " + (f"scenario {label}: " if label else "")
        try:
            if per_scenario:
                swept, found = ttobench.resolve_open_data(swept, path)
                warnings += [w for w in found if w not in warnings]
            specs.append(spec_of(name, parameters, swept))
        except config.StudyError as error:
            problems += [where + p for p in error.problems if where + p not in problems]
    reference = None
    if "reference" in raw:
        try:
            reference = config.Reference.model_validate(raw["reference"])
        except ValidationError as error:
            problems += [f"{source}: reference.{line}" for line in config.describe_errors(error, config.Reference)]
    if problems:
        raise config.StudyError(problems)
    along = (raw.get("sweep") or {}).get("warm_start")
    lines = tuple(tuple(specs[i].scenario_id for i in line)
                  for line in sweep.warm_lines([p for p, _ in expanded], along))
    return Study(name, source, tuple(specs), reference, lines, tuple(warnings))


def spec_of(study_name: str, parameters: dict, swept: dict) -> sweep.ScenarioSpec:
    """One scenario of a raw study mapping with its sweep applied: train
    defaults merged, validated, its model built (which checks what only the
    model can, e.g. a force table's reach). Raises config.StudyError."""
    resolved = config.apply_train_defaults(swept)
    scenario = config.validate_scenario(resolved)
    case = case_model(scenario)
    names = [t.name for t in scenario.trains]
    problems = too_big(case) or schedule_too_short(case, names) or window_ends_too_short(case, names)
    if problems:
        raise config.StudyError(problems)
    return sweep.ScenarioSpec(study_name, sweep.scenario_id(scenario), dict(parameters), resolved, case)


MAX_TRAJECTORY_GIB = 8.0  # one run's arrays beyond this are a typo, not a study


def too_big(case: CaseModel) -> list[str]:
    """A horizon or a train count whose arrays would not fit a workstation."""
    gib = 20 * 8 * len(case.trains) * (case.n_steps + 1) / 2 ** 30  # ~20 (N, K) float arrays
    if gib <= MAX_TRAJECTORY_GIB:
        return []
    return [f"numerics.time_step_s: {case.n_steps} steps of {case.dt_s:g} s for {len(case.trains)} train "
            f"sections would need {gib:.0f} GiB per run (limit {MAX_TRAJECTORY_GIB:g}); check the departures, "
            f"run times and time step"]


# The least running time of a section on the ideal supply of schedule_too_short,
# by the supply and line it runs on, then the section: a sweep's scenarios
# mostly check the same runs (phase_sweep: 262 for two distinct sections,
# 1.5 s of each load of the study, now 0.23 s). Emptied when it holds
# _LEAST_TIMES_KEPT (make fuzz loads thousands of mutants in one process).
_LEAST_TIME_S: dict[tuple[bytes, bytes], float] = {}
_LEAST_TIMES_KEPT = 4096
_NOT_IN_RUN = ("name", "departure_s", "present_from_s", "present_until_s", "section")


def _as_bytes(values: object) -> bytes:
    """A key of scalars and arrays, each array with its shape (so none runs into the next)."""
    return b"\0".join(repr(value.shape).encode() + value.tobytes() if isinstance(value, np.ndarray)
                       else repr(value).encode() for value in values)


def _run_key(train: TrainModel) -> bytes:
    """What a flat-out run of a section depends on: everything but its name and times."""
    return _as_bytes(getattr(train, f.name) for f in dataclasses.fields(train) if f.name not in _NOT_IN_RUN)


def _supply_key(case: CaseModel) -> bytes:
    """What a flat-out run of a section depends on besides the section: the
    supply, the line, the numerics (some shape the trains' kernel arrays), the
    driver's brake and the tolerance its arrival is met to."""
    return _as_bytes((*case.kernel_feeding(), *case.kernel_line(), case.numerics,
                      case.driver.brake_fraction, case.optimizer.position_tolerance_m))


def schedule_too_short(case: CaseModel, names: list[str]) -> list[str]:
    """Sections scheduled faster than the train can run them on any supply:
    alone, flat out, its pantograph held at the highest voltage that does not
    squeeze (baseline.minimum_running_time_s on an ideal supply), each with
    that time. On the real line, other trains' regeneration can lift the
    voltage but not above that."""
    voltage = float(max(t.squeeze_start_V for t in case.trains))
    ideal = dataclasses.replace(case, substation_position_m=np.zeros(1), substation_emf_V=np.full(1, voltage),
                                substation_resistance_ohm=np.full(1, 1e-4), line_resistance_ohm_per_m=0.0)
    problems = []
    supply = _supply_key(ideal)
    for j, train in enumerate(case.trains):
        key = supply, _run_key(train)
        if key not in _LEAST_TIME_S:
            if len(_LEAST_TIME_S) >= _LEAST_TIMES_KEPT:
                _LEAST_TIME_S.clear()
            _LEAST_TIME_S[key] = baseline.minimum_running_time_s(ideal, j)
        least = _LEAST_TIME_S[key]
        if least > train.run_time_s:
            where = f"trains[{names.index(train.name)}]" + (f" section {train.section}" if train.section else "")
            reach = f"needs at least {least:.1f} s" if np.isfinite(least) else \
                f"needs more than {baseline.minimum_time_horizon_s(ideal, j):g} s, if it gets there at all"
            problems.append(f"{where}: {train.route_length_m:g} m from {train.origin_m:g} m scheduled in "
                            f"{train.run_time_s:g} s; alone, flat out, on any supply it {reach}")
    return problems


def window_ends_too_short(case: CaseModel, names: list[str]) -> list[str]:
    """Free dwells and running times at whose ends a section has less time
    than it needs alone, flat out (schedule_too_short on every section the
    end shortens, the other windows at their starts): at its longest, a
    dwell or running time shortens the section that absorbs it; at its
    shortest, a running time is its own section's. The search would run
    timetables no run curve can keep."""
    ends = [(free, "dwell_s", "max_s") for free in case.free_dwells]
    ends += [(free, "run_time_s", bound) for free in case.free_run_times for bound in ("max_s", "min_s")]
    problems = []
    for free, key, bound in ends:
        value = getattr(free, bound)
        there = case.with_timetable({**case.timetable_s, free.name: value})
        shorter = tuple(new for old, new in zip(case.trains, there.trains) if new.run_time_s < old.run_time_s)
        if not shorter:  # the end is where the window starts
            continue
        where = f"trains[{names.index(free.train)}].stops[{free.stop}].{key}.{bound}"
        problems += [f"{where}: at {value:g} s, {problem}"
                     for problem in schedule_too_short(dataclasses.replace(there, trains=shorter), names)]
    return problems


def case_of(spec: sweep.ScenarioSpec) -> CaseModel:
    return spec.case
