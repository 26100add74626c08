"""The model layer (pipeline.model) against values derived by hand.

The numbers come from studies/base/ko_miyatake_2006.yaml: 6 motor cars of
32800 kg (rotary allowance 0.10) and 4 trailers of 26300 kg (0.05), each with
18186.5 kg of passengers; a_max 3.0 km/h/s, constant force to 40 km/h,
constant power to 60 km/h; b_max 4.0 km/h/s, electric brake constant force to
70 km/h; the JNR EMU resistance formula with the schema's default
coefficients; 100 km/h limit, level line, min_voltage_V 900, base voltage 1500.
"""
from __future__ import annotations

import math
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline import config
from pipeline.model import case as model
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"

EXACT = 1e-12  # exact arithmetic, up to float rounding
KMH = 1 / 3.6  # [m/s] per [km/h]
G = 9.80665    # standard gravity: [N] per [kgf]

# Loaded cars: 32800 + 18186.5 = 50986.5 kg, x 6 = 305919.0 kg of motor cars;
# 26300 + 18186.5 = 44486.5 kg, x 4 = 177946.0 kg of trailers.
MOTOR_KG = 305919.0
TRAILER_KG = 177946.0
MASS_KG = 483865.0          # 305919.0 + 177946.0
# Rotary allowance: 305919.0 x 1.10 = 336510.9, 177946.0 x 1.05 = 186843.3.
MASS_EFF_KG = 523354.2      # 336510.9 + 186843.3

# Traction: F0 = M_eff a_max = 523354.2 x 3.0 / 3.6 = 523354.2 / 1.2.
FORCE0_N = 436128.5
V1_MPS = 40 * KMH
V2_MPS = 60 * KMH
# At v2, constant power: F0 v1 / v2 = 436128.5 x 40 / 60 = 872257 / 3.
FORCE_V2_N = 872257 / 3                    # 290752.333... N
# Between the corners F v = F0 v1 = 436128.5 x 40 / 3.6 = 17445140 / 3.6.
POWER_W = 17445140 / 3.6                   # 4845872.22... W
# Beyond v2 F v^2 = F0 v1 v2 = 436128.5 x 40 x 60 / 3.6^2 = 1046708400 / 12.96.
FORCE_V2_SQUARED = 1046708400 / 12.96      # [N (m/s)^2]
# At 100 km/h: F0 (40 x 60) / 100^2 = 436128.5 x 0.24.
FORCE_100_KMH_N = 104670.84

# Electric brake: B0 = M_eff b_max = 523354.2 x 4.0 / 3.6 = 5233542 / 9.
BRAKE0_N = 5233542 / 9                     # 581504.666... N
VB1_MPS = 70 * KMH
MAX_DECEL_MPS2 = 4.0 / 3.6
# One corner, so constant power beyond it: B v = B0 vb1 = 40705326.666... / 3.6;
# at 100 km/h B0 x 70 / 100.
BRAKE_POWER_W = 5233542 / 9 * 70 / 3.6
BRAKE_100_KMH_N = 5233542 / 9 * 0.7        # 407053.266... N

# JNR EMU, R [kgf] = (1.65 + 0.0247 V) W_M + (0.78 + 0.0028 V) W_T
# + (0.028 + 0.0078 (n - 1)) V^2, V [km/h], W_M = 305.919 t, W_T = 177.946 t, n = 10.
# A = 1.65 x 305.919 + 0.78 x 177.946 = 504.76635 + 138.79788 kgf.
DAVIS_A_N = 643.56423 * G
# B = 0.0247 x 305.919 + 0.0028 x 177.946 = 7.5561993 + 0.4982488 kgf/(km/h);
# V = 3.6 v, so per m/s one more factor 3.6.
DAVIS_B_N_PER_MPS = 8.0544481 * 3.6 * G
# C = 0.028 + 0.0078 x 9 kgf/(km/h)^2, and 3.6^2 = 12.96 per (m/s)^2.
DAVIS_C_N_PER_MPS2 = 0.0982 * 12.96 * G

# The envelopes reach _TABLE_REACH = 2 times the limit seen at the lowest
# voltage: 2 x (100 / 3.6) x 1500 / 900 = 1000 / 10.8 m/s (333.3 km/h).
TOP_SPEED_MPS = 1000 / 10.8
KNOT_RATIO = 1.005  # model._KNOT_RATIO, the geometric spacing of the knots


