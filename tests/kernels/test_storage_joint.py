"""A storage whose control is optimised (commanded): its schedule on top of
its voltage law against closed forms, idle commands as the law exactly,
its energy identity and SOC bounds, and the exact gradient by its commands
(Taylor test and central differences)."""
import numpy as np
import pytest

from kernels import layout
from kernels.circuit import CIRCUIT_OK, storage_exchange
from kernels.costate import objective_value
from kernels.integrate import simulate

from .conftest import NUMERICS, circuit_at, level_line, make_trains
from .test_costate import SPEED_PENALTY, STEPS, TERMINAL, exact_gradient, slope, taylor_remainders
from .test_integrate import driver_for, empty_trajectory
from .test_storage import braking_into_storage, constant_power, storage_problem, with_storage

REL = 1e-9  # Newton stops within 1e-9 V: relative errors of that order
R_SUB = 0.05
E = 1500.0


def commanded(**kw):
    """with_storage, its control optimised (fade 50 V)."""
    return with_storage(commanded=1.0, **kw)


@pytest.mark.parametrize("soc, share", [(0.5, 1.0), (0.12, 0.4)])
def test_a_discharge_command_feeds_its_share_of_the_tapered_power_limit_into_a_load(soc, share):
    """Storage, substation and a standing 1.5 MW load at one node, the line
    above discharge_below_V (the law idle) and within 50 V below E (the
    command window w = (E - e) / 50 fading): the storage feeds
    d share P_max w (taper: (soc - 0.1) / 0.05), the substation the rest,
    e (E - e) / R = P - d share P_max (E - e) / 50, a quadratic in E - e."""
    load_W, limit_W, d = 1.5e6, 2.0e6, 0.6
    current = np.empty(1)
    status, voltage, sub_current, _, _ = circuit_at(
        constant_power(load_W), commanded(position_m=0.0, max_power_W=limit_W), [0.0], [0.0], [0.0],
        [False], soc=[soc], storage_current=current, storage_discharge=[d])
    assert status == CIRCUIT_OK
    k = d * share * limit_W / 50.0
    sag = ((E + R_SUB * k) - np.sqrt((E + R_SUB * k) ** 2 - 4 * R_SUB * load_W)) / 2
    e = E - sag
    fed = k * sag
    assert 0.0 < sag < 50.0 and e > 1450.0
    assert voltage[0] == pytest.approx(e, rel=REL)
    assert -current[0] * voltage[2] == pytest.approx(fed, rel=REL)
    assert sub_current[0] == pytest.approx((E - e) / R_SUB, rel=1e-7)


def test_a_charge_command_from_the_substation_fades_as_the_line_falls_to_discharge_below_V():
    """No train; the storage 1000 m out charges at c P_max from the
    substation, faded by w = (e - 1450) / 50 below 1500 V: e (E - e) / R_loop
    = c P_max (e - 1450) / 50, a quadratic in e."""
    c, limit_W = 0.8, 8.0e6
    loop = R_SUB + 4e-5 * 1000.0
    current = np.empty(1)
    status, voltage, sub_current, _, _ = circuit_at(
        make_trains(1), commanded(position_m=1000.0, max_power_W=limit_W), [2000.0], [0.0], [0.0], [False],
        storage_current=current, storage_charge=[c])
    assert status == CIRCUIT_OK
    k = loop * c * limit_W
    e = ((50 * E - k) + np.sqrt((50 * E - k) ** 2 + 4 * 50 * 1450.0 * k)) / 100
    assert 1450.0 < e < 1500.0  # in the fade band: the window is what the test checks
    assert voltage[2] == pytest.approx(e, rel=REL)
    assert current[0] * e == pytest.approx(c * limit_W * (e - 1450.0) / 50.0, rel=1e-8)
    assert sub_current[0] == pytest.approx(current[0], rel=1e-8)


