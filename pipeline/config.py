"""The study schema: the single source of truth for keys, units and defaults.

A study file holds one scenario's configuration plus an optional ``sweep``
that varies any of its values (:mod:`pipeline.study.sweep`). Every scenario is
validated before any compute starts; all problems are collected and reported
as ``file: dotted.path: message (got value)``.
"""
from __future__ import annotations

import difflib
import functools
import math
import typing
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Share = Annotated[float, Field(gt=0, le=1)]


class Strict(BaseModel):
    """Base of every schema class: unknown keys are errors, values are
    frozen, and NaN or infinity is no number a study may give."""
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Car(Strict):
    """One group of identical cars in a train's formation."""
    count: Annotated[int, Field(ge=1, description="Number of identical cars in this group [-].")]
    empty_mass_kg: Positive = Field(description="Empty mass of one car, without passengers [kg].")
    rotary_allowance: Annotated[float, Field(ge=0, le=1, description=(
        "Rotating-mass allowance: effective mass is the loaded car mass times (1 + this) [-]."))]
    motored: bool = Field(description=(
        "True for motor cars (M), false for trailer cars (T), as the JNR EMU resistance formula needs."))


class ParametricTraction(Strict):
    """VVVF envelope at base voltage: constant force F0 = M_eff a_max, then
    constant power, then F ~ 1/v^2 (Fig. 2a)."""
    model: Literal["parametric"] = Field("parametric", description="Selects this parametric envelope (the default).")
    max_accel_kmh_per_s: Positive = Field(description=(
        "Maximum acceleration a_max, which sets the constant force F0 = M_eff a_max [km/h/s]."))
    constant_force_until_kmh: Positive = Field(description=(
        "Corner speed v1 at base voltage, where constant force gives way to constant power [km/h]."))
    constant_power_until_kmh: Positive = Field(description=(
        "Corner speed v2 at base voltage, where constant power gives way to F ~ 1/v^2 [km/h]."))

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
    model: Literal["parametric"] = Field("parametric", description="Selects this parametric envelope (the default).")
    constant_force_until_kmh: Positive = Field(description=(
        "Corner speed vb1 at base voltage, where the constant brake force M_eff b_max gives way to "
        "constant power [km/h]."))


class ForceTable(Strict):
    """F_max or B_max at base voltage, linearly interpolated in speed."""
    model: Literal["table"] = Field(description="Selects a force table; must be 'table'.")
    speed_kmh: list[NonNegative] = Field(description="Speeds of the table's points, from 0 and increasing [km/h].")
    force_N: list[NonNegative] = Field(description="Force at base voltage at each speed of speed_kmh [N].")

    @model_validator(mode="after")
    def _table_shape(self):
        if len(self.speed_kmh) != len(self.force_N) or len(self.speed_kmh) < 2:
            raise ValueError(
                f"speed_kmh and force_N need the same length >= 2 "
                f"(got {len(self.speed_kmh)} and {len(self.force_N)})")
        if self.speed_kmh[0] != 0 or any(b <= a for a, b in zip(self.speed_kmh, self.speed_kmh[1:])):
            raise ValueError(f"speed_kmh must start at 0 and increase (got {self.speed_kmh})")
        return self


class PowerLimited(Strict):
    """F_max(v) = min(max_force_N, max_power_W / v) at base voltage: constant
    force, then constant power, as TTOBench gives a train; tabulated as far as
    the run needs."""
    model: Literal["power_limited"] = Field(description="Selects this envelope; must be 'power_limited'.")
    max_force_N: Positive = Field(description="Constant force at low speed [N].")
    max_power_W: Positive = Field(description="Constant power above the corner speed max_power_W / max_force_N [W].")


class TunnelResistance(Strict):
    """One point of a train's added air resistance in tunnels, by cross section."""
    cross_section_m2: Positive = Field(description="The tunnel's cross section [m^2].")
    c_N_per_mps2: NonNegative = Field(description=(
        "Added quadratic resistance term C_t in tunnels of that cross section, C_t v^2 [N/(m/s)^2]."))


