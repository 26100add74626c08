"""Problem.hessian_vector on the paper case and on a graded four-train line
with an optimised storage: symmetric, and the derivative of the exact
gradient (its Taylor remainder falls as h^2)."""
from pathlib import Path

import numpy as np
import pytest

from pipeline import optimize
from pipeline.model import baseline
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"

GRADED_WITH_STORAGE = f"""base: {BASE}
numerics: {{time_step_s: 0.5}}
optimizer: {{control_interval_s: 2.0}}
line:
  grade_permille: [{{start_m: 0.0, value: 0.0}}, {{start_m: 2000.0, value: 10.0}}, {{start_m: 3500.0, value: -5.0}}]
  speed_limit_kmh: [{{start_m: 0.0, value: 100.0}}, {{start_m: 2500.0, value: 80.0}}, {{start_m: 4000.0, value: 100.0}}]
train_defaults: {{run_time_s: 330.0}}
feeding:
  substations:
    - {{position_m: 0.0, emf_V: 1500.0, resistance_ohm: 0.05}}
    - {{position_m: 3000.0, emf_V: 1500.0, resistance_ohm: 0.05}}
    - {{position_m: 6000.0, emf_V: 1500.0, resistance_ohm: 0.05}}
  storages:
    - {{position_m: 3000.0, capacity_MJ: 10.0, max_power_W: 2.0e+6, charge_above_V: 1600.0,
       discharge_below_V: 1450.0, droop_ohm: 0.02, taper_soc: 0.12, control: optimised}}
trains:
  - {{name: up_1, origin_m: 0.0, destination_m: 6000.0, departure_s: 0.0}}
  - {{name: up_2, origin_m: 0.0, destination_m: 6000.0, departure_s: 150.0}}
  - {{name: down_1, origin_m: 6000.0, destination_m: 0.0, departure_s: 0.0}}
  - {{name: down_2, origin_m: 6000.0, destination_m: 0.0, departure_s: 150.0}}
"""


def paper_case(tmp_path):
    """The t_s = 90 s paper case at the paper's grade (dt 0.1 s, 1 s controls)."""
    return study.load(ROOT / "studies" / "paper_cases.yaml").scenarios[1].case


def graded_case(tmp_path):
    path = tmp_path / "graded_storage.yaml"
    path.write_text(GRADED_WITH_STORAGE)
    return study.load(path).scenarios[0].case


def powering_or_braking(problem, seed):
    """The tuned driver's commands, noisy, with 0.02 more traction where an
    interval would coast (a = b = 0 is the netting's kink, where the
    gradient takes one-sided slopes and no Hessian exists), and the
    storage's commands between 0.1 and 0.4."""
    driven = baseline.tune(problem.case).trajectory
    n = problem.size
    rng = np.random.default_rng(seed)
    x = np.concatenate([problem.average(driven.traction_command, driven.brake_command),
                        rng.uniform(0.1, 0.4, 2 * problem.storage_size)])
    x[:2 * n] = np.clip(x[:2 * n] + 0.03 * rng.standard_normal(2 * n), 0.0, 1.0)
    x[:n] = np.clip(x[:n] + 0.02, 0.0, 1.0)
    x[n:2 * n] = np.where(x[:n] > x[n:2 * n], 0.0, x[n:2 * n])
    assert np.all(x[:n] != x[n:2 * n])
    return x


# h over which the gradient's remainder is read: on the graded line a
# random direction over 3240 commands meets a switch (a diode, the
# squeezing band) within 1e-6 of the point, so its steps are shorter.
CASES = {"paper": (paper_case, np.array([1e-5, 1e-6, 1e-7])),
         "graded_storage": (graded_case, np.array([3e-7, 1e-7, 3e-8]))}


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_hessian_vector_product_is_symmetric_and_the_gradients_derivative(name, tmp_path):
    """Measured: w' H v - v' H w is 2.8e-14 (paper) and 8.6e-16 (graded) of
    w' H v; the remainder |g(x + h v) - g(x) - h H v| falls from 763 to
    0.075 (paper) and from 231 to 2.3 (graded), by h^2, while |g(x + h v) -
    g(x)| falls by h."""
    make, steps = CASES[name]
    problem = optimize.Problem(make(tmp_path))
    x = powering_or_braking(problem, seed=2)
    rng = np.random.default_rng(4)
    v, w = rng.standard_normal(x.size), rng.standard_normal(x.size)
    terminal = problem.penalty
    hv = problem.hessian_vector(x, v, terminal)
    hw = problem.hessian_vector(x, w, terminal)
    assert problem.hessian_evaluations == 2
    assert w @ hv == pytest.approx(v @ hw, rel=1e-12)
    gradient = problem.gradient(problem.run(x), terminal)
    first, second = [], []
    for h in steps:
        shifted = problem.gradient(problem.run(x + h * v), terminal)
        first.append(np.linalg.norm(shifted - gradient))
        second.append(np.linalg.norm(shifted - gradient - h * hv))
    slopes = [np.polyfit(np.log10(steps), np.log10(r), 1)[0] for r in (first, second)]
    assert slopes[0] == pytest.approx(1.0, abs=0.05)
    assert slopes[1] >= 1.8
    assert second[-1] < 1e-4 * first[-1]
