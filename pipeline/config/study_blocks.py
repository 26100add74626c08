"""Study-level blocks beside a scenario's keys: calibration, timetable services, published references."""
from __future__ import annotations

import difflib
from typing import Annotated

from pydantic import Field, ValidationError, model_validator

from pipeline.config.base import NonNegative, Positive, Strict
from pipeline.config.errors import StudyError, describe_errors
from pipeline.config.trains import Departure, DepartureWindow


class CalibrationCase(Strict):
    """One case of a calibration: the values it sets and its published energy."""
    set: dict[str, float | str] = Field(description="Dotted path -> value for this case.")
    target_energy_MJ: Positive = Field(description="Published optimal energy J of this case [MJ].")


class CalibrationParameter(Strict):
    """A physically uncertain value to fit, or to table the sensitivity of."""
    path: str = Field(description="Dotted path of the value, as in sweeps, e.g. trains[*].passenger_load_kg_per_car.")
    lower: float = Field(description="Lower end of its physical range, in its unit.")
    upper: float = Field(description="Upper end of its physical range, in its unit.")
    step: Positive = Field(description=(
        "Central-difference step for its sensitivity, in its unit: large enough to move J well "
        "beyond the optimiser's scatter (~0.15 %), clipped into [lower, upper]."))

    @model_validator(mode="after")
    def _range(self):
        if self.upper <= self.lower:
            raise ValueError(f"upper must be > lower (got {self.upper} <= {self.lower})")
        return self


class Calibration(Strict):
    """A calibration study's fit (pipeline.run.calibrate): bounded least squares of
    the ``fit`` cases' relative energy residuals over ``parameters``, each
    residual a full optimisation; then leave-one-out and ``predict``."""
    parameters: list[CalibrationParameter] = Field(min_length=1, description=(
        "The values fitted, each inside its physical range; the fit starts from the study's values."))
    fit: list[CalibrationCase] = Field(min_length=1, description=(
        "The cases whose optimal J, relative to its target, is fitted by least squares."))
    predict: list[CalibrationCase] = Field(default_factory=list, description=(
        "Further cases run with the fitted values and set beside their targets."))
    candidates: list[CalibrationParameter] = Field(default_factory=list, description=(
        "Further parameters whose sensitivity dJ/dp on every fit case is only tabled, to choose what to fit."))
    max_evaluations: Annotated[int, Field(ge=1, le=100)] = Field(10, description=(
        "Budget of residual evaluations (each one optimisation per case) of each least-squares fit [-]."))

    @model_validator(mode="after")
    def _fit_determined(self):
        if len(self.fit) < len(self.parameters):
            raise ValueError(f"fit: needs at least one case per parameter "
                             f"(got {len(self.fit)} cases for {len(self.parameters)} parameters)")
        return self


class Service(Strict):
    """A timetable pattern: ``count`` trains along ``stations``, ``headway_s`` apart."""
    name: str = Field(description="Prefix of the generated trains' names (name_01, name_02, ...).")
    stations: list[str] = Field(min_length=2, description=(
        "Stopping pattern in running order, names of line.stations: origin first, destination last."))
    first_departure_s: Departure = Field(description=(
        "Departure of the first train from the origin; or a window {earliest_s, latest_s, start_s} the "
        "optimiser chooses it in, the pattern's other trains moving with the first (moves_with) [s]."))
    headway_s: Positive = Field(description="Time between two trains' departures [s].")
    count: Annotated[int, Field(ge=1, le=1000)] = Field(description="How many trains the pattern generates.")
    dwell_s: NonNegative = Field(description="Standing time at every intermediate stop [s].")
    section_run_times_s: list[Positive] = Field(min_length=1, description=(
        "Running time of each section between consecutive stations of the pattern [s]."))
    max_speed_kmh: Positive | None = Field(None, description=(
        "The top speed of the pattern's trains, as a train's max_speed_kmh; none to keep train_defaults' [km/h]."))

    @model_validator(mode="after")
    def _sections(self):
        if len(self.section_run_times_s) != len(self.stations) - 1:
            raise ValueError(f"section_run_times_s: needs one time per section, {len(self.stations) - 1} "
                             f"for {len(self.stations)} stations (got {len(self.section_run_times_s)})")
        return self

    def trains(self, positions: dict[str, float]) -> list[dict]:
        """The explicit trains of the pattern, as study mappings."""
        stops = [{"station": name, "run_time_s": run, "dwell_s": self.dwell_s}
                 for name, run in zip(self.stations[1:-1], self.section_run_times_s)]
        run_time = sum(self.section_run_times_s) + self.dwell_s * len(stops)
        top = {} if self.max_speed_kmh is None else {"max_speed_kmh": self.max_speed_kmh}
        return [{"name": self._train_name(i), "origin_m": positions[self.stations[0]],
                 "destination_m": positions[self.stations[-1]], **self._departure(i), "run_time_s": run_time,
                 "stops": stops, **top} for i in range(self.count)]

    def _train_name(self, i: int) -> str:
        return f"{self.name}_{i + 1:02d}"

    def _departure(self, i: int) -> dict:
        """The departure of the pattern's i-th train: its window, the first's
        shifted by i headways, where the first departure is free; its
        moves_with the first (which moves alone)."""
        after = i * self.headway_s
        window = self.first_departure_s
        if not isinstance(window, DepartureWindow):
            return {"departure_s": window + after}
        shifted = {key: getattr(window, key) + after for key in window.BOUNDS}
        if window.start_s is not None:
            shifted["start_s"] = window.start_s + after
        return {"departure_s": shifted, **({"moves_with": self._train_name(0)} if i else {})}


def expand_services(raw: dict) -> dict:
    """``raw`` with its ``services`` block turned into trains after the explicit ones."""
    if "services" not in raw:
        return raw
    resolved = dict(raw)
    block = resolved.pop("services")
    if not isinstance(block, list):
        raise StudyError([f"services: must be a list of timetable patterns (got {block!r})"])
    line = resolved.get("line") if isinstance(resolved.get("line"), dict) else {}
    stations = line.get("stations") if isinstance(line.get("stations"), list) else []
    positions = {s.get("name"): s.get("position_m") for s in stations if isinstance(s, dict)}
    problems, trains = [], []
    for i, item in enumerate(block):
        try:
            service = Service.model_validate(item)
        except ValidationError as error:
            problems += [f"services[{i}].{line}" for line in describe_errors(error, Service)]
            continue
        for k, name in enumerate(service.stations):
            if name not in positions:
                close = difflib.get_close_matches(name, [str(n) for n in positions], n=1)
                hint = f"; did you mean '{close[0]}'?" if close else "; line.stations names none like it"
                problems.append(f"services[{i}].stations[{k}]: no such station {name!r}{hint}")
        if not problems:
            trains += service.trains(positions)
    if problems:
        raise StudyError(problems)
    explicit = resolved.get("trains", [])
    resolved["trains"] = (explicit if isinstance(explicit, list) else []) + trains
    return resolved


class Reference(Strict):
    """Published energies to set the results beside (a study-level block)."""
    source: str = Field(description="Where the published energies come from.")
    parameter: str = Field(description="The dotted path the energies are keyed by.")
    energy_MJ: dict[float, Positive] = Field(description="Parameter value -> published energy J [MJ].")