def scenario(**overrides) -> config.Scenario:
    """The base file with one train from 0 to 2180 m, ``overrides`` merged in
    (a ``model`` tag other than the base's replaces that mapping). The base
    file has no ``base:`` of its own, so plain YAML reading is enough."""
    raw = yaml.safe_load(BASE.read_text())
    raw["trains"] = [{"name": "a", "origin_m": 0.0, "destination_m": 2180.0, "departure_s": 0.0}]
    return config.validate_scenario(config.apply_train_defaults(config.deep_merge(raw, overrides)))


@pytest.fixture(scope="module")
def base_train() -> model.TrainModel:
    (train,) = model.case_model(scenario()).trains
    return train


# --- masses --------------------------------------------------------------------

def test_masses(base_train):
    assert base_train.mass_kg == pytest.approx(MASS_KG, rel=EXACT)
    assert base_train.mass_eff_kg == pytest.approx(MASS_EFF_KG, rel=EXACT)
    assert base_train.max_decel_mps2 == pytest.approx(MAX_DECEL_MPS2, rel=EXACT)


def test_paper_case_trains_through_the_study_loader():
    # Both trains of paper_cases.yaml take the base file's train_defaults.
    spec = study.load(ROOT / "studies" / "paper_cases.yaml").scenarios[0]
    first, second = study.case_of(spec).trains
    for train in (first, second):
        assert (train.mass_kg, train.mass_eff_kg) == pytest.approx((MASS_KG, MASS_EFF_KG), rel=EXACT)
        assert train.davis_a_N == pytest.approx(DAVIS_A_N, rel=EXACT)
        assert train.route_length_m == 2180.0
        assert train.max_current_A == math.inf  # max_current_A unset: no limit
    assert (first.direction, second.direction) == (1.0, -1.0)
    assert (first.arrival_s, second.arrival_s) == (130.0, 90.0 + 130.0)


# --- traction envelope -----------------------------------------------------------

def test_traction_corners(base_train):
    speed, force = base_train.traction_speed_mps, base_train.traction_force_N
    assert (speed[0], force[0]) == (0.0, pytest.approx(FORCE0_N, rel=EXACT))
    # the geometric knots start at v1, where the force is still F0
    assert speed[1] == pytest.approx(V1_MPS, rel=EXACT)
    assert force[speed <= V1_MPS] == pytest.approx(np.full((speed <= V1_MPS).sum(), FORCE0_N), rel=EXACT)
    (at_v2,) = np.flatnonzero(np.isclose(speed, V2_MPS, rtol=EXACT, atol=0.0))
    assert force[at_v2] == pytest.approx(FORCE_V2_N, rel=EXACT)


def test_traction_power_and_square_laws(base_train):
    speed, force = base_train.traction_speed_mps, base_train.traction_force_N
    between = (speed > V1_MPS) & (speed <= V2_MPS)
    beyond = speed > V2_MPS
    assert between.sum() >= 50 and beyond.sum() >= 50  # both laws are really tested
    assert force[between] * speed[between] == pytest.approx(np.full(between.sum(), POWER_W), rel=EXACT)
    assert force[beyond] * speed[beyond] ** 2 == pytest.approx(
        np.full(beyond.sum(), FORCE_V2_SQUARED), rel=EXACT)


def test_traction_knots_reach_the_top_speed(base_train):
    speed = base_train.traction_speed_mps
    assert speed[-2] < TOP_SPEED_MPS <= speed[-1]
    ratio = speed[2:] / speed[1:-1]
    off_grid = ~np.isclose(ratio, KNOT_RATIO, rtol=1e-12, atol=0.0)
    # only the two intervals either side of the inserted v2 break the spacing
    assert off_grid.sum() == 2


def test_traction_interpolated_between_knots(base_train):
    # The kernels interpolate linearly. Over a knot ratio q the chord of 1/v^2
    # errs by at most h^2 / 8 x f''/f = (q - 1)^2 v^2 / 8 x 6 / v^2
    # = 0.75 x 0.005^2 = 1.9e-5 of the force, and lies above it (convex).
    value = np.interp(100 * KMH, base_train.traction_speed_mps, base_train.traction_force_N)
    assert 0.0 <= value / FORCE_100_KMH_N - 1.0 <= 0.75 * (KNOT_RATIO - 1) ** 2


# --- electric brake envelope --------------------------------------------------------

