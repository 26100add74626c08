"""Train characteristics and the held-force step."""
import functools

import numpy as np
import pytest

from kernels import layout
from kernels.train import advance_on_line, squeeze_factor, step_train, voltage_scaled_force

from .conftest import KMH, level_line, make_trains


def traction_force(trains, v, e):
    return voltage_scaled_force(v, e, trains.base_voltage_V[0], trains.traction_speed_mps,
                                trains.traction_force_N, trains.traction_offset[0],
                                trains.traction_offset[1])[0]


def test_corner_speeds_halve_at_half_the_base_voltage():
    trains = make_trains(1)
    f0 = trains.traction_force_N[0]
    v1, v2 = 40 * KMH, 60 * KMH
    for e, scale in ((1500.0, 1.0), (750.0, 0.5)):
        # Constant force right up to the first corner, then constant power.
        assert traction_force(trains, 0.999 * v1 * scale, e) == pytest.approx(f0, rel=1e-12)
        assert traction_force(trains, 1.2 * v1 * scale, e) == pytest.approx(f0 / 1.2, rel=1e-5)
        # Beyond the second corner the force falls as 1/v^2.
        v = 1.5 * v2 * scale
        assert traction_force(trains, v, e) == pytest.approx(f0 * v1 * v2 * scale**2 / v**2, rel=1e-5)
    # The whole curve is a rescaling of the speed axis: F(v, e/2) = F(2v, e).
    for v in np.linspace(0.5, 25.0, 50):
        assert traction_force(trains, v, 750.0) == pytest.approx(traction_force(trains, 2 * v, 1500.0),
                                                                 rel=1e-12)


def test_squeeze_factor_falls_linearly_across_the_band():
    assert squeeze_factor(1700.0, 1750.0, 1850.0, 2.0) == (1.0, 0.0)
    assert squeeze_factor(1775.0, 1750.0, 1850.0, 2.0)[0] == pytest.approx(0.75)
    assert squeeze_factor(1850.0, 1750.0, 1850.0, 2.0)[0] == pytest.approx(0.0, abs=1e-15)
    # The corner at the band's start is rounded over +-2 V, C^1.
    e = np.linspace(1745.0, 1755.0, 2001)
    share, slope = np.array([squeeze_factor(v, 1750.0, 1850.0, 2.0) for v in e]).T
    assert np.all(share[e <= 1748.0] == 1.0)
    np.testing.assert_allclose(share[e >= 1752.0], (1850.0 - e[e >= 1752.0]) / 100.0, rtol=1e-12)
    assert np.abs(np.diff(slope)).max() <= (e[1] - e[0]) / (4.0 * 100.0) * 1.01
    assert np.all(np.diff(share) <= 0.0)


LEVEL = level_line()
# Grade breaks every few metres, up to +-35 permille, for steps that cross them.
GRADED = layout.make_line([-np.inf, 3.0, 5.5, 9.0, 30.0, np.inf],
                          np.sin(np.arctan(np.array([0.0, 35.0, -20.0, 10.0, -35.0]) / 1000.0)),
                          [-np.inf, np.inf], [100 * KMH])
# GRADED with curves (per weight) and tunnels (cross sections) on its
# segments, and a train whose tunnel table adds C v^2 there.
CURVED = layout.make_line(GRADED.grade_breaks_m, GRADED.grade_sin, GRADED.speed_limit_breaks_m,
                          GRADED.speed_limit_mps, [0.0, 2e-3, 0.0, 5e-3, 1e-3], [0.0, 30.0, 30.0, 0.0, 45.0])
TUNNEL_TABLE = dict(tunnel_area_m2=[20.0, 40.0], tunnel_c_N_per_mps2=[80.0, 40.0])
# Names of the partials in StepResult: output prefix and input suffix.
OUTPUTS = {"v_next": "dvn", "ds": "dds", "power": "dp"}
INPUTS = (("a", "da", 1e-6), ("b", "db", 1e-6), ("v", "dv", 1e-6), ("e", "de", 1e-3), ("x", "ds", 1e-6))


def motion(v, x, force, line=LEVEL, dt=0.1, direction=1.0):
    trains = one_train(direction)
    return advance_on_line(v, x, force, 0, trains, line, dt), trains


