"""A train's schema: its cars, characteristics (traction, brake, running resistance), route and timetable."""
from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import Discriminator, Field, Tag, model_validator

from pipeline.config.base import NonNegative, Positive, Share, Strict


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


class _Window(Strict):
    """A time the optimiser chooses on the time grid between two bounds
    (BOUNDS, the names of its fields), from start_s or their midpoint."""
    BOUNDS: ClassVar[tuple[str, str]]

    @model_validator(mode="after")
    def _ordered(self):
        (low_name, high_name), (low, high) = self.BOUNDS, self.bounds_s
        if high < low:
            raise ValueError(f"{high_name} must be >= {low_name} (got {high} < {low})")
        if self.start_s is not None and not low <= self.start_s <= high:
            raise ValueError(f"start_s must lie in [{low_name}, {high_name}] = [{low}, {high}] (got {self.start_s})")
        return self

    @property
    def bounds_s(self) -> tuple[float, float]:
        return getattr(self, self.BOUNDS[0]), getattr(self, self.BOUNDS[1])

    @property
    def initial_s(self) -> float:
        """Where the search starts: start_s, or the midpoint of the bounds. [s]"""
        return self.start_s if self.start_s is not None else 0.5 * sum(self.bounds_s)


def time_or_window(window: type[_Window], time: object = NonNegative) -> object:
    """A ``time`` or a ``window``, told apart by the value's shape (a mapping
    is a window), so that a bad number is reported once, as a time, and not
    also as a window that it is not."""
    def kind(value: object) -> str:
        return "window" if isinstance(value, (dict, window)) else "time"
    return Annotated[Annotated[time, Tag("time")] | Annotated[window, Tag("window")], Discriminator(kind)]


class DwellWindow(_Window):
    """A dwell left free: the optimiser chooses it on the time grid within
    [min_s, max_s], with the run curves (pipeline.optimize.timetable). The
    arrival at the stop is kept and the departure from it moves: the next
    section whose arrival is kept (the next whose running time is not free
    itself) gives or takes what the dwell takes or gives."""
    min_s: NonNegative = Field(description="The shortest dwell, a multiple of numerics.time_step_s [s].")
    max_s: NonNegative = Field(description="The longest dwell, a multiple of numerics.time_step_s [s].")
    start_s: NonNegative | None = Field(None, description=(
        "Where the search starts: the run curves are first optimised at this dwell; none for the range's "
        "midpoint. A multiple of numerics.time_step_s [s]."))
    BOUNDS = ("min_s", "max_s")


Dwell = time_or_window(DwellWindow)


class RunTimeWindow(_Window):
    """A section's running time left free: the optimiser chooses it on the
    time grid within [min_s, max_s], with the run curves
    (pipeline.optimize.timetable). The dwell at the stop is kept: the
    arrival here moves, the next section departs as much later, and the next
    section whose arrival is kept (the next whose running time is not free
    itself) gives the difference, so the journey's total stays."""
    min_s: Positive = Field(description="The shortest running time, a multiple of numerics.time_step_s [s].")
    max_s: Positive = Field(description="The longest running time, a multiple of numerics.time_step_s [s].")
    start_s: Positive | None = Field(None, description=(
        "Where the search starts: the run curves are first optimised at this running time; none for the "
        "range's midpoint. A multiple of numerics.time_step_s [s]."))
    BOUNDS = ("min_s", "max_s")


RunTime = time_or_window(RunTimeWindow, Positive)


class Stop(Strict):
    """An intermediate stop: where, when the section to it ends, how long the train stands."""
    station: str | None = Field(None, description="Name of a station of line.stations (or give position_m).")
    position_m: float | None = Field(None, description="Line position of the stop (or give station) [m].")
    run_time_s: RunTime | None = Field(None, description=(
        "Running time of the section ending here, from the previous departure (or give arrival_s); or a "
        "window {min_s, max_s, start_s} the optimiser chooses it in, the next section whose arrival is kept "
        "giving or taking the difference [s]."))
    arrival_s: NonNegative | None = Field(None, description="Scheduled arrival time (or give run_time_s) [s].")
    dwell_s: Dwell = Field(0.0, description=(
        "Time standing at the stop, in the circuit; or a window {min_s, max_s, start_s} the optimiser "
        "chooses it in, the next section whose arrival is kept giving or taking the difference [s]."))

    @property
    def dwell_window(self) -> DwellWindow | None:
        return self.dwell_s if isinstance(self.dwell_s, DwellWindow) else None

    @property
    def run_time_window(self) -> RunTimeWindow | None:
        return self.run_time_s if isinstance(self.run_time_s, RunTimeWindow) else None

    @property
    def initial_run_time_s(self) -> float | None:
        """The running time as given, or where a free one's search starts
        (RunTimeWindow.initial_s); none where the stop gives arrival_s. [s]"""
        return self.run_time_s.initial_s if isinstance(self.run_time_s, RunTimeWindow) else self.run_time_s

    @property
    def initial_dwell_s(self) -> float:
        """The dwell as given, or where a free one's search starts (DwellWindow.initial_s). [s]"""
        return self.dwell_s.initial_s if isinstance(self.dwell_s, DwellWindow) else self.dwell_s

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


class DepartureWindow(_Window):
    """A departure left free: the optimiser chooses it on the time grid within
    [earliest_s, latest_s], with the run curves (pipeline.optimize.timetable).
    The whole train moves with it: its run time, its stops' run times and
    dwells are kept; its passing points' windows stay where they are."""
    earliest_s: NonNegative = Field(description="The earliest it may depart, a multiple of numerics.time_step_s [s].")
    latest_s: NonNegative = Field(description="The latest it may depart, a multiple of numerics.time_step_s [s].")
    start_s: NonNegative | None = Field(None, description=(
        "Where the search starts: the run curves are first optimised at this departure; none for the "
        "window's midpoint. A multiple of numerics.time_step_s [s]."))
    BOUNDS = ("earliest_s", "latest_s")


Departure = time_or_window(DepartureWindow)


class Train(Strict):
    """One train: route, timetable, formation and characteristics (docs/model.md sec. 1)."""
    name: str = Field(description="The train's name in results and reports.")
    origin_m: float = Field(description="Line position the train departs from [m].")
    destination_m: float = Field(description=(
        "Line position the train must stop at, on either side of origin_m [m]."))
    departure_s: Departure = Field(description=(
        "Departure time, a multiple of numerics.time_step_s; or a window {earliest_s, latest_s, start_s} "
        "the optimiser chooses it in [s]."))
    moves_with: str | None = Field(None, description=(
        "The name of another train with a free departure that this one's moves with, by the same shift: "
        "its own departure_s window must be that train's shifted by one offset (as a timetable pattern's "
        "trains keep their headway); none to move alone."))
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

    @property
    def departure_window(self) -> DepartureWindow | None:
        """The window of a free departure; None for a fixed one."""
        return self.departure_s if isinstance(self.departure_s, DepartureWindow) else None

    @property
    def initial_departure_s(self) -> float:
        """The departure as given, or where a free one's search starts (DepartureWindow.initial_s). [s]"""
        window = self.departure_window
        return window.initial_s if window is not None else self.departure_s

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
