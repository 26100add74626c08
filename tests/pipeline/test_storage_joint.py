"""Joint optimisation of a storage's schedule with the trains' controls
(pipeline.optimize.joint): it starts exactly at the voltage law's optimum
and ends at or below it."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline import optimize, study

BASE = Path(__file__).resolve().parents[2] / "studies" / "base" / "ko_miyatake_2006.yaml"


def paper_case(tmp_path: Path, method: str, max_iterations: int):
    """The t_s = 65 s paper case on a coarse grid, a 10 MJ / 2 MW storage
    at the substation whose control is optimised."""
    path = tmp_path / "joint.yaml"
    path.write_text(f"""base: {BASE}
numerics: {{time_step_s: 0.5}}
optimizer: {{control_interval_s: 2.0, max_iterations: {max_iterations}, method: {method}}}
feeding:
  storages:
    - {{position_m: 0.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0,
       discharge_below_V: 1450.0, droop_ohm: 0.02, taper_soc: 0.12, control: optimised}}
trains:
  - {{name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}}
  - {{name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 65.0}}
""")
    return study.load(path).scenarios[0].case


def test_the_optimised_storage_ends_below_the_voltage_laws_optimum(tmp_path):
    """lbfgsb: the first stage (the storage on its voltage law) converges;
    the second starts from the schedule that reproduces that run, so at
    its J exactly, and lowers J by more than the stopping tolerances could
    explain (0.41 MJ measured of 272 MJ), the SOC within its bounds.

    Most of that gain (0.37 MJ, measured with the storage's gradient
    zeroed) is the trains' once the storage follows a schedule instead of
    reacting to their voltage; restarting the first stage from its own
    optimum gains nothing. The storage gradient itself is checked by
    tests/kernels/test_storage_joint.py and test_network_cases."""
    case = paper_case(tmp_path, "lbfgsb", 3000)
    result = optimize.optimize(case)
    assert "voltage law first: converged" in result.stop_reason
    assert result.start_energy_MJ == pytest.approx(result.rule_storage_energy_MJ, rel=1e-9)
    assert result.status == "converged"
    assert result.energy_MJ < result.rule_storage_energy_MJ - 0.1
    soc = result.trajectory.storage_soc
    assert soc.min() >= 0.1 and soc.max() <= 0.9
    charge, discharge = result.trajectory.storage_charge_command, result.trajectory.storage_discharge_command
    assert charge.max() > 0.5 and discharge.max() > 0.5  # the schedule does both


def test_exact_cg_descends_from_the_voltage_laws_run_too(tmp_path):
    """exact_cg on the same variables and bounds, a short budget: its
    second stage starts at the first's J and lowers it."""
    case = paper_case(tmp_path, "exact_cg", 60)
    result = optimize.optimize(case)
    assert result.start_energy_MJ == pytest.approx(result.rule_storage_energy_MJ, rel=1e-9)
    assert result.energy_MJ < result.start_energy_MJ
    problem = optimize.Problem(case)
    assert result.commands.size == 2 * problem.size + 2 * case.n_steps
    assert np.all((result.commands >= 0.0) & (result.commands <= 1.0))


def test_a_warm_start_carries_the_trains_commands_only(tmp_path):
    """A neighbour's optimum starts the trains; the storage schedule starts
    from the scenario's own voltage law (so a chain never hands a schedule
    to a storage of another size or place)."""
    case = paper_case(tmp_path, "lbfgsb", 4)
    result = optimize.optimize(case)
    warm = result.warm_start()
    assert warm.commands.size == 2 * optimize.Problem(case).size
    assert warm.storage_commands.size == 0
    assert optimize.warm_start_fits(case, warm)
