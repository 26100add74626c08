"""One scenario, all values resolved, and the checks that span its blocks (routes, substations, passing points)."""
from __future__ import annotations

import difflib
import math
import typing

from pydantic import Field, model_validator

from pipeline.config.base import Strict
from pipeline.config.feeding import Feeding
from pipeline.config.line import Line, Station
from pipeline.config.numerics import BaselineDriver, Numerics, Optimizer
from pipeline.config.timetable import Timetable, timetable_problems
from pipeline.config.trains import PassingPoint, Stop, Train


class Scenario(Strict):
    """Everything one run needs, all values resolved. Use
    :func:`validate_scenario`, which also checks the schedule's time grid."""
    feeding: Feeding = Field(description="The DC feeding circuit: line resistance and substations.")
    line: Line = Field(description="Grade and speed-limit profiles along the line.")
    trains: list[Train] = Field(min_length=1,
                                description="The trains, each with its route, timetable and characteristics.")
    numerics: Numerics = Field(Numerics(), description="Time step, smoothing and circuit-solver settings.")
    baseline_driver: BaselineDriver = Field(BaselineDriver(), description=(
        "The simple accelerate, coast, brake driver the optimum is compared with."))
    optimizer: Optimizer = Field(Optimizer(), description="How the optimal controls are found.")
    timetable: Timetable = Field(Timetable(), description=(
        "Bounds the timetable keeps (headway, latest arrival), wherever trains' departures are free."))

    @model_validator(mode="after")
    def _routes(self):
        problems = [f"trains[{j}].{p}" for j, train in enumerate(self.trains)
                    for p in route_problems(train, self.line.stations)]
        names = [t.name for t in self.trains]
        problems += [f"trains[{j}].name: {name!r} is also trains[{names.index(name)}]'s; names must be unique"
                     for j, name in enumerate(names) if names.index(name) != j]
        problems += substation_problems(self)
        problems += passing_problems(self)
        problems += timetable_problems(self.trains, self.timetable)
        problems += dwell_problems(self.trains, self.line.stations)
        if self.optimizer.method == "algorithm3":
            problems += [f"trains[{j}].passing_points: a time window needs an exact method (optimizer.method "
                         f"lbfgsb or exact_cg): algorithm3's per-train costates do not hold it"
                         for j, t in enumerate(self.trains)
                         if any(p.earliest_s is not None or p.latest_s is not None for p in t.passing_points)]
        if problems:
            raise ValueError("; ".join(problems))
        return self


class Section(typing.NamedTuple):
    """One run between two stops of a train's route."""
    origin_m: float
    destination_m: float
    departure_s: float
    run_time_s: float
    dwell_after_s: float   # standing at its destination before the next section [s]


def _stop_position(stop: Stop, stations: list[Station]) -> float | None:
    if stop.position_m is not None:
        return stop.position_m
    return next((s.position_m for s in stations if s.name == stop.station), None)


def sections(train: Train, stations: list[Station]) -> list[Section]:
    """The train's route cut at its stops, in running order (one section
    without stops), from its initial departure (Train.initial_departure_s)."""
    result = []
    origin, departure = train.origin_m, train.initial_departure_s
    for stop in train.stops:
        position = _stop_position(stop, stations)
        arrival = stop.arrival_s if stop.arrival_s is not None else departure + stop.initial_run_time_s
        result.append(Section(origin, position, departure, arrival - departure, stop.initial_dwell_s))
        origin, departure = position, arrival + stop.initial_dwell_s
    arrival = train.initial_departure_s + train.run_time_s
    result.append(Section(origin, train.destination_m, departure, arrival - departure, 0.0))
    return result