class JnrEmuResistance(Strict):
    """JNR EMU formula, R [kgf] = (a_M + b_M V) W_M + (a_T + b_T V) W_T
    + (c_front + c_car (n - 1)) V^2, V in km/h, W in t of motor / trailer cars."""
    model: Literal["jnr_emu"] = Field("jnr_emu", description="Selects the JNR EMU formula (the default).")
    motor_a_kgf_per_t: NonNegative = Field(1.65, description="Constant term a_M per tonne of motor cars [kgf/t].")
    motor_b_kgf_per_t_kmh: NonNegative = Field(0.0247, description=(
        "Speed term b_M per tonne of motor cars [kgf/(t km/h)]."))
    trailer_a_kgf_per_t: NonNegative = Field(0.78, description="Constant term a_T per tonne of trailer cars [kgf/t].")
    trailer_b_kgf_per_t_kmh: NonNegative = Field(0.0028, description=(
        "Speed term b_T per tonne of trailer cars [kgf/(t km/h)]."))
    front_c_kgf_per_kmh2: NonNegative = Field(0.028, description=(
        "Air-resistance term c_front of the leading car [kgf/(km/h)^2]."))
    car_c_kgf_per_kmh2: NonNegative = Field(0.0078, description=(
        "Air-resistance term c_car of each further car [kgf/(km/h)^2]."))


class DavisResistance(Strict):
    """Running resistance in the Davis form R(v) = A + B v + C v^2, v in m/s."""
    model: Literal["davis"] = Field(description="Selects the Davis form; must be 'davis'.")
    a_N: NonNegative = Field(description="Constant term A [N].")
    b_N_per_mps: NonNegative = Field(description="Linear term B [N/(m/s)].")
    c_N_per_mps2: NonNegative = Field(description="Quadratic term C [N/(m/s)^2].")


class Stop(Strict):
    """An intermediate stop: where, when the section to it ends, how long the train stands."""
    station: str | None = Field(None, description="Name of a station of line.stations (or give position_m).")
    position_m: float | None = Field(None, description="Line position of the stop (or give station) [m].")
    run_time_s: Positive | None = Field(None, description=(
        "Running time of the section ending here, from the previous departure (or give arrival_s) [s]."))
    arrival_s: NonNegative | None = Field(None, description="Scheduled arrival time (or give run_time_s) [s].")
    dwell_s: NonNegative = Field(0.0, description="Time standing at the stop, in the circuit [s].")

    @model_validator(mode="after")
    def _one_of_each(self):
        if (self.station is None) == (self.position_m is None):
            raise ValueError("give exactly one of station and position_m")
        if (self.run_time_s is None) == (self.arrival_s is None):
            raise ValueError("give exactly one of run_time_s and arrival_s")
        return self


class PassingPoint(Strict):
    """A timing point the train runs through: a window of times, and of speeds."""
    position_m: float = Field(description="Line position of the point, strictly inside one section of the route [m].")
    earliest_s: NonNegative | None = Field(None, description=(
        "The train passes it no earlier than this; none for no bound. Held by the optimiser [s]."))
    latest_s: NonNegative | None = Field(None, description=(
        "The train passes it no later than this; none for no bound. Held by the optimiser [s]."))
    min_speed_kmh: NonNegative | None = Field(None, description=(
        "Lowest speed to pass it at; none for no bound. Checked and reported, not held [km/h]."))
    max_speed_kmh: Positive | None = Field(None, description=(
        "Highest speed to pass it at; none for no bound. Checked and reported, not held [km/h]."))

    @model_validator(mode="after")
    def _windows(self):
        for low, high in (("earliest_s", "latest_s"), ("min_speed_kmh", "max_speed_kmh")):
            a, b = getattr(self, low), getattr(self, high)
            if a is not None and b is not None and b < a:
                raise ValueError(f"{high} must be >= {low} (got {b} < {a})")
        return self


