"""The circuit solve against closed forms and the power balance."""
import numpy as np
import pytest

from kernels import layout
from kernels.circuit import CIRCUIT_OK

from .conftest import NUMERICS, circuit_at, make_feeding, make_trains

# Newton stops when no voltage moves more than 1e-9 V; on ~1500 V that is
# ~1e-12 relative, so 1e-9 relative leaves three decades of margin.
REL = 1e-9


def constant_power_load(power_W, n=1):
    """Inactive trains draw their auxiliary power only: a constant-power load."""
    return make_trains(n, aux_power_W=[power_W] * n)


@pytest.mark.parametrize("x_m", [0.0, 1000.0, 2180.0])  # 0: train on the substation's node
@pytest.mark.parametrize("power_W", [0.5e6, 2e6, 3e6])
def test_constant_power_load_matches_closed_form(x_m, power_W):
    feeding = make_feeding()
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        constant_power_load(power_W), feeding, [x_m], [0.0], [0.0], [False])
    assert status == CIRCUIT_OK
    resistance = 0.05 + 4e-5 * x_m
    expected = (1500.0 + np.sqrt(1500.0**2 - 4 * resistance * power_W)) / 2
    assert voltage[1] == pytest.approx(expected, rel=REL)
    assert sub_current[0] == pytest.approx(power_W / expected, rel=REL)
    assert line_loss == pytest.approx(4e-5 * x_m * (power_W / expected) ** 2, rel=REL, abs=1e-9)


def test_two_substations_divide_the_current_by_resistance():
    feeding = make_feeding(positions=(0.0, 4000.0), emf=(1500.0, 1500.0), resistance=(0.05, 0.05))
    status, voltage, sub_current, train_current, _ = circuit_at(
        constant_power_load(2e6), feeding, [1000.0], [0.0], [0.0], [False])
    assert status == CIRCUIT_OK
    left = 0.05 + 4e-5 * 1000.0
    right = 0.05 + 4e-5 * 3000.0
    assert sub_current[0] / sub_current[1] == pytest.approx(right / left, rel=REL)
    assert sub_current.sum() == pytest.approx(train_current[0], rel=REL)
    assert voltage[2] == pytest.approx(1500.0 - left * sub_current[0], rel=REL)


def test_diode_blocks_the_lower_substation():
    # The 1600 V substation alone feeds a small load near it; the line at the
    # 1500 V substation sits above 1500 V, so its diode blocks.
    feeding = make_feeding(positions=(0.0, 4000.0), emf=(1500.0, 1600.0), resistance=(0.05, 0.05))
    power = 0.5e6
    status, voltage, sub_current, _, _ = circuit_at(
        constant_power_load(power), feeding, [3500.0], [0.0], [0.0], [False])
    assert status == CIRCUIT_OK
    assert sub_current[0] == 0.0
    resistance = 0.05 + 4e-5 * 500.0
    expected = (1600.0 + np.sqrt(1600.0**2 - 4 * resistance * power)) / 2
    assert voltage[2] == pytest.approx(expected, rel=REL)
    assert voltage[0] == pytest.approx(expected, rel=REL)  # no current in the left part


def test_no_load_line_floats_at_the_highest_emf():
    feeding = make_feeding(positions=(0.0, 4000.0), emf=(1500.0, 1600.0), resistance=(0.05, 0.05))
    status, voltage, sub_current, _, _ = circuit_at(
        constant_power_load(0.0), feeding, [2000.0], [0.0], [0.0], [False], guess=1550.0)
    assert status == CIRCUIT_OK
    np.testing.assert_allclose(voltage, 1600.0, rtol=REL)
    np.testing.assert_allclose(sub_current, 0.0, atol=1e-6)


def test_lone_regenerating_train_is_squeezed_to_zero_current():
    trains = make_trains(1)
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        trains, make_feeding(), [1500.0], [-0.5], [20.0], [True])
    assert status == CIRCUIT_OK
    # Nothing can take the regenerated current: the diode blocks and the
    # voltage rises to the end of the squeezing band, where s = 0.
    assert sub_current[0] == 0.0
    assert voltage[1] == pytest.approx(1850.0, rel=REL)
    assert abs(train_current[0]) < 1e-6
    assert line_loss < 1e-9