def scheduled_run(feeding, charge, discharge, trains=None, steps=1300, coast_speed_mps=25.0):
    """One train braking into a storage at 1950 m (test_storage's), the
    storage on the given per-step schedule."""
    trains = make_trains(1, arrival_step=[steps], present_until_step=[steps]) if trains is None else trains
    traj = empty_trajectory(1, 1, steps, n_store=1)
    traj.storage_charge_command[0] = charge
    traj.storage_discharge_command[0] = discharge
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(1, coast_speed_mps=coast_speed_mps), traj)
    return traj


def test_energy_identity_with_a_commanded_storage_at_every_step_and_over_the_run():
    """Random schedule, charging and discharging at once on many steps (the
    power circulates through both losses): every step sum E I = R I^2 +
    line loss + e i + e I_s (1e-9 of the power moved), e I_s = charging -
    discharging, and over the run charged - discharged = held change +
    losses (rel 1e-12)."""
    rng = np.random.default_rng(5)
    charge, discharge = rng.uniform(0.0, 1.0, (2, 1300))
    feeding = commanded(position_m=1950.0, capacity_J=40e6, max_power_W=2e6)
    traj = scheduled_run(feeding, charge, discharge)
    assert not traj.step_flags.any()
    drawing = traj.substation_current_A[0]
    supplied = E * drawing - R_SUB * drawing**2
    at_storage = traj.storage_voltage_V[0] * traj.storage_current_A[0]
    at_trains = traj.voltage_V[0] * traj.current_A[0]
    scale = np.abs(supplied).max() + np.abs(at_trains).max()
    np.testing.assert_allclose(supplied - traj.line_loss_W - at_trains - at_storage, 0.0, atol=1e-9 * scale)
    np.testing.assert_allclose(traj.storage_charging_W[0] - traj.storage_discharging_W[0], at_storage,
                               atol=1e-9 * scale)
    both = (traj.storage_charging_W[0] > 1e4) & (traj.storage_discharging_W[0] > 1e4)
    assert both.sum() > 300
    charged = traj.storage_charging_W[0].sum() * NUMERICS.dt_s
    discharged = traj.storage_discharging_W[0].sum() * NUMERICS.dt_s
    held = 40e6 * (traj.storage_soc[0, -1] - traj.storage_soc[0, 0])
    losses = 0.1 * charged + (1 / 0.8 - 1) * discharged
    assert charged - discharged == pytest.approx(held + losses, rel=1e-12, abs=1e-3)


def test_full_commands_keep_the_soc_within_its_bounds():
    """An 8 MJ, 2 MW storage commanded to discharge flat out for the first
    30 s (into the accelerating train), then to charge flat out (from the
    substation and the train's braking): its SOC reaches deep into each
    taper band and never past a bound, and its power never past its
    tapered limit."""
    steps = 1300
    discharge = np.where(np.arange(steps) < 300, 1.0, 0.0)
    feeding = commanded(position_m=1950.0, capacity_J=8e6, max_power_W=2e6)
    traj = scheduled_run(feeding, 1.0 - discharge, discharge)
    soc = traj.storage_soc[0]
    assert soc.min() >= 0.1 and soc.max() <= 0.9
    assert soc.max() > 0.9 - 0.05 / 2 and soc.min() < 0.1 + 0.05 / 2  # deep in both taper bands
    share_c = np.clip((0.9 - soc[:-1]) / 0.05, 0.0, 1.0)
    share_d = np.clip((soc[:-1] - 0.1) / 0.05, 0.0, 1.0)
    assert np.all(traj.storage_charging_W[0] <= share_c * 2e6 * (1 + 1e-12))
    assert np.all(traj.storage_discharging_W[0] <= share_d * 2e6 * (1 + 1e-12))


