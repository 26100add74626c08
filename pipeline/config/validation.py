"""Scenarios validated: the schedule's time grid checked, train defaults merged into each train."""
from __future__ import annotations

import math

from pydantic import ValidationError

from pipeline.config.errors import StudyError, _field_value, describe_errors
from pipeline.config.numerics import Numerics
from pipeline.config.scenario import Scenario
from pipeline.config.study_blocks import expand_services
from pipeline.config.trains import DepartureWindow, DwellWindow, RunTimeWindow, Stop, Train


def schedule_problems(resolved: dict) -> list[str]:
    """Departures and run times off the ``numerics.time_step_s`` grid.

    Checked on the mapping, not in a Scenario validator: pydantic skips those
    once any field has an error, and this check should be reported with them.
    """
    dt = _field_value(Numerics, "time_step_s", resolved.get("numerics", {}))
    trains = resolved.get("trains")
    if dt is None or not isinstance(trains, list):
        return []
    problems = []
    for j, train in enumerate(trains):
        departure = _field_value(Train, "departure_s", train)
        if isinstance(departure, DepartureWindow):
            problems += _window_off_grid(f"trains[{j}].departure_s", departure, dt)
        else:
            problems += _off_grid(f"trains[{j}].departure_s", departure, dt)
        problems += _off_grid(f"trains[{j}].run_time_s", _field_value(Train, "run_time_s", train), dt)
        stops = train.get("stops") if isinstance(train, dict) else None
        for i, stop in enumerate(stops if isinstance(stops, list) else []):
            for key in ("run_time_s", "arrival_s", "dwell_s"):
                value = _field_value(Stop, key, stop)
                path = f"trains[{j}].stops[{i}].{key}"
                problems += (_window_off_grid(path, value, dt) if isinstance(value, (DwellWindow, RunTimeWindow))
                             else _off_grid(path, value, dt))
    return problems


def _window_off_grid(path: str, window: DepartureWindow | DwellWindow | RunTimeWindow, dt: float) -> list[str]:
    """A free departure's, dwell's or running time's bounds and start off the grid; where
    no start is given, its midpoint, which the search would start at."""
    problems = [p for key in (*window.BOUNDS, "start_s")
                for p in _off_grid(f"{path}.{key}", getattr(window, key), dt)]
    if window.start_s is None and _off_grid(path, window.initial_s, dt):
        problems.append(f"{path}.start_s: none starts the search at the window's midpoint {window.initial_s:g} s, "
                        f"not a multiple of numerics.time_step_s={dt}: give start_s")
    return problems


def _off_grid(path: str, value: float | None, dt: float) -> list[str]:
    if value is None or not math.isfinite(value):
        return []  # missing or not a number: the schema's own error says so
    steps = value / dt
    if not math.isfinite(steps) or abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        return [f"{path}: must be a multiple of numerics.time_step_s={dt} (got {value})"]
    return []


def validate_scenario(resolved: dict) -> Scenario:
    """Validate one resolved scenario mapping; raise StudyError with every
    problem, one line each, without the file name."""
    try:
        scenario, problems = Scenario.model_validate(resolved), []
    except ValidationError as error:
        scenario, problems = None, describe_errors(error)
    problems += schedule_problems(resolved)
    if problems:
        raise StudyError(problems)
    return scenario


def deep_merge(base: dict, override: dict) -> dict:
    """Mappings merge key by key; anything else in ``override`` replaces.

    A mapping that names a ``model`` other than the one it overrides replaces
    it too: its keys belong to another class of a tagged union.
    """
    merged = dict(base)
    for key, value in override.items():
        old = merged.get(key)
        if isinstance(value, dict) and isinstance(old, dict) and _same_model(old, value):
            merged[key] = deep_merge(old, value)
        else:
            merged[key] = value
    return merged


def _same_model(base: dict, override: dict) -> bool:
    """False when ``override`` names a ``model`` tag other than ``base``'s."""
    return override.get("model", base.get("model")) == base.get("model")


def apply_train_defaults(raw: dict) -> dict:
    """``raw`` with its services expanded to trains and without
    ``train_defaults``, merged under every train (the train's own keys win).
    Raises StudyError if they are not a mapping."""
    resolved = dict(expand_services(raw))
    defaults = resolved.pop("train_defaults", {})
    if not isinstance(defaults, dict):
        raise StudyError([f"train_defaults: must be a mapping of train keys (got {defaults!r})"])
    if isinstance(resolved.get("trains"), list):
        resolved["trains"] = [deep_merge(defaults, t) if isinstance(t, dict) else t
                              for t in resolved["trains"]]
    return resolved
