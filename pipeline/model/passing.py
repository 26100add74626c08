"""Passing points: their time windows as bounds for the optimiser, and how a
run kept them.

A train passes a point at distance d of its section no earlier than t_lo
exactly when it is at most at d at t_lo, and no later than t_hi when it is
at least at d at t_hi, its position never falling. On the time grid the
bounds are taken at the first step at or after t_lo and the last at or
before t_hi, so holding them holds the windows. A bound outside the
section's run holds by itself (before departure the train is at 0, after
arrival at the end) and is left out.
"""
from __future__ import annotations

import math

import numpy as np

from kernels import layout
from pipeline.model.case import CaseModel

KMH = 1.0 / 3.6


def kernel_passing(case: CaseModel, weight_J_per_m2: float) -> layout.Passing:
    """The time windows of every section's passing points as kernel bounds."""
    rows = []
    for j, train in enumerate(case.trains):
        first, last = case.step_of(train.departure_s), case.step_of(train.arrival_s)
        for point in train.passing_points:
            if np.isfinite(point.earliest_s):
                k = math.ceil(point.earliest_s / case.dt_s - 1e-9)
                if first < k < last:
                    rows.append((j, k, point.distance_m, 1.0))
            if np.isfinite(point.latest_s):
                k = math.floor(point.latest_s / case.dt_s + 1e-9)
                if first < k < last:
                    rows.append((j, k, point.distance_m, -1.0))
    if not rows:
        return layout.no_passing()
    train, step, distance, sense = zip(*rows)
    return layout.Passing(np.array(train, dtype=np.int64), np.array(step, dtype=np.int64), np.array(distance),
                          np.array(sense), np.zeros(len(rows)), np.full(len(rows), float(weight_J_per_m2)))


def bound_values(passing: layout.Passing, traj: layout.Trajectory) -> np.ndarray:
    """The value g = sense (s_k - d) of every bound: > 0 where it is broken. (P,) [m]"""
    return passing.sense * (traj.distance_m[passing.train, passing.step] - passing.distance_m)


def latest_kept(case: CaseModel, traj: layout.Trajectory, tolerance_m: float) -> np.ndarray:
    """Which train sections pass each of their points by its latest time,
    to ``tolerance_m``. (N,) bool"""
    bounds = kernel_passing(case, 1.0)
    late = (bounds.sense < 0.0) & (bound_values(bounds, traj) > tolerance_m)
    kept = np.ones(len(case.trains), dtype=bool)
    kept[bounds.train[late]] = False
    return kept


def window_excess_m(passing: layout.Passing, traj: layout.Trajectory) -> float:
    """The most any train is on the wrong side of a passing point at its bound's step, 0 if none. [m]"""
    return float(np.max(bound_values(passing, traj), initial=0.0))


def errors(case: CaseModel, traj: layout.Trajectory) -> tuple[float, float]:
    """How far outside its windows the worst passing point was passed: in
    time [s] and in speed [km/h], time and speed at the point interpolated
    linearly between steps (0, 0 when every point is inside, or there are none)."""
    time_error, speed_error = 0.0, 0.0
    for j, train in enumerate(case.trains):
        distance, speed = traj.distance_m[j], traj.speed_mps[j]
        for point in train.passing_points:
            k = int(np.searchsorted(distance, point.distance_m, side="right"))  # first step past it
            if k == 0 or k >= distance.size:
                time_error = math.inf  # never passed
                continue
            share = (point.distance_m - distance[k - 1]) / (distance[k] - distance[k - 1])
            at_s = (k - 1 + share) * case.dt_s
            at_mps = speed[k - 1] + share * (speed[k] - speed[k - 1])
            time_error = max(time_error, point.earliest_s - at_s, at_s - point.latest_s)
            speed_error = max(speed_error, (point.min_speed_mps - at_mps) / KMH, (at_mps - point.max_speed_mps) / KMH)
    return time_error, speed_error