def substation_problems(scenario: Scenario) -> list[str]:
    """Substations off the line (the span of its routes, stations and
    profile points) or too weak to hold any train at the minimum voltage;
    storages off the line or with a taper band one step can cross."""
    places = [x for t in scenario.trains for x in (t.origin_m, t.destination_m)]
    places += [s.position_m for s in scenario.line.stations]
    places += [p.start_m for p in (*scenario.line.grade_permille, *scenario.line.speed_limit_kmh)]
    low, high = min(places), max(places)
    feeding = scenario.feeding
    problems = []
    for m, substation in enumerate(feeding.substations):
        if not low <= substation.position_m <= high:
            problems.append(f"feeding.substations[{m}].position_m: {substation.position_m} m is off the line, "
                            f"which runs from {low} to {high} m (its routes, stations and profiles)")
        if substation.emf_V <= feeding.min_voltage_V:
            problems.append(f"feeding.substations[{m}].emf_V: {substation.emf_V} V is not above "
                            f"feeding.min_voltage_V ({feeding.min_voltage_V} V): it could feed no train")
    dt = scenario.numerics.time_step_s
    for s, storage in enumerate(feeding.storages):
        where = f"feeding.storages[{s}]"
        if not low <= storage.position_m <= high:
            problems.append(f"{where}.position_m: {storage.position_m} m is off the line, "
                            f"which runs from {low} to {high} m (its routes, stations and profiles)")
        highest_emf = max(sub.emf_V for sub in feeding.substations)
        if storage.charge_above_V <= highest_emf:
            problems.append(f"{where}.charge_above_V: must be > the highest substation emf_V ({highest_emf} V), "
                            f"or the storage charges from the substations, not from regeneration "
                            f"(got {storage.charge_above_V})")
        gap = highest_emf - storage.discharge_below_V
        if storage.control == "optimised" and storage.command_fade_V > gap:
            # Wider, and the two fades would overlap: somewhere in between
            # neither path could be scheduled at full power.
            problems.append(f"{where}.command_fade_V: must be <= the highest substation emf_V - "
                            f"discharge_below_V = {gap:g} V, the band both scheduled paths fade in "
                            f"(got {storage.command_fade_V})")
        if storage.control == "optimised" and scenario.optimizer.method == "algorithm3":
            problems.append(f"{where}.control: optimised needs an exact method (optimizer.method lbfgsb or "
                            f"exact_cg): algorithm3 freezes the voltages and optimises each train alone, "
                            f"with no storage commands (got method algorithm3)")
        # One step at full power must not cross the taper band, or the SOC
        # could step past its bound (the taper is linear in the SOC at the
        # step's start; discharging moves the SOC faster, by 1 / efficiency).
        least = dt * storage.max_power_W / (storage.discharge_efficiency * storage.capacity_MJ * 1e6)
        if storage.taper_soc < least:
            problems.append(f"{where}.taper_soc: must be >= numerics.time_step_s x max_power_W / "
                            f"(discharge_efficiency x capacity) = {least:.4g}, the SOC one step at full "
                            f"power moves, or the SOC could step past its bound (got {storage.taper_soc})")
    return problems


