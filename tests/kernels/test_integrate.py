"""Forward sweeps: power balance every step, work-energy, the driver, the fallback."""
import numpy as np
import pytest

from kernels import layout
from kernels.integrate import STEP_NO_SOLUTION, STEP_TRACTION_LIMITED, simulate

from .conftest import NUMERICS, compiled_only, level_line, make_feeding, make_trains, newton_floor_W


def empty_trajectory(n_trains, n_sub, n_steps, n_store=0, number=float):
    shapes = {name: (n_trains, n_steps) for name in layout.Trajectory._fields}
    shapes.update(distance_m=(n_trains, n_steps + 1), speed_mps=(n_trains, n_steps + 1),
                  substation_voltage_V=(n_sub, n_steps), substation_current_A=(n_sub, n_steps),
                  storage_voltage_V=(n_store, n_steps), storage_current_A=(n_store, n_steps),
                  storage_soc=(n_store, n_steps + 1), storage_charge_command=(n_store, n_steps),
                  storage_discharge_command=(n_store, n_steps), storage_charging_W=(n_store, n_steps),
                  storage_discharging_W=(n_store, n_steps),
                  line_loss_W=(n_steps,), traction_scale=(n_steps,))
    arrays = {k: np.zeros(s, number) for k, s in shapes.items()}
    arrays["step_flags"] = np.zeros(n_steps, dtype=np.int64)
    arrays["newton_iterations"] = np.zeros(n_steps, dtype=np.int64)
    return layout.Trajectory(**arrays)


def driver_for(n, coast_speed_mps=22.0, enabled=True):
    return layout.Driver(np.full(n, enabled), np.full(n, coast_speed_mps), np.zeros(n), np.full(n, 0.9))


def two_train_run(numerics=NUMERICS, feeding=None):
    """Train 1 runs 0 -> 2000 m from t = 0; train 2 runs 2000 -> 0 m from
    t = 100 s, as train 1 brakes; both have 130 s, driven by the baseline rule."""
    trains = make_trains(2, origin_m=[0.0, 2000.0], direction=[1.0, -1.0],
                         departure_step=[0, 1000], arrival_step=[1300, 2300])
    feeding = make_feeding() if feeding is None else feeding
    traj = empty_trajectory(2, len(feeding.substation_emf_V), 2300)
    simulate(trains, feeding, level_line(), numerics, driver_for(2), traj)
    return trains, feeding, traj


def test_power_balance_holds_on_every_step_of_a_two_train_run():
    trains, feeding, traj = two_train_run()
    supplied = feeding.substation_emf_V @ traj.substation_current_A
    internal = feeding.substation_resistance_ohm @ traj.substation_current_A**2
    at_trains = np.sum(traj.voltage_V * traj.current_A, axis=0)
    scale = supplied + internal + traj.line_loss_W + np.sum(np.abs(traj.voltage_V * traj.current_A), axis=0)
    floor = np.array([newton_floor_W(feeding, trains, traj, k) for k in range(traj.line_loss_W.shape[0])])
    residual = np.abs(supplied - internal - traj.line_loss_W - at_trains)
    assert np.all(residual <= 1e-9 * scale + floor)
    # The run exercises what the identity should cover: both trains drawing,
    # regeneration, and the diode blocked.
    assert traj.current_A.max() > 1000.0 and traj.current_A.min() < -100.0
    assert np.any(traj.substation_current_A[0] == 0.0)
    assert not np.any(traj.step_flags)


def test_work_balances_kinetic_energy_exactly_for_the_held_force_step():
    trains, _, traj = two_train_run()
    dt = NUMERICS.dt_s
    for j in range(2):
        ds = traj.mean_speed_mps[j] * dt
        work = np.sum((traj.tractive_force_N[j] - traj.brake_force_N[j]
                       - traj.resistance_force_N[j] - traj.grade_force_N[j]) * ds)
        kinetic = 0.5 * trains.mass_eff_kg[j] * (traj.speed_mps[j] ** 2)
        # Step by step, not just in total: each held-force step is exact.
        per_step = (traj.tractive_force_N[j] - traj.brake_force_N[j] - traj.resistance_force_N[j]
                    - traj.grade_force_N[j]) * ds - np.diff(kinetic)
        assert np.max(np.abs(per_step)) <= 1e-9 * kinetic.max()
        assert work == pytest.approx(kinetic[-1] - kinetic[0], abs=1e-9 * kinetic.max())


def fixed_control_run(dt):
    """One train on a stiff supply, controls fixed in time (not by the driver):
    full traction 30 s, coast 40 s, brake at u = -0.6 for 20 s."""
    steps = int(round(90.0 / dt))
    trains = make_trains(1, route_length_m=[1e5], arrival_step=[steps])
    feeding = make_feeding(resistance=(1e-6,), line=0.0)
    numerics = NUMERICS._replace(dt_s=dt)
    traj = empty_trajectory(1, 1, steps)
    t = np.arange(steps) * dt
    traj.traction_command[0] = np.where(t < 30.0, 1.0, 0.0)
    traj.brake_command[0] = np.where(t < 70.0, 0.0, 0.6)
    simulate(trains, feeding, level_line(), numerics, driver_for(1, enabled=False), traj)
    return traj