class Train(Strict):
    """One train: route, timetable, formation and characteristics (docs/model.md sec. 1)."""
    name: str = Field(description="The train's name in results and reports.")
    origin_m: float = Field(description="Line position the train departs from [m].")
    destination_m: float = Field(description=(
        "Line position the train must stop at, on either side of origin_m [m]."))
    departure_s: NonNegative = Field(description=(
        "Departure time, a multiple of numerics.time_step_s [s]."))
    run_time_s: Positive = Field(description=(
        "Scheduled time from departure at origin to arrival at destination, dwells included, "
        "a multiple of numerics.time_step_s [s]."))
    stops: list[Stop] = Field(default_factory=list, description=(
        "Intermediate stops in running order, strictly between origin and destination; the last "
        "section's time is what run_time_s leaves."))
    passing_points: list[PassingPoint] = Field(default_factory=list, description=(
        "Points the train runs through inside windows of time (held) and speed (checked), in running order."))
    cars: list[Car] = Field(min_length=1, description="The formation, as groups of identical cars.")
    passenger_load_kg_per_car: NonNegative = Field(description="Passenger mass added to every car [kg].")
    max_decel_kmh_per_s: Positive = Field(description=(
        "Maximum blended (electric plus mechanical) deceleration b_max [km/h/s]."))
    max_accel_kmh_per_s: Positive | None = Field(None, description=(
        "Comfort limit on acceleration: the tractive force is capped at M_eff times this, so traction "
        "alone never accelerates the train faster on level track; none for no cap [km/h/s]."))
    max_speed_kmh: Positive | None = Field(None, description=(
        "The train's own top speed: it runs at min(line limit, this) [km/h]; none for the line's limits alone."))
    traction: Annotated[ParametricTraction | ForceTable | PowerLimited, Field(discriminator="model", description=(
        "Maximum tractive force F_max(v) at base voltage: a parametric envelope, a table or "
        "min(force, power / v)."))]
    electric_brake: Annotated[ParametricBrake | ForceTable | PowerLimited, Field(discriminator="model", description=(
        "Maximum electric brake force B_max(v) at base voltage: a parametric envelope, a table or "
        "min(force, power / v)."))]
    running_resistance: Annotated[JnrEmuResistance | DavisResistance, Field(discriminator="model", description=(
        "Running resistance R(v): the JNR EMU formula or Davis coefficients."))]
    tunnel_resistance: list[TunnelResistance] = Field(default_factory=list, description=(
        "Added air resistance in tunnels by cross section, interpolated linearly between the points "
        "(the end values beyond them), in increasing cross section; none for no tunnel resistance."))
    base_voltage_V: Positive = Field(1500.0, description=(
        "Line voltage e_base of the traction and brake characteristics; corner speeds scale with e / e_base [V]."))
    eta_motoring: Share = Field(description="Efficiency from pantograph to wheel when motoring [-].")
    eta_braking: Share = Field(description="Efficiency from wheel to pantograph when regenerating [-].")
    squeeze_start_V: Positive = Field(description=(
        "Pantograph voltage at which squeezing starts to cut the electric brake [V]."))
    squeeze_end_V: Positive = Field(description=(
        "Pantograph voltage at which squeezing has cut the electric brake to zero [V]."))
    max_current_A: Positive | None = Field(None, description="Line-current limit; none for no limit [A].")
    aux_power_W: NonNegative = Field(0.0, description=(
        "Auxiliary load, drawn from departure to final arrival, standing at stops too [W]."))

    @model_validator(mode="after")
    def _consistent(self):
        if self.squeeze_end_V <= self.squeeze_start_V:
            raise ValueError(f"squeeze_end_V must be > squeeze_start_V "
                             f"(got {self.squeeze_end_V} <= {self.squeeze_start_V})")
        if self.destination_m == self.origin_m:
            raise ValueError(f"destination_m must differ from origin_m (got {self.origin_m} for both)")
        areas = [p.cross_section_m2 for p in self.tunnel_resistance]
        if any(b <= a for a, b in zip(areas, areas[1:])):
            raise ValueError(f"tunnel_resistance: cross_section_m2 must increase (got {areas})")
        return self


class Inverter(Strict):
    """A reversible substation's inverter (docs/model.md sec. 2): above start_V it
    takes current (e - start_V) / droop_ohm from the line, up to a cap, and
    returns ``efficiency`` of the power e I it takes to the grid."""
    start_V: Positive = Field(description="Line voltage above which the inverter takes current, > the EMF [V].")
    droop_ohm: Positive = Field(description="Slope of its droop line: 1 A more per droop_ohm volts more [ohm].")
    efficiency: Share = Field(description="Share of the power it takes from the line that reaches the grid [-].")
    max_power_W: Positive = Field(description=(
        "Its rating: the current is capped at max_power_W / start_V [W]."))
    # The tariff of returned energy against drawn energy: 1 credits it in
    # full, 0 counts it in the report but not in J.
    credit: Annotated[float, Field(ge=0, le=1)] = Field(1.0, description=(
        "Share of the returned energy's value credited to J, against drawn energy [-]."))


class Substation(Strict):
    """A rectifier substation: an EMF behind an internal resistance, with a
    diode, so it never absorbs current; optionally an inverter beside it."""
    position_m: float = Field(description="Line position of the substation [m].")
    emf_V: Positive = Field(description="No-load voltage E_m of the source [V].")
    resistance_ohm: Positive = Field(description="Internal resistance R_m of the source [ohm].")
    inverter: Inverter | None = Field(None, description=(
        "An inverter returning regeneration to the grid (a reversible substation); none by default."))

    @model_validator(mode="after")
    def _inverter_above_emf(self):
        if self.inverter is not None and self.inverter.start_V <= self.emf_V:
            raise ValueError(f"inverter.start_V must be > emf_V, or the rectifier feeds the inverter "
                             f"(got {self.inverter.start_V} <= {self.emf_V})")
        return self


