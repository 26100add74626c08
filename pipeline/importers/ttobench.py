"""TTOBench track and train files (JSON) as study keys.

TTOBench (github.com/dkouzoup/TTOBench, later nuorail/ttobench; BSD 2-Clause)
gives every quantity as ``{"unit": .., "value": ..}`` and every profile as
``{"units": {"position": .., <quantity>: ..}, "values": [[position, value], ...]}``,
each pair holding from its position to the next, as ours do. Its conventions,
from its tracks/README.md, trains/README.md and utils/validate_*.py:

- positions in m or km from the track's start; ``stops`` (``{"unit", "values"}``,
  unnamed) or, in later versions, ``timing points`` (``[{"position", "name"}]``);
  the last stop is the track's length unless a ``length`` is given;
- gradients in permil, positive uphill in the direction of increasing
  position (TTOBench negates them when it reverses a track), which is our
  ``grade_permille``; optional, a level track without them;
- speed limits in km/h or m/s;
- train mass in kg or t; ``rho`` the rotating-mass allowance in % or as a
  share (0 allowed, so it is the allowance, not the factor 1 + allowance);
  powers in W, kW or MW; forces in N or kN, braking ones positive;
  ``rolling resistance r0, r1, r2`` the train's whole resistance
  r0 + r1 v + r2 v^2 in kN with v in km/h (or N, m/s), not per unit mass;
  efficiencies in % or as a share; decelerations in m/s^2, positive;
- ``curvatures`` as (position, radius at start, radius at end), either sign,
  "infinity" for straight track, the curvature linear in between (a
  clothoid); ``tunnels`` as (position, length, cross section in m^2); a
  train's ``tunnel resistance`` as (cross section, added quadratic
  coefficient), here read as added to r2 inside a tunnel of that section.

Neither kind of file gives a line voltage: a ``voltage`` quantity (V or kV)
is read if present, otherwise the study gives ``train_defaults.base_voltage_V``.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline import config

KMH = 1.0 / 3.6  # [m/s] per [km/h]

# Units to the unit our keys hold, as factors.
POSITION_TO_M = {"m": 1.0, "km": 1000.0}
SPEED_TO_KMH = {"km/h": 1.0, "m/s": 3.6}
SLOPE_TO_PERMILLE = {"permil": 1.0, "permille": 1.0, "%": 10.0, "-": 1000.0}
MASS_TO_KG = {"kg": 1.0, "t": 1000.0}
POWER_TO_W = {"W": 1.0, "kW": 1e3, "MW": 1e6}
FORCE_TO_N = {"N": 1.0, "kN": 1e3}
VOLTAGE_TO_V = {"V": 1.0, "kV": 1e3}
ACCEL_TO_MPS2 = {"m/s^2": 1.0}
SHARE_TO_ONE = {"-": 1.0, "%": 0.01}
R0_TO_N = FORCE_TO_N
R1_TO_N_PER_MPS = {"N/(m/s)": 1.0, "kN/(m/s)": 1e3, "N/(km/h)": 3.6, "kN/(km/h)": 3.6e3}
R2_TO_N_PER_MPS2 = {"N/(m/s)^2": 1.0, "kN/(m/s)^2": 1e3, "N/(km/h)^2": 3.6**2, "kN/(km/h)^2": 3.6**2 * 1e3}

AREA_TO_M2 = {"m^2": 1.0}
# TTOBench makes efficiencies optional; absent, this share is assumed each way.
DEFAULT_EFFICIENCY = 0.9
# Squeezing is not in TTOBench: it starts and ends at these multiples of the
# base voltage unless the study says otherwise.
SQUEEZE_START_PER_BASE = 1.15
SQUEEZE_END_PER_BASE = 1.25
# A clothoid (radius changing along it) becomes curves of constant radius at
# most this long, each at the curvature of its middle.
CLOTHOID_PIECE_M = 25.0

# What the files hold that the model does not use, and why (validate warns).
# (A track's altitude is not among them: only height differences matter, and
# the gradients give them.)
UNUSED_WHY = {
    "ETCS braking data": "ETCS braking curves are not modelled; the driver brakes at max_decel_kmh_per_s",
    "num seats": "passenger load is passenger_load_kg_per_car",
    "num coaches": "the train is one car group of its whole mass",
    "length": "the train is a point mass: grades, curves and tunnels act at its position",
}
TRACK_UNUSED = ("ETCS braking data",)
TRAIN_UNUSED = ("num seats", "num coaches", "length", "ETCS braking data")


@dataclass(frozen=True)
class TrackData:
    """A TTOBench track as our ``line`` keys, with what is kept for documentation.

    Attributes
    ----------
    line : dict
        ``grade_permille``, ``speed_limit_kmh`` (lists of ``{start_m, value}``),
        ``stations`` (list of ``{name, position_m}``, in line order) and, if
        the file has them, ``curves`` and ``tunnels``.
    length_m : float
        The track's length [m].
    voltage_V : float or None
        The line voltage, if the file gives one [V].
    unused : tuple of str
        Keys of the file that are not converted.
    """
    line: dict[str, list[dict[str, Any]]]
    length_m: float
    voltage_V: float | None
    unused: tuple[str, ...]


@dataclass(frozen=True)
class TrainData:
    """A TTOBench train as our Train keys, with what is kept for documentation.

    Attributes
    ----------
    keys : dict
        Train keys of ``pipeline.config.Train`` (all but name, route and schedule).
    max_speed_kmh : float
        The vehicle's top speed, also in ``keys`` [km/h].
    unused : tuple of str
        Keys of the file that are not converted.
    """
    keys: dict[str, Any]
    max_speed_kmh: float
    unused: tuple[str, ...]


def _error(path: Path | str, key: str, what: str, got: object = ...) -> config.StudyError:
    shown = "" if got is ... else f" (got {got!r})"
    return config.StudyError([f"{path}: {key}: {what}{shown}"])


def load_json(path: Path | str) -> dict[str, Any]:
    """The JSON object in ``path``.

    Raises
    ------
    config.StudyError
        If the file is missing, is not valid JSON or does not hold an object.
    """
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise config.StudyError([f"{path}: no such TTOBench file"]) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise config.StudyError([f"{path}: not valid JSON: {error}"]) from None
    except OSError as error:
        raise config.StudyError([f"{path}: cannot read the TTOBench file ({error.strerror})"]) from None
    if not isinstance(data, dict):
        raise config.StudyError([f"{path}: must hold a JSON object (got {type(data).__name__})"])
    return data


_JSON_NAMES = {dict: "an object", list: "an array", str: "a string", object: "a value"}


def _typed(value: Any, kind: type, path: Path | str, where: str) -> Any:
    """``value``, which must be of ``kind`` (dict, list, str or object)."""
    if not isinstance(value, kind):
        raise _error(path, where, f"must be {_JSON_NAMES[kind]}", value)
    return value


def _item(data: dict, key: str, kind: type, path: Path | str, where: str) -> Any:
    """``data[key]``, which must be of ``kind``; ``where`` is its dotted key."""
    if key not in data:
        raise _error(path, where, "missing key")
    return _typed(data[key], kind, path, where)


def _number(value: object, path: Path | str, where: str) -> float:
    """A finite JSON number as a float."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _error(path, where, "must be a finite number", value)
    return float(value)


