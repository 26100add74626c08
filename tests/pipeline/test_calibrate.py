"""The calibration's least squares and leave-one-out on synthetic energy
models (no optimisation), its difference steps and its start values; the
shipped study runs end to end in tests/pipeline/test_runner.py (smoke)."""
import numpy as np
import pytest

from pipeline import config
from pipeline.run import calibrate

LOAD = config.CalibrationParameter(path="trains[*].passenger_load_kg_per_car", lower=0.0, upper=22000.0,
                                   step=2000.0)
ETA = config.CalibrationParameter(path="trains[*].eta_braking", lower=0.80, upper=0.92, step=0.04)
# A linear stand-in for J(load, eta) of three cases [MJ]: J grows with the
# load and falls with the braking efficiency, by different amounts per case.
SLOPES = np.array([[0.0060, -150.0], [0.0065, -90.0], [0.0070, -20.0]])
OFFSETS = np.array([270.0, 250.0, 230.0])


def linear(p, cases):
    return SLOPES[list(cases)] @ p + OFFSETS[list(cases)]


def linear_slope(p, cases):
    return SLOPES[list(cases)]


# The fit stops when a step is below 1 % of the parameters' size in steps:
# the energies then agree to a few 1e-4, below the optimiser's 0.15 % scatter.
J_RTOL = 5e-4
P_RTOL = 2e-3


def test_least_squares_recovers_the_parameters_of_consistent_targets():
    truth = np.array([15000.0, 0.88])
    targets = linear(truth, [0, 1, 2])
    found = calibrate.fit(linear, linear_slope, [LOAD, ETA], targets, [0, 1, 2],
                          start=np.array([10000.0, 0.85]), max_evaluations=10, label="all")
    assert linear(found.values, [0, 1, 2]) == pytest.approx(targets, rel=J_RTOL)
    assert found.values == pytest.approx(truth, rel=P_RTOL)
    assert found.at_bound == (False, False)


@pytest.mark.parametrize("left_out", [0, 1, 2])
def test_two_cases_fix_two_parameters_and_predict_the_third_of_a_consistent_model(left_out):
    truth = np.array([15000.0, 0.88])
    targets = linear(truth, [0, 1, 2])
    others = [c for c in (0, 1, 2) if c != left_out]
    found = calibrate.fit(linear, linear_slope, [LOAD, ETA], targets, others,
                          start=np.array([10000.0, 0.85]), max_evaluations=10, label="loo")
    assert linear(found.values, [left_out])[0] == pytest.approx(targets[left_out], rel=J_RTOL)


def test_a_fit_that_wants_beyond_the_physical_range_stops_on_its_end_and_says_so():
    # The targets need eta = 1.0, above the range's 0.92.
    targets = linear(np.array([15000.0, 1.0]), [0, 1, 2])
    found = calibrate.fit(linear, linear_slope, [LOAD, ETA], targets, [0, 1, 2],
                          start=np.array([10000.0, 0.85]), max_evaluations=20, label="all")
    assert found.values[1] == pytest.approx(0.92, abs=1e-3)
    assert found.at_bound == (False, True)


def test_a_noisy_model_is_fitted_to_its_noise_not_led_astray_by_it():
    """The optimiser scatters J by ~0.15 % (deterministically in p); the
    fit with the steps' slopes must end near the noiseless answer."""
    truth = np.array([15000.0, 0.88])
    targets = linear(truth, [0, 1, 2])

    def noisy(p, cases):
        scatter = 1.5e-3 * np.sin(1e3 * p[0] + 1e5 * p[1] + np.arange(3))[list(cases)]
        return linear(p, cases) * (1.0 + scatter)

    found = calibrate.fit(noisy, linear_slope, [LOAD, ETA], targets, [0, 1, 2],
                          start=np.array([10000.0, 0.85]), max_evaluations=10, label="all")
    # 0.15 % of J is ~0.4 MJ: ~60 kg of load, ~0.01 of efficiency.
    assert abs(found.values[0] - truth[0]) < 600.0 and abs(found.values[1] - truth[1]) < 0.03


def test_difference_points_are_central_and_clipped_into_the_range():
    assert calibrate.difference_points(ETA, 0.856) == pytest.approx((0.816, 0.896))
    assert calibrate.difference_points(LOAD, 1000.0) == (0.0, 3000.0)
    position = config.CalibrationParameter(path="feeding.substations[0].position_m", lower=0.0,
                                           upper=2180.0, step=400.0)
    assert calibrate.difference_points(position, 0.0) == (0.0, 400.0)


def test_the_start_is_the_studys_value_with_train_defaults_merged():
    raw = {"train_defaults": {"eta_braking": 0.856}, "trains": [{"name": "a"}, {"name": "b"}],
           "feeding": {"substations": [{"position_m": 0.0}]}}
    assert calibrate.start_value(raw, "trains[*].eta_braking") == 0.856
    assert calibrate.start_value(raw, "feeding.substations[0].position_m") == 0.0
    raw["trains"][1]["eta_braking"] = 0.9
    with pytest.raises(config.StudyError, match=r"needs one value to start from \(got \[0.856, 0.9\]\)"):
        calibrate.start_value(raw, "trains[*].eta_braking")


def test_a_calibration_needs_a_case_per_parameter_and_ranges_the_right_way_round():
    case = {"set": {"trains[1].departure_s": 90.0}, "target_energy_MJ": 244.1}
    with pytest.raises(ValueError, match="needs at least one case per parameter"):
        config.Calibration.model_validate({"parameters": [LOAD.model_dump(), ETA.model_dump()], "fit": [case]})
    with pytest.raises(ValueError, match="upper must be > lower"):
        config.CalibrationParameter(path="x", lower=1.0, upper=1.0, step=0.1)