def test_time_stepping_converges_at_first_order():
    # Forces are held over each step, so the scheme is first order in dt: the
    # distance run halves its error when dt halves (ratio of successive
    # differences -> 2).
    distances = [fixed_control_run(dt).distance_m[0, -1] for dt in (0.2, 0.1, 0.05)]
    ratio = (distances[0] - distances[1]) / (distances[1] - distances[2])
    assert ratio == pytest.approx(2.0, rel=0.05)
    assert abs(distances[1] - distances[2]) < 1e-3 * distances[2]


def test_driver_stops_exactly_at_the_platform_and_its_controls_replay():
    trains, feeding, traj = two_train_run()
    for j, (arrive, length) in enumerate(zip(trains.arrival_step, trains.route_length_m)):
        assert traj.speed_mps[j, arrive] == 0.0
        assert traj.distance_m[j, arrive] == pytest.approx(length, abs=1e-6)
    replay = empty_trajectory(2, 1, traj.traction_command.shape[1])
    replay.traction_command[:] = traj.traction_command
    replay.brake_command[:] = traj.brake_command
    simulate(trains, feeding, level_line(), NUMERICS, driver_for(2, enabled=False), replay)
    np.testing.assert_array_equal(replay.speed_mps, traj.speed_mps)
    np.testing.assert_array_equal(replay.voltage_V, traj.voltage_V)


def test_a_lone_braking_train_holds_the_line_at_the_squeeze_end():
    # 30 s of full traction to get up to speed, then braking with nothing on
    # the line to take the regenerated current.
    trains = make_trains(1, origin_m=[1500.0], arrival_step=[400], route_length_m=[1e5])
    traj_full = empty_trajectory(1, 1, 400)
    traj_full.traction_command[0, :300] = 1.0
    traj_full.brake_command[0, 300:] = 0.5
    simulate(trains, make_feeding(), level_line(), NUMERICS, driver_for(1, enabled=False), traj_full)
    braking = slice(300, 400)
    assert np.all(traj_full.speed_mps[0, 300:400] > 0.0)
    np.testing.assert_allclose(traj_full.voltage_V[0, braking], 1850.0, rtol=1e-9)
    np.testing.assert_allclose(traj_full.substation_current_A[0, braking], 0.0, atol=1e-6)
    # All the electric capacity is squeezed away: the mechanical brake takes it.
    assert np.all(np.abs(traj_full.electric_brake_force_N[0, braking]) < 1e-3)
    assert np.all(traj_full.electric_brake_capacity_N[0, braking] > 1e5)


@compiled_only
def test_fallback_cuts_traction_to_hold_the_minimum_voltage():
    # A weak line: 0.5 ohm substation, 1 mohm/m, two trains. Full demand would
    # pull the far train below 900 V; the step is flagged and traction cut.
    feeding = make_feeding(resistance=(0.5,), line=1e-3, min_voltage=900.0)
    trains, _, traj = two_train_run(feeding=feeding)
    limited = (traj.step_flags & STEP_TRACTION_LIMITED) != 0
    assert limited.any()
    assert not np.any(traj.step_flags & STEP_NO_SOLUTION)
    assert np.all(traj.traction_scale[limited] < 1.0)
    assert np.all(traj.traction_scale[~limited] == 1.0)
    # The cut is found to the circuit's own precision: the binding train sits
    # on the limit, not only near it.
    assert traj.voltage_V.min() >= 900.0
    np.testing.assert_allclose(np.min(traj.voltage_V[:, limited], axis=0), 900.0, atol=1e-6)


@pytest.mark.parametrize("brake", [2.2250738585e-311, 1e-300, 1e-200])
def test_a_train_braking_at_a_denormal_command_leaves_the_line_at_rest(brake):
    # Found by the property tests: a brake command of 1e-311 gave a network
    # conductance that underflowed, an infinite voltage from the path solve
    # and then a segfault compiled. Such a train regenerates nothing
    # measurable, so the line must sit at the substation's EMF, every value finite.
    trains = make_trains(1, route_length_m=[2000.0])
    traj = empty_trajectory(1, 1, 200)
    traj.traction_command[0, :100] = 1.0
    traj.brake_command[0, 100:] = brake
    simulate(trains, make_feeding(), level_line(), NUMERICS, driver_for(1, enabled=False), traj)
    for name in ("speed_mps", "distance_m", "voltage_V", "current_A", "substation_voltage_V"):
        assert np.all(np.isfinite(getattr(traj, name))), name
    np.testing.assert_allclose(traj.voltage_V[0, 100:], 1500.0, atol=1e-6)
    assert traj.step_flags[100:].max() == 0