def _clean(value: float) -> float:
    """``value`` to 15 significant digits: 70 % is 0.7, not 0.7000000000000001."""
    return float(f"{value:.15g}")


def _factor(unit: object, factors: dict[str, float], path: Path | str, where: str) -> float:
    if unit not in factors:
        raise _error(path, where, f"unknown unit; allowed: {', '.join(factors)}", unit)
    return factors[unit]


def quantity(data: dict, key: str, factors: dict[str, float], path: Path | str, positive: bool = True) -> float:
    """``data[key]``, a TTOBench ``{"unit": .., "value": ..}``, in our unit.

    Parameters
    ----------
    data : dict
        The file's object.
    key : str
        The quantity's key, e.g. ``"max traction force"``.
    factors : dict of str to float
        Our unit per TTOBench unit, e.g. ``FORCE_TO_N``.
    path : Path or str
        The file, for error messages.
    positive : bool
        Whether the value must be > 0 (else >= 0).

    Returns
    -------
    float
        The value times its unit's factor.

    Raises
    ------
    config.StudyError
        If the key is missing, malformed, of an unknown unit or out of range.
    """
    entry = _item(data, key, dict, path, key)
    value = _number(_item(entry, "value", object, path, f"{key}.value"), path, f"{key}.value")
    factor = _factor(_item(entry, "unit", str, path, f"{key}.unit"), factors, path, f"{key}.unit")
    if value < 0 or (positive and value == 0):
        raise _error(path, f"{key}.value", "must be > 0" if positive else "must be >= 0", value)
    return _clean(value * factor)


def _increasing(positions_m: list[float], path: Path | str, where: str) -> None:
    for k, (a, b) in enumerate(zip(positions_m, positions_m[1:]), start=1):
        if b <= a:
            raise _error(path, f"{where}[{k}]", f"positions must increase (got {b} m after {a} m)")