def test_brake_envelope(base_train):
    speed, force = base_train.brake_speed_mps, base_train.brake_force_N
    assert (speed[0], force[0]) == (0.0, pytest.approx(BRAKE0_N, rel=EXACT))
    assert speed[1] == pytest.approx(VB1_MPS, rel=EXACT)
    # one corner: constant power all the way up, no 1/v^2 part
    beyond = speed > VB1_MPS
    assert beyond.sum() >= 50
    assert force[beyond] * speed[beyond] == pytest.approx(np.full(beyond.sum(), BRAKE_POWER_W), rel=EXACT)
    assert speed[-2] < TOP_SPEED_MPS <= speed[-1]
    # 1/v between knots: the chord errs by at most (q - 1)^2 / 4 = 6.25e-6
    value = np.interp(100 * KMH, speed, force)
    assert 0.0 <= value / BRAKE_100_KMH_N - 1.0 <= (KNOT_RATIO - 1) ** 2 / 4


def test_parametric_envelope_on_round_numbers():
    # F0 = 1000 N, corners 10 and 20 m/s, up to 25 m/s: knots 0, 10 x 1.005^k
    # for k = 0..184, since ln 2.5 / ln 1.005 = 0.91629 / 0.0049875 = 183.7
    # (10 x 1.005^183 = 24.91 < 25 <= 10 x 1.005^184 = 25.04), plus 20 itself.
    # At 20 m/s: 1000 x 10 / 20 = 500 N; at the last knot 1000 x 10 x 20 / v^2.
    speed, force = model.parametric_envelope(1000.0, [10.0, 20.0], 25.0)
    assert len(speed) == 1 + 185 + 1
    assert speed[-1] == pytest.approx(10 * 1.005 ** 184, rel=EXACT)
    assert force[speed == 20.0] == pytest.approx([500.0], rel=EXACT)
    assert force[-1] == pytest.approx(1000 * 10 * 20 / (10 * 1.005 ** 184) ** 2, rel=EXACT)


# --- running resistance -------------------------------------------------------------

def test_jnr_emu_resistance(base_train):
    assert base_train.davis_a_N == pytest.approx(DAVIS_A_N, rel=EXACT)
    assert base_train.davis_b_N_per_mps == pytest.approx(DAVIS_B_N_PER_MPS, rel=EXACT)
    assert base_train.davis_c_N_per_mps2 == pytest.approx(DAVIS_C_N_PER_MPS2, rel=EXACT)


def test_jnr_emu_at_100_kmh(base_train):
    # The same formula evaluated in its own units at V = 100 km/h:
    # 643.56423 + 8.0544481 x 100 + 0.0982 x 100^2 = 643.56423 + 805.44481 + 982
    # = 2431.00904 kgf.
    v = 100 * KMH
    resistance_N = base_train.davis_a_N + base_train.davis_b_N_per_mps * v + base_train.davis_c_N_per_mps2 * v ** 2
    assert resistance_N == pytest.approx(2431.00904 * G, rel=EXACT)


def test_davis_resistance_is_taken_as_given():
    resistance = {"model": "davis", "a_N": 5000.0, "b_N_per_mps": 120.5, "c_N_per_mps2": 7.25}
    (train,) = model.case_model(scenario(train_defaults={"running_resistance": resistance})).trains
    assert (train.davis_a_N, train.davis_b_N_per_mps, train.davis_c_N_per_mps2) == (5000.0, 120.5, 7.25)


# --- force tables -------------------------------------------------------------------

# A 54 km/h limit seen at 900 V of a 1500 V train: 54 x 1500 / 900 = 90 km/h,
# the speed a table must reach.
SLOW_LINE = {"line": {"speed_limit_kmh": [{"start_m": 0.0, "value": 54.0}]}}


def test_force_tables_converted_to_si():
    # 45 km/h = 12.5 m/s, 100 km/h = 27.77... m/s; the forces are in N already.
    traction = {"model": "table", "speed_kmh": [0.0, 45.0, 100.0], "force_N": [2.0e5, 2.0e5, 9.0e4]}
    brake = {"model": "table", "speed_kmh": [0.0, 90.0], "force_N": [3.0e5, 1.5e5]}
    (train,) = model.case_model(scenario(
        **SLOW_LINE, train_defaults={"traction": traction, "electric_brake": brake})).trains
    assert train.traction_speed_mps == pytest.approx([0.0, 12.5, 100 / 3.6], rel=EXACT)
    assert train.traction_force_N == pytest.approx([2.0e5, 2.0e5, 9.0e4], rel=EXACT)
    assert train.brake_speed_mps == pytest.approx([0.0, 25.0], rel=EXACT)
    assert train.brake_force_N == pytest.approx([3.0e5, 1.5e5], rel=EXACT)


