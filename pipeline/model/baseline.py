"""The baseline driver tuned to the timetable: the optimiser's u^0.

Each train powers to a target speed, coasts, and brakes to stop exactly at
its destination. The target speed is bisected for the latest on-time arrival
that passes every passing point by its latest time (it does not steer by
their earliest times);
if even the speed limit is too slow, the train holds the limit and the point
where it starts coasting is bisected instead. All trains are bisected
together, so tuning costs the same few dozen simulations for two trains or
three hundred sections.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from kernels import layout
from pipeline.model import energy, passing, simulation
from pipeline.model.case import CaseModel


@dataclass(frozen=True)
class Baseline:
    trajectory: layout.Trajectory
    driver: layout.Driver
    on_time: np.ndarray        # (N,) bool
    status: str                # 'converged' or 'infeasible'
    message: str


def _arrivals(case: CaseModel, driver: layout.Driver) -> np.ndarray:
    """Which trains are at rest at their destination by their arrival time,
    having passed each passing point by its latest time. The driver stops
    exactly, so the tuning asks for rest, not just the tolerance."""
    traj = simulation.run(case, driver=driver)
    position, speed = energy.terminal_errors(case, traj)
    tolerance = case.optimizer.position_tolerance_m
    return (position <= tolerance) & (speed == 0.0) & passing.latest_kept(case, traj, tolerance)


def tune(case: CaseModel) -> Baseline:
    """Bisect every train's set point at once, one simulation per step of
    the bisection for all trains together (the circuit couples them, and
    each simulation sees everyone's latest trial); a further pass re-tunes
    only the trains still late. Storages run by their voltage law: a
    schedule is the optimiser's (CaseModel.with_rule_storages)."""
    case = case.with_rule_storages()
    n = len(case.trains)
    settings = case.driver
    top_speed = np.array([t.top_speed_mps(float(case.speed_limit_mps.max())) for t in case.trains])
    route = np.array([t.route_length_m for t in case.trains])
    driver = layout.Driver(
        enabled=np.ones(n, dtype=bool), coast_speed_mps=top_speed.copy(),
        coast_start_m=np.zeros(n), brake_fraction=np.full(n, settings.brake_fraction))
    todo = np.ones(n, dtype=bool)
    # Two passes more than asked, for the trains a neighbour's final set
    # point left late (it moved while they were bisected).
    for _ in range(settings.tuning_passes + 2):
        driver.coast_speed_mps[todo] = top_speed[todo]
        driver.coast_start_m[todo] = 0.0
        # On time at full speed: bisect the speed; else hold the limit and
        # bisect where coasting starts.
        by_speed = todo & _arrivals(case, driver)
        by_start = todo & ~by_speed
        low = np.zeros(n)
        high = np.where(by_speed, top_speed, route)
        for _ in range(settings.speed_bisections):
            middle = 0.5 * (low + high)
            driver.coast_speed_mps[by_speed] = middle[by_speed]
            driver.coast_start_m[by_start] = middle[by_start]
            arrives = _arrivals(case, driver)
            high = np.where(todo & arrives, middle, high)
            low = np.where(todo & ~arrives, middle, low)
        driver.coast_speed_mps[by_speed] = high[by_speed]
        driver.coast_start_m[by_start] = high[by_start]
        todo = ~_arrivals(case, driver)
        if not todo.any():
            break
    traj = simulation.run(case, driver=driver)
    position, speed = energy.terminal_errors(case, traj)
    # The same terminal tolerances the optimiser's results are held to.
    on_time = (position <= case.optimizer.position_tolerance_m) & (speed <= case.optimizer.speed_tolerance_mps)
    if on_time.all():
        return Baseline(traj, driver, on_time, "converged", "every train arrives on time")
    missed = "; ".join(_missed_stop(case, j, position[j], speed[j]) for j in np.flatnonzero(~on_time))
    return Baseline(traj, driver, on_time, "infeasible", f"the baseline driver misses a stop: {missed}")


def _missed_stop(case: CaseModel, j: int, position_error_m: float, speed_mps: float) -> str:
    """Why section j of the tuned driver is not on time: late, where the
    section needs more than its schedule flat out; else where it ends.
    Tuned on the whole line, every train's set point moves the others'
    stops through the line's voltage, and a pass can leave one a few metres
    off (the Yizhuang peak hour at dt 1 s: 2.8 m after the default passes,
    on time after 4)."""
    train, settings = case.trains[j], case.optimizer
    least = minimum_running_time_s(case, j)
    where = f"{train.name} section {train.section}: {train.run_time_s:g} s scheduled, {least:.1f} s at the least"
    if least > train.run_time_s:
        return f"{where}, late even holding the speed limit to the braking point"
    return (f"{where}, but the tuned driver ends {position_error_m:.2f} m from its stop at {speed_mps:.2f} m/s, "
            f"outside optimizer.position_tolerance_m ({settings.position_tolerance_m:g}) or speed_tolerance_mps "
            f"({settings.speed_tolerance_mps:g}): raise baseline_driver.tuning_passes (the other trains' set "
            f"points move its stop) or lower numerics.time_step_s")


MAX_HORIZON_S = 6 * 3600.0  # the longest flat-out run looked for [s]
MAX_HORIZON_STEPS = 2_000_000  # ... and in steps, so a tiny time step cannot exhaust memory


def minimum_time_horizon_s(case: CaseModel, j: int) -> float:
    """How long a flat-out run of section j is simulated: three times the
    route at the top speed limit plus five minutes, or twice the schedule,
    at most MAX_HORIZON_S and MAX_HORIZON_STEPS."""
    train = case.trains[j]
    at_top_speed_s = train.route_length_m / train.top_speed_mps(float(case.speed_limit_mps.max()))
    return min(max(3.0 * at_top_speed_s + 300.0, 2.0 * train.run_time_s), MAX_HORIZON_S,
               MAX_HORIZON_STEPS * case.dt_s)


def minimum_running_time_s(case: CaseModel, j: int) -> float:
    """The least time section j can be run in, alone on the line: full
    traction up to the limits, no coasting, braking to stop at its end.
    Inf if it does not get there within ``minimum_time_horizon_s`` (a supply
    too weak, a grade too steep)."""
    train = case.trains[j]
    horizon_s = minimum_time_horizon_s(case, j)
    alone = dataclasses.replace(train, departure_s=0.0, run_time_s=case.dt_s * np.ceil(horizon_s / case.dt_s),
                                present_from_s=0.0, present_until_s=horizon_s)
    solo = dataclasses.replace(case, trains=(alone,))
    flat_out = layout.Driver(enabled=np.ones(1, dtype=bool),
                             coast_speed_mps=np.full(1, alone.top_speed_mps(float(case.speed_limit_mps.max()))),
                             coast_start_m=np.full(1, alone.route_length_m),
                             brake_fraction=np.full(1, case.driver.brake_fraction))
    traj = simulation.run(solo, driver=flat_out)
    there = (np.abs(traj.distance_m[0] - alone.route_length_m) <= case.optimizer.position_tolerance_m) \
        & (traj.speed_mps[0] == 0.0)
    return float(np.argmax(there) * case.dt_s) if there.any() else float("inf")