def profile(data: dict, key: str, quantity_name: str, factors: dict[str, float],
            path: Path | str) -> list[dict[str, float]]:
    """A TTOBench profile (pairs of position and value) as ``[{start_m, value}]``.

    Parameters
    ----------
    data : dict
        The track's object.
    key : str
        The profile's key, ``"speed limits"`` or ``"gradients"``.
    quantity_name : str
        The value's key in the profile's ``units``, ``"velocity"`` or ``"slope"``.
    factors : dict of str to float
        Our unit per TTOBench unit of the value.
    path : Path or str
        The file, for error messages.

    Returns
    -------
    list of dict
        One ``{"start_m": .., "value": ..}`` per pair, positions increasing.

    Raises
    ------
    config.StudyError
        If the profile is missing, malformed, of unknown units, empty or its
        positions do not increase.
    """
    entry = _item(data, key, dict, path, key)
    units = _item(entry, "units", dict, path, f"{key}.units")
    to_m = _factor(_item(units, "position", str, path, f"{key}.units.position"), POSITION_TO_M, path,
                   f"{key}.units.position")
    scale = _factor(_item(units, quantity_name, str, path, f"{key}.units.{quantity_name}"), factors, path,
                    f"{key}.units.{quantity_name}")
    pairs = _item(entry, "values", list, path, f"{key}.values")
    if not pairs:
        raise _error(path, f"{key}.values", "must hold at least one [position, value] pair", pairs)
    points = []
    for k, pair in enumerate(pairs):
        where = f"{key}.values[{k}]"
        if not isinstance(pair, list) or len(pair) != 2:
            raise _error(path, where, "must be a [position, value] pair", pair)
        points.append({"start_m": _clean(_number(pair[0], path, f"{where}[0]") * to_m),
                       "value": _clean(_number(pair[1], path, f"{where}[1]") * scale)})
    _increasing([p["start_m"] for p in points], path, f"{key}.values")
    return points


def stations(data: dict, path: Path | str) -> list[dict[str, Any]]:
    """The track's stops as ``[{name, position_m}]`` in line order.

    Named ``timing points`` (later TTOBench) keep their names; unnamed
    ``stops`` are named ``S1``, ``S2``, ... in line order.

    Raises
    ------
    config.StudyError
        If neither key is there, or they are malformed or not increasing.
    """
    if "timing points" in data:
        entry = _item(data, "timing points", dict, path, "timing points")
        units = _item(entry, "units", dict, path, "timing points.units")
        to_m = _factor(_item(units, "position", str, path, "timing points.units.position"), POSITION_TO_M,
                       path, "timing points.units.position")
        points = _item(entry, "values", list, path, "timing points.values")
        found = []
        for k, point in enumerate(points):
            where = f"timing points.values[{k}]"
            point = _typed(point, dict, path, where)
            name = _item(point, "name", str, path, f"{where}.name")
            position = _number(_item(point, "position", object, path, f"{where}.position"), path,
                               f"{where}.position")
            found.append({"name": name, "position_m": _clean(position * to_m)})
        key = "timing points.values"
    else:
        entry = _item(data, "stops", dict, path, "stops")
        to_m = _factor(_item(entry, "unit", str, path, "stops.unit"), POSITION_TO_M, path, "stops.unit")
        values = _item(entry, "values", list, path, "stops.values")
        found = [{"name": f"S{k + 1}", "position_m": _clean(_number(v, path, f"stops.values[{k}]") * to_m)}
                 for k, v in enumerate(values)]
        key = "stops.values"
    if len(found) < 2:
        raise _error(path, key, "must hold at least two stops", len(found))
    _increasing([s["position_m"] for s in found], path, key)
    return found


def _radius(value: object, to_m: float, path: Path | str, where: str) -> float:
    """A TTOBench radius (a number, either sign, or "infinity") in m; inf for straight track."""
    if value == "infinity":
        return math.inf
    radius = _number(value, path, where) * to_m
    if radius == 0:
        raise _error(path, where, "a radius must not be 0 (straight track is \"infinity\")", value)
    return radius


def _table_rows(data: dict, key: str, columns: tuple[tuple[str, dict[str, float]], ...], shape: str,
                path: Path | str) -> tuple[list[float], list[tuple[str, list]]]:
    """A TTOBench table ``{"units": {column: unit}, "values": [[...], ...]}``:
    each column's factor to our unit (``columns``: its name and its unit
    table), and each row with its dotted key; a row not a list of one value
    per column is refused as not ``shape``."""
    entry = _item(data, key, dict, path, key)
    units = _item(entry, "units", dict, path, f"{key}.units")
    factors = [_factor(_item(units, name, str, path, f"{key}.units.{name}"), table, path, f"{key}.units.{name}")
               for name, table in columns]
    rows = []
    for k, row in enumerate(_item(entry, "values", list, path, f"{key}.values")):
        where = f"{key}.values[{k}]"
        if not isinstance(row, list) or len(row) != len(columns):
            raise _error(path, where, f"must be {shape}", row)
        rows.append((where, row))
    return factors, rows


