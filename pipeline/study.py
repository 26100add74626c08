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
    every problem of every scenario (each reported once).

    Order matters: the sweep applies to the raw study, so it can vary
    ``train_defaults``; then those are merged under the trains; then each
    scenario is validated and gets its id from the validated config.
    """
    source = str(path)
    raw = config.read_study(path)
    name = raw.get("name", Path(path).stem)
    specs: list[sweep.ScenarioSpec] = []
    problems: list[str] = []
    for parameters, swept in sweep.expand(raw, source):
        label = ", ".join(f"{k}={v}" for k, v in parameters.items())
        where = f"{source}: " + (f"scenario {label}: " if label else "")
        try:
            resolved = config.apply_train_defaults(swept)
            scenario = config.validate_scenario(resolved)
            model.case_model(scenario)  # checks only the model can make, e.g. a force table's reach
        except config.StudyError as error:
            problems += [where + p for p in error.problems if where + p not in problems]
            continue
        specs.append(sweep.ScenarioSpec(name, sweep.scenario_id(scenario), parameters, resolved))
    if problems:
        raise config.StudyError(problems)
    return Study(name, source, tuple(specs))


def case_of(spec: sweep.ScenarioSpec) -> model.CaseModel:
    return model.case_model(config.Scenario.model_validate(spec.resolved))