@functools.cache
def one_train(direction):
    """One train running in ``direction``, with TUNNEL_TABLE, built once:
    building it takes ~1 ms, the step it is used for a microsecond (the
    kernels only read it)."""
    return make_trains(1, direction=[direction])._replace(
        tunnel_offset=np.array([0, 2]), **{k: np.array(v) for k, v in TUNNEL_TABLE.items()})


def line_work(x, ds, direction, v, trains):
    """Work against CURVED's curves and tunnels over [x, x + direction ds] at
    the tunnel term of start speed v, summed piece by piece. [J]"""
    lo, hi = sorted((x, x + direction * ds))
    breaks = CURVED.grade_breaks_m
    total = 0.0
    for i in range(len(CURVED.grade_sin)):
        overlap = min(breaks[i + 1], hi) - max(breaks[i], lo)
        area = CURVED.tunnel_area_m2[i]
        c = np.interp(area, TUNNEL_TABLE["tunnel_area_m2"], TUNNEL_TABLE["tunnel_c_N_per_mps2"]) if area else 0.0
        if overlap > 0:
            total += overlap * (trains.mass_kg[0] * 9.80665 * CURVED.curve_resistance[i] + c * v * v)
    return total


def elevation(x):
    """h(x) of GRADED by summing its grade pieces, independently of the kernel."""
    breaks, sin = GRADED.grade_breaks_m, GRADED.grade_sin
    lo, hi = min(x, breaks[1]), max(x, breaks[1])
    total = 0.0
    for i in range(len(sin)):
        a, b = max(breaks[i], lo), min(breaks[i + 1], hi)
        if b > a:
            total += sin[i] * (b - a)
    return total if x >= breaks[1] else -total


def test_held_force_motion_is_exact_for_constant_acceleration():
    v, force, dt = 10.0, 2.0e5, 0.7
    m, trains = motion(v, 0.0, force, dt=dt)
    a = force / trains.mass_eff_kg[0]
    assert m.v_next == pytest.approx(v + a * dt, rel=1e-15)
    assert m.ds == pytest.approx(v * dt + 0.5 * a * dt**2, rel=1e-15)
    assert m.rise == 0.0


def test_a_train_that_would_reverse_stops_at_its_stopping_point():
    trains = make_trains(1)
    force = -trains.mass_eff_kg[0]  # 1 m/s^2 from 0.3 m/s: stops at 0.3 s
    m, _ = motion(0.3, 0.0, force, dt=1.0)
    assert m.v_next == 0.0
    assert m.ds == pytest.approx(0.3**2 / 2.0, rel=1e-14)
    assert motion(0.0, 0.0, -1.0)[0][:2] == (0.0, 0.0)  # at rest stays at rest


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.parametrize("v, force", [(8.0, 1e5), (8.0, -3e5), (0.4, -4e5), (0.0, 2e5), (30.0, 0.0)])
def test_work_against_gravity_is_the_elevation_gained(direction, v, force):
    # Kinetic energy gained = held force x distance - M g (h(end) - h(start)),
    # to round-off, wherever the step starts among the grade breaks.
    for x in np.linspace(-2.0, 32.0, 69):
        m, trains = motion(v, x, force, GRADED, dt=0.5, direction=direction)
        rise = elevation(x + direction * m.ds) - elevation(x)
        assert m.rise == pytest.approx(rise, abs=1e-12)
        kinetic = 0.5 * trains.mass_eff_kg[0] * (m.v_next**2 - v**2)
        work = force * m.ds - trains.mass_kg[0] * 9.80665 * rise
        assert kinetic == pytest.approx(work, abs=1e-9 * trains.mass_eff_kg[0] * max(v, 1.0) ** 2)


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.parametrize("v, force", [(8.0, 1e5), (8.0, -3e5), (0.4, -4e5), (0.0, 2e5), (30.0, 0.0)])
def test_work_against_curves_and_tunnels_is_their_resistance_over_the_distance(direction, v, force):
    # Kinetic energy gained = held force x distance - gravity's work - the
    # work against curves and tunnels, and that work is theirs piece by piece.
    for x in np.linspace(-2.0, 32.0, 69):
        m, trains = motion(v, x, force, CURVED, dt=0.5, direction=direction)
        assert m.rise == pytest.approx(elevation(x + direction * m.ds) - elevation(x), abs=1e-12)
        assert m.line_work == pytest.approx(line_work(x, m.ds, direction, v, trains), rel=1e-12, abs=1e-9)
        kinetic = 0.5 * trains.mass_eff_kg[0] * (m.v_next**2 - v**2)
        work = force * m.ds - trains.mass_kg[0] * 9.80665 * m.rise - m.line_work
        assert kinetic == pytest.approx(work, abs=1e-9 * trains.mass_eff_kg[0] * max(v, 1.0) ** 2)