def _curvature_profile(data: dict, path: Path | str) -> list[tuple[float, float, float]]:
    """``curvatures`` as (start [m], radius at start [m], radius at end [m]), positions increasing."""
    to_m, table = _table_rows(data, "curvatures", tuple((name, POSITION_TO_M) for name in (
        "position", "radius at start", "radius at end")), "a [position, radius at start, radius at end] triple", path)
    rows = []
    for where, triple in table:
        rows.append((_clean(_number(triple[0], path, f"{where}[0]") * to_m[0]),
                     _radius(triple[1], to_m[1], path, f"{where}[1]"),
                     _radius(triple[2], to_m[2], path, f"{where}[2]")))
    _increasing([r[0] for r in rows], path, "curvatures.values")
    return rows


def curves(profile: list[tuple[float, float, float]], length_m: float) -> list[dict[str, float]]:
    """Our ``line.curves`` from a curvature profile: each section to the next
    (the last to ``length_m``) at constant radius, or, where the radius
    changes (a clothoid: curvature linear in distance), in pieces of at most
    CLOTHOID_PIECE_M at the curvature of each piece's middle; straight track
    gives none."""
    result = []
    ends = [row[0] for row in profile[1:]] + [length_m]
    for (start, r0, r1), end in zip(profile, ends):
        k0, k1 = 1.0 / r0, 1.0 / r1   # curvature [1/m], 0 where straight
        pieces = 1 if k0 == k1 else max(1, math.ceil((end - start) / CLOTHOID_PIECE_M - 1e-9))
        for n in range(pieces):
            a = start + (end - start) * n / pieces
            b = start + (end - start) * (n + 1) / pieces
            k = k0 + (k1 - k0) * (n + 0.5) / pieces
            if k != 0.0:
                result.append({"start_m": _clean(a), "end_m": _clean(b), "radius_m": _clean(1.0 / k)})
    return result


def tunnels(data: dict, path: Path | str) -> list[dict[str, float]]:
    """``tunnels`` as our ``line.tunnels``: ``[{start_m, length_m, cross_section_m2}]``."""
    factors, table = _table_rows(data, "tunnels", (("position", POSITION_TO_M), ("length", POSITION_TO_M),
                                                  ("cross section", AREA_TO_M2)),
                                 "a [position, length, cross section] triple", path)
    result = []
    for where, triple in table:
        values = [_clean(_number(v, path, f"{where}[{i}]") * f) for i, (v, f) in enumerate(zip(triple, factors))]
        if values[1] <= 0 or values[2] <= 0:
            raise _error(path, where, "length and cross section must be > 0", triple)
        result.append(dict(zip(("start_m", "length_m", "cross_section_m2"), values)))
    _increasing([t["start_m"] for t in result], path, "tunnels.values")
    return result


def tunnel_resistance(data: dict, path: Path | str) -> list[dict[str, float]]:
    """A train's ``tunnel resistance`` (added C v^2 by tunnel cross section) as our
    ``tunnel_resistance``: ``[{cross_section_m2, c_N_per_mps2}]``, areas increasing."""
    (to_m2, to_c), table = _table_rows(data, "tunnel resistance", (("cross section", AREA_TO_M2),
                                                                   ("coefficient", R2_TO_N_PER_MPS2)),
                                       "a [cross section, coefficient] pair", path)
    result = []
    for where, pair in table:
        area, c = (_number(v, path, f"{where}[{i}]") for i, v in enumerate(pair))
        if area <= 0 or c < 0:
            raise _error(path, where, "cross section must be > 0 and coefficient >= 0", pair)
        result.append({"cross_section_m2": _clean(area * to_m2), "c_N_per_mps2": _clean(c * to_c)})
    result.sort(key=lambda p: p["cross_section_m2"])
    return result


def _optional_voltage(data: dict, path: Path | str) -> float | None:
    return quantity(data, "voltage", VOLTAGE_TO_V, path) if "voltage" in data else None


def _collect(*parts: tuple[str, Any]) -> dict[str, Any]:
    """Call each part's function; raise one StudyError with every part's problems."""
    values, problems = {}, []
    for name, build in parts:
        try:
            values[name] = build()
        except config.StudyError as error:
            problems += error.problems
    if problems:
        raise config.StudyError(problems)
    return values


