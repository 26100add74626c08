"""Scenarios from a study's sweep axes, and their stable ids.

``sweep.grid`` axes combine as a product, ``sweep.zip`` axes advance together;
the two combine as a product. An axis is a dotted path into the scenario
(``trains[1].departure_s``, ``trains[*].squeeze_start_V``) and its values: a
list, or ``{start, stop, step}`` with ``stop`` included when on the grid.
Axes apply to the study before ``train_defaults`` are merged under its
trains, so ``train_defaults.<key>`` is an axis too.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass

from pipeline.config import Scenario, StudyError
from pipeline.model.case import CaseModel

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_INDEX = r"\[([0-9]+|\*)\]"
# A name, then any run of '.name' and '[index]': no stray, doubled or missing dots.
_PATH = re.compile(rf"{_NAME}(?:\.{_NAME}|{_INDEX})*")
_TOKEN = re.compile(rf"({_NAME})|{_INDEX}")


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario of a study: its resolved config and the swept values."""
    study: str
    scenario_id: str
    parameters: dict      # dotted path -> value, for the summary columns
    resolved: dict        # the full config, every sweep and train_defaults applied
    case: CaseModel       # built from it once, at validation


def parse_path(path: str) -> list:
    """'trains[1].departure_s' -> ['trains', 1, 'departure_s'] ('*' kept)."""
    if not isinstance(path, str) or not _PATH.fullmatch(path):
        raise ValueError(f"not a dotted path (got {path!r})")
    return [name or ("*" if index == "*" else int(index)) for name, index in _TOKEN.findall(path)]


def set_path(config: dict, parts: list, value: object, path: str) -> None:
    """Set ``value`` at ``parts`` inside ``config``, '*' meaning every element."""
    node = config
    for depth, part in enumerate(parts[:-1]):
        if part == "*":
            if not isinstance(node, list):
                raise ValueError(f"{path}: '[*]' needs a list at {parts[:depth]}")
            for item in node:
                set_path(item, parts[depth + 1:], value, path)
            return
        node = _child(node, part, path, create=not isinstance(parts[depth + 1], int))
    last = parts[-1]
    if last == "*":
        raise ValueError(f"{path}: cannot end in '[*]'")
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ValueError(f"{path}: index {last} out of range")
        node[last] = copy.deepcopy(value)
    else:
        if not isinstance(node, dict):
            raise ValueError(f"{path}: {last!r} is not inside a mapping")
        node[last] = copy.deepcopy(value)


def _child(node: object, part: str | int, path: str, create: bool):
    if isinstance(part, int):
        if not isinstance(node, list) or part >= len(node):
            raise ValueError(f"{path}: index {part} out of range (have {len(node) if isinstance(node, list) else 0})")
        return node[part]
    if not isinstance(node, dict):
        raise ValueError(f"{path}: {part!r} is not inside a mapping")
    if part not in node:
        if not create:
            raise ValueError(f"{path}: no key {part!r}")
        node[part] = {}
    return node[part]


def _is_number(value: object) -> bool:
    # bool is an int to Python, but `step: true` is a typo, not 1
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


MAX_SCENARIOS = 10_000  # a study beyond this is a typo in a range, or several studies


def axis_values(spec: object) -> list:
    """An axis's values: a non-empty list as written, or a {start, stop, step} range."""
    if isinstance(spec, list) and spec:
        return spec
    if isinstance(spec, dict) and set(spec) == {"start", "stop", "step"}:
        start, stop, step = spec["start"], spec["stop"], spec["step"]
        if not all(_is_number(v) for v in (start, stop, step)) or step <= 0 or stop < start:
            raise ValueError(f"range needs numbers with step > 0 and stop >= start (got {spec})")
        count = int((stop - start) / step + 1e-9) + 1
        if count > MAX_SCENARIOS:
            raise ValueError(f"range gives {count} values, more than a study's {MAX_SCENARIOS} scenarios "
                             f"(got {spec})")
        values = [start + i * step for i in range(count)]
        return [round(v, 12) if isinstance(v, float) else v for v in values]
    raise ValueError(f"values must be a non-empty list or {{start, stop, step}} (got {spec!r})")


