"""Train characteristics and the held-force step."""
import numpy as np
import pytest

from kernels.train import advance_motion, squeeze_factor, step_train, voltage_scaled_force

from .conftest import KMH, make_trains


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
    assert squeeze_factor(1700.0, 1750.0, 1850.0) == (1.0, 0.0)
    assert squeeze_factor(1775.0, 1750.0, 1850.0)[0] == pytest.approx(0.75)
    assert squeeze_factor(1850.0, 1750.0, 1850.0)[0] == pytest.approx(0.0, abs=1e-15)


def test_held_force_motion_is_exact_for_constant_acceleration():
    v, force, mass, dt = 10.0, 2.0e5, 4.0e5, 0.7
    v_next, ds, *_ = advance_motion(v, force, mass, dt)
    a = force / mass
    assert v_next == pytest.approx(v + a * dt, rel=1e-15)
    assert ds == pytest.approx(v * dt + 0.5 * a * dt**2, rel=1e-15)


def test_a_train_that_would_reverse_stops_at_its_stopping_point():
    v, force, mass, dt = 0.3, -4.0e5, 4.0e5, 1.0   # 1 m/s^2 from 0.3 m/s: stops at 0.3 s
    v_next, ds, *_ = advance_motion(v, force, mass, dt)
    assert v_next == 0.0
    assert ds == pytest.approx(v**2 / 2.0, rel=1e-15)
    assert advance_motion(0.0, -1.0, mass, dt)[:2] == (0.0, 0.0)  # at rest stays at rest


def test_partials_of_motion_match_finite_differences():
    mass, dt = 4.0e5, 0.5
    for v, force in ((10.0, 1e5), (10.0, -1e5), (0.4, -4e5)):  # moving, braking, stopping
        _, _, dvn_dv, dvn_df, dds_dv, dds_df = advance_motion(v, force, mass, dt)
        h_v, h_f = 1e-6, 1e-1
        plus = advance_motion(v + h_v, force, mass, dt)
        minus = advance_motion(v - h_v, force, mass, dt)
        assert dvn_dv == pytest.approx((plus[0] - minus[0]) / (2 * h_v), rel=1e-6, abs=1e-9)
        assert dds_dv == pytest.approx((plus[1] - minus[1]) / (2 * h_v), rel=1e-6)
        plus = advance_motion(v, force + h_f, mass, dt)
        minus = advance_motion(v, force - h_f, mass, dt)
        assert dvn_df == pytest.approx((plus[0] - minus[0]) / (2 * h_f), rel=1e-6, abs=1e-15)
        assert dds_df == pytest.approx((plus[1] - minus[1]) / (2 * h_f), rel=1e-6)


# Smooth points of each branch of the pantograph power (away from the kinks
# of the tables and of min()): motoring in constant force / constant power,
# current-limited motoring, braking below and inside the squeezing band,
# current-limited regeneration.
POWER_CASES = [
    dict(u=0.8, v=8.0, e=1500.0),
    dict(u=1.0, v=14.0, e=1300.0),
    dict(u=1.0, v=14.0, e=1500.0, max_current_A=2000.0),
    dict(u=-0.7, v=25.0, e=1600.0),
    dict(u=-0.7, v=25.0, e=1800.0),
    dict(u=-1.0, v=15.0, e=1600.0, max_current_A=1500.0),
]


@pytest.mark.parametrize("case", POWER_CASES)
def test_step_partials_match_finite_differences(case):
    case = dict(case)
    u, v, e = case.pop("u"), case.pop("v"), case.pop("e")
    trains = make_trains(1, **{k: [val] for k, val in case.items()}, aux_power_W=[3e4])
    dt = 0.1
    result = step_train(u, v, e, 0.0, 1.0, 0, 0, trains, dt)
    partials = np.array(result[9:]).reshape(3, 3)  # rows v_next, ds, P; columns u, v, e
    outputs = (0, 1, 8)
    for column, (name, h) in enumerate((("u", 1e-6), ("v", 1e-6), ("e", 1e-3))):
        args = {"u": u, "v": v, "e": e}
        args[name] += h
        plus = step_train(args["u"], args["v"], args["e"], 0.0, 1.0, 0, 0, trains, dt)
        args[name] -= 2 * h
        minus = step_train(args["u"], args["v"], args["e"], 0.0, 1.0, 0, 0, trains, dt)
        for row, index in enumerate(outputs):
            numeric = (plus[index] - minus[index]) / (2 * h)
            # Central differences on smooth pieces: truncation ~h^2 f''' is far
            # below 1e-6 relative; round-off is ~eps |f| / h, allowed 10x.
            round_off = 10 * np.finfo(float).eps * abs(result[index]) / h
            assert abs(partials[row, column] - numeric) <= 1e-6 * abs(numeric) + round_off, (name, index)
    if "max_current_A" in case:
        assert abs(result[8] / e) == pytest.approx(case["max_current_A"], rel=1e-12)


@pytest.mark.parametrize("side", [1, -1])
def test_coasting_gives_one_sided_partials_in_u(side):
    trains = make_trains(1)
    dt, v, e = 0.1, 15.0, 1600.0
    at_zero = step_train(0.0, v, e, 0.0, 1.0, side, 0, trains, dt)
    h = 1e-7 * side
    nudged = step_train(h, v, e, 0.0, 1.0, 0, 0, trains, dt)
    for index, partial in ((0, 9), (1, 12), (8, 15)):
        assert at_zero[partial] == pytest.approx((nudged[index] - at_zero[index]) / h, rel=1e-5)
    # Both sides give the same values, only the slopes differ.
    assert step_train(0.0, v, e, 0.0, 1.0, -side, 0, trains, dt)[:9] == at_zero[:9]


def test_current_limit_caps_the_line_current():
    trains = make_trains(1, max_current_A=[1000.0], aux_power_W=[5e4])
    e = 1500.0
    power = step_train(1.0, 12.0, e, 0.0, 1.0, 0, 0, trains, 0.1)[8]
    assert power / e == pytest.approx(1000.0, rel=1e-12)
    unlimited = step_train(1.0, 12.0, e, 0.0, 1.0, 0, 0, make_trains(1, aux_power_W=[5e4]), 0.1)[8]
    assert unlimited / e > 1000.0


def test_braking_splits_into_electric_and_mechanical_within_b_max():
    trains = make_trains(1)
    # Above the electric corner (70 km/h) B_max falls as 1/v: at 100 km/h
    # full braking exceeds it and the mechanical brake takes the rest.
    v = 100 * KMH
    _, _, _, brake, electric, capacity, *_ = step_train(-1.0, v, 1500.0, 0.0, 1.0, 0, 0, trains, 0.1)
    assert brake == pytest.approx(trains.mass_eff_kg[0] * trains.max_decel_mps2[0])
    assert capacity == pytest.approx(brake * 70 / 100, rel=1e-5)
    assert electric == capacity  # below the squeezing band nothing is cut
    _, _, _, _, electric, capacity, *_ = step_train(-1.0, v, 1800.0, 0.0, 1.0, 0, 0, trains, 0.1)
    assert electric == pytest.approx(0.5 * capacity, rel=1e-12)  # half-way through the band