def track_to_line(path: Path | str) -> TrackData:
    """A TTOBench track file as our ``line`` keys.

    Parameters
    ----------
    path : Path or str
        The track's JSON file.

    Returns
    -------
    TrackData
        ``line`` with ``grade_permille`` (level if the file has no gradients),
        ``speed_limit_kmh`` and ``stations``; the length [m] (``length`` if
        given, else the last stop) and the voltage [V], if given.

    Raises
    ------
    config.StudyError
        With ``path: dotted key: problem (got ...)`` for every problem found.
    """
    data = load_json(path)
    parts = _collect(
        ("stations", lambda: stations(data, path)),
        ("speed_limit_kmh", lambda: profile(data, "speed limits", "velocity", SPEED_TO_KMH, path)),
        ("grade_permille", lambda: profile(data, "gradients", "slope", SLOPE_TO_PERMILLE, path)
         if "gradients" in data else [{"start_m": 0.0, "value": 0.0}]),
        ("length_m", lambda: quantity(data, "length", POSITION_TO_M, path) if "length" in data else None),
        ("voltage_V", lambda: _optional_voltage(data, path)),
        ("curvatures", lambda: _curvature_profile(data, path) if "curvatures" in data else []),
        ("tunnels", lambda: tunnels(data, path) if "tunnels" in data else []),
    )
    problems = [f"{path}: speed limits.values[{k}][1]: must be > 0 (got {p['value']})"
                for k, p in enumerate(parts["speed_limit_kmh"]) if p["value"] <= 0]
    length_m = parts["length_m"] if parts["length_m"] is not None else parts["stations"][-1]["position_m"]
    curvature_starts = [{"start_m": start} for start, _, _ in parts["curvatures"]]
    for key, points in (("speed limits", parts["speed_limit_kmh"]), ("gradients", parts["grade_permille"]),
                        ("curvatures", curvature_starts)):
        if key in data and not 0 <= points[0]["start_m"] <= points[-1]["start_m"] < length_m:
            problems.append(f"{path}: {key}.values: positions must lie in [0, {length_m}) m, the track "
                            f"(got {points[0]['start_m']} to {points[-1]['start_m']})")
    if not 0 <= parts["stations"][0]["position_m"] <= parts["stations"][-1]["position_m"] <= length_m:
        problems.append(f"{path}: stops: positions must lie in [0, {length_m}] m, the track (got "
                        f"{parts['stations'][0]['position_m']} to {parts['stations'][-1]['position_m']})")
    for k, tunnel in enumerate(parts["tunnels"]):
        if not 0 <= tunnel["start_m"] < tunnel["start_m"] + tunnel["length_m"] <= length_m:
            problems.append(f"{path}: tunnels.values[{k}]: must lie in [0, {length_m}] m, the track (got "
                            f"{tunnel['start_m']} to {tunnel['start_m'] + tunnel['length_m']})")
    if problems:
        raise config.StudyError(problems)
    line = {key: parts[key] for key in ("grade_permille", "speed_limit_kmh", "stations")}
    if parts["curvatures"]:
        line["curves"] = curves(parts["curvatures"], length_m)
    if parts["tunnels"]:
        line["tunnels"] = parts["tunnels"]
    return TrackData(line, length_m, parts["voltage_V"], tuple(k for k in TRACK_UNUSED if k in data))


def power_limited(max_force_N: float, max_power_W: float) -> dict[str, Any]:
    """TTOBench's min(F_max, P_max / v) as our envelope: tabulated by the model
    as far as the study's speeds and voltages need (pipeline.model)."""
    return {"model": "power_limited", "max_force_N": max_force_N, "max_power_W": max_power_W}


def _efficiency(data: dict, key: str, path: Path | str) -> float:
    """An efficiency as a share; DEFAULT_EFFICIENCY when the file has none."""
    if key not in data:
        return DEFAULT_EFFICIENCY
    share = quantity(data, key, SHARE_TO_ONE, path)
    if share > 1.0:
        raise _error(path, f"{key}.value", "an efficiency must be at most 100 %", data[key]["value"])
    if data[key]["unit"] == "%" and data[key]["value"] <= 1.0:
        # TTOBench's own CH_Stadler_FLIRT_TPF.json says 0.9 with unit %
        raise _error(path, f"{key}.value", "at most 1 %: a share written with unit '%'? Use unit '-'",
                     data[key]["value"])
    return share


def _davis(data: dict, path: Path | str) -> dict[str, Any]:
    return {"model": "davis",
            "a_N": quantity(data, "rolling resistance r0", R0_TO_N, path, positive=False),
            "b_N_per_mps": quantity(data, "rolling resistance r1", R1_TO_N_PER_MPS, path, positive=False),
            "c_N_per_mps2": quantity(data, "rolling resistance r2", R2_TO_N_PER_MPS2, path, positive=False)}