def test_regeneration_feeds_a_nearby_load_inside_the_squeezing_band():
    trains = make_trains(2, aux_power_W=[0.0, 0.5e6])
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        trains, make_feeding(), [1500.0, 1000.0], [-0.5, 0.0], [20.0, 0.0], [True, False])
    assert status == CIRCUIT_OK
    assert sub_current[0] == 0.0
    assert 1750.0 < voltage[1] < 1850.0  # regenerating train inside the band
    delivered = -voltage[1] * train_current[0]
    taken = voltage[2] * train_current[1]
    assert taken == pytest.approx(0.5e6, rel=REL)
    assert delivered == pytest.approx(taken + line_loss, rel=REL)


def test_motoring_train_takes_regeneration_and_relieves_the_substation():
    trains = make_trains(2)
    x, v, active = [1500.0, 1200.0], [20.0, 10.0], [True, True]
    _, _, alone, _, _ = circuit_at(trains, make_feeding(), x, [0.0, 1.0], v, active)
    status, voltage, together, train_current, line_loss = circuit_at(
        trains, make_feeding(), x, [-0.5, 1.0], v, active)
    assert status == CIRCUIT_OK
    assert train_current[0] < 0.0 < train_current[1]
    regenerated = -voltage[1] * train_current[0]
    # The substation supplies what the motoring train needs beyond the regen.
    assert together[0] < alone[0]
    assert 1500.0 * (alone[0] - together[0]) > 0.5 * regenerated


@pytest.mark.parametrize("case", range(20))
def test_power_balance_identity_on_random_networks(case):
    rng = np.random.default_rng(case)
    n_trains, n_sub = rng.integers(1, 5), rng.integers(1, 4)
    feeding = make_feeding(positions=np.sort(rng.uniform(0, 6000, n_sub)),
                           emf=rng.uniform(1450, 1600, n_sub), resistance=rng.uniform(0.02, 0.1, n_sub))
    trains = make_trains(n_trains, aux_power_W=rng.uniform(0, 2e5, n_trains))
    x = rng.uniform(0, 6000, n_trains)
    u = rng.uniform(-1, 1, n_trains)
    v = rng.uniform(0, 25, n_trains)
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        trains, feeding, x, u, v, np.ones(n_trains, bool))
    assert status == CIRCUIT_OK
    supplied = np.sum(feeding.substation_emf_V * sub_current)
    internal = np.sum(feeding.substation_resistance_ohm * sub_current**2)
    at_trains = np.sum(voltage[n_sub:] * train_current)
    scale = supplied + internal + line_loss + np.sum(np.abs(voltage[n_sub:] * train_current))
    # With (nearly) no load the relative test is empty; then allow the power
    # one Newton tolerance of voltage error drives through a substation.
    floor = NUMERICS.newton_tolerance_V * feeding.substation_emf_V.max() / feeding.substation_resistance_ohm.min()
    assert supplied - internal - line_loss - at_trains == pytest.approx(0.0, abs=REL * scale + floor)
    assert np.all(sub_current >= 0.0)


def reversible(start_V=1650.0, droop_ohm=0.04, max_current_A=3000.0, efficiency=0.9, credit=1.0):
    """A substation at 0 m with an inverter beside its rectifier."""
    return make_feeding(inverters=layout.Inverters(*(np.array([value], float) for value in (
        start_V, droop_ohm, max_current_A, efficiency, credit))))


def constant_power_source(power_W):
    """A standing train with a negative auxiliary load: a constant-power source."""
    return make_trains(1, aux_power_W=[-power_W])


@pytest.mark.parametrize("x_m", [0.0, 1500.0])
@pytest.mark.parametrize("power_W", [0.3e6, 1.5e6])
def test_a_lone_source_feeds_the_inverter_as_the_closed_form_says(x_m, power_W):
    """Rectifier blocked, inverter taking i: (R_inv + r d) i^2 + E_inv i - P = 0."""
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        constant_power_source(power_W), reversible(), [x_m], [0.0], [0.0], [False])
    assert status == CIRCUIT_OK
    loop = 0.04 + 4e-5 * x_m
    taken = (-1650.0 + np.sqrt(1650.0**2 + 4 * loop * power_W)) / (2 * loop)
    assert sub_current[0] == pytest.approx(-taken, rel=REL)
    assert voltage[0] == pytest.approx(1650.0 + 0.04 * taken, rel=REL)
    assert voltage[1] == pytest.approx(power_W / taken, rel=REL)
    assert line_loss == pytest.approx(4e-5 * x_m * taken**2, rel=REL, abs=1e-9)