def scenario_id(scenario: Scenario) -> str:
    """Stable id: hash of the validated scenario's canonical JSON, so spellings
    that validate alike (90 and 90.0, a default written out or left to the
    schema) give the same id."""
    canonical = json.dumps(scenario.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()[:12]


def expand(raw: dict, source: str) -> list[tuple[dict, dict]]:
    """Every scenario of a raw study (one if it has no sweep), as pairs of
    (swept values by dotted path, the study with them applied and without
    ``sweep``, ``name``, ``description``, ``calibration`` and ``reference``)."""
    base = copy.deepcopy(raw)
    sweep = base.pop("sweep", None) or {}
    base.pop("name", None)
    base.pop("description", None)
    # A calibration study's scenarios are its base config; the fit itself is
    # pipeline.run.calibrate's (its block is validated there).
    base.pop("calibration", None)
    base.pop("reference", None)
    problems = []
    if not isinstance(sweep, dict) or set(sweep) - {"grid", "zip", "warm_start"}:
        raise StudyError([f"{source}: sweep: allowed keys are grid, zip and warm_start (got {sweep!r})"])
    axes: dict[str, list] = {}
    for kind in ("grid", "zip"):
        entries = sweep.get(kind)
        if entries is None:
            continue
        if not isinstance(entries, dict):
            problems.append(f"{source}: sweep.{kind}: must be a mapping of dotted paths to values "
                            f"(got {entries!r})")
            continue
        for path, spec in entries.items():
            try:
                parse_path(path)
            except ValueError as error:
                # the key itself is the bad value, shown quoted after "got"
                problems.append(f"{source}: sweep.{kind}: {error}")
                continue
            try:
                axes[(kind, path)] = axis_values(spec)
            except ValueError as error:
                problems.append(f"{source}: sweep.{kind}.{path}: {error}")
    problems += [f"{source}: sweep: {path} is swept more than once (in grid and in zip)"
                 for kind, path in axes if kind == "grid" and ("zip", path) in axes]
    zipped = [(path, values) for (kind, path), values in axes.items() if kind == "zip"]
    if len({len(v) for _, v in zipped}) > 1:
        problems.append(f"{source}: sweep.zip: axes must have equal lengths "
                        f"(got {', '.join(f'{p}: {len(v)}' for p, v in zipped)})")
    grid = [(path, values) for (kind, path), values in axes.items() if kind == "grid"]
    total = math.prod(len(v) for _, v in grid) * (len(zipped[0][1]) if zipped else 1)
    if total > MAX_SCENARIOS:
        problems.append(f"{source}: sweep: {total} scenarios, more than a study's {MAX_SCENARIOS}; "
                        f"split it into several studies")
    if problems:
        raise StudyError(problems)
    along = sweep.get("warm_start")
    if along is not None:
        numeric = {path: all(_is_number(v) for v in values) for (_, path), values in axes.items()}
        if not isinstance(along, str) or along not in numeric:
            problems.append(f"{source}: sweep.warm_start: must be one of the swept paths "
                            f"({', '.join(sorted(numeric)) or 'none'}) (got {along!r})")
        elif not numeric[along]:
            problems.append(f"{source}: sweep.warm_start: {along} must sweep numbers, so that its "
                            f"scenarios have neighbours")
    if problems:
        raise StudyError(problems)
    zip_rows = list(zip(*[values for _, values in zipped])) if zipped else [()]
    grid_rows = itertools.product(*[values for _, values in grid])
    scenarios = []
    for grid_row, zip_row in itertools.product(list(grid_rows), zip_rows):
        parameters = dict(zip([p for p, _ in grid], grid_row)) | dict(zip([p for p, _ in zipped], zip_row))
        swept = copy.deepcopy(base)
        for path, value in parameters.items():
            try:
                set_path(swept, parse_path(path), value, path)
            except ValueError as error:
                problems.append(f"{source}: sweep: {error}")
        scenarios.append((parameters, swept))
    if problems:
        raise StudyError(sorted(set(problems)))
    return scenarios


CHAIN_LENGTH = 16  # scenarios per warm-start chain: a constant, so results never depend on the worker count


def warm_lines(parameters: list[dict], along: str | None) -> list[list[int]]:
    """The scenarios (by index) that differ only in ``along``, each line
    ordered by its value: a scenario's neighbours on its line are the
    scenarios next to it along that axis. Without ``along`` every scenario
    is a line of its own."""
    if along is None:
        return [[i] for i in range(len(parameters))]
    lines: dict[str, list[int]] = {}
    for i, values in enumerate(parameters):
        others = json.dumps({k: v for k, v in values.items() if k != along}, sort_keys=True, default=str)
        lines.setdefault(others, []).append(i)
    return [sorted(members, key=lambda i: parameters[i][along]) for members in lines.values()]


def warm_chains(lines: list[list]) -> list[list]:
    """The lines cut into chains of CHAIN_LENGTH that run in order, each
    scenario warm-started from the optimum of the one before it."""
    return [line[i:i + CHAIN_LENGTH] for line in lines for i in range(0, len(line), CHAIN_LENGTH)]


# A swept setting that is also a summary column keeps the column's name.
_PARAMETER_COLUMNS = {"optimizer.method": "method"}


def parameter_column(path: str) -> str:
    """The summary column of a swept dotted path."""
    return _PARAMETER_COLUMNS.get(path, path)
