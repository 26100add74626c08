"""Joint optimisation of a storage's schedule with the trains' controls
(pipeline.optimize.joint): it starts exactly at the voltage law's optimum
and ends below it where the law leaves something to gain."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline import optimize
from pipeline.study import loading as study

BASE = Path(__file__).resolve().parents[2] / "studies" / "base" / "ko_miyatake_2006.yaml"


def paper_case(tmp_path: Path, method: str, max_iterations: int, charge_above_V: float = 1600.0,
               discharge_below_V: float = 1450.0, droop_ohm: float = 0.02):
    """The t_s = 65 s paper case on a coarse grid, a 10 MJ / 2 MW storage
    at the substation whose control is optimised, on the given voltage law
    (by default storage_sweep's)."""
    path = tmp_path / "joint.yaml"
    path.write_text(f"""base: {BASE}
numerics: {{time_step_s: 0.5}}
optimizer: {{control_interval_s: 2.0, max_iterations: {max_iterations}, method: {method}}}
feeding:
  storages:
    - {{position_m: 0.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: {charge_above_V},
       discharge_below_V: {discharge_below_V}, droop_ohm: {droop_ohm}, taper_soc: 0.12, control: optimised}}
trains:
  - {{name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}}
  - {{name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 65.0}}
""")
    return study.load(path).scenarios[0].case


WEAK_LAW = {"charge_above_V": 1700.0, "discharge_below_V": 1400.0, "droop_ohm": 0.5}


def test_the_schedule_lowers_j_below_a_weak_voltage_laws_optimum(tmp_path):
    """lbfgsb on a storage whose law charges only above 1700 V along a 0.5
    ohm droop (2 MW would need 1700 V + 590 V): the first stage converges;
    the second starts at its J exactly (commands 0 are the law) and lowers
    it by scheduling more charging while the trains brake and more
    discharging while they draw (0.66 MJ measured of 271 MJ), the SOC
    within its bounds. Restarting the first stage from its own optimum
    gains 0.0003 MJ (measured), so the gain is the schedule's. Since the
    trains apply their net command, the first stage ends on a kink of the
    trains' commands, and the second stage finds the schedule's descent only
    by kink_descent's per-block probes; it then crawls along that kink to
    its budget (0.48 MJ gained of 3000 iterations, 0.71 MJ of 8000,
    measured), so it is not required to converge."""
    case = paper_case(tmp_path, "lbfgsb", 3000,
                      **WEAK_LAW)
    result = optimize.optimize(case)
    assert "voltage law first: converged" in result.stop_reason
    assert result.start_energy_MJ == pytest.approx(result.rule_storage_energy_MJ, rel=1e-12)
    assert result.energy_MJ < result.rule_storage_energy_MJ - 0.2
    soc = result.trajectory.storage_soc
    assert soc.min() >= 0.1 and soc.max() <= 0.9
    charge, discharge = result.trajectory.storage_charge_command, result.trajectory.storage_discharge_command
    assert charge.max() > 0.05 and discharge.max() > 0.05  # the schedule does both


def test_exact_cg_descends_from_the_voltage_laws_optimum_too(tmp_path):
    """exact_cg on the same variables and bounds (the weak law of the test
    above): its second stage starts at the first's optimum and lowers J by
    the schedule. With a budget that cuts the first stage short (60
    iterations), where the first stage ends decides whether the second can
    descend: since stop 41 (a change of the Newton start that moved every
    path by round-off) the first ended at 343.75 MJ, 25 % above its optimum,
    and the second stopped at once at a kink certificate (343.81 MJ, the
    schedule unused). From the converged first stage (274.74 MJ, measured)
    the schedule lowers J."""
    case = paper_case(tmp_path, "exact_cg", 2000, **WEAK_LAW)
    result = optimize.optimize(case)
    assert "voltage law first: converged" in result.stop_reason, result.stop_reason
    assert result.start_energy_MJ == pytest.approx(result.rule_storage_energy_MJ, rel=1e-9)
    assert result.energy_MJ < result.start_energy_MJ
    charge, discharge = result.trajectory.storage_charge_command, result.trajectory.storage_discharge_command
    assert max(charge.max(), discharge.max()) > 0.05  # the schedule is used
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
    assert optimize.warm_start_fits(case, warm)
