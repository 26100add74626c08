"""Regression: the paper's three cases, against the paper and against our own
stored results, and the paper's qualitative findings as assertions.

One module fixture runs studies/paper_cases.yaml at its own settings (dt =
0.1 s) on two worker processes, as `make study` does: in `make test` the
default method on all three cases and every method at t_s = 90 s; with
RUNCURVE_REGRESSION=full (`make regression`) all 3 x 3. Algorithm III at
65 and 40 s always runs to its 3000-iteration cap, and those two and CG's
two were 140 of the fixture's 330 CPU seconds.
"""
import dataclasses
import json
import os
from pathlib import Path

import pytest

from pipeline import config, optimize
from pipeline.model import baseline
from pipeline.model import case as model
from pipeline.output import findings, tables
from pipeline.run import runner
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
PAPER_CASES = ROOT / "studies" / "paper_cases.yaml"
STORED = Path(__file__).with_name("paper_cases_stored.json")
PAPER_MJ = {90.0: 244.1, 65.0: 280.4, 40.0: 329.1}
DEPARTURE = "trains[1].departure_s"
METHOD = "method"

# Tolerances against our own stored results. The optimisers are iterative
# and end where their stopping tests fire: changing the passenger load by
# 3e-6 relative moved L-BFGS-B's t_s = 90 s optimum by 0.18 %, and compiled
# kernels may differ in the last bits on another CPU (FMA). So energies
# within 0.5 % (the methods differ from each other by 1-2 %), iteration
# counts within a band. A new kind of machine can move them further: on the
# machine of 2026-12-24, with the same code and packages, every run moved (up
# to 0.5 %) and Algorithm III settled at 90 s after 53 iterations, not 143;
# round-off where a step crosses the level line's one break moved them again
# (docs/paper_reproduction.md). Then the stored file is rewritten there, by
# `make regression-data`, and the commit says what moved.
ENERGY_RTOL = 5e-3
ITERATIONS_BAND = (0.5, 1.5)
FULL = os.environ.get("RUNCURVE_REGRESSION") == "full"


def in_make_test(departure, method):
    return FULL or method == "lbfgsb" or departure == 90.0


def full_only(departure, method):
    if not in_make_test(departure, method):
        pytest.skip("run by make regression (RUNCURVE_REGRESSION=full)")


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    loaded = study.load(PAPER_CASES)
    kept = tuple(s for s in loaded.scenarios
                 if in_make_test(s.parameters[DEPARTURE], s.parameters["optimizer.method"]))
    ids = {s.scenario_id for s in kept}
    loaded = dataclasses.replace(loaded, scenarios=kept,
                                 lines=tuple(line for line in loaded.lines if set(line) <= ids))
    folder = tmp_path_factory.mktemp("paper_cases")
    with runner.make_executor("processes", 2) as executor:
        summary = runner.run_study(loaded, folder, executor, progress=False)
    trains = tables.TRAINS.read(folder)
    return loaded, summary, trains


def row(summary, departure, method):
    rows = summary[(summary[DEPARTURE] == departure) & (summary[METHOD] == method)]
    assert len(rows) == 1
    return rows.iloc[0]


@pytest.mark.parametrize("departure", [90.0, 65.0, 40.0])
def test_energy_within_two_percent_of_the_paper(paper, departure):
    """The load and the braking efficiency are fitted on these three
    energies (studies/calibration.yaml): two parameters, three cases."""
    _, summary, _ = paper
    best = row(summary, departure, "lbfgsb")
    assert best["status"] == "converged"
    assert best["energy_MJ"] == pytest.approx(PAPER_MJ[departure], rel=0.02)


@pytest.mark.parametrize("method", sorted(optimize.METHODS))
def test_energies_are_in_the_papers_order(paper, method):
    full_only(65.0, method)
    _, summary, _ = paper
    energies = [row(summary, t, method)["energy_MJ"] for t in (90.0, 65.0, 40.0)]
    assert energies[0] < energies[1] < energies[2]


@pytest.mark.parametrize("departure", [90.0, 65.0, 40.0])
def test_the_exact_gradient_ends_no_higher_than_algorithm3(paper, departure):
    """The default method (L-BFGS-B) converges and ends no higher than the
    paper's method; exact_cg, which ends at other kinks, is only compared."""
    full_only(departure, "algorithm3")
    _, summary, _ = paper
    paper_method = row(summary, departure, "algorithm3")["energy_MJ"]
    assert row(summary, departure, "lbfgsb")["status"] == "converged"
    best = min(row(summary, departure, m)["energy_MJ"] for m in ("exact_cg", "lbfgsb"))
    assert best <= paper_method * 1.001


def test_against_our_stored_results(paper):
    """`make regression-data` rewrites the stored file from a fresh run."""
    _, summary, _ = paper
    stored = [entry for entry in json.loads(STORED.read_text())["cases"]
              if in_make_test(entry[DEPARTURE], entry[METHOD])]
    assert len(stored) == len(summary)  # every scenario run has its stored result
    for entry in stored:
        now = row(summary, entry[DEPARTURE], entry[METHOD])
        assert now["energy_MJ"] == pytest.approx(entry["energy_MJ"], rel=ENERGY_RTOL), entry
        low, high = ITERATIONS_BAND
        assert low * entry["iterations"] <= now["iterations"] <= high * entry["iterations"], entry


def test_converged_exact_runs_were_checked_for_a_local_minimum(paper):
    """An exact method's converged run has had the curvature check (its
    least Ritz value stored): the paper cases' end points sit on kinks,
    with negative curvature of the reduced Hessian along which J' rises
    both ways (docs/optimiser_speed.md)."""
    _, summary, _ = paper
    exact = summary[summary[METHOD] != "algorithm3"]
    assert (exact["status"] == "converged").all()
    assert exact["least_curvature_J"].notna().all()
    assert exact["message"].str.contains("a local minimum").all()


def test_train_1_brakes_while_train_2_accelerates_at_90_s(paper):
    _, summary, trains = paper
    sid = row(summary, 90.0, "lbfgsb")["scenario_id"]
    overlap, braking, _ = findings.braking_overlap_s(trains, sid, "train_1", "train_2")
    assert braking > 0 and overlap >= 0.5 * braking


@pytest.mark.parametrize("departure", [90.0, 65.0, 40.0])
def test_braking_is_moderated_at_high_speed(paper, departure):
    loaded, summary, trains = paper
    sid = row(summary, departure, "lbfgsb")["scenario_id"]
    corner_mps = 70.0 / 3.6  # the electric brake's constant-force corner at 1500 V
    fast, slow = findings.braking_command(trains, sid, "train_1", corner_mps)
    assert fast < 0.5 * slow


def test_train_1_runs_faster_than_when_optimised_alone(paper):
    """The paper's 'energy storage device': with train 2 to feed, train 1
    stores more kinetic energy than it would for itself."""
    loaded, summary, trains = paper
    spec = next(s for s in loaded.scenarios
                if s.parameters == {DEPARTURE: 90.0, "optimizer.method": "lbfgsb"})
    alone = dict(spec.resolved, trains=spec.resolved["trains"][:1])
    case = model.case_model(config.validate_scenario(alone))
    result = optimize.optimize(case, start=baseline.tune(case).trajectory)
    assert result.converged
    peak_alone = float(result.trajectory.speed_mps[0].max() * 3.6)
    peak_paired = findings.peak_speed_kmh(trains, spec.scenario_id, "train_1")
    assert peak_paired > peak_alone, (peak_paired, peak_alone)
