"""Forward physics and gradient on small lines with three trains, stops,
blocked diodes and a reversible substation: cases the paper's two trains
never reach.

Each case perturbs the baseline driver's commands so that every command is
inside (0, 1), then checks the energy identity at every step and the exact
gradient of J' against central differences along a random direction.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline import optimize
from pipeline.model import baseline, energy
from pipeline.study import loading as study

BASE = Path(__file__).resolve().parents[2] / "studies" / "base" / "ko_miyatake_2006.yaml"
HEAD = f"base: {BASE}\nnumerics: {{time_step_s: 0.5}}\noptimizer: {{control_interval_s: 2.0}}\n"
# Train a runs 0 -> 2180 m; train c leaves 2180 m as a brakes.
OUT_AND_BACK = """trains:
  - {name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}
  - {name: c, origin_m: 2180.0, destination_m: 0.0, departure_s: 110.0}
"""
CASES = {
    # Train 1 brakes into 1200 m while train 2 leaves 2180 m: with the
    # substation at 0 m blocked, train 1's surplus lifts the line into the
    # squeezing band (a forced-conducting answer used to break KCL here).
    "three trains": """
trains:
  - {name: a, origin_m: 0.0, destination_m: 1200.0, departure_s: 0.0, run_time_s: 90.0}
  - {name: b, origin_m: 1300.0, destination_m: 2180.0, departure_s: 90.0, run_time_s: 110.0}
  - {name: c, origin_m: 2180.0, destination_m: 0.0, departure_s: 60.0}
""",
    # Train 1 brakes while train 2 is still far: its surplus lifts the line to
    # the inverter at 0 m, which returns it to the grid (credited at 0.8).
    "a reversible substation": """
feeding:
  substations:
    - {position_m: 0.0, emf_V: 1500.0, resistance_ohm: 0.05,
       inverter: {start_V: 1650.0, droop_ohm: 0.05, efficiency: 0.95, max_power_W: 3.0e6, credit: 0.8}}
""" + OUT_AND_BACK,
    # Train 1 brakes into a 20 MJ storage at 1800 m (filling it into its
    # taper band) while train 2 starts from 2180 m and draws it down.
    "a storage": """
feeding:
  storages:
    - {position_m: 1800.0, capacity_MJ: 20.0, soc_min: 0.2, soc_max: 0.8, initial_soc: 0.5, max_power_W: 3.0e+6,
       charge_above_V: 1600.0, discharge_below_V: 1460.0, droop_ohm: 0.05, taper_soc: 0.1}
""" + OUT_AND_BACK,
    # A storage with its control optimised: its charge and discharge
    # commands are variables of J' too (both inside (0, 1) at every step);
    # large enough (100 MJ) that its SOC stays off its bounds, where the
    # taper's corner (share 0) would put J' on a kink at every step; its
    # command window fades over the whole 100 V between discharge_below_V
    # and the EMF (at 50 V the window's corners are sharp enough that central
    # differences at h = 1e-5 straddle them: 0.3 % off, 3e-10 at h = 1e-6).
    "an optimised storage": """
feeding:
  storages:
    - {position_m: 1800.0, capacity_MJ: 100.0, soc_min: 0.2, soc_max: 0.8, initial_soc: 0.5, max_power_W: 3.0e+6,
       charge_above_V: 1600.0, discharge_below_V: 1400.0, droop_ohm: 0.05, taper_soc: 0.1, control: optimised,
       command_fade_V: 100.0}
""" + OUT_AND_BACK,
    # Curves (Roeckl's resistance and one by hand), two tunnels the trains
    # meet with their own C v^2, and a top speed of 80 km/h below the line's 100.
    "curves, tunnels and a top speed": """
line:
  curves: [{start_m: 300.0, end_m: 700.0, radius_m: 400.0}, {start_m: 1500.0, end_m: 1600.0, resistance_permille: 3.0}]
  tunnels: [{start_m: 600.0, length_m: 500.0, cross_section_m2: 30.0},
            {start_m: 1800.0, length_m: 200.0, cross_section_m2: 45.0}]
train_defaults:
  max_speed_kmh: 80.0
  tunnel_resistance: [{cross_section_m2: 25.0, c_N_per_mps2: 40.0}, {cross_section_m2: 45.0, c_N_per_mps2: 20.0}]
""" + OUT_AND_BACK,
    "a stop and a dwell": """
line:
  stations: [{name: A, position_m: 0.0}, {name: B, position_m: 1200.0}, {name: C, position_m: 2180.0}]
trains:
  - {name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0, run_time_s: 200.0,
     stops: [{station: B, run_time_s: 90.0, dwell_s: 20.0}]}
  - {name: c, origin_m: 2180.0, destination_m: 0.0, departure_s: 60.0}
