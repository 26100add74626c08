"""Frozen SI models of trains, line and feeding network, and their kernel arrays.

Built from a validated :class:`pipeline.config.Scenario`: unit conversions,
car compositions, resistance formulas and characteristic tables are resolved
here once, so the kernels see plain SI arrays (:mod:`kernels.layout`).
"""
from __future__ import annotations

import dataclasses
import functools
from collections import namedtuple
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from kernels import layout
from pipeline import config

KMH = 1.0 / 3.6          # [m/s] per [km/h]
KGF = layout.GRAVITY_MPS2  # [N] per [kgf]
# Geometric knot spacing for tabulating the 1/v and 1/v^2 parts of the
# parametric envelopes: linear interpolation of 1/v over a ratio q errs by
# about (q - 1)^2 / 4, here 6e-6 of the force.
_KNOT_RATIO = 1.005
# Tables reach this multiple of the fastest speed a run may need (speed limit
# at the lowest allowed voltage), so extrapolation never happens in practice.
_TABLE_REACH = 2.0


class PassingModel(NamedTuple):
    """A passing point of a train section: its route distance from the
    section's origin [m], its window of times [s] (-inf, inf where open) and
    of speeds [m/s] (0, inf where open)."""
    distance_m: float
    earliest_s: float
    latest_s: float
    min_speed_mps: float
    max_speed_mps: float


@dataclass(frozen=True)
class TrainModel:
    """One train in SI units, with its route and schedule."""
    name: str
    mass_kg: float
    mass_eff_kg: float
    max_decel_mps2: float
    base_voltage_V: float
    eta_motoring: float
    eta_braking: float
    squeeze_start_V: float
    squeeze_end_V: float
    max_current_A: float
    aux_power_W: float
    davis_a_N: float
    davis_b_N_per_mps: float
    davis_c_N_per_mps2: float
    origin_m: float
    destination_m: float
    departure_s: float
    run_time_s: float
    traction_speed_mps: np.ndarray
    traction_force_N: np.ndarray
    brake_speed_mps: np.ndarray
    brake_force_N: np.ndarray
    max_speed_mps: float = np.inf          # its own top speed [m/s]
    # added C v^2 in tunnels, by cross section (empty: none) [m^2], [N s^2/m^2]
    tunnel_area_m2: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    tunnel_c_N_per_mps2: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    passing_points: tuple[PassingModel, ...] = ()  # in this section's run
    # A train with stops is one TrainModel per section, each in the circuit
    # from its departure until the next section's (its dwell) or its arrival.
    section: int = 0
    present_from_s: float = 0.0
    present_until_s: float = 0.0
    # Its departure and running time as the study's timetable gives them [s]:
    # a timetable search (CaseModel.with_timetable) moves departure_s and
    # run_time_s, not these.
    timetabled_departure_s: float = 0.0
    timetabled_run_time_s: float = 0.0

    @property
    def route_length_m(self) -> float:
        return abs(self.destination_m - self.origin_m)

    @property
    def direction(self) -> float:
        return 1.0 if self.destination_m > self.origin_m else -1.0

    @property
    def arrival_s(self) -> float:
        return self.departure_s + self.run_time_s

    @property
    def dwell_s(self) -> float:
        """Standing at its destination, in the circuit, before its next section departs. [s]"""
        return self.present_until_s - self.arrival_s

    def top_speed_mps(self, line_limit_mps: float) -> float:
        """The fastest it may run on a line whose top limit is ``line_limit_mps``. [m/s]"""
        return min(line_limit_mps, self.max_speed_mps)


KernelInputs = namedtuple("KernelInputs", ["trains", "feeding", "line", "numerics"])


class FreeDeparture(NamedTuple):
    """A train whose departure the optimiser chooses (config.DepartureWindow),
    by the train's name, and the trains that move with it by the same shift
    (config.Train.moves_with). [s]"""
    train: str
    earliest_s: float
    latest_s: float
    followers: tuple[str, ...] = ()


class FreeDwell(NamedTuple):
    """A stop whose dwell the optimiser chooses (config.DwellWindow): the
    train's name and the stop's place among its stops (its section's). [s]"""
    train: str
    stop: int
    min_s: float
    max_s: float

    @property
    def name(self) -> str:
        """The dwell's name among the timetable's variables (CaseModel.timetable_s)."""
        return f"{self.train} dwell at stop {self.stop}"