def train_to_keys(path: Path | str, base_voltage_V: float | None = None,
                  fallback_voltage_V: float | None = None) -> TrainData:
    """A TTOBench train file as our Train keys.

    One car group (count 1) of the train's mass, no passenger load; traction
    and electric (regenerative) brake as min(F_max, P_max / v); the Davis
    terms in SI; the blended deceleration from ``max deceleration``, or,
    without one, from the regenerative plus pneumatic brake forces over the
    effective mass; ``max acceleration``, ``max speed`` and ``tunnel
    resistance`` as max_accel_kmh_per_s, max_speed_kmh and
    tunnel_resistance. Squeezing, not in TTOBench, from
    SQUEEZE_START_PER_BASE and SQUEEZE_END_PER_BASE times the base voltage.

    Parameters
    ----------
    path : Path or str
        The train's JSON file.
    base_voltage_V : float, optional
        The base voltage to use, winning over the file's ``voltage`` [V].
    fallback_voltage_V : float, optional
        The base voltage if neither the argument nor the file gives one,
        e.g. the track's [V].

    Returns
    -------
    TrainData
        The keys, the vehicle's top speed [km/h] and the keys not converted.

    Raises
    ------
    config.StudyError
        With ``path: dotted key: problem (got ...)`` for every problem found,
        also when no base voltage is known.
    """
    data = load_json(path)
    q = quantity
    parts = _collect(
        ("mass_kg", lambda: q(data, "mass", MASS_TO_KG, path)),
        ("rotary", lambda: q(data, "rho", SHARE_TO_ONE, path, positive=False) if "rho" in data else 0.0),
        ("traction_W", lambda: q(data, "max traction power", POWER_TO_W, path)),
        ("traction_N", lambda: q(data, "max traction force", FORCE_TO_N, path)),
        ("regen_W", lambda: q(data, "max reg braking power", POWER_TO_W, path)),
        ("regen_N", lambda: q(data, "max reg braking force", FORCE_TO_N, path)),
        ("pneumatic_N", lambda: q(data, "max pn braking force", FORCE_TO_N, path, positive=False)
         if "max pn braking force" in data else 0.0),
        ("decel_mps2", lambda: q(data, "max deceleration", ACCEL_TO_MPS2, path)
         if "max deceleration" in data else None),
        ("max_speed_kmh", lambda: q(data, "max speed", SPEED_TO_KMH, path)),
        ("accel_mps2", lambda: q(data, "max acceleration", ACCEL_TO_MPS2, path)
         if "max acceleration" in data else None),
        ("tunnel", lambda: tunnel_resistance(data, path) if "tunnel resistance" in data else []),
        ("resistance", lambda: _davis(data, path)),
        ("eta_motoring", lambda: _efficiency(data, "efficiency traction", path)),
        ("eta_braking", lambda: _efficiency(data, "efficiency reg brake", path)),
        ("voltage_V", lambda: _optional_voltage(data, path)),
    )
    if parts["rotary"] > 1.0:
        raise _error(path, "rho.value", "the rotating-mass allowance must be at most 100 %", data["rho"]["value"])
    voltage_V = next((v for v in (base_voltage_V, parts["voltage_V"], fallback_voltage_V) if v is not None), None)
    if voltage_V is None or voltage_V <= 0:
        raise _error(path, "voltage", "no base voltage: give train_defaults.base_voltage_V in the study", voltage_V)
    mass_eff_kg = parts["mass_kg"] * (1.0 + parts["rotary"])
    decel_mps2 = parts["decel_mps2"]
    if decel_mps2 is None:
        decel_mps2 = (parts["regen_N"] + parts["pneumatic_N"]) / mass_eff_kg
    keys = {
        "cars": [{"count": 1, "empty_mass_kg": parts["mass_kg"], "rotary_allowance": parts["rotary"],
                  "motored": True}],
        "passenger_load_kg_per_car": 0.0,
        "max_decel_kmh_per_s": _clean(decel_mps2 / KMH),
        "traction": power_limited(parts["traction_N"], parts["traction_W"]),
        # TTOBench's regenerative brake is our electric brake; its pneumatic
        # brake only enters the blended deceleration above.
        "electric_brake": power_limited(parts["regen_N"], parts["regen_W"]),
        "max_speed_kmh": parts["max_speed_kmh"],
        "running_resistance": parts["resistance"],
        "eta_motoring": parts["eta_motoring"],
        "eta_braking": parts["eta_braking"],
        "base_voltage_V": voltage_V,
        "squeeze_start_V": _clean(SQUEEZE_START_PER_BASE * voltage_V),
        "squeeze_end_V": _clean(SQUEEZE_END_PER_BASE * voltage_V),
    }
    if parts["accel_mps2"] is not None:
        keys["max_accel_kmh_per_s"] = _clean(parts["accel_mps2"] / KMH)
    if parts["tunnel"]:
        keys["tunnel_resistance"] = parts["tunnel"]
    return TrainData(keys, parts["max_speed_kmh"], tuple(k for k in TRAIN_UNUSED if k in data))