def test_a_train_at_rest_in_a_curve_moves_only_when_the_force_beats_it():
    trains = one_train(1.0)
    # on [9, 30) m: 10 permille up and a curve of 5 permille
    held = trains.mass_kg[0] * 9.80665 * (CURVED.grade_sin[3] + CURVED.curve_resistance[3])
    assert motion(0.0, 12.0, 0.99 * held, CURVED)[0][:2] == (0.0, 0.0)
    assert motion(0.0, 12.0, 1.01 * held, CURVED)[0].ds > 0.0


@pytest.mark.parametrize("line", [GRADED, CURVED], ids=["graded", "curved"])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_step_is_continuous_as_its_start_crosses_grade_breaks(direction, line):
    # ds and v_next sampled every 1.6 mm of start position. Their slopes are
    # up to ~0.1 per m here (the step's mean grade changes as it slides over a
    # break), so neighbours differ by < 2e-4; a grade taken at the step's
    # start would jump by c M g (grade change) ~ 0.06 m in ds, 0.25 m/s in v.
    xs = np.linspace(0.0, 32.0, 20001)
    rows = np.array([motion(6.0, x, 5e4, line, dt=0.5, direction=direction)[0][:2] for x in xs])
    assert np.abs(np.diff(rows, axis=0)).max() < 3e-4


@pytest.mark.parametrize("direction, x", [(1.0, 5.45), (-1.0, 5.55)])
def test_a_train_cresting_at_walking_pace_ends_its_step_continuously(direction, x):
    # The crest between +35 and -20 permille at 5.5 m (a crest both ways:
    # backwards it climbs 20 permille, then falls 35), coasting up to it at
    # 0.05-0.4 m/s. The step's energy root
    # with ds = (v + v_next) dt / 2 had two roots there that met and vanished:
    # v_next jumped from about 0 at the crest to the far root past it.
    speeds = np.linspace(0.05, 0.4, 35001)
    rows = np.array([motion(v, x, -2e3, GRADED, dt=0.5, direction=direction)[0][:2] for v in speeds])
    step = speeds[1] - speeds[0]
    assert np.abs(np.diff(rows, axis=0)).max() < 50 * step


@pytest.mark.parametrize("line", [GRADED, CURVED], ids=["graded", "curved"])
@pytest.mark.parametrize("v, x, force", [(10.0, 2.0, 1e5), (10.0, 2.9, -1e5), (0.4, 4.0, -4e5),
                                         (3.0, 8.9, 5e4), (0.0, 4.0, 3e5)])
def test_partials_of_motion_match_finite_differences(v, x, force, line):
    m, _ = motion(v, x, force, line, dt=0.5)
    for name, h, partials in (("v", 1e-6, (m.dvn_dv, m.dds_dv)), ("force", 1e-1, (m.dvn_df, m.dds_df)),
                              ("x", 1e-7, (m.dvn_ds, m.dds_ds))):
        if name == "v" and v == 0.0:
            continue  # one-sided at rest
        args = {"v": v, "x": x, "force": force}
        args[name] += h
        plus = motion(args["v"], args["x"], args["force"], line, dt=0.5)[0]
        args[name] -= 2 * h
        minus = motion(args["v"], args["x"], args["force"], line, dt=0.5)[0]
        for index, partial in enumerate(partials):
            numeric = (plus[index] - minus[index]) / (2 * h)
            assert partial == pytest.approx(numeric, rel=1e-5, abs=1e-9), (name, index)