@pytest.mark.parametrize("part", ["traction", "electric_brake"])
def test_force_table_short_of_the_needed_speed(part):
    short = {"model": "table", "speed_kmh": [0.0, 45.0, 80.0], "force_N": [2.0e5, 2.0e5, 1.0e5]}
    with pytest.raises(config.StudyError,
                       match=rf"^trains\[0\]\.{part}\.speed_kmh: the table must reach 90\.0 km/h, "
                             r"the top speed \(the line's, or max_speed_kmh if lower\) seen at min_voltage_V "
                             r"\(got up to 80\.0\)$"):
        model.case_model(scenario(**SLOW_LINE, train_defaults={part: short}))


# --- line profiles ------------------------------------------------------------------

def test_base_line_profiles():
    case = model.case_model(scenario())
    assert case.grade_breaks_m.tolist() == [-math.inf, math.inf]
    assert case.grade_sin.tolist() == [0.0]
    assert case.speed_limit_breaks_m.tolist() == [-math.inf, math.inf]
    assert case.speed_limit_mps == pytest.approx([100 / 3.6], rel=EXACT)


def test_graded_line_profiles():
    # sin(atan(x)) = x / sqrt(1 + x^2): 10 permille -> 0.01 / sqrt(1.0001),
    # -25 permille -> -0.025 / sqrt(1.000625). The first start_m (200) is
    # dropped: the first value also holds before it.
    line = {"grade_permille": [{"start_m": 200.0, "value": 0.0}, {"start_m": 500.0, "value": 10.0},
                               {"start_m": 1500.0, "value": -25.0}],
            "speed_limit_kmh": [{"start_m": 0.0, "value": 100.0}, {"start_m": 1000.0, "value": 60.0}]}
    case = model.case_model(scenario(line=line))
    assert case.grade_breaks_m.tolist() == [-math.inf, 500.0, 1500.0, math.inf]
    assert case.grade_sin == pytest.approx([0.0, 0.01 / math.sqrt(1.0001), -0.025 / math.sqrt(1.000625)],
                                           rel=EXACT)
    assert case.speed_limit_breaks_m.tolist() == [-math.inf, 1000.0, math.inf]
    assert case.speed_limit_mps == pytest.approx([100 / 3.6, 60 / 3.6], rel=EXACT)


def test_profile_scales_values():
    points = [config.ProfilePoint(start_m=0.0, value=36.0), config.ProfilePoint(start_m=50.0, value=72.0)]
    breaks, values = model._profile(points, KMH)
    assert breaks.tolist() == [-math.inf, 50.0, math.inf]
    assert values == pytest.approx([10.0, 20.0], rel=EXACT)  # 36 and 72 km/h in m/s


# --- registries match the schema ---------------------------------------------------------

def _schema_tags(field: str) -> set[str]:
    """The ``model`` tags of the classes in a tagged union of config.Train."""
    union = config.Train.model_fields[field].annotation
    return {typing.get_args(c.model_fields["model"].annotation)[0] for c in typing.get_args(union)}


@pytest.mark.parametrize("field, builders", [
    ("traction", model.TRACTION_BUILDERS),
    ("electric_brake", model.ELECTRIC_BRAKE_BUILDERS),
    ("running_resistance", model.RUNNING_RESISTANCE_BUILDERS),
])
def test_builders_cover_exactly_the_schema_tags(field, builders):
    tags = _schema_tags(field)
    assert len(tags) >= 2  # the union was read, not an empty set on both sides
    assert set(builders) == tags
    # the JSON Schema editors see names the same tags
    mapping = config.Train.model_json_schema()["properties"][field]["discriminator"]["mapping"]
    assert set(mapping) == tags


# --- curves, tunnels, top speed and acceleration limit ------------------------------------

