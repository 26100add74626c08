"""The study schema: the single source of truth for keys, units and defaults.

A study file holds one scenario's configuration plus an optional ``sweep``
that varies any of its values (:mod:`pipeline.sweep`). Every scenario is
validated before any compute starts; all problems are collected and reported
as ``file: dotted.path: message (got value)``.
"""
from __future__ import annotations

import difflib
import functools
import math
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Share = Annotated[float, Field(gt=0, le=1)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Car(Strict):
    count: Annotated[int, Field(ge=1)]
    empty_mass_kg: Positive
    rotary_allowance: Annotated[float, Field(ge=0, le=1)]
    motored: bool


class ParametricTraction(Strict):
    """VVVF envelope at base voltage: constant force F0 = M_eff a_max, then
    constant power, then F ~ 1/v^2 (Fig. 2a)."""
    model: Literal["parametric"] = "parametric"
    max_accel_kmh_per_s: Positive
    constant_force_until_kmh: Positive
    constant_power_until_kmh: Positive

    @model_validator(mode="after")
    def _corners_ordered(self):
        if self.constant_power_until_kmh < self.constant_force_until_kmh:
            raise ValueError(
                f"constant_power_until_kmh must be >= constant_force_until_kmh "
                f"(got {self.constant_power_until_kmh} < {self.constant_force_until_kmh})")
        return self


class ParametricBrake(Strict):
    """Electric brake envelope at base voltage: the full blended deceleration's
    force up to the corner, then constant power."""
    model: Literal["parametric"] = "parametric"
    constant_force_until_kmh: Positive


class ForceTable(Strict):
    """F_max or B_max at base voltage, linearly interpolated in speed."""
    model: Literal["table"]
    speed_kmh: list[NonNegative]
    force_N: list[NonNegative]

    @model_validator(mode="after")
    def _table_shape(self):
        if len(self.speed_kmh) != len(self.force_N) or len(self.speed_kmh) < 2:
            raise ValueError(
                f"speed_kmh and force_N need the same length >= 2 "
                f"(got {len(self.speed_kmh)} and {len(self.force_N)})")
        if self.speed_kmh[0] != 0 or any(b <= a for a, b in zip(self.speed_kmh, self.speed_kmh[1:])):
            raise ValueError(f"speed_kmh must start at 0 and increase (got {self.speed_kmh})")
        return self


class JnrEmuResistance(Strict):
    """JNR EMU formula, R [kgf] = (a_M + b_M V) W_M + (a_T + b_T V) W_T
    + (c_front + c_car (n - 1)) V^2, V in km/h, W in t of motor / trailer cars."""
    model: Literal["jnr_emu"] = "jnr_emu"
    motor_a_kgf_per_t: NonNegative = 1.65
    motor_b_kgf_per_t_kmh: NonNegative = 0.0247
    trailer_a_kgf_per_t: NonNegative = 0.78
    trailer_b_kgf_per_t_kmh: NonNegative = 0.0028
    front_c_kgf_per_kmh2: NonNegative = 0.028
    car_c_kgf_per_kmh2: NonNegative = 0.0078


class DavisResistance(Strict):
    model: Literal["davis"]
    a_N: NonNegative
    b_N_per_mps: NonNegative
    c_N_per_mps2: NonNegative


class Train(Strict):
    name: str
    origin_m: float
    destination_m: float
    departure_s: NonNegative
    run_time_s: Positive
    cars: list[Car] = Field(min_length=1)
    passenger_load_kg_per_car: NonNegative
    max_decel_kmh_per_s: Positive
    traction: Annotated[ParametricTraction | ForceTable, Field(discriminator="model")]
    electric_brake: Annotated[ParametricBrake | ForceTable, Field(discriminator="model")]
    running_resistance: Annotated[JnrEmuResistance | DavisResistance, Field(discriminator="model")]
    base_voltage_V: Positive = 1500.0
    eta_motoring: Share
    eta_braking: Share
    squeeze_start_V: Positive
    squeeze_end_V: Positive
    max_current_A: Positive | None = None
    aux_power_W: NonNegative = 0.0

    @model_validator(mode="after")
    def _consistent(self):
        if self.squeeze_end_V <= self.squeeze_start_V:
            raise ValueError(f"squeeze_end_V must be > squeeze_start_V "
                             f"(got {self.squeeze_end_V} <= {self.squeeze_start_V})")
        if self.destination_m == self.origin_m:
            raise ValueError(f"destination_m must differ from origin_m (got {self.origin_m} for both)")
        return self


class Substation(Strict):
    position_m: float
    emf_V: Positive
    resistance_ohm: Positive


class Feeding(Strict):
    line_resistance_ohm_per_m: NonNegative
    min_voltage_V: Positive
    substations: list[Substation] = Field(min_length=1)


class ProfilePoint(Strict):
    start_m: float
    value: float


class Line(Strict):
    """Piecewise-constant profiles; each point's value holds from start_m to
    the next point (the first also before, the last also after)."""
    grade_permille: list[ProfilePoint] = Field(default_factory=lambda: [ProfilePoint(start_m=0.0, value=0.0)])
    speed_limit_kmh: list[ProfilePoint] = Field(min_length=1)

    @model_validator(mode="after")
    def _profiles(self):
        for name in ("grade_permille", "speed_limit_kmh"):
            starts = [p.start_m for p in getattr(self, name)]
            if not starts or any(b <= a for a, b in zip(starts, starts[1:])):
                raise ValueError(f"{name}: start_m must increase (got {starts})")
        if any(p.value <= 0 for p in self.speed_limit_kmh):
            raise ValueError(f"speed_limit_kmh values must be > 0 (got {[p.value for p in self.speed_limit_kmh]})")
        return self


class Numerics(Strict):
    time_step_s: Positive = 0.1
    # The paper's mollifiers (sec. 2.4): optima sit on these corners (braking
    # just short of squeezing, the electric brake at its limit), and a kink
    # there stalls the optimisers.
    # Half-width of the rounded corner at squeeze_start_V [V].
    squeeze_smoothing_V: Positive = 2.0
    # Half-width of the rounded corner of min(brake demand, B_max), as a
    # share of the full blended brake force [-].
    electric_brake_blend: Annotated[float, Field(gt=0, lt=0.5)] = 0.005
    newton_tolerance_V: Positive = 1e-8
    newton_max_iterations: Annotated[int, Field(ge=1)] = 60
    newton_max_step_V: Positive = 100.0
    fallback_bisections: Annotated[int, Field(ge=1)] = 30


class BaselineDriver(Strict):
    """Full traction, coast (or cruise), brake: tuned per train to arrive on time."""
    brake_fraction: Share = 0.9
    speed_bisections: Annotated[int, Field(ge=1)] = 24
    tuning_passes: Annotated[int, Field(ge=1)] = 2


class Optimizer(Strict):
    """How the optimal controls are found (pipeline.optimize, MODEL.md sec. 4)."""
    method: Literal["lbfgsb", "exact_cg", "algorithm3"] = "lbfgsb"
    max_iterations: Annotated[int, Field(ge=1)] = 2000
    max_outer_iterations: Annotated[int, Field(ge=1)] = 8
    # Converged (exact methods) when no command moved over its range could
    # lower J' by more than this share of J', to first order (at kinks of J',
    # as probed by moving the commands the gradient names).
    stationarity_rtol: Positive = 1e-4
    # A restart of L-BFGS-B that gains less than this share of J' does not
    # pay; Algorithm III has settled when J' moves by less between iterations.
    energy_rtol: Positive = 1e-6
    voltage_tolerance_V: Positive = 0.1
    # The voltage test looks only where a train exchanges this much current:
    # with no current anywhere the line's voltage is not determined.
    voltage_check_min_current_A: Positive = 1.0
    # Controls are held over intervals of this length from each departure.
    control_interval_s: Positive = 1.0
    position_tolerance_m: Positive = 0.5
    speed_tolerance_mps: Positive = 0.05
    # Eqn (11): p_j1 (s(t_f) - L)^2 + p_j2 v(t_f)^2, the same for every train.
    position_penalty_J_per_m2: Positive = 1e6
    speed_penalty_J_per_mps2: Positive = 1e7
    # Speed limit (7) as dt * weight * (mean over the step of max(0, v - v_max)^2).
    overspeed_penalty_J_per_mps2_s: Positive = 1e7


class Scenario(Strict):
    """Everything one run needs, all values resolved. Use
    :func:`validate_scenario`, which also checks the schedule's time grid."""
    feeding: Feeding
    line: Line
    trains: list[Train] = Field(min_length=1)
    numerics: Numerics = Numerics()
    baseline_driver: BaselineDriver = BaselineDriver()
    optimizer: Optimizer = Optimizer()


class CalibrationCase(Strict):
    set: dict[str, float | str]          # dotted path -> value for this case
    target_energy_MJ: Positive


class Calibration(Strict):
    """A calibration study's fit (pipeline.calibrate): ``parameter`` (a dotted
    path) in [lower, upper] such that the ``fit`` case's optimal J is its target."""
    parameter: str
    lower: float
    upper: float
    fit: CalibrationCase
    predict: list[CalibrationCase] = Field(default_factory=list)
    tolerance: Positive = 10.0  # on the parameter, in its unit


class Reference(Strict):
    """Published energies to set the results beside (a study-level block)."""
    source: str
    parameter: str                        # the dotted path the energies are keyed by
    energy_MJ: dict[float, Positive]      # parameter value -> published energy J


def _without_required(node):
    if isinstance(node, dict):
        return {k: _without_required(v) for k, v in node.items() if k != "required"}
    if isinstance(node, list):
        return [_without_required(v) for v in node]
    return node


def study_json_schema() -> dict:
    """JSON Schema of a study file, for editors (studies/schema.json).

    Nothing is required at any level, since base files and train_defaults
    may supply any key; unknown keys are still errors, which is what catches
    typos while typing. The full check is ``python -m pipeline validate``.
    """
    schema = _without_required(Scenario.model_json_schema())
    defs = schema.setdefault("$defs", {})
    defs.update(_without_required(Calibration.model_json_schema(ref_template="#/$defs/{model}"))
                .get("$defs", {}))
    defs["Calibration"] = {k: v for k, v in _without_required(
        Calibration.model_json_schema(ref_template="#/$defs/{model}")).items() if k != "$defs"}
    defs["Reference"] = _without_required(Reference.model_json_schema())
    axis = {"anyOf": [{"type": "array", "minItems": 1},
                      {"type": "object", "additionalProperties": False,
                       "properties": {k: {"type": "number"} for k in ("start", "stop", "step")}}]}
    schema["properties"].update({
        "name": {"type": "string"},
        "description": {"type": "string"},
        "base": {"anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}]},
        "train_defaults": {"$ref": "#/$defs/Train"},
        "sweep": {"type": "object", "additionalProperties": False, "properties": {
            kind: {"type": "object", "additionalProperties": axis} for kind in ("grid", "zip")}},
        "calibration": {"$ref": "#/$defs/Calibration"},
        "reference": {"$ref": "#/$defs/Reference"},
    })
    schema["title"] = "runcurve study"
    return schema


class StudyError(Exception):
    """All problems of a study file, one line each."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


def locate(loc: tuple) -> tuple[str, type[BaseModel] | None]:
    """A pydantic error location as the user wrote it, and the schema class
    owning its last key: ('trains', 0, 'traction', 'table', 'forse_N') ->
    ('trains[0].traction.forse_N', ForceTable).

    Pydantic puts a tagged union's ``model`` tag in the location: it selects
    the union's class and is not a key of the file.
    """
    text, owner, classes = "", None, [Scenario]
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
            continue
        tagged = [c for c in classes if _tag(c) == part]
        if tagged:
            classes = tagged
            continue
        text += f".{part}" if text else str(part)
        owner = classes[0] if len(classes) == 1 else None
        field = owner.model_fields.get(part) if owner else None
        classes = _schema_classes(field.annotation) if field else []
    return text, owner


def _tag(model: type[BaseModel]) -> str | None:
    field = model.model_fields.get("model")
    return typing.get_args(field.annotation)[0] if field else None


def _schema_classes(annotation) -> list[type[BaseModel]]:
    """The schema classes inside an annotation (through list, union, Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [c for arg in typing.get_args(annotation) for c in _schema_classes(arg)]


def describe_errors(error: ValidationError) -> list[str]:
    """One line per problem: dotted path, what is allowed, the value found."""
    lines = []
    for item in error.errors():
        path, owner = locate(item["loc"])
        if item["type"] == "extra_forbidden":
            loc = item["loc"]
            known = list(owner.model_fields) if owner else []
            close = difflib.get_close_matches(str(loc[-1]), known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else (f"; allowed: {', '.join(known)}" if known else "")
            lines.append(f"{path}: unknown key{hint}")
            continue
        message = item["msg"].removeprefix("Value error, ")
        # A missing key's input is its parent mapping: nothing worth showing.
        if item["type"] in ("value_error", "missing") or "input" not in item:
            lines.append(f"{path}: {message}" if path else message)
        else:
            lines.append(f"{path}: {message} (got {item['input']!r})")
    return lines


@functools.cache
def _field_adapter(model: type[BaseModel], key: str) -> TypeAdapter:
    field = model.model_fields[key]
    return TypeAdapter(Annotated[field.annotation, field])


def _field_value(model: type[BaseModel], key: str, data) -> Any:
    """``data[key]`` as the schema field holds it (its default when absent), or
    None when missing or invalid: pydantic's own report covers those."""
    if not isinstance(data, dict):
        return None
    if key not in data:
        field = model.model_fields[key]
        return None if field.is_required() else field.get_default()
    try:
        return _field_adapter(model, key).validate_python(data[key])
    except ValidationError:
        return None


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
        for key in ("departure_s", "run_time_s"):
            value = _field_value(Train, key, train)
            if value is None:
                continue
            steps = value / dt
            if not math.isfinite(steps) or abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                problems.append(f"trains[{j}].{key}: must be a multiple of numerics.time_step_s="
                                f"{dt} (got {value})")
    return problems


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


def _read_with_bases(path: Path, reading: tuple[Path, ...] = ()) -> dict:
    """``reading``: the files that include this one, to catch cycles."""
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise StudyError([f"{path}: no such study file"]) from None
    except yaml.YAMLError as error:
        raise StudyError([f"{path}: not valid YAML: {error}"]) from None
    if not isinstance(raw, dict):
        raise StudyError([f"{path}: must be a mapping of keys (got {type(raw).__name__})"])
    bases = raw.pop("base", [])
    bases = [bases] if isinstance(bases, str) else bases
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise StudyError([f"{path}: base: must be a file name or a list of file names (got {bases!r})"])
    reading = (*reading, path.resolve())
    for base in bases:
        if (path.parent / base).resolve() in reading:
            cycle = " -> ".join(p.name for p in reading)
            raise StudyError([f"{path}: base: {base!r} makes a cycle of base files ({cycle} -> {base})"])
        raw = deep_merge(_read_with_bases(path.parent / base, reading), raw)
    return raw


def read_study(path: str | Path) -> dict:
    """A study file with its ``base`` files merged in (the study's own keys
    win). Returns the raw mapping, ``train_defaults`` and ``sweep`` still in
    it, so a sweep can vary train_defaults too (:func:`apply_train_defaults`)."""
    return _read_with_bases(Path(path))


def apply_train_defaults(raw: dict) -> dict:
    """``raw`` without ``train_defaults``, merged under every train (the
    train's own keys win). Raises StudyError if they are not a mapping."""
    resolved = dict(raw)
    defaults = resolved.pop("train_defaults", {})
    if not isinstance(defaults, dict):
        raise StudyError([f"train_defaults: must be a mapping of train keys (got {defaults!r})"])
    if isinstance(resolved.get("trains"), list):
        resolved["trains"] = [deep_merge(defaults, t) if isinstance(t, dict) else t
                              for t in resolved["trains"]]
    return resolved
