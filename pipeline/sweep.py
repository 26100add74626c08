"""Scenarios from a study's sweep axes, and their stable ids.

``sweep.grid`` axes combine as a product, ``sweep.zip`` axes advance together;
the two combine as a product. An axis is a dotted path into the scenario
(``trains[1].departure_s``, ``trains[*].squeeze_start_V``) and its values: a
list, or ``{start, stop, step}`` with ``stop`` included when on the grid.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass

from pipeline.config import StudyError

_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+|\*)\]|\.")


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario of a study: its resolved config and the swept values."""
    study: str
    scenario_id: str
    parameters: dict      # dotted path -> value, for the summary columns
    resolved: dict        # the full config, every sweep applied


def parse_path(path: str) -> list:
    """'trains[1].departure_s' -> ['trains', 1, 'departure_s'] ('*' kept)."""
    parts: list = []
    position = 0
    for match in _TOKEN.finditer(path):
        if match.start() != position:
            break
        position = match.end()
        name, index = match.groups()
        if name:
            parts.append(name)
        elif index:
            parts.append("*" if index == "*" else int(index))
    if position != len(path) or not parts or not isinstance(parts[0], str):
        raise ValueError(f"not a dotted path (got {path!r})")
    return parts


def set_path(config: dict, parts: list, value, path: str) -> None:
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


def _child(node, part, path, create):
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


def axis_values(spec, path: str) -> list:
    if isinstance(spec, list) and spec:
        return spec
    if isinstance(spec, dict) and set(spec) == {"start", "stop", "step"}:
        start, stop, step = spec["start"], spec["stop"], spec["step"]
        if not all(isinstance(v, (int, float)) for v in (start, stop, step)) or step <= 0 or stop < start:
            raise ValueError(f"{path}: range needs numbers with step > 0 and stop >= start (got {spec})")
        count = int((stop - start) / step + 1e-9) + 1
        values = [start + i * step for i in range(count)]
        return [round(v, 12) if isinstance(v, float) else v for v in values]
    raise ValueError(f"{path}: values must be a non-empty list or {{start, stop, step}} (got {spec!r})")


def scenario_id(resolved: dict) -> str:
    """Stable id: hash of the canonical JSON of the resolved config."""
    canonical = json.dumps(resolved, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:12]


def expand(raw: dict, study: str, source: str) -> list[ScenarioSpec]:
    """Every scenario of a study (one if it has no sweep)."""
    base = copy.deepcopy(raw)
    sweep = base.pop("sweep", None) or {}
    base.pop("name", None)
    base.pop("description", None)
    problems = []
    if not isinstance(sweep, dict) or set(sweep) - {"grid", "zip"}:
        raise StudyError([f"{source}: sweep: allowed keys are grid and zip (got {sweep!r})"])
    axes: dict[str, list] = {}
    for kind in ("grid", "zip"):
        for path, spec in (sweep.get(kind) or {}).items():
            try:
                parse_path(path)
                axes[(kind, path)] = axis_values(spec, path)
            except ValueError as error:
                problems.append(f"{source}: sweep.{kind}.{error}")
    zipped = [(path, values) for (kind, path), values in axes.items() if kind == "zip"]
    if len({len(v) for _, v in zipped}) > 1:
        problems.append(f"{source}: sweep.zip: axes must have equal lengths "
                        f"(got {', '.join(f'{p}: {len(v)}' for p, v in zipped)})")
    if problems:
        raise StudyError(problems)
    grid = [(path, values) for (kind, path), values in axes.items() if kind == "grid"]
    zip_rows = list(zip(*[values for _, values in zipped])) if zipped else [()]
    grid_rows = itertools.product(*[values for _, values in grid])
    specs = []
    for grid_row, zip_row in itertools.product(list(grid_rows), zip_rows):
        parameters = dict(zip([p for p, _ in grid], grid_row)) | dict(zip([p for p, _ in zipped], zip_row))
        resolved = copy.deepcopy(base)
        for path, value in parameters.items():
            try:
                set_path(resolved, parse_path(path), value, path)
            except ValueError as error:
                problems.append(f"{source}: sweep: {error}")
        specs.append(ScenarioSpec(study, scenario_id(resolved), parameters, resolved))
    if problems:
        raise StudyError(sorted(set(problems)))
    return specs