def test_curves_and_tunnels_cut_the_grade_segments():
    # Roeckl: 650 / (1055 - 55) = 0.65 permille at 1055 m, 500 / (230 - 30) = 2.5 at 230 m.
    line = {"grade_permille": [{"start_m": 0.0, "value": 0.0}, {"start_m": 500.0, "value": 10.0}],
            "speed_limit_kmh": [{"start_m": 0.0, "value": 100.0}],
            "curves": [{"start_m": 300.0, "end_m": 600.0, "radius_m": -1055.0},
                       {"start_m": 800.0, "end_m": 900.0, "radius_m": 230.0},
                       {"start_m": 1000.0, "end_m": 1100.0, "resistance_permille": 4.0}],
            "tunnels": [{"start_m": 550.0, "length_m": 300.0, "cross_section_m2": 40.0}]}
    case = model.case_model(scenario(line=line))
    assert case.grade_breaks_m.tolist() == [-math.inf, 300.0, 500.0, 550.0, 600.0, 800.0, 850.0, 900.0,
                                            1000.0, 1100.0, math.inf]
    grades = [0, 0, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
    assert case.grade_sin == pytest.approx(np.sin(np.arctan(grades)), rel=EXACT)
    assert case.curve_resistance == pytest.approx([0, 6.5e-4, 6.5e-4, 6.5e-4, 0, 2.5e-3, 2.5e-3, 0, 4e-3, 0],
                                                  rel=EXACT)
    assert case.tunnel_area_m2.tolist() == [0, 0, 0, 40, 40, 40, 0, 0, 0, 0]
    assert config.roeckl_permille(300.0) == pytest.approx(650 / 245, rel=EXACT)


@pytest.mark.parametrize("line, match", [
    ({"curves": [{"start_m": 0.0, "end_m": 10.0, "radius_m": 25.0}]}, r"Roeckl's formula holds for \|radius\| > 30 m"),
    ({"curves": [{"start_m": 0.0, "end_m": 10.0}]}, "give exactly one of radius_m and resistance_permille"),
    ({"curves": [{"start_m": 0.0, "end_m": 10.0, "radius_m": 500.0},
                 {"start_m": 5.0, "end_m": 20.0, "radius_m": 500.0}]},
     r"curves\[1\]: starts at 5.0 m, before curves\[0\] ends at 10.0 m"),
    ({"tunnels": [{"start_m": 0.0, "length_m": 10.0, "cross_section_m2": 40.0},
                  {"start_m": 5.0, "length_m": 20.0, "cross_section_m2": 40.0}]}, r"tunnels\[1\]: starts at 5.0 m"),
])
def test_bad_curves_and_tunnels_are_refused(line, match):
    with pytest.raises(config.StudyError, match=match):
        scenario(line=line)


def test_acceleration_limit_caps_the_traction_envelope_exactly():
    # M_eff x 2.0 km/h/s = 523354.2 / 1.8 N, below F0 = M_eff x 3.0 km/h/s; the
    # cap meets the constant-power part at F0 v1 / cap = 40 x 3 / 2 = 60 km/h.
    (train,) = model.case_model(scenario(train_defaults={"max_accel_kmh_per_s": 2.0})).trains
    cap = MASS_EFF_KG * 2.0 * KMH
    speed, force = train.traction_speed_mps, train.traction_force_N
    assert force.max() == pytest.approx(cap, rel=EXACT)
    assert np.any(np.isclose(speed, 60 * KMH, rtol=1e-12))  # the new corner is a knot
    uncapped = next(iter(model.case_model(scenario()).trains))
    np.testing.assert_allclose(force, np.minimum(cap, np.interp(speed, uncapped.traction_speed_mps,
                                                                uncapped.traction_force_N)), rtol=1e-12)


def test_top_speed_lowers_the_needed_table_reach():
    # A table to 100 km/h is short of the line's 100 km/h at 900 V (166.7 km/h)
    # but reaches a 60 km/h train's 100 km/h there.
    table = {"model": "table", "speed_kmh": [0.0, 40.0, 100.0], "force_N": [3e5, 3e5, 1.2e5]}
    with pytest.raises(config.StudyError, match=r"the table must reach 166\.7 km/h"):
        model.case_model(scenario(train_defaults={"traction": table}))
    (train,) = model.case_model(scenario(train_defaults={"traction": table, "max_speed_kmh": 60.0})).trains
    assert train.max_speed_mps == pytest.approx(60 * KMH, rel=EXACT)
    assert train.top_speed_mps(100 * KMH) == pytest.approx(60 * KMH, rel=EXACT)