def test_an_inverter_at_its_cap_takes_its_cap_and_the_line_rises():
    power_W, cap_A = 1.5e6, 400.0
    status, voltage, sub_current, _, _ = circuit_at(
        constant_power_source(power_W), reversible(max_current_A=cap_A), [1500.0], [0.0], [0.0], [False])
    assert status == CIRCUIT_OK
    assert sub_current[0] == pytest.approx(-cap_A, rel=REL)
    assert voltage[1] == pytest.approx(power_W / cap_A, rel=REL)
    assert voltage[0] == pytest.approx(power_W / cap_A - 4e-5 * 1500.0 * cap_A, rel=REL)


def test_a_surplus_no_rectifier_can_take_lifts_the_line_to_the_inverter():
    """A train braking at 11.35 m/s at 312 m, downhill, sends 174 W more than a train
    standing at the far substation (2000 m, its inverter from 1650 V) draws
    with the line's loss: no rectifier can take the rest, so the line rises
    to that inverter, and it takes the rest on its droop line. From no load
    Newton circles at the rectifiers' corner; the simulator then starts it
    in the squeezing band (1750 V), as here. Its first step down, clamped to
    100 V, landed on the inverter's start exactly, where an idle inverter
    left the line floating and Newton went back to the corner for good (a
    hypothesis example of the simulator's power balance, the step then
    left unsolved)."""
    inverters = layout.Inverters(np.array([np.inf, 1650.0]), np.full(2, 0.05), np.array([0.0, 1500.0]),
                                 np.array([0.0, 0.9]), np.array([0.0, 1.0]))
    feeding = make_feeding(positions=[0.0, 2000.0], emf=[1500.0, 1500.0], resistance=[0.05, 0.05],
                           inverters=inverters)
    trains = make_trains(2, origin_m=[0.0, 2000.0], direction=[1.0, -1.0], aux_power_W=[1e5, 137e3])
    downhill = layout.make_line([-np.inf, 423.0, np.inf], [-0.03125, 0.0], [-np.inf, np.inf], [10.0])
    status, voltage, sub_current, train_current, line_loss = circuit_at(
        trains, feeding, [312.05699047, 2000.0], [-0.05, 0.0], [11.35160412, 0.0], [True, False], guess=1750.0,
        line=downhill)
    assert status == CIRCUIT_OK
    assert 1650.0 < voltage[1] < 1650.0 + 0.05 * 1500.0  # on the droop line, below the cap
    assert sub_current[0] == 0.0
    assert sub_current[1] == pytest.approx(-(voltage[1] - 1650.0) / 0.05, rel=REL)
    assert sub_current[1] - train_current.sum() == pytest.approx(0.0, abs=1e-9)  # KCL
    sent = -voltage[2] * train_current[0]
    taken = voltage[3] * train_current[1] + voltage[1] * -sub_current[1] + line_loss
    assert sent == pytest.approx(taken, rel=REL)


def test_newton_finds_the_narrow_droop_band_of_an_inverter():
    """A braking train lifts a line starting just below the inverter's start
    into its droop band (24 V wide, from start to the cap). Newton's steps
    cross the band from the dead band below to the cap above and back; a
    trust radius that grows back fully after each turn cycled here for ever
    (found on the paper line's t_s = 65 s case with an inverter at 1650 V)."""
    feeding = reversible(start_V=1650.0, droop_ohm=0.02, max_current_A=1212.0)
    status, voltage, sub_current, train_current, _ = circuit_at(
        make_trains(1), feeding, [729.4], [-0.1], [23.0], [True], guess=1649.9947)
    assert status == CIRCUIT_OK
    assert 1650.0 < voltage[0] < 1650.0 + 0.02 * 1212.0  # on the droop line, below the cap
    assert sub_current[0] == pytest.approx(-(voltage[0] - 1650.0) / 0.02, rel=REL)
    assert sub_current[0] == pytest.approx(train_current[0], rel=1e-9)
