"""Curves, tunnels, a train's own top speed and its acceleration limit, through
the baseline driver and the optimiser on the paper's line."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline import optimize
from pipeline.model import baseline, energy
from pipeline.study import loading as study

BASE = Path(__file__).resolve().parents[2] / "studies" / "base" / "ko_miyatake_2006.yaml"
HEAD = f"""base: {BASE}
numerics: {{time_step_s: 0.5}}
optimizer: {{control_interval_s: 2.0}}
trains:
  - {{name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}}
"""
# A 4 permille curve over 1 km and a 600 m tunnel with its C v^2 doubled.
CURVED = """line:
  curves: [{start_m: 500.0, end_m: 1500.0, resistance_permille: 4.0}]
  tunnels: [{start_m: 200.0, length_m: 600.0, cross_section_m2: 40.0}]
train_defaults:
  tunnel_resistance: [{cross_section_m2: 40.0, c_N_per_mps2: 12.0}]
"""


def case_of(tmp_path: Path, text: str):
    path = tmp_path / "case.yaml"
    path.write_text(HEAD + text)
    return study.load(path).scenarios[0].case


def test_curves_and_tunnels_cost_the_driver_their_work(tmp_path):
    plain = baseline.tune(case_of(tmp_path, ""))
    case = case_of(tmp_path, CURVED)
    curved = baseline.tune(case)
    assert curved.status == "converged"
    (row,) = energy.train_energies(case, curved.trajectory)
    assert abs(energy.kinetic_balance_MJ(row)) < 1e-9  # their work is in the running resistance
    (plain_row,) = energy.train_energies(case, plain.trajectory)
    # The curve alone is M g 0.004 x 1000 m = 19.0 MJ of resistance work.
    curve_MJ = 1e-6 * case.trains[0].mass_kg * 9.80665 * 4e-3 * 1000.0
    assert row["resistance_work_MJ"] - plain_row["resistance_work_MJ"] > curve_MJ
    assert energy.totals(case, curved.trajectory)["energy_MJ"] > energy.totals(case, plain.trajectory)["energy_MJ"]


@pytest.mark.parametrize("top_kmh", [75.0, 85.0])
def test_driver_and_optimiser_hold_the_train_top_speed(tmp_path, top_kmh):
    case = case_of(tmp_path, f"train_defaults: {{max_speed_kmh: {top_kmh}}}\n")
    tuned = baseline.tune(case)
    assert tuned.status == "converged"
    # The driver runs the train as on a line limited to its top speed, step for step.
    limit = f"line: {{speed_limit_kmh: [{{start_m: 0.0, value: {top_kmh}}}]}}\n"
    line_limited = baseline.tune(case_of(tmp_path, limit))
    np.testing.assert_array_equal(tuned.trajectory.speed_mps, line_limited.trajectory.speed_mps)
    top = top_kmh / 3.6
    result = optimize.optimize(case, start=tuned.trajectory)
    assert result.status == "converged", result.message
    # The limit is held by the optimiser's penalty, as the line's limits are.
    assert result.trajectory.speed_mps.max() <= top + 0.05


def test_acceleration_limit_holds_on_level_track(tmp_path):
    case = case_of(tmp_path, "train_defaults: {max_accel_kmh_per_s: 1.5}\n")
    traj = baseline.tune(case).trajectory
    accel = np.diff(traj.speed_mps[0]) / case.dt_s
    assert accel.max() <= 1.5 / 3.6 + 1e-9
    assert accel.max() >= 0.9 * 1.5 / 3.6  # the cap binds, not the old 3.0 km/h/s


def test_a_top_speed_too_low_for_the_schedule_is_refused(tmp_path):
    # 2180 m in 130 s is out of reach at 60 km/h: validation says so with the least time.
    with pytest.raises(study.config.StudyError, match=r"trains\[0\]: 2180 m from 0 m scheduled in 130 s; "
                                                      r"alone, flat out, on any supply it needs at least 14\d\.\d s"):
        case_of(tmp_path, "train_defaults: {max_speed_kmh: 60.0}\n")