class FreeRunTime(NamedTuple):
    """A section whose running time the optimiser chooses
    (config.RunTimeWindow): the train's name and the stop it ends at, by its
    place among the train's stops (the section's). [s]"""
    train: str
    stop: int
    min_s: float
    max_s: float

    @property
    def name(self) -> str:
        """The running time's name among the timetable's variables (CaseModel.timetable_s)."""
        return f"{self.train} run time to stop {self.stop}"


class Headway(NamedTuple):
    """Two following trains on the same track (config.following_pairs), by
    name: the follower departs at least min_headway_s after the leader. [s]"""
    leader: str
    follower: str
    min_headway_s: float


@dataclass(frozen=True)
class CaseModel:
    """A whole scenario in SI: trains, feeding network, line profiles, grid."""
    trains: tuple[TrainModel, ...]
    substation_position_m: np.ndarray
    substation_emf_V: np.ndarray
    substation_resistance_ohm: np.ndarray
    inverters: layout.Inverters
    storages: layout.Storages
    line_resistance_ohm_per_m: float
    min_voltage_V: float
    grade_breaks_m: np.ndarray
    grade_sin: np.ndarray
    speed_limit_breaks_m: np.ndarray
    speed_limit_mps: np.ndarray
    numerics: config.Numerics
    driver: config.BaselineDriver
    optimizer: config.Optimizer
    # On the grade segments (cut at every curve and tunnel end): curve
    # resistance per weight [N/N] and tunnel cross section (0: open air) [m^2].
    curve_resistance: np.ndarray | None = None
    tunnel_area_m2: np.ndarray | None = None
    # The timetable's freedom (pipeline.optimize.timetable): free departures,
    # the headways kept while they move, and the horizon that holds the
    # latest arrival they allow, so every departure is run on one time axis.
    free_departures: tuple[FreeDeparture, ...] = ()
    free_dwells: tuple[FreeDwell, ...] = ()
    free_run_times: tuple[FreeRunTime, ...] = ()
    headways: tuple[Headway, ...] = ()
    horizon_s: float = 0.0

    @property
    def dt_s(self) -> float:
        return self.numerics.time_step_s

    @property
    def n_steps(self) -> int:
        return int(round(max(self.horizon_s, *(t.arrival_s for t in self.trains)) / self.dt_s))

    @property
    def departures_s(self) -> dict[str, float]:
        """Each train's departure from its origin (its first section's), by name. [s]"""
        return {name: next(t.departure_s for t in self.trains if t.name == name)
                for name in dict.fromkeys(t.name for t in self.trains)}

    def dwell_of(self, free: FreeDwell) -> float:
        """The dwell at a free dwell's stop, as this case runs it. [s]"""
        return next(t.dwell_s for t in self.trains if t.name == free.train and t.section == free.stop)

    def run_time_of(self, free: FreeRunTime) -> float:
        """The running time of a free running time's section, as this case runs it. [s]"""
        return next(t.run_time_s for t in self.trains if t.name == free.train and t.section == free.stop)

    @property
    def reshaping(self) -> tuple[FreeDwell | FreeRunTime, ...]:
        """The free variables that change how long some section runs (its
        control intervals with it): the free dwells and running times."""
        return (*self.free_dwells, *self.free_run_times)

    @property
    def timetable_s(self) -> dict[str, float]:
        """The timetable's free variables as this case runs them, by name:
        each free departure (the train's name), free dwell (FreeDwell.name)
        and free running time (FreeRunTime.name). [s]"""
        departures = self.departures_s
        return {**{f.train: departures[f.train] for f in self.free_departures},
                **{f.name: self.dwell_of(f) for f in self.free_dwells},
                **{f.name: self.run_time_of(f) for f in self.free_run_times}}

    def with_timetable(self, values_s: dict[str, float]) -> CaseModel:
        """A copy of the case with these departures (by train name), dwells
        (by FreeDwell.name) and running times (by FreeRunTime.name), and
        every one fixed: the case one evaluation of the timetable's search
        optimises. A train departing elsewhere moves whole (its sections'
        departures, dwells and presence, by the same shift; its passing
        windows stay put), and the trains that move with it
        (FreeDeparture.followers) by the same shift. Along each train, in
        running order, every section departs where the one before it
        arrived plus its dwell; it runs for its running time where that is
        free, and else to its arrival as timetabled (shifted with the
        train), so the next fixed arrival gives or takes what a dwell or
        running time before it moved."""
        dwells = {f.name: (f.train, f.stop) for f in self.free_dwells}
        runs = {f.name: (f.train, f.stop) for f in self.free_run_times}
        shift = {name: values_s[name] - old for name, old in self.departures_s.items() if name in values_s}
        shift |= {follower: shift[f.train] for f in self.free_departures if f.train in shift
                  for follower in f.followers}
        unknown = set(values_s) - set(shift) - set(dwells) - set(runs)
        if unknown:
            raise KeyError(f"no such train, free dwell or free running time: {sorted(unknown)}")
        dwell_at = {dwells[name]: value for name, value in values_s.items() if name in dwells}
        run_of = {runs[name]: value for name, value in values_s.items() if name in runs}
        touched = set(shift) | {train for train, _ in (*dwell_at, *run_of)}
        new: dict[tuple[str, int], TrainModel] = {}
        departure: dict[str, float] = {}  # where each touched train's next section departs
        for t in self.trains:  # a train's sections in running order
            if t.name not in touched:
                continue
            by = shift.get(t.name, 0.0)
            leaves = departure.get(t.name, t.departure_s + by)
            run = run_of.get((t.name, t.section), t.arrival_s + by - leaves)
            stands = dwell_at.get((t.name, t.section), t.dwell_s)
            new[t.name, t.section] = dataclasses.replace(
                t, departure_s=leaves, run_time_s=run, present_from_s=leaves,
                present_until_s=leaves + run + stands)
            departure[t.name] = leaves + run + stands
        return dataclasses.replace(self, trains=tuple(new.get((t.name, t.section), t) for t in self.trains),
                                   free_departures=(), free_dwells=(), free_run_times=())

    @property
    def time_s(self) -> np.ndarray:
        """Start of every step. (K,) [s]"""
        return np.arange(self.n_steps) * self.dt_s

    def step_of(self, time_s: float) -> int:
        return int(round(time_s / self.dt_s))

    @property
    def commanded_storages(self) -> np.ndarray:
        """Indices of the storages whose control is optimised. (S_opt,) int"""
        return np.flatnonzero(self.storages.commanded)

    def with_rule_storages(self) -> CaseModel:
        """A copy of the case with every storage on its voltage law (the
        baseline driver's case, and the optimiser's first stage)."""
        if not self.commanded_storages.size:
            return self
        return dataclasses.replace(self, storages=self.storages._replace(
            commanded=np.zeros_like(self.storages.commanded)))

    def with_optimizer(self, **changes: object) -> CaseModel:
        """A copy of the case with some optimizer settings changed (the optimiser reads them here only)."""
        return dataclasses.replace(self, optimizer=self.optimizer.model_copy(update=changes))

    @functools.cached_property
    def kernels(self) -> KernelInputs:
        """The kernel arrays, built once per case."""
        return KernelInputs(self.kernel_trains(), self.kernel_feeding(), self.kernel_line(),
                            self.kernel_numerics())

    def kernel_trains(self) -> layout.Trains:
        t = self.trains

        def column(name: str, dtype: type = float) -> np.ndarray:
            return np.array([getattr(train, name) for train in t], dtype=dtype)

        def packed(speed: str, force: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            offset = np.cumsum([0] + [len(getattr(train, speed)) for train in t]).astype(np.int64)
            return (offset, np.concatenate([getattr(train, speed) for train in t]),
                    np.concatenate([getattr(train, force) for train in t]))

        traction = packed("traction_speed_mps", "traction_force_N")
        brake = packed("brake_speed_mps", "brake_force_N")
        tunnel = packed("tunnel_area_m2", "tunnel_c_N_per_mps2")
        return layout.Trains(
            mass_kg=column("mass_kg"), mass_eff_kg=column("mass_eff_kg"),
            max_decel_mps2=column("max_decel_mps2"), base_voltage_V=column("base_voltage_V"),
            eta_motoring=column("eta_motoring"), eta_braking=column("eta_braking"),
            squeeze_start_V=column("squeeze_start_V"), squeeze_end_V=column("squeeze_end_V"),
            squeeze_smoothing_V=np.full(len(t), float(self.numerics.squeeze_smoothing_V)),
            electric_blend_N=np.array([self.numerics.electric_brake_blend * x.mass_eff_kg * x.max_decel_mps2
                                       for x in t]),
            max_current_A=column("max_current_A"), aux_power_W=column("aux_power_W"),
            davis_a_N=column("davis_a_N"), davis_b_N_per_mps=column("davis_b_N_per_mps"),
            davis_c_N_per_mps2=column("davis_c_N_per_mps2"), max_speed_mps=column("max_speed_mps"),
            origin_m=column("origin_m"),
            direction=column("direction"), route_length_m=column("route_length_m"),
            departure_step=np.array([self.step_of(x.departure_s) for x in t], dtype=np.int64),
            arrival_step=np.array([self.step_of(x.arrival_s) for x in t], dtype=np.int64),
            present_from_step=np.array([self.step_of(x.present_from_s) for x in t], dtype=np.int64),
            present_until_step=np.array([self.step_of(x.present_until_s) for x in t], dtype=np.int64),
            traction_offset=traction[0], traction_speed_mps=traction[1], traction_force_N=traction[2],
            brake_offset=brake[0], brake_speed_mps=brake[1], brake_force_N=brake[2],
            tunnel_offset=tunnel[0], tunnel_area_m2=tunnel[1], tunnel_c_N_per_mps2=tunnel[2],
        )

    def kernel_feeding(self) -> layout.Feeding:
        return layout.Feeding(self.substation_position_m, self.substation_emf_V,
                              self.substation_resistance_ohm, float(self.line_resistance_ohm_per_m),
                              float(self.min_voltage_V), *self.inverters, *self.storages)

    def kernel_line(self) -> layout.Line:
        return layout.make_line(self.grade_breaks_m, self.grade_sin, self.speed_limit_breaks_m,
                                self.speed_limit_mps, self.curve_resistance, self.tunnel_area_m2)

    def kernel_numerics(self) -> layout.Numerics:
        n = self.numerics
        return layout.Numerics(float(n.time_step_s), float(n.newton_tolerance_V),
                               int(n.newton_max_iterations), float(n.newton_max_step_V),
                               int(n.fallback_bisections))

    @functools.cached_property
    def _trajectory_shapes(self) -> dict[str, tuple[int, ...]]:
        n, m, k = len(self.trains), len(self.substation_emf_V), self.n_steps
        s = len(self.storages.position_m)
        shapes = dict.fromkeys(layout.Trajectory._fields, (n, k))
        shapes.update(
            distance_m=(n, k + 1), speed_mps=(n, k + 1),
            substation_voltage_V=(m, k), substation_current_A=(m, k),
            storage_voltage_V=(s, k), storage_current_A=(s, k), storage_soc=(s, k + 1),
            storage_charge_command=(s, k), storage_discharge_command=(s, k),
            storage_charging_W=(s, k), storage_discharging_W=(s, k),
            line_loss_W=(k,), traction_scale=(k,), step_flags=(k,), newton_iterations=(k,))
        return shapes

    def empty_trajectory(self, number: type = np.float64) -> layout.Trajectory:
        """Zeroed arrays for one run (traction_scale 1), their values of type
        ``number``: complex128 for a run that carries a tangent (kernels.branching)."""
        arrays = {name: np.zeros(shape, dtype=np.int64 if name in _COUNTED else number)
                  for name, shape in self._trajectory_shapes.items()}
        arrays["traction_scale"][:] = 1.0
        return layout.Trajectory(**arrays)


_COUNTED = ("step_flags", "newton_iterations")  # the trajectory's integer arrays


Envelope = tuple[np.ndarray, np.ndarray]  # knots: speed (n,) [m/s], force (n,) [N]


class Davis(NamedTuple):
    """Running resistance R(v) = a + b v + c v^2 in SI."""
    a_N: float
    b_N_per_mps: float
    c_N_per_mps2: float


def parametric_envelope(force0_N: float, corner_speeds_mps: list[float], top_speed_mps: float) -> Envelope:
    """Knots of: constant force up to the first corner, then force falling as
    1/v up to the second corner (constant power), then as 1/v^2.

    Parameters
    ----------
    force0_N : float
        The constant force below the first corner. [N]
    corner_speeds_mps : list of float
        One corner (constant power beyond it) or two. [m/s]
    top_speed_mps : float
        The last knot is the first at or above this speed. [m/s]

    Returns
    -------
    speed : (n,) ndarray
        Knots, 0 first, then geometric from the first corner; the second
        corner is one of them if they pass it. [m/s]
    force : (n,) ndarray
        The envelope at the knots. [N]
    """
    v1 = corner_speeds_mps[0]
    v2 = corner_speeds_mps[1] if len(corner_speeds_mps) > 1 else np.inf
    count = int(np.ceil(np.log(max(top_speed_mps / v1, 1.0 + 1e-12)) / np.log(_KNOT_RATIO))) + 1
    tail = v1 * _KNOT_RATIO ** np.arange(count)
    if np.isfinite(v2) and v2 < tail[-1]:
        tail = np.union1d(tail, [v2])
    speed = np.concatenate([[0.0], tail])
    force = np.where(speed <= v1, force0_N, force0_N * v1 / np.maximum(speed, v1))
    beyond = speed > v2
    force[beyond] = force0_N * v1 * v2 / speed[beyond] ** 2
    return speed, force


def _mass_kg(spec: config.Train) -> float:
    load = spec.passenger_load_kg_per_car
    return sum(c.count * (c.empty_mass_kg + load) for c in spec.cars)


def _mass_eff_kg(spec: config.Train) -> float:
    """The mass to accelerate: each car's rotary allowance stands for its
    wheels, gears and motors spinning up too."""
    load = spec.passenger_load_kg_per_car
    return sum(c.count * (c.empty_mass_kg + load) * (1.0 + c.rotary_allowance) for c in spec.cars)


def _max_decel_mps2(spec: config.Train) -> float:
    return spec.max_decel_kmh_per_s * KMH


def _force_table(table: config.ForceTable, train: config.Train, top_speed_mps: float, where: str) -> Envelope:
    """The table's knots in m/s; refused if short of what a run may need,
    since the kernels would extrapolate it."""
    speed = np.asarray(table.speed_kmh) * KMH
    if speed[-1] * _TABLE_REACH < top_speed_mps:
        raise config.StudyError([
            f"{where}.speed_kmh: the table must reach {top_speed_mps / _TABLE_REACH / KMH:.1f} km/h, "
            f"the top speed (the line's, or max_speed_kmh if lower) seen at min_voltage_V "
            f"(got up to {table.speed_kmh[-1]})"])
    return speed, np.asarray(table.force_N, dtype=float)


def _parametric_traction(traction: config.ParametricTraction, train: config.Train,
                         top_speed_mps: float, where: str) -> Envelope:
    # F0 = M_eff a_max: the rated acceleration from standstill
    force0_N = _mass_eff_kg(train) * traction.max_accel_kmh_per_s * KMH
    corners_mps = [traction.constant_force_until_kmh * KMH, traction.constant_power_until_kmh * KMH]
    return parametric_envelope(force0_N, corners_mps, top_speed_mps)


def _parametric_brake(brake: config.ParametricBrake, train: config.Train,
                      top_speed_mps: float, where: str) -> Envelope:
    # The full blended deceleration's force: below the corner the electric
    # brake alone can give it
    force0_N = _mass_eff_kg(train) * _max_decel_mps2(train)
    return parametric_envelope(force0_N, [brake.constant_force_until_kmh * KMH], top_speed_mps)


def _power_limited(envelope: config.PowerLimited, train: config.Train, top_speed_mps: float,
                   where: str) -> Envelope:
    return parametric_envelope(envelope.max_force_N, [envelope.max_power_W / envelope.max_force_N], top_speed_mps)


def capped(envelope: Envelope, cap_N: float) -> Envelope:
    """min(F(v), cap_N) of a piecewise-linear envelope, exact: a knot is added
    wherever F crosses the cap between two knots."""
    speed, force = envelope
    above = force > cap_N
    cross = np.flatnonzero(above[:-1] != above[1:])  # the cap is crossed within [k, k + 1]
    share = (cap_N - force[cross]) / (force[cross + 1] - force[cross])
    speed = np.concatenate([speed, speed[cross] + share * (speed[cross + 1] - speed[cross])])
    force = np.concatenate([force, np.full(cross.size, cap_N)])
    order = np.argsort(speed, kind="stable")
    return speed[order], np.minimum(force[order], cap_N)


def _jnr_emu_resistance(resistance: config.JnrEmuResistance, train: config.Train) -> Davis:
    """A, B, C in SI from the formula's kgf, t and km/h (config.JnrEmuResistance)."""
    load = train.passenger_load_kg_per_car
    motor_t = sum(c.count * (c.empty_mass_kg + load) for c in train.cars if c.motored) / 1000.0
    trailer_t = sum(c.count * (c.empty_mass_kg + load) for c in train.cars if not c.motored) / 1000.0
    cars = sum(c.count for c in train.cars)
    # V [km/h] = 3.6 v [m/s], so B gains one factor 3.6 and C two
    return Davis(
        KGF * (resistance.motor_a_kgf_per_t * motor_t + resistance.trailer_a_kgf_per_t * trailer_t),
        KGF * 3.6 * (resistance.motor_b_kgf_per_t_kmh * motor_t
                     + resistance.trailer_b_kgf_per_t_kmh * trailer_t),
        KGF * 3.6 ** 2 * (resistance.front_c_kgf_per_kmh2 + resistance.car_c_kgf_per_kmh2 * (cars - 1)),
    )


def _davis_resistance(resistance: config.DavisResistance, train: config.Train) -> Davis:
    return Davis(resistance.a_N, resistance.b_N_per_mps, resistance.c_N_per_mps2)


# One builder per tag of config.Train's tagged unions, so a new model is a
# schema class plus one entry here; tests/model checks that the tags match.
# An envelope builder takes (its part of the spec, the train, top speed [m/s],
# the part's dotted path for errors); a resistance builder (its part, the train).
EnvelopeBuilder = Callable[[Any, config.Train, float, str], Envelope]
ResistanceBuilder = Callable[[Any, config.Train], Davis]
TRACTION_BUILDERS: dict[str, EnvelopeBuilder] = {
    "parametric": _parametric_traction,
    "table": _force_table,
    "power_limited": _power_limited,
}
ELECTRIC_BRAKE_BUILDERS: dict[str, EnvelopeBuilder] = {
    "parametric": _parametric_brake,
    "table": _force_table,
    "power_limited": _power_limited,
}
RUNNING_RESISTANCE_BUILDERS: dict[str, ResistanceBuilder] = {
    "jnr_emu": _jnr_emu_resistance,
    "davis": _davis_resistance,
}


def train_model(spec: config.Train, top_speed_mps: float, where: str) -> TrainModel:
    """The SI model of one validated train.

    Parameters
    ----------
    spec : config.Train
        The train as the schema holds it.
    top_speed_mps : float
        The fastest speed its envelopes must cover. [m/s]
    where : str
        The train's dotted path in the study (``trains[0]``), for errors.

    Returns
    -------
    TrainModel

    Raises
    ------
    config.StudyError
        A force table short of ``top_speed_mps / _TABLE_REACH``.
    """
    traction = TRACTION_BUILDERS[spec.traction.model](
        spec.traction, spec, top_speed_mps, f"{where}.traction")
    if spec.max_accel_kmh_per_s is not None:
        traction = capped(traction, _mass_eff_kg(spec) * spec.max_accel_kmh_per_s * KMH)
    brake = ELECTRIC_BRAKE_BUILDERS[spec.electric_brake.model](
        spec.electric_brake, spec, top_speed_mps, f"{where}.electric_brake")
    davis = RUNNING_RESISTANCE_BUILDERS[spec.running_resistance.model](spec.running_resistance, spec)
    return TrainModel(
        name=spec.name, mass_kg=_mass_kg(spec), mass_eff_kg=_mass_eff_kg(spec),
        max_decel_mps2=_max_decel_mps2(spec),
        base_voltage_V=spec.base_voltage_V, eta_motoring=spec.eta_motoring,
        eta_braking=spec.eta_braking, squeeze_start_V=spec.squeeze_start_V,
        squeeze_end_V=spec.squeeze_end_V,
        max_current_A=np.inf if spec.max_current_A is None else spec.max_current_A,
        aux_power_W=spec.aux_power_W, davis_a_N=davis.a_N, davis_b_N_per_mps=davis.b_N_per_mps,
        davis_c_N_per_mps2=davis.c_N_per_mps2, origin_m=spec.origin_m, destination_m=spec.destination_m,
        departure_s=spec.initial_departure_s, run_time_s=spec.run_time_s,
        timetabled_departure_s=spec.initial_departure_s, timetabled_run_time_s=spec.run_time_s,
        traction_speed_mps=traction[0], traction_force_N=traction[1],
        brake_speed_mps=brake[0], brake_force_N=brake[1],
        max_speed_mps=np.inf if spec.max_speed_kmh is None else spec.max_speed_kmh * KMH,
        tunnel_area_m2=np.array([p.cross_section_m2 for p in spec.tunnel_resistance], dtype=float),
        tunnel_c_N_per_mps2=np.array([p.c_N_per_mps2 for p in spec.tunnel_resistance], dtype=float),
    )


def train_sections(spec: config.Train, stations: list[config.Station], top_speed_mps: float,
                   where: str) -> list[TrainModel]:
    """One TrainModel per section of the train's route (config.sections), in running order."""
    whole = train_model(spec, top_speed_mps, where)
    parts = config.sections(spec, stations)

    def passing(i: int) -> tuple[PassingModel, ...]:
        def bound(value: float | None, open_value: float, scale: float = 1.0) -> float:
            return open_value if value is None else value * scale
        return tuple(PassingModel(abs(p.position_m - parts[i].origin_m), bound(p.earliest_s, -np.inf),
                                  bound(p.latest_s, np.inf), bound(p.min_speed_kmh, 0.0, KMH),
                                  bound(p.max_speed_kmh, np.inf, KMH))
                     for p in spec.passing_points if config.passing_section(p, parts) == i)

    return [dataclasses.replace(
        whole, origin_m=part.origin_m, destination_m=part.destination_m, departure_s=part.departure_s,
        run_time_s=part.run_time_s, timetabled_departure_s=part.departure_s, timetabled_run_time_s=part.run_time_s,
        section=i,
        present_from_s=part.departure_s,
        present_until_s=part.departure_s + part.run_time_s + part.dwell_after_s, passing_points=passing(i))
        for i, part in enumerate(parts)]


def _profile(points: list[config.ProfilePoint], scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Breaks (first and last extended to +-inf) and values of a profile."""
    starts = [p.start_m for p in points]
    breaks = np.array([-np.inf] + starts[1:] + [np.inf])
    return breaks, np.array([p.value * scale for p in points])


def inverters(substations: list[config.Substation]) -> layout.Inverters:
    """Each substation's inverter in kernel form; its current cap is its power cap at start_V."""
    table = layout.no_inverters(len(substations))
    for m, substation in enumerate(substations):
        inverter = substation.inverter
        if inverter is not None:
            values = (inverter.start_V, inverter.droop_ohm, inverter.max_power_W / inverter.start_V,
                      inverter.efficiency, inverter.credit)
            for column, value in zip(table, values):
                column[m] = value
    return table


def storages(specs: list[config.Storage]) -> layout.Storages:
    """The wayside storages in kernel form (SI: capacity in J)."""
    if not specs:
        return layout.no_storages()
    derived = {"capacity_J": [spec.capacity_MJ * 1e6 for spec in specs],
               "commanded": [float(spec.control == "optimised") for spec in specs]}
    return layout.Storages(**{name: np.array(derived[name] if name in derived else
                                             [getattr(spec, name) for spec in specs], dtype=float)
                              for name in layout.Storages._fields})


def line_segments(line: config.Line) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The grade profile cut wherever a curve or a tunnel starts or ends.

    Returns
    -------
    breaks : (G + 1,) ndarray
        The segments' ends, the first and last +-inf. [m]
    grade_permille, curve_resistance, tunnel_area_m2 : (G,) ndarray
        Each segment's grade [permille], curve resistance per weight [N/N]
        and tunnel cross section (0 outside tunnels) [m^2].
    """
    grade_breaks, grade_permille = _profile(line.grade_permille, 1.0)
    curves = [(c.start_m, c.end_m, c.permille / 1000.0) for c in line.curves]
    tunnels = [(t.start_m, t.start_m + t.length_m, t.cross_section_m2) for t in line.tunnels]
    cuts = [x for start, end, _ in curves + tunnels for x in (start, end)]
    breaks = np.union1d(grade_breaks, cuts)
    # a point inside each segment, for its values
    inner = np.where(np.isfinite(breaks[:-1]), breaks[:-1], np.where(np.isfinite(breaks[1:]), breaks[1:] - 1.0, 0.0))

    def spans(items: list[tuple[float, float, float]]) -> np.ndarray:
        values = np.zeros(inner.size)
        for start, end, value in items:
            values[(inner >= start) & (inner < end)] = value
        return values

    grade = grade_permille[np.minimum(np.searchsorted(grade_breaks, inner, side="right") - 1, grade_permille.size - 1)]
    return breaks, grade, spans(curves), spans(tunnels)


def case_model(scenario: config.Scenario) -> CaseModel:
    """The SI model of a validated scenario."""
    grade_breaks, grade_permille, curve_resistance, tunnel_area_m2 = line_segments(scenario.line)
    limit_breaks, limit_mps = _profile(scenario.line.speed_limit_kmh, KMH)
    feeding = scenario.feeding

    def table_reach_mps(train: config.Train) -> float:
        # the fastest it may run, at the lowest voltage's corner speeds
        top = limit_mps.max() if train.max_speed_kmh is None else min(limit_mps.max(), train.max_speed_kmh * KMH)
        return top * train.base_voltage_V / feeding.min_voltage_V * _TABLE_REACH

    trains = tuple(section for j, t in enumerate(scenario.trains)
                   for section in train_sections(t, scenario.line.stations, table_reach_mps(t), f"trains[{j}]"))
    free, dwells, runs, headways, horizon = timetable_freedom(scenario)
    return CaseModel(
        trains=trains,
        substation_position_m=np.array([s.position_m for s in feeding.substations]),
        substation_emf_V=np.array([s.emf_V for s in feeding.substations]),
        substation_resistance_ohm=np.array([s.resistance_ohm for s in feeding.substations]),
        inverters=inverters(feeding.substations),
        storages=storages(feeding.storages),
        line_resistance_ohm_per_m=feeding.line_resistance_ohm_per_m,
        min_voltage_V=feeding.min_voltage_V,
        grade_breaks_m=grade_breaks, grade_sin=np.sin(np.arctan(grade_permille / 1000.0)),
        speed_limit_breaks_m=limit_breaks, speed_limit_mps=limit_mps,
        numerics=scenario.numerics, driver=scenario.baseline_driver, optimizer=scenario.optimizer,
        curve_resistance=curve_resistance, tunnel_area_m2=tunnel_area_m2,
        free_departures=free, free_dwells=dwells, free_run_times=runs, headways=headways, horizon_s=horizon,
    )


def timetable_freedom(scenario: config.Scenario) -> tuple[
        tuple[FreeDeparture, ...], tuple[FreeDwell, ...], tuple[FreeRunTime, ...], tuple[Headway, ...], float]:
    """The scenario's free departures, free dwells and free running times,
    its headways between following trains (where timetable.min_headway_s is
    set) and the latest arrival its departure windows allow (0 where no
    departure is free; a free dwell or running time moves no train's last
    arrival). [s]"""
    trains = scenario.trains
    free = tuple(FreeDeparture(t.name, *config.departure_range_s(t),
                               tuple(other.name for other in trains if other.moves_with == t.name))
                 for t in trains if t.departure_window and t.moves_with is None)
    dwells = tuple(FreeDwell(t.name, i, *stop.dwell_window.bounds_s)
                   for t in trains for i, stop in enumerate(t.stops) if stop.dwell_window)
    runs = tuple(FreeRunTime(t.name, i, *stop.run_time_window.bounds_s)
                 for t in trains for i, stop in enumerate(t.stops) if stop.run_time_window)
    gap = scenario.timetable.min_headway_s
    headways = () if gap is None else tuple(Headway(trains[a].name, trains[b].name, gap)
                                            for a, b in config.following_pairs(trains))
    horizon = max((config.departure_range_s(t)[1] + t.run_time_s for t in trains), default=0.0) if free else 0.0
    return free, dwells, runs, headways, horizon
