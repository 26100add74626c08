"""The line's schema: grades, speed limits, stations, curves and tunnels."""
from __future__ import annotations

from pydantic import Field, model_validator

from pipeline.config.base import NonNegative, Positive, Strict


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