class Storage(Strict):
    """A wayside storage (docs/model.md sec. 2): a node at position_m that charges
    from the line above charge_above_V and discharges into it below
    discharge_below_V, each by a droop line (1 A per droop_ohm volts past the
    threshold) capped at max_power_W, the current tapered linearly to zero
    over the last taper_soc before soc_max (charging) or soc_min
    (discharging). What it holds at the end against its initial_soc is priced
    into J at its discharge efficiency (kernels.costate)."""
    position_m: float = Field(description="Line position of the storage [m].")
    capacity_MJ: Positive = Field(description="Energy it holds at state of charge 1 [MJ].")
    soc_min: Annotated[float, Field(ge=0, lt=1)] = Field(0.1, description="Lowest state of charge [-].")
    soc_max: Annotated[float, Field(gt=0, le=1)] = Field(0.9, description="Highest state of charge [-].")
    initial_soc: Annotated[float, Field(ge=0, le=1)] = Field(0.5, description=(
        "State of charge at the start of the run, in [soc_min, soc_max] [-]."))
    max_power_W: Positive = Field(description="Power limit, charging or discharging: |I| <= max_power_W / e [W].")
    charge_efficiency: Share = Field(0.95, description="Share of the power it draws that is stored [-].")
    discharge_efficiency: Share = Field(0.95, description=(
        "Share of the stored energy it releases that reaches the line [-]."))
    charge_above_V: Positive = Field(description="Line voltage above which it charges [V].")
    discharge_below_V: Positive = Field(description="Line voltage below which it discharges, < charge_above_V [V].")
    droop_ohm: Positive = Field(description="Slope of its droop lines: 1 A more per droop_ohm volts [ohm].")
    taper_soc: Annotated[float, Field(gt=0, le=1)] = Field(0.05, description=(
        "Width of the SOC band before each bound over which its current tapers to zero [-]."))
    control: Literal["rule", "optimised"] = Field("rule", description=(
        "rule: by its voltage thresholds alone; optimised: on top of them, a schedule of charge and "
        "discharge commands, one each per time step, optimised jointly with the trains' controls "
        "(lbfgsb, exact_cg), each raising its path from what the thresholds ask towards its power limit [-]."))
    command_fade_V: Positive = Field(50.0, description=(
        "Optimised control only: its scheduled charging fades to zero over this band as the line falls "
        "to discharge_below_V, its scheduled discharging as the line rises to the highest substation "
        "emf_V [V]."))

    @model_validator(mode="after")
    def _consistent(self):
        problems = []
        if self.soc_max <= self.soc_min:
            problems.append(f"soc_max must be > soc_min (got {self.soc_max} <= {self.soc_min})")
        elif not self.soc_min <= self.initial_soc <= self.soc_max:
            problems.append(f"initial_soc must be in [soc_min, soc_max] = [{self.soc_min}, {self.soc_max}] "
                            f"(got {self.initial_soc})")
        elif self.taper_soc > self.soc_max - self.soc_min:
            problems.append(f"taper_soc must be <= soc_max - soc_min = {self.soc_max - self.soc_min:g} "
                            f"(got {self.taper_soc})")
        if self.charge_above_V <= self.discharge_below_V:
            problems.append(f"charge_above_V must be > discharge_below_V, or it charges and discharges at "
                            f"once (got {self.charge_above_V} <= {self.discharge_below_V})")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class Feeding(Strict):
    """The DC feeding circuit (docs/model.md sec. 2)."""
    line_resistance_ohm_per_m: NonNegative = Field(description=(
        "Loop resistance r per metre of line, feeder plus rail, tracks tied [ohm/m]."))
    min_voltage_V: Positive = Field(description=(
        "Lowest allowed train voltage: traction is cut to keep every pantograph at or above it [V]."))
    substations: list[Substation] = Field(min_length=1, description="The substations feeding the line.")
    storages: list[Storage] = Field(default_factory=list, description="Wayside storages; none by default.")


class ProfilePoint(Strict):
    """One point of a piecewise-constant profile along the line."""
    start_m: float = Field(description="Line position from which this point's value holds [m].")
    value: float = Field(description="The profile's value from start_m to the next point, in the profile's unit.")