# Smooth points of each branch of the pantograph power (away from the kinks
# of the tables and of min()): motoring in constant force / constant power,
# current-limited motoring, braking below and inside the squeezing band,
# current-limited regeneration, both commands at once; each on a graded line,
# at a start on a break, inside a piece, and just before a break.
POWER_CASES = [
    dict(a=0.8, b=0.0, v=8.0, e=1500.0),
    dict(a=1.0, b=0.0, v=14.0, e=1300.0),
    dict(a=1.0, b=0.0, v=14.0, e=1500.0, max_current_A=2000.0),
    dict(a=0.0, b=0.7, v=25.0, e=1600.0),
    dict(a=0.0, b=0.7, v=25.0, e=1800.0),
    dict(a=0.0, b=1.0, v=15.0, e=1600.0, max_current_A=1500.0),
    dict(a=0.3, b=0.2, v=20.0, e=1600.0),
]


@pytest.mark.parametrize("x", [0.0, 4.6, 29.5])
@pytest.mark.parametrize("case", POWER_CASES)
def test_step_partials_match_finite_differences(case, x):
    case = dict(case)
    args = {name: case.pop(name) for name in ("a", "b", "v", "e")}
    args["x"] = x
    trains = make_trains(1, **{k: [val] for k, val in case.items()}, aux_power_W=[3e4])

    def step(values):
        return step_train(values["a"], values["b"], values["v"], values["e"], values["x"], 1.0, 0,
                          trains, GRADED, 0.1)

    result = step(args)
    for name, suffix, h in INPUTS:
        shifted = dict(args)
        shifted[name] += h
        plus = step(shifted)
        shifted[name] -= 2 * h
        minus = step(shifted)
        for output, prefix in OUTPUTS.items():
            numeric = (getattr(plus, output) - getattr(minus, output)) / (2 * h)
            # Central differences on smooth pieces: truncation ~h^2 f''' is far
            # below 1e-6 relative; round-off is ~eps |f| / h, allowed 100x.
            round_off = 100 * np.finfo(float).eps * abs(getattr(result, output)) / h
            partial = getattr(result, f"{prefix}_{suffix}")
            assert abs(partial - numeric) <= 1e-6 * abs(numeric) + round_off, (name, output)
    if "max_current_A" in case:
        assert abs(result.power / args["e"]) == pytest.approx(case["max_current_A"], rel=1e-9)


def test_coasting_partials_are_the_slopes_of_each_command_from_zero():
    trains = make_trains(1)
    dt, v, e = 0.1, 15.0, 1600.0
    at_zero = step_train(0.0, 0.0, v, e, 0.0, 1.0, 0, trains, LEVEL, dt)
    h = 1e-7
    for a, b, suffix in ((h, 0.0, "da"), (0.0, h, "db")):
        nudged = step_train(a, b, v, e, 0.0, 1.0, 0, trains, LEVEL, dt)
        for output, prefix in OUTPUTS.items():
            slope = (getattr(nudged, output) - getattr(at_zero, output)) / h
            assert getattr(at_zero, f"{prefix}_{suffix}") == pytest.approx(slope, rel=1e-5)


def test_current_limit_caps_the_line_current():
    trains = make_trains(1, max_current_A=[1000.0], aux_power_W=[5e4])
    e = 1500.0
    for line in (LEVEL, GRADED):
        power = step_train(1.0, 0.0, 12.0, e, 2.9, 1.0, 0, trains, line, 0.1).power
        assert power / e == pytest.approx(1000.0, rel=1e-12)
    unlimited = step_train(1.0, 0.0, 12.0, e, 0.0, 1.0, 0, make_trains(1, aux_power_W=[5e4]), LEVEL, 0.1)
    assert unlimited.power / e > 1000.0


def test_braking_splits_into_electric_and_mechanical_within_b_max():
    trains = make_trains(1)
    # Above the electric corner (70 km/h) B_max falls as 1/v: at 100 km/h
    # full braking exceeds it and the mechanical brake takes the rest.
    v = 100 * KMH
    r = step_train(0.0, 1.0, v, 1500.0, 0.0, 1.0, 0, trains, LEVEL, 0.1)
    assert r.brake == pytest.approx(trains.mass_eff_kg[0] * trains.max_decel_mps2[0])
    assert r.capacity == pytest.approx(r.brake * 70 / 100, rel=1e-5)
    assert r.electric == r.capacity  # below the squeezing band nothing is cut
    r = step_train(0.0, 1.0, v, 1800.0, 0.0, 1.0, 0, trains, LEVEL, 0.1)
    assert r.electric == pytest.approx(0.5 * r.capacity, rel=1e-12)  # half-way through the band