TIME_TO_S = {"s": 1.0, "min": 60.0, "h": 3600.0}
_JOURNEY_COLUMNS = ("position", "lower time constraint", "upper time constraint", "lower speed constraint",
                    "upper speed constraint")


@dataclass(frozen=True)
class JourneyData:
    """A TTOBench journey as one of our trains, and the track it runs on.

    Attributes
    ----------
    train : dict
        Train keys: ``name`` (the journey's id), ``origin_m``,
        ``destination_m``, ``departure_s``, ``run_time_s``, ``stops`` and
        ``passing_points``.
    track_id : str
        The journey's ``associated track``, a file of ``tracks/``.
    """
    train: dict[str, Any]
    track_id: str


def _timing_points(data: dict, path: Path | str) -> list[tuple]:
    """``timing points`` as (position [m], t_lo, t_hi [s], v_lo, v_hi [km/h]), None where open."""
    factors, table = _table_rows(
        data, "timing points", tuple(zip(_JOURNEY_COLUMNS, (POSITION_TO_M, TIME_TO_S, TIME_TO_S, SPEED_TO_KMH,
                                                            SPEED_TO_KMH))),
        "[position, lower time, upper time, lower speed, upper speed]", path)
    rows = []
    for where, point in table:
        if point[0] is None:
            raise _error(path, f"{where}[0]", "a timing point needs a position", point)
        row = tuple(None if v is None else _clean(_number(v, path, f"{where}[{i}]") * f)
                    for i, (v, f) in enumerate(zip(point, factors)))
        for low, high, what in ((1, 2, "time"), (3, 4, "speed")):
            if row[low] is not None and row[high] is not None and row[high] < row[low]:
                raise _error(path, where, f"its upper {what} constraint is below its lower one", point)
        rows.append(row)
    if len(rows) < 2:
        raise _error(path, "timing points.values", "must hold at least two timing points", len(rows))
    return rows


def _stopping(row: tuple) -> bool:
    return row[3] == 0.0 and row[4] == 0.0


def journey_to_train(path: Path | str) -> JourneyData:
    """A TTOBench journey file as one train of ours, run as late as its
    windows allow at every stop and as early as they allow from it (the most
    running time the timetable gives).

    The first timing point is the departure (its lower time, or its upper if
    it has none), the last the arrival (its upper time, or its lower); an
    intermediate station's two stopping points at one position are a stop,
    arriving at the first's upper time and leaving at the second's lower one
    (not before arriving). Every other point is a passing point with its
    windows of time (held by the optimiser) and speed (checked).

    Raises
    ------
    config.StudyError
        A malformed file, points out of order, a stop without a time, or the
        first or last point not a stopping point.
    """
    data = load_json(path)
    metadata = _item(data, "metadata", dict, path, "metadata")
    track_id = _item(metadata, "associated track", str, path, "metadata.associated track")
    name = _item(metadata, "id", str, path, "metadata.id")
    rows = _timing_points(data, path)
    positions = [r[0] for r in rows]
    for k, (a, b) in enumerate(zip(positions, positions[1:]), start=1):
        if b < a or (b == a and not (_stopping(rows[k - 1]) and _stopping(rows[k]))):
            raise _error(path, f"timing points.values[{k}]", "positions must not decrease, and only a station's "
                         f"two stopping points may share one (got {b} m after {a} m)")
    for k in (0, len(rows) - 1):
        if not _stopping(rows[k]):
            raise _error(path, f"timing points.values[{k}]", "the first and last timing points must be stopping "
                         "points (both speed constraints 0)", list(rows[k]))

    def time(k: int, first: int, second: int) -> float:
        value = rows[k][first] if rows[k][first] is not None else rows[k][second]
        if value is None:
            raise _error(path, f"timing points.values[{k}]", "a stopping point needs a time constraint", list(rows[k]))
        return value

    departure = time(0, 1, 2)
    stops, passing, k = [], [], 1
    while k < len(rows) - 1:
        row = rows[k]
        if _stopping(row):
            arrival = time(k, 2, 1)
            leave = k + 1 if k + 1 < len(rows) - 1 and rows[k + 1][0] == row[0] else k
            leaving = max(arrival, rows[leave][1] if rows[leave][1] is not None else arrival)
            stops.append({"position_m": row[0], "arrival_s": arrival, "dwell_s": _clean(leaving - arrival)})
            k = leave + 1
            continue
        point = {"position_m": row[0]}
        for key, value in zip(("earliest_s", "latest_s", "min_speed_kmh", "max_speed_kmh"), row[1:]):
            if value is not None:
                point[key] = value
        passing.append(point)
        k += 1
    train = {"name": name, "origin_m": rows[0][0], "destination_m": rows[-1][0], "departure_s": departure,
             "run_time_s": _clean(time(len(rows) - 1, 2, 1) - departure), "stops": stops,
             "passing_points": passing}
    return JourneyData(train, track_id)