class Station(Strict):
    """A named place on the line where trains stop."""
    name: str = Field(description="The station's name, as stops name it.")
    position_m: float = Field(description="Line position of the station [m].")


# Roeckl's curve resistance for standard gauge, as tabled by Wende
# (Fahrdynamik des Schienenverkehrs, 2003) and Bruenger and Dahlhaus (Running
# time estimation, in Hansen and Pachl, Railway Timetabling and Operations,
# 2014): w = 650 / (r - 55) permille for r >= 300 m, 500 / (r - 30) below.
ROECKL_SMALLEST_RADIUS_M = 30.0


def roeckl_permille(radius_m: float) -> float:
    """Roeckl's specific curve resistance [permille, N per kN of weight] of a curve of ``radius_m`` [m]."""
    r = abs(radius_m)
    return 650.0 / (r - 55.0) if r >= 300.0 else 500.0 / (r - 30.0)


class Curve(Strict):
    """A curve of constant radius from start_m to end_m; its resistance opposes motion either way."""
    start_m: float = Field(description="Line position where the curve starts [m].")
    end_m: float = Field(description="Line position where it ends, > start_m [m].")
    radius_m: float | None = Field(None, description=(
        "Its radius, either sign (left or right), |radius| > 30 m; sets the resistance by Roeckl's formula, "
        "650 / (r - 55) permille for r >= 300 m, 500 / (r - 30) below [m]."))
    resistance_permille: NonNegative | None = Field(None, description=(
        "Its specific resistance by hand, N per kN of the train's weight, instead of Roeckl's from "
        "radius_m [permille]."))

    @model_validator(mode="after")
    def _one_of_each(self):
        if self.end_m <= self.start_m:
            raise ValueError(f"end_m must be > start_m (got {self.end_m} <= {self.start_m})")
        if (self.radius_m is None) == (self.resistance_permille is None):
            raise ValueError("give exactly one of radius_m and resistance_permille")
        if self.radius_m is not None and abs(self.radius_m) <= ROECKL_SMALLEST_RADIUS_M:
            raise ValueError(f"radius_m: Roeckl's formula holds for |radius| > {ROECKL_SMALLEST_RADIUS_M:g} m; "
                             f"give resistance_permille for a tighter curve (got {self.radius_m})")
        return self

    @property
    def permille(self) -> float:
        return self.resistance_permille if self.resistance_permille is not None else roeckl_permille(self.radius_m)


class Tunnel(Strict):
    """A tunnel of one cross section; trains meet their own tunnel_resistance in it."""
    start_m: float = Field(description="Line position of its first portal [m].")
    length_m: Positive = Field(description="Its length [m].")
    cross_section_m2: Positive = Field(description="Its cross section [m^2].")


def _overlapping(spans: list[tuple[float, float]]) -> int | None:
    """Index of the first span that starts before the previous one ends, or None (spans in order)."""
    return next((k for k in range(1, len(spans)) if spans[k][0] < spans[k - 1][1]), None)


class Line(Strict):
    """Piecewise-constant profiles; each point's value holds from start_m to
    the next point (the first also before, the last also after)."""
    grade_permille: list[ProfilePoint] = Field(
        default_factory=lambda: [ProfilePoint(start_m=0.0, value=0.0)],
        description="Grade profile, positive rising towards increasing position; level by default [permille].")
    speed_limit_kmh: list[ProfilePoint] = Field(min_length=1, description=(
        "Speed-limit profile v_max(x), every value > 0 [km/h]."))
    stations: list[Station] = Field(default_factory=list, description=(
        "Named stations in increasing position, for stops and services."))
    curves: list[Curve] = Field(default_factory=list, description=(
        "Curves in increasing position, not overlapping; straight track elsewhere."))
    tunnels: list[Tunnel] = Field(default_factory=list, description=(
        "Tunnels in increasing position, not overlapping; open air elsewhere."))

    @model_validator(mode="after")
    def _profiles(self):
        for name in ("grade_permille", "speed_limit_kmh"):
            starts = [p.start_m for p in getattr(self, name)]
            if not starts or any(b <= a for a, b in zip(starts, starts[1:])):
                raise ValueError(f"{name}: start_m must increase (got {starts})")
        if any(p.value <= 0 for p in self.speed_limit_kmh):
            raise ValueError(f"speed_limit_kmh values must be > 0 (got {[p.value for p in self.speed_limit_kmh]})")
        positions = [s.position_m for s in self.stations]
        if any(b <= a for a, b in zip(positions, positions[1:])):
            raise ValueError(f"stations: position_m must increase (got {positions})")
        names = [s.name for s in self.stations]
        if len(set(names)) != len(names):
            raise ValueError(f"stations: names must be unique (got {names})")
        for name, spans in (("curves", [(c.start_m, c.end_m) for c in self.curves]),
                            ("tunnels", [(t.start_m, t.start_m + t.length_m) for t in self.tunnels])):
            k = _overlapping(spans)
            if k is not None:
                raise ValueError(f"{name}[{k}]: starts at {spans[k][0]} m, before {name}[{k - 1}] ends at "
                                 f"{spans[k - 1][1]} m; they must be in increasing position, not overlapping")
        return self


