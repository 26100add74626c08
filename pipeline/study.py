"""A study file in, validated scenarios out: every problem found before compute."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from pipeline import config, model, sweep


# --smoke: the whole pipeline on a coarse grid with a short optimiser budget
# and a few scenarios spread over the sweep; for checking that a study runs
# end to end, not for its numbers.
SMOKE_OVERRIDES = {
    "numerics": {"time_step_s": 0.5},
    "optimizer": {"max_iterations": 15, "control_interval_s": 2.0},
    "baseline_driver": {"speed_bisections": 12, "tuning_passes": 1},
}
SMOKE_SCENARIOS = 3


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    scenarios: tuple[sweep.ScenarioSpec, ...]
    reference: config.Reference | None = None


def load(path: str | Path, smoke: bool = False) -> Study:
    """Read, expand and validate a study; raise config.StudyError listing
    every problem of every scenario (each reported once). ``smoke`` applies
    SMOKE_OVERRIDES and keeps SMOKE_SCENARIOS scenarios.

    Order matters: the sweep applies to the raw study, so it can vary
    ``train_defaults``; then those are merged under the trains; then each
    scenario is validated and gets its id from the validated config.
    """
    source = str(path)
    raw = config.read_study(path)
    name = raw.get("name", Path(path).stem)
    specs: list[sweep.ScenarioSpec] = []
    problems: list[str] = []
    expanded = sweep.expand(raw, source)
    if smoke:
        keep = sorted(set(round(i * (len(expanded) - 1) / max(SMOKE_SCENARIOS - 1, 1))
                          for i in range(SMOKE_SCENARIOS)))
        expanded = [(p, config.deep_merge(r, SMOKE_OVERRIDES)) for i, (p, r) in enumerate(expanded)
                    if i in keep]
        name += "_smoke"
    for parameters, swept in expanded:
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
    reference = None
    if "reference" in raw:
        try:
            reference = config.Reference.model_validate(raw["reference"])
        except ValidationError as error:
            problems += [f"{source}: reference.{line}" for line in config.describe_errors(error)]
    if problems:
        raise config.StudyError(problems)
    return Study(name, source, tuple(specs), reference)


def case_of(spec: sweep.ScenarioSpec) -> model.CaseModel:
    return model.case_model(config.Scenario.model_validate(spec.resolved))
