"""A study file in, validated scenarios out: every problem found before compute."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline import config, model, sweep


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    scenarios: tuple[sweep.ScenarioSpec, ...]


def load(path: str | Path) -> Study:
    """Read, expand and validate a study; raise config.StudyError listing
    every problem of every scenario (each reported once)."""
    source = str(path)
    raw = config.read_study(path)
    name = raw.get("name", Path(path).stem)
    specs = sweep.expand(raw, name, source)
    problems: list[str] = []
    for spec in specs:
        label = ", ".join(f"{k}={v}" for k, v in spec.parameters.items())
        try:
            model.case_model(config.validate_scenario(spec.resolved, source, label))
        except config.StudyError as error:
            problems += [p for p in error.problems if p not in problems]
    if problems:
        raise config.StudyError(problems)
    return Study(name, source, tuple(specs))


def case_of(spec: sweep.ScenarioSpec) -> model.CaseModel:
    return model.case_model(config.Scenario.model_validate(spec.resolved))