class Numerics(Strict):
    """Time stepping, smoothing and the circuit solver's settings."""
    time_step_s: Positive = Field(0.1, description=(
        "Simulation time step; departures and run times must be multiples of it [s]."))
    # The paper's mollifiers (sec. 2.4): optima sit on these corners (braking
    # just short of squeezing, the electric brake at its limit), and a kink
    # there stalls the optimisers.
    squeeze_smoothing_V: Positive = Field(2.0, description="Half-width of the rounded corner at squeeze_start_V [V].")
    electric_brake_blend: Annotated[float, Field(gt=0, lt=0.5)] = Field(0.005, description=(
        "Half-width of the rounded corner of min(brake demand, B_max), as a "
        "share of the full blended brake force [-]."))
    newton_tolerance_V: Positive = Field(1e-8, description=(
        "A circuit solve stops when no node voltage moves more than this [V]."))
    newton_max_iterations: Annotated[int, Field(ge=1)] = Field(60, description=(
        "Most Newton iterations per circuit solve [-]."))
    newton_max_step_V: Positive = Field(100.0, description="Largest node-voltage change per Newton iteration [V].")
    fallback_bisections: Annotated[int, Field(ge=1)] = Field(30, description=(
        "When the line cannot carry the full demand, the traction cut is found to "
        "2^-n of it (or to newton_tolerance_V of min_voltage_V), by regula falsi [-]."))


class BaselineDriver(Strict):
    """Full traction, coast (or cruise), brake: tuned per train to arrive on time."""
    brake_fraction: Share = Field(0.9, description=(
        "Share of b_max the driver brakes at, for the stop and for lower speed limits ahead [-]."))
    speed_bisections: Annotated[int, Field(ge=1)] = Field(24, description=(
        "Bisections of each train's cruise speed or coasting point when tuning it to arrive on time [-]."))
    tuning_passes: Annotated[int, Field(ge=1)] = Field(2, description=(
        "Passes of the tuning (all trains bisected together); each later pass, and two more, "
        "re-tunes only the trains still late [-]."))