def test_idle_commands_are_the_voltage_law_exactly():
    """A commanded storage at commands 0 draws what the voltage law draws,
    step by step, at the same voltages, to the same SOC: the joint stage
    starts at the rule's optimum."""
    trains, rule_feeding, rule = braking_into_storage(capacity_J=8e6, max_power_W=2e6)
    assert (rule.storage_current_A[0] > 0).sum() > 50 and (rule.storage_current_A[0] < 0).sum() > 50
    feeding = commanded(position_m=1950.0, capacity_J=8e6, max_power_W=2e6)
    traj = scheduled_run(feeding, 0.0, 0.0, trains=trains, coast_speed_mps=25.0)
    for name in ("storage_current_A", "storage_soc", "voltage_V", "substation_current_A", "storage_charging_W"):
        # (e I_law) / e against I_law: round-off only
        np.testing.assert_allclose(getattr(traj, name), getattr(rule, name), rtol=1e-13, atol=1e-9, err_msg=name)


def test_the_schedule_raises_the_voltage_laws_charging_towards_the_power_limit():
    """Train braking into the storage (the law charging on its droop line):
    a charge command of 0.5 takes half of the room between the law's power
    and the limit, at the same step's voltage; the SOC still within bounds."""
    trains, _, rule = braking_into_storage(capacity_J=500e6, max_power_W=2e6)
    feeding = commanded(position_m=1950.0, capacity_J=500e6, max_power_W=2e6)
    traj = scheduled_run(feeding, 0.5, 0.0, trains=trains, coast_speed_mps=25.0)
    e, current = traj.storage_voltage_V[0], traj.storage_current_A[0]
    law = np.clip((e - 1600.0) / 0.05, 0.0, 2e6 / e)  # away from the taper: share 1
    above = e > 1600.0
    assert above.sum() > 50
    np.testing.assert_allclose(e[above] * current[above],
                               e[above] * law[above] + 0.5 * (2e6 - e[above] * law[above]), rtol=1e-12)
    assert traj.storage_soc[0, -1] > rule.storage_soc[0, -1]  # it stored more


def joint_problem():
    """test_storage's two-train problem with its storage commanded: charge
    and discharge schedules around 0.3 (both at once, so no command sits at
    a bound), and a direction in every command."""
    trains, rule_feeding, commands, direction = storage_problem()
    # 200 kW auxiliary power per train, standing too: a discharging storage
    # always has a taker. On a line at rest it would lift the line to where
    # its window closes (charge_above_V) and hold it there, the line
    # floating above, and J' kinked (one-sided in the commands) at every such step.
    trains = trains._replace(aux_power_W=np.full(2, 2e5))
    # Its law acts only at the extremes (discharging below 1250 V, charging
    # above 1700 V), so the schedule has room most of the time.
    feeding = commanded(position_m=1000.0, capacity_J=20e6, soc_min=0.3, soc_max=0.7, initial_soc=0.5,
                        max_power_W=2e6, charge_above_V=1700.0, discharge_below_V=1250.0, droop_ohm=0.05,
                        taper_soc=0.1, command_fade_V=40.0)
    rng = np.random.default_rng(11)
    t = np.arange(commands.shape[2]) * NUMERICS.dt_s
    schedule = np.stack([0.3 + 0.2 * np.sin(2 * np.pi * t / 90.0), 0.3 + 0.2 * np.cos(2 * np.pi * t / 70.0)])
    schedule = np.clip(schedule + 0.02 * rng.standard_normal(schedule.shape), 0.01, 0.99)[:, None, :]
    storage_direction = np.zeros_like(schedule)
    for c in range(2):
        for f in range(1, 6):
            storage_direction[c, 0] += rng.standard_normal() * np.sin(2 * np.pi * f * t / 230 + rng.uniform(0, 6))
    return trains, feeding, commands, direction, schedule, storage_direction