""",
}


@pytest.fixture(scope="module", params=sorted(CASES))
def perturbed(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("network") / "case.yaml"
    path.write_text(HEAD + CASES[request.param])
    case = study.load(path).scenarios[0].case
    tuned = baseline.tune(case)
    problem = optimize.Problem(case)
    rng = np.random.default_rng(1)
    x = np.clip(problem.average(tuned.trajectory.traction_command, tuned.trajectory.brake_command), 0, 1)
    x = np.concatenate([x, np.zeros(2 * problem.storage_size)])  # commanded storages: on their law alone
    x = np.clip(x + 0.1 * rng.random(x.size), 0.0, 1.0) * 0.9 + 0.05
    return case, problem, x, rng.standard_normal(x.size)


def test_energy_identity_holds_at_every_step(perturbed):
    case, problem, x, _ = perturbed
    traj = problem.run(x)
    drawing = np.maximum(traj.substation_current_A, 0.0)
    drawn = (case.substation_emf_V[:, None] * drawing).sum(axis=0)
    inverted = energy.inverter_power_W(traj).sum(axis=0)
    trains = (traj.voltage_V * traj.current_A).sum(axis=0)
    stored = energy.storage_power_W(traj).sum(axis=0)
    losses = (case.substation_resistance_ohm[:, None] * drawing ** 2).sum(axis=0) + traj.line_loss_W
    assert np.abs(drawn - inverted - trains - stored - losses).max() <= 1e-9 * np.abs(traj.power_W).max()
    assert not traj.step_flags.any()
    # What the inverters take is what they return plus what they lose.
    totals = energy.totals(case, traj)
    assert totals["returned_to_grid_MJ"] + totals["inverter_loss_MJ"] == pytest.approx(
        1e-6 * case.dt_s * inverted.sum(), rel=1e-12, abs=1e-12)
    if np.isfinite(case.inverters.start_V).any():
        assert totals["returned_to_grid_MJ"] > 1.0  # the case exercises the inverter
        assert totals["energy_MJ"] == pytest.approx(totals["drawn_MJ"] - 0.8 * totals["returned_to_grid_MJ"])
    # What the storages draw is what they hold more plus their conversion
    # losses; J prices what they hold less at the discharge efficiency.
    assert totals["storage_charged_MJ"] - totals["storage_discharged_MJ"] == pytest.approx(
        totals["storage_held_change_MJ"] + totals["storage_loss_MJ"], rel=1e-9, abs=1e-9)
    if len(case.storages.position_m):
        assert totals["storage_charged_MJ"] > 1.0 and totals["storage_discharged_MJ"] > 1.0
        assert totals["storage_end_price_MJ"] == pytest.approx(-0.95 * totals["storage_held_change_MJ"])
        assert totals["energy_MJ"] == pytest.approx(totals["drawn_MJ"] + totals["storage_end_price_MJ"])


def test_exact_gradient_matches_central_differences(perturbed):
    _, problem, x, direction = perturbed
    terminal = problem.penalty
    gradient = problem.gradient(problem.run(x), terminal)
    h = 1e-5
    difference = (problem.objective(problem.run(x + h * direction), terminal)
                  - problem.objective(problem.run(x - h * direction), terminal)) / (2 * h)
    assert gradient @ direction == pytest.approx(difference, rel=1e-4)


REVERSIBLE = """feeding:
  substations:
    - {position_m: 0.0, emf_V: 1500.0, resistance_ohm: 0.05,
       inverter: {start_V: 1650.0, droop_ohm: 0.05, efficiency: 0.95, max_power_W: 3.0e6}}
"""


STORAGE = """feeding:
  storages:
    - {position_m: 1000.0, capacity_MJ: 200.0, max_power_W: 3.0e+6, charge_above_V: 1600.0,
       discharge_below_V: 1400.0, droop_ohm: 0.05}
"""


@pytest.mark.parametrize("feeding", ["", REVERSIBLE, STORAGE], ids=["diode", "reversible", "storage"])
def test_braking_from_coasting_at_rest_is_priced_one_sided(tmp_path, feeding):
    """A lone train coasting with no auxiliary load leaves the line at rest,
    its substation just at E carrying nothing. More brake there regenerates
    into a line that cannot take it (squeezed, J unchanged) or, with an
    inverter, lifts it to the inverter's start (returned, credited), so
    dJ'/db at b = 0 is the one-sided slope into b > 0, not the
    conducting-diode slope: the adjoint must match the forward difference
    into the bound. With a storage, it lifts the line to the storage's
    charging threshold instead (stored, and the SOC's end price falls)."""
    path = tmp_path / "one.yaml"
    path.write_text(HEAD + feeding
                    + "trains:\n  - {name: a, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}\n")
    case = study.load(path).scenarios[0].case
    problem = optimize.Problem(case)
    tuned = baseline.tune(case).trajectory
    x = np.clip(problem.average(tuned.traction_command, tuned.brake_command), 0, 1)
    traj = problem.run(x)
    terminal = problem.penalty
    gradient = problem.gradient(traj, terminal)
    a, b = problem.expand(x)
    at_rest = (a == 0) & (b == 0) & (np.abs(traj.current_A) == 0)
    coasting = [i for i in range(problem.size) if x[i] == 0 and x[problem.size + i] == 0
                and at_rest[problem.expand(np.eye(x.size)[problem.size + i])[1] > 0].all()]
    assert len(coasting) >= 3
    h = 1e-7
    value = problem.objective(traj, terminal)
    for i in coasting[:3]:
        step = np.zeros(x.size)
        step[problem.size + i] = h
        one_sided = (problem.objective(problem.run(x + step), terminal) - value) / h
        assert gradient[problem.size + i] == pytest.approx(one_sided, rel=1e-4)


def test_a_run_written_over_an_old_one_is_a_fresh_run(perturbed):
    """Problem.run(reuse=...) clears only the commands, so the forward sweep
    must write every other array. The old run is filled with nan (-1 in the
    counts) first: an entry the sweep leaves alone shows."""
    _, problem, x, direction = perturbed
    old = problem.run(np.clip(x + 0.3 * direction, 0.0, 1.0))
    for array in old:
        array.fill(-1 if array.dtype.kind == "i" else np.nan)
    again = problem.run(x, reuse=old)
    fresh = problem.run(x)
    assert again is old
    for name, written, new in zip(fresh._fields, again, fresh, strict=True):
        np.testing.assert_array_equal(written, new, err_msg=name)