class Optimizer(Strict):
    """How the optimal controls are found (pipeline.optimize, docs/model.md sec. 5)."""
    method: Literal["lbfgsb", "exact_cg", "algorithm3"] = Field("lbfgsb", description=(
        "Method: L-BFGS-B or conjugate gradients on the exact gradient, or the paper's Algorithm III."))
    max_iterations: Annotated[int, Field(ge=1)] = Field(2000, description=(
        "Most gradient iterations in total, over all outer iterations [-]."))
    max_outer_iterations: Annotated[int, Field(ge=1)] = Field(8, description=(
        "Most outer iterations of the exact methods, each updating the terminal-condition penalties [-]."))
    # Converged (exact methods) when no command moved over its range could
    # lower J' by more than this share of J', to first order (at kinks of J',
    # as probed by moving the commands the gradient names).
    stationarity_rtol: Positive = Field(1e-4, description=(
        "Stationarity tolerance of the exact methods, as a share of J' [-]."))
    # A restart of L-BFGS-B that gains less than this share of J' does not
    # pay; Algorithm III has settled when J' moves by less between iterations.
    energy_rtol: Positive = Field(1e-6, description=(
        "Smallest relative change of J' that still counts: for L-BFGS-B restarts and Algorithm III's stop [-]."))
    voltage_tolerance_V: Positive = Field(0.1, description=(
        "Algorithm III stops only when no train's voltage changes more than this between iterations [V]."))
    # With no current anywhere the line's voltage is not determined.
    voltage_check_min_current_A: Positive = Field(1.0, description=(
        "The voltage test looks only where a train exchanges at least this much current [A]."))
    control_interval_s: Positive = Field(1.0, description=(
        "Controls are held over intervals of this length from each departure [s]."))
    position_tolerance_m: Positive = Field(0.5, description="Largest terminal position error of a converged run [m].")
    speed_tolerance_mps: Positive = Field(0.05, description="Largest terminal speed of a converged run [m/s].")
    # Eqn (11): p_j1 (s(t_f) - L)^2 + p_j2 v(t_f)^2, the same for every train
    # (Algorithm III). The exact methods' augmented Lagrangian starts from
    # them, softened for a train whose arrival is more sensitive to its
    # commands than the paper's trains' (optimize.scaled_penalty).
    position_penalty_J_per_m2: Positive = Field(1e6, description=(
        "Terminal position penalty weight p_j1 of eqn (11), the same for every train; the exact methods "
        "soften it for trains whose arrival is more sensitive than the paper's [J/m^2]."))
    speed_penalty_J_per_mps2: Positive = Field(1e7, description=(
        "Terminal speed penalty weight p_j2 of eqn (11), the same for every train; the exact methods "
        "soften it for trains whose arrival is more sensitive than the paper's [J/(m/s)^2]."))
    passing_penalty_J_per_m2: Positive = Field(1e6, description=(
        "Weight of a passing point's time window, weight / 2 (metres on the wrong side of the point at "
        "the window's edge)^2 [J/m^2]."))
    # Speed limit (7) as dt * weight * (mean over the step of max(0, v - v_max)^2).
    overspeed_penalty_J_per_mps2_s: Positive = Field(1e7, description=(
        "Weight of the speed-limit penalty, dt * weight * mean of max(0, v - v_max)^2 per step [J/((m/s)^2 s)]."))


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

    @model_validator(mode="after")
    def _routes(self):
        problems = [f"trains[{j}].{p}" for j, train in enumerate(self.trains)
                    for p in route_problems(train, self.line.stations)]
        names = [t.name for t in self.trains]
        problems += [f"trains[{j}].name: {name!r} is also trains[{names.index(name)}]'s; names must be unique"
                     for j, name in enumerate(names) if names.index(name) != j]
        problems += substation_problems(self)
        problems += passing_problems(self)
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
    """The train's route cut at its stops, in running order (one section without stops)."""
    result = []
    origin, departure = train.origin_m, train.departure_s
    for stop in train.stops:
        position = _stop_position(stop, stations)
        arrival = stop.arrival_s if stop.arrival_s is not None else departure + stop.run_time_s
        result.append(Section(origin, position, departure, arrival - departure, stop.dwell_s))
        origin, departure = position, arrival + stop.dwell_s
    arrival = train.departure_s + train.run_time_s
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
    train's top speed, all the way)."""
    problems = []
    for j, train in enumerate(scenario.trains):
        parts = sections(train, scenario.line.stations)
        for i, point in enumerate(train.passing_points):
            k = passing_section(point, parts)
            if k is None:
                continue  # route_problems says so
            part, where = parts[k], f"trains[{j}].passing_points[{i}]"
            before = least_time_s(scenario.line, train.max_speed_kmh, part.origin_m, point.position_m)
            after = least_time_s(scenario.line, train.max_speed_kmh, point.position_m, part.destination_m)
            arrival = part.departure_s + part.run_time_s
            if point.latest_s is not None and part.departure_s + before > point.latest_s:
                problems.append(f"{where}.latest_s: {point.latest_s:g} s, but from its departure at "
                                f"{part.departure_s:g} s the {abs(point.position_m - part.origin_m):g} m to "
                                f"{point.position_m:g} m take at least {before:.1f} s at the speed limits")
            if point.earliest_s is not None and point.earliest_s + after > arrival:
                problems.append(f"{where}.earliest_s: {point.earliest_s:g} s, but the "
                                f"{abs(part.destination_m - point.position_m):g} m from {point.position_m:g} m to "
                                f"the stop at {part.destination_m:g} m take at least {after:.1f} s at the speed "
                                f"limits, past its arrival at {arrival:g} s")
    return problems


def passing_section(point: PassingPoint, parts: list[Section]) -> int | None:
    """The section whose run passes ``point`` strictly between its ends, if any."""
    return next((i for i, s in enumerate(parts)
                 if min(s.origin_m, s.destination_m) < point.position_m < max(s.origin_m, s.destination_m)), None)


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
    first_departure_s: NonNegative = Field(description="Departure of the first train from the origin [s].")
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
        return [{"name": f"{self.name}_{i + 1:02d}", "origin_m": positions[self.stations[0]],
                 "destination_m": positions[self.stations[-1]],
                 "departure_s": self.first_departure_s + i * self.headway_s, "run_time_s": run_time,
                 "stops": stops, **top} for i in range(self.count)]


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