def run_joint(trains, feeding, commands, schedule):
    traj = empty_trajectory(2, 1, commands.shape[2], n_store=1)
    traj.traction_command[:] = commands[0]
    traj.brake_command[:] = commands[1]
    traj.storage_charge_command[:] = schedule[0]
    traj.storage_discharge_command[:] = schedule[1]
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(2, enabled=False), traj)
    value = objective_value(trains, feeding, level_line(), NUMERICS, traj, TERMINAL, SPEED_PENALTY, layout.no_passing())
    return value, traj


@pytest.fixture(scope="module")
def joint():
    trains, feeding, commands, direction, schedule, storage_direction = joint_problem()
    value, traj = run_joint(trains, feeding, commands, schedule)
    storage_grad = np.zeros((2, 1, commands.shape[2]))
    grad, singular = exact_gradient(trains, feeding, level_line(), traj, storage_grad)
    return trains, feeding, commands, direction, schedule, storage_direction, value, traj, grad, storage_grad, \
        singular


def test_the_joint_problem_exercises_the_commanded_storage(joint):
    """What the gradient tests below must see: the storage in its taper
    bands and in its command windows' fades, charging and discharging,
    and an end SOC the end price weighs."""
    *_, value, traj, grad, storage_grad, singular = joint
    assert singular == 0 and not traj.step_flags.any()
    soc, e = traj.storage_soc[0, :-1], traj.storage_voltage_V[0]
    assert ((soc > 0.6) | (soc < 0.4)).sum() > 200            # tapered
    assert (((1250.0 < e) & (e < 1250.0 + 40.0)) | ((1700.0 - 40.0 < e) & (e < 1700.0))).sum() > 50  # faded
    assert (e > 1700.0).sum() > 50 and (e < 1250.0).sum() > 0  # the law charging, and discharging
    assert (traj.storage_current_A[0] > 0).sum() > 50 and (traj.storage_current_A[0] < 0).sum() > 50
    assert abs(traj.storage_soc[0, -1] - 0.5) > 0.01
    # Each command moves J' where its window is open and there is room above the law.
    assert np.all((np.abs(storage_grad[:, 0]) > 1.0).sum(axis=1) > 1000)


def test_taylor_remainders_by_the_storage_commands_fall_at_slopes_one_and_two(joint):
    """J'(c + h dc) - J'(c): slope 1 in h; less h dc . dJ'/dc: slope 2 (the
    trains' commands held)."""
    trains, feeding, commands, _, schedule, storage_direction, value, _, _, storage_grad, _ = joint
    first, second = taylor_remainders(
        lambda h: run_joint(trains, feeding, commands, schedule + h * storage_direction)[0], value,
        np.sum(storage_grad * storage_direction))
    assert slope(STEPS, first) == pytest.approx(1.0, abs=0.05)
    # As in test_storage's Taylor test: the second-order remainder is read
    # over the three larger steps, above the Newton-noise floor of J'.
    assert slope(STEPS[:3], second[:3]) >= 1.8
    assert second[2] < 1e-5 * first[2]


def test_the_gradient_along_all_commands_at_once_matches_central_differences(joint):
    """Along a direction in the trains' and the storage's commands together
    (the trains' gradient priced through a circuit with the commanded
    storage in it): (J'(x + h d) - J'(x - h d)) / 2h at h = 1e-5. The
    trains' noisy commands put J' on kinks (diodes, squeezing, the brake
    blend), so no second-order Taylor slope can be read along this
    direction; central differences average the two sides of a kink."""
    trains, feeding, commands, direction, schedule, storage_direction, _, _, grad, storage_grad, _ = joint
    exact = np.sum(grad * direction) + np.sum(storage_grad * storage_direction)
    h = 1e-5
    up, _ = run_joint(trains, feeding, commands + h * direction, schedule + h * storage_direction)
    down, _ = run_joint(trains, feeding, commands - h * direction, schedule - h * storage_direction)
    assert exact == pytest.approx((up - down) / (2 * h), rel=1e-4)