def apply_open_data(raw: dict, study_path: Path | str) -> dict:
    """``raw`` with its ``open_data`` block replaced by the files it names
    (:func:`resolve_open_data` without its warnings)."""
    return resolve_open_data(raw, study_path)[0]


def _unused(path: Path, keys: tuple[str, ...]) -> list[str]:
    return [f"{os.path.normpath(path)}: {key}: not used ({UNUSED_WHY[key]})" for key in keys]


def resolve_open_data(raw: dict, study_path: Path | str) -> tuple[dict, list[str]]:
    """``raw`` with its ``open_data`` block replaced by the files it names,
    and a warning for each key of those files the model does not use.

    ``open_data: {track: <file>, train: <file>, journey: <file>}`` (any may
    be absent; paths relative to ``study_path``): the track's profiles and
    stations are merged under ``line`` and the train's keys under
    ``train_defaults``; the keys already in ``raw`` (the study's and its base
    files') win. A journey is a train of its own (:func:`journey_to_train`),
    put first among the study's trains, or merged under the study's train
    of its name (the id in its metadata), whose keys win; without a ``track``, its
    associated track is read from ``../tracks/`` beside it. The train's base
    voltage is ``train_defaults.base_voltage_V`` if ``raw`` has it, else the
    train file's, else the track file's.

    Parameters
    ----------
    raw : dict
        A study mapping with its base files merged.
    study_path : Path or str
        The study file, for relative paths and error messages.

    Returns
    -------
    dict
        A new mapping without ``open_data``; ``raw`` itself is not changed.
    list of str
        ``file: key: not used (why)`` for each key of the files not converted.

    Raises
    ------
    config.StudyError
        If the block or a file it names is malformed.
    """
    if "open_data" not in raw:
        return raw, []
    resolved = dict(raw)
    block = resolved.pop("open_data")
    if not isinstance(block, dict) or set(block) - {"track", "train", "journey"} or not all(
            isinstance(v, str) for v in block.values()):
        raise config.StudyError([f"{study_path}: open_data: must be a mapping of track, train and/or journey "
                                 f"to file names (got {block!r})"])
    for key in ("line", "train_defaults"):
        if not isinstance(resolved.get(key, {}), dict):
            raise config.StudyError([f"{study_path}: {key}: must be a mapping (got {resolved[key]!r})"])
    folder = Path(study_path).parent
    for key, name in block.items():
        if not (folder / name).is_file():
            what = "is not a file" if (folder / name).exists() else "no such file"
            raise config.StudyError([f"{study_path}: open_data.{key}: {what}: {name!r} (looked for {folder / name})"])
    warnings = []
    if "journey" in block:
        journey = journey_to_train(folder / block["journey"])
        trains = resolved.get("trains", [])
        trains = trains if isinstance(trains, list) else []
        # a study train of the journey's name amends it (its keys win); else the journey runs first
        named = [k for k, t in enumerate(trains) if isinstance(t, dict) and t.get("name") == journey.train["name"]]
        if named:
            trains = list(trains)
            trains[named[0]] = config.deep_merge(journey.train, trains[named[0]])
        else:
            trains = [journey.train] + trains
        resolved["trains"] = trains
        if "track" not in block:
            block = dict(block, track=os.path.join(os.path.dirname(block["journey"]), "..", "tracks",
                                                   f"{journey.track_id}.json"))
            if not (folder / block["track"]).is_file():
                raise config.StudyError([f"{study_path}: open_data.journey: its associated track "
                                         f"{journey.track_id!r} is not at {os.path.normpath(folder / block['track'])}; "
                                         f"name it as open_data.track"])
    track = track_to_line(folder / block["track"]) if "track" in block else None
    if track is not None:
        resolved["line"] = config.deep_merge(track.line, resolved.get("line", {}))
        warnings += _unused(folder / block["track"], track.unused)
    if "train" in block:
        defaults = resolved.get("train_defaults", {})
        # a study value that is not a number is left to the Train validator
        voltage_V = defaults.get("base_voltage_V")
        voltage_V = voltage_V if isinstance(voltage_V, int | float) and not isinstance(voltage_V, bool) else None
        train = train_to_keys(folder / block["train"], voltage_V, track.voltage_V if track is not None else None)
        resolved["train_defaults"] = config.deep_merge(train.keys, defaults)
        warnings += _unused(folder / block["train"], train.unused)
    return resolved, warnings