def _without_required(node: object):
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
    defs["Service"] = _without_required(Service.model_json_schema())
    axis = {"anyOf": [{"type": "array", "minItems": 1},
                      {"type": "object", "additionalProperties": False,
                       "properties": {k: {"type": "number", "description": text} for k, text in (
                           ("start", "First value of the range."),
                           ("stop", "Last value of the range, included when on the grid."),
                           ("step", "Spacing of the range's values, > 0."))}}]}
    sweep_kinds = {"grid": "Axes combined as a product: dotted path -> values.",
                   "zip": "Axes advanced together, of equal lengths: dotted path -> values."}
    schema["properties"].update({
        "name": {"type": "string", "description": "The study's name; the file name without .yaml if absent."},
        "description": {"type": "string", "description": "What the study is for, in prose."},
        "base": {"anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}],
                 "description": "Study files (relative to this one) merged under it; this file's own keys win."},
        "train_defaults": {"$ref": "#/$defs/Train",
                           "description": "Train keys merged under every train; each train's own keys win."},
        "sweep": {"type": "object", "additionalProperties": False, "properties": {
            **{kind: {"type": "object", "additionalProperties": axis, "description": text}
               for kind, text in sweep_kinds.items()},
            "warm_start": {"type": "string", "description": (
                "A swept numeric path: scenarios differing only in it run in chains ordered by it "
                "(16 each), each optimised from the optimum of the one before; a run that did not "
                "converge, or ended above its neighbours' line, is run again from a converged neighbour.")}},
            "description": "Values to vary over the study's scenarios (grid and zip combine as a product)."},
        "calibration": {"$ref": "#/$defs/Calibration",
                        "description": "Fit parameters so that cases' optimal energies match their targets."},
        "reference": {"$ref": "#/$defs/Reference",
                      "description": "Published energies to set the results beside."},
        "services": {"type": "array", "items": {"$ref": "#/$defs/Service"}, "description": (
            "Timetable patterns, each generating trains after the explicit ones (every number sweepable)")},
        "open_data": {"type": "object", "additionalProperties": False, "properties": {
            "track": {"type": "string", "description": "A TTOBench track JSON, relative to the study file: "
                      "its grades, speed limits and stops become line keys."},
            "train": {"type": "string", "description": "A TTOBench train JSON, relative to the study file: "
                      "its characteristics become train_defaults."},
            "journey": {"type": "string", "description": "A TTOBench journey JSON, relative to the study file: "
                        "one train (run first, or amended by the study's train of its name) whose stops and "
                        "timing points become stops and passing_points; its track too, unless track is given."}},
            "description": "Open data read into the study (pipeline.importers.ttobench); the study's own keys win."},
    })
    from pipeline.importers import line_csv  # here, not at the top: line_csv imports this module
    line_csv.add_to_json_schema(schema)
    schema["title"] = "runcurve study"
    return schema


class StudyError(Exception):
    """All problems of a study file, one line each."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


def locate(loc: tuple, root: type[BaseModel] | None = None) -> tuple[str, type[BaseModel] | None]:
    """A pydantic error location as the user wrote it, and the schema class
    owning its last key: ('trains', 0, 'traction', 'table', 'forse_N') ->
    ('trains[0].traction.forse_N', ForceTable).

    Pydantic puts a tagged union's ``model`` tag in the location: it selects
    the union's class and is not a key of the file.
    """
    text, owner, classes = "", None, [root or Scenario]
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


def _schema_classes(annotation: object) -> list[type[BaseModel]]:
    """The schema classes inside an annotation (through list, union, Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [c for arg in typing.get_args(annotation) for c in _schema_classes(arg)]


def describe_errors(error: ValidationError, root: type[BaseModel] | None = None) -> list[str]:
    """One line per problem: dotted path, what is allowed, the value found;
    paths and allowed keys from ``root``, the class validated (a Scenario by default)."""
    lines = []
    for item in error.errors():
        path, owner = locate(item["loc"], root)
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


def _field_value(model: type[BaseModel], key: str, data: object) -> Any:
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
            problems += _off_grid(f"trains[{j}].{key}", _field_value(Train, key, train), dt)
        stops = train.get("stops") if isinstance(train, dict) else None
        for i, stop in enumerate(stops if isinstance(stops, list) else []):
            for key in ("run_time_s", "arrival_s", "dwell_s"):
                problems += _off_grid(f"trains[{j}].stops[{i}].{key}", _field_value(Stop, key, stop), dt)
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