@pytest.mark.parametrize("which", ["charge", "discharge"])
@pytest.mark.parametrize("phase_s", [(0.0, 100.0), (100.0, 160.0), (160.0, 230.0)],
                         ids=["train 1 alone", "train 1 braking, train 2 leaving", "train 2 alone"])
def test_the_gradient_by_a_block_of_storage_commands_matches_central_differences(joint, which, phase_s):
    """dJ'/dc summed over 2 s of one command (20 steps, the first block of
    the phase where that command moves J' by > 1 J at every step), against (J'(c +
    h) - J'(c - h)) / 2h at h = 1e-3."""
    trains, feeding, commands, _, schedule, _, _, _, _, storage_grad, _ = joint
    row = 0 if which == "charge" else 1
    live = np.abs(storage_grad[row, 0]) > 1.0
    first, last = (int(t / NUMERICS.dt_s) for t in phase_s)
    start = next(k for k in range(first, last - 20) if live[k:k + 20].all())
    block = slice(start, start + 20)
    bump = np.zeros_like(schedule)
    bump[row, 0, block] = 1.0
    h = 1e-3
    up, _ = run_joint(trains, feeding, commands, schedule + h * bump)
    down, _ = run_joint(trains, feeding, commands, schedule - h * bump)
    exact = storage_grad[row, 0, block].sum()
    assert abs(exact) > 1e3
    # Newton leaves ~1e-2 J of noise in each J': over 2 h that is 10 J.
    assert exact == pytest.approx((up - down) / (2 * h), rel=1e-3, abs=10.0)


@pytest.mark.parametrize("variable", ["e", "soc", "charge", "discharge"])
def test_every_partial_of_the_commanded_exchange_matches_central_differences(variable):
    """dI and d(stored-energy rate) by e, SOC and each command, at 3000
    random points over the law's droop lines, its cap, the taper bands and
    the command windows' fades, against central differences (rel 1e-6
    where a kink is not within the difference's step)."""
    feeding = commanded(capacity_J=20e6, soc_min=0.2, soc_max=0.8, max_power_W=3e6, charge_above_V=1600.0,
                        discharge_below_V=1460.0, droop_ohm=0.05, taper_soc=0.1, command_fade_V=50.0)
    index = ["e", "soc", "charge", "discharge"].index(variable)
    h = [1e-5, 1e-8, 1e-7, 1e-7][index]
    # The corners: thresholds, window fades' ends, and where each droop
    # line meets the power cap, e |e - V| = droop x P_max; the taper's ends.
    caps = [(1600.0 + np.sqrt(1600.0**2 + 4 * 0.05 * 3e6)) / 2, (1460.0 + np.sqrt(1460.0**2 - 4 * 0.05 * 3e6)) / 2]
    kinks = [np.array([1460.0, 1510.0, 1550.0, 1600.0, *caps]), np.array([0.2, 0.3, 0.7, 0.8])]
    rng = np.random.default_rng(index)
    checked = 0
    for _ in range(3000):
        point = [rng.uniform(1350.0, 1800.0), rng.uniform(0.2, 0.8), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)]
        if index < 2 and np.min(np.abs(kinks[index] - point[index])) < 10 * h:
            continue
        x = storage_exchange(*point, 0, feeding)
        up, down = list(point), list(point)
        up[index] += h
        down[index] -= h
        xu, xd = storage_exchange(*up, 0, feeding), storage_exchange(*down, 0, feeding)
        for name, exact in (("current", [x.di_de, x.di_dsoc, x.di_dcharge, x.di_ddischarge][index]),
                            ("rate", [x.drate_de, x.drate_dsoc, x.drate_dcharge, x.drate_ddischarge][index])):
            difference = (getattr(xu, name) - getattr(xd, name)) / (2 * h)
            scale = {"current": 1e-3, "rate": 1.0}[name]  # round-off of the differences [A, W per unit]
            assert exact == pytest.approx(difference, rel=1e-6, abs=scale), (name, point)
        checked += 1
    assert checked > 2500
