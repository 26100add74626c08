"""The study schema: the single source of truth for keys, units and defaults.

A study file holds one scenario's configuration plus an optional ``sweep``
that varies any of its values (:mod:`pipeline.sweep`). Every scenario is
validated before any compute starts; all problems are collected and reported
as ``file: dotted.path: message (got value)``.
"""
from __future__ import annotations

import difflib
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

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
    newton_tolerance_V: Positive = 1e-8
    newton_max_iterations: Annotated[int, Field(ge=1)] = 60
    newton_max_step_V: Positive = 100.0
    fallback_bisections: Annotated[int, Field(ge=1)] = 30


class BaselineDriver(Strict):
    """Full traction, coast (or cruise), brake: tuned per train to arrive on time."""
    brake_fraction: Share = 0.9
    speed_bisections: Annotated[int, Field(ge=1)] = 40
    tuning_passes: Annotated[int, Field(ge=1)] = 3


class Scenario(Strict):
    """Everything one run needs, all values resolved."""
    feeding: Feeding
    line: Line
    trains: list[Train] = Field(min_length=1)
    numerics: Numerics = Numerics()
    baseline_driver: BaselineDriver = BaselineDriver()

    @model_validator(mode="after")
    def _schedule_on_grid(self):
        dt = self.numerics.time_step_s
        problems = []
        for j, train in enumerate(self.trains):
            for key in ("departure_s", "run_time_s"):
                steps = getattr(train, key) / dt
                if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                    problems.append(f"trains[{j}].{key}: must be a multiple of numerics.time_step_s="
                                    f"{dt} (got {getattr(train, key)})")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class StudyError(Exception):
    """All problems of a study file, one line each."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


def format_location(loc: tuple) -> str:
    """('trains', 1, 'departure_s') -> 'trains[1].departure_s'."""
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in ("parametric", "table", "jnr_emu", "davis"):
            continue  # discriminator tags, not keys the user wrote
        else:
            text += f".{part}" if text else str(part)
    return text


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The schema class that owns the last key of a location, for did-you-mean."""
    model: Any = Scenario
    for part in loc[:-1]:
        if isinstance(part, int) or model is None:
            continue
        if part in ("parametric", "table", "jnr_emu", "davis"):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        annotation = field.annotation
        model = _schema_class(annotation)
    return model


def _schema_class(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = _schema_class(arg)
        if found is not None:
            return found
    return None


def describe_errors(error: ValidationError, prefix: str = "") -> list[str]:
    """One line per problem: dotted path, what is allowed, the value found."""
    lines = []
    for item in error.errors():
        loc = item["loc"]
        path = prefix + format_location(loc)
        if item["type"] == "extra_forbidden":
            owner = _model_at(loc)
            known = list(owner.model_fields) if owner else []
            close = difflib.get_close_matches(str(loc[-1]), known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else (f"; allowed: {', '.join(known)}" if known else "")
            lines.append(f"{path}: unknown key{hint}")
            continue
        message = item["msg"].removeprefix("Value error, ")
        if item["type"] == "value_error" or "input" not in item:
            lines.append(f"{path}: {message}" if path else message)
        else:
            lines.append(f"{path}: {message} (got {item['input']!r})")
    return lines


def validate_scenario(resolved: dict, source: str, label: str = "") -> Scenario:
    """Validate one resolved scenario dict; raise StudyError with every problem."""
    try:
        return Scenario.model_validate(resolved)
    except ValidationError as error:
        where = f"{source}: " + (f"scenario {label}: " if label else "")
        raise StudyError([where + line for line in describe_errors(error)]) from None


def deep_merge(base: dict, override: dict) -> dict:
    """Mappings merge key by key; anything else in ``override`` replaces."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _read_with_bases(path: Path) -> dict:
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise StudyError([f"{path}: no such study file"]) from None
    except yaml.YAMLError as error:
        raise StudyError([f"{path}: not valid YAML: {error}"]) from None
    if not isinstance(raw, dict):
        raise StudyError([f"{path}: must be a mapping of keys (got {type(raw).__name__})"])
    bases = raw.pop("base", [])
    for base in [bases] if isinstance(bases, str) else bases:
        raw = deep_merge(_read_with_bases(path.parent / base), raw)
    return raw


def read_study(path: str | Path) -> dict:
    """A study file with its ``base`` files merged in (the study's own keys
    win) and ``train_defaults`` merged under every train. Returns the raw
    mapping, not yet validated."""
    raw = _read_with_bases(Path(path))
    defaults = raw.pop("train_defaults", None)
    if isinstance(defaults, dict) and isinstance(raw.get("trains"), list):
        raw["trains"] = [deep_merge(defaults, t) if isinstance(t, dict) else t for t in raw["trains"]]
    return raw