def route_problems(train: Train, stations: list[Station]) -> list[str]:
    """Stops off the line's stations, out of running order, or sections with no time to run."""
    problems = []
    names = [s.name for s in stations]
    for i, stop in enumerate(train.stops):
        if stop.station is not None and stop.station not in names:
            close = difflib.get_close_matches(stop.station, names, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else (
                f"; stations: {', '.join(names)}" if names else "; line.stations is empty")
            problems.append(f"stops[{i}].station: no such station {stop.station!r}{hint}")
    if problems:
        return problems
    direction = 1.0 if train.destination_m > train.origin_m else -1.0
    previous = train.origin_m
    for i, stop in enumerate(train.stops):
        position = _stop_position(stop, stations)
        if not (direction * previous < direction * position < direction * train.destination_m):
            problems.append(f"stops[{i}]: at {position} m, not between the previous stop ({previous} m) "
                            f"and destination_m ({train.destination_m} m) in running order")
        previous = position
    parts = sections(train, stations)
    for i, section in enumerate(parts):
        if section.run_time_s <= 0.0:
            where = f"stops[{i}]" if i < len(train.stops) else "run_time_s"
            problems.append(f"{where}: section {i} from {section.origin_m} m to {section.destination_m} m "
                            f"has {section.run_time_s:g} s to run (it must be > 0)")
    for i, point in enumerate(train.passing_points):
        if passing_section(point, parts) is None:
            problems.append(f"passing_points[{i}].position_m: {point.position_m} m is not strictly inside a "
                            f"section of the route (its stops: {[s.origin_m for s in parts[1:]]} m, from "
                            f"{train.origin_m} to {train.destination_m} m)")
    return problems


def least_time_s(line: Line, top_speed_kmh: float | None, a_m: float, b_m: float) -> float:
    """A lower bound on the time from line position a_m to b_m: each metre at
    the speed limit there (or the train's top speed if lower). [s]"""
    low, high = min(a_m, b_m), max(a_m, b_m)
    starts = [p.start_m for p in line.speed_limit_kmh]
    total = 0.0
    for k, point in enumerate(line.speed_limit_kmh):
        start = -math.inf if k == 0 else point.start_m
        end = starts[k + 1] if k + 1 < len(starts) else math.inf
        length = min(end, high) - max(start, low)
        if length > 0:
            total += length / (min(point.value, top_speed_kmh or math.inf) / 3.6)
    return total


def passing_problems(scenario: Scenario) -> list[str]:
    """Passing-point windows no train could keep: reaching the point by its
    latest time, or the section's end from it by the arrival, faster than
    the speed limits allow (a lower bound on the time: the limits, or the
    train's top speed, all the way). A free departure is checked where each
    is hardest: the latest time at its latest departure, the earliest at
    its earliest (the windows stay put while the train moves)."""
    problems = []
    for j, train in enumerate(scenario.trains):
        latest_parts, earliest_parts = (sections(at, scenario.line.stations) for at in _departure_ends(train))
        for i, point in enumerate(train.passing_points):
            k = passing_section(point, latest_parts)
            if k is None:
                continue  # route_problems says so
            where = f"trains[{j}].passing_points[{i}]"
            late, early = latest_parts[k], earliest_parts[k]
            before = least_time_s(scenario.line, train.max_speed_kmh, late.origin_m, point.position_m)
            after = least_time_s(scenario.line, train.max_speed_kmh, point.position_m, early.destination_m)
            arrival = early.departure_s + early.run_time_s
            if point.latest_s is not None and late.departure_s + before > point.latest_s:
                problems.append(f"{where}.latest_s: {point.latest_s:g} s, but from its departure at "
                                f"{late.departure_s:g} s the {abs(point.position_m - late.origin_m):g} m to "
                                f"{point.position_m:g} m take at least {before:.1f} s at the speed limits")
            if point.earliest_s is not None and point.earliest_s + after > arrival:
                problems.append(f"{where}.earliest_s: {point.earliest_s:g} s, but the "
                                f"{abs(early.destination_m - point.position_m):g} m from {point.position_m:g} m to "
                                f"the stop at {early.destination_m:g} m take at least {after:.1f} s at the speed "
                                f"limits, past its arrival at {arrival:g} s")
    return problems


def _departure_ends(train: Train) -> tuple[Train, Train]:
    """The train at its latest and at its earliest departure (itself twice where it is fixed)."""
    window = train.departure_window
    if window is None:
        return train, train
    return (train.model_copy(update={"departure_s": window.latest_s}),
            train.model_copy(update={"departure_s": window.earliest_s}))


def passing_section(point: PassingPoint, parts: list[Section]) -> int | None:
    """The section whose run passes ``point`` strictly between its ends, if any."""
    return next((i for i, s in enumerate(parts)
                 if min(s.origin_m, s.destination_m) < point.position_m < max(s.origin_m, s.destination_m)), None)


_WINDOW_NOUNS = {"run_time_s": "a running time", "dwell_s": "a dwell"}


def absorbing_section(train: Train, stop: int) -> int:
    """The section that gives or takes what a free dwell or running time at
    ``stop`` moves: the first after it whose arrival is kept (its own
    running time not free; the last section's arrival always is)."""
    later = range(stop + 1, len(train.stops))
    return next((k for k in later if train.stops[k].run_time_window is None), len(train.stops))


def dwell_problems(trains: list[Train], stations: list[Station]) -> list[str]:
    """Free running times and free dwells whose longest leaves the section
    that absorbs them (absorbing_section) no running time: its arrival is
    kept, so what they take above where they start comes out of its running
    time (both at their longest, where a stop has both)."""
    problems = []
    for j, train in enumerate(trains):
        parts = sections(train, stations)
        for i, stop in enumerate(train.stops):
            windows = {key: window for key, window in (("run_time_s", stop.run_time_window),
                                                        ("dwell_s", stop.dwell_window)) if window is not None}
            if not windows:
                continue
            absorbing = absorbing_section(train, i)
            which = "the next section" if absorbing == i + 1 else f"section {absorbing}"
            room = parts[absorbing].run_time_s
            left = room - sum(window.max_s - window.initial_s for window in windows.values())
            if left > 0.0:
                continue
            where = f"trains[{j}].stops[{i}]."
            if len(windows) == 1:
                (key, window), = windows.items()
                problems.append(
                    f"{where}{key}.max_s: {_WINDOW_NOUNS[key]} of {window.max_s:g} s leaves {which} "
                    f"{left:g} s of running time ({room:g} s at its start {window.initial_s:g} s): lower max_s "
                    f"below {window.initial_s + room:g} s")
            else:
                keys = " and ".join(f"{key}.max_s" for key in windows)
                longest = " and ".join(f"{_WINDOW_NOUNS[key]} of {w.max_s:g} s" for key, w in windows.items())
                starts = " and ".join(f"{w.initial_s:g}" for w in windows.values())
                problems.append(
                    f"{where}{keys}: {longest} leave {which} {left:g} s of running time ({room:g} s at "
                    f"their starts {starts} s): together they must take less than {room:g} s above their starts")
    return problems
