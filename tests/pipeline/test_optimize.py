"""The optimisers on problems whose answer is known in shape and bound."""
import dataclasses
import re
import typing
from pathlib import Path

import numpy as np
import pytest

from kernels import layout
from pipeline import config, optimize
from pipeline.model import baseline, energy
from pipeline.model import case as model
from pipeline.optimize import curvature, exact
from pipeline.study import loading as study

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def stiff():
    """One train on a stiff supply, and the best full-traction / coast /
    brake run on time, found by the driver's one-dimensional search."""
    case = study.case_of(study.load(HERE / "stiff_one_train.yaml").scenarios[0])
    tuned = baseline.tune(case)
    assert tuned.status == "converged"
    return case, tuned


@pytest.mark.parametrize("method", ["exact_cg", "lbfgsb", "algorithm3"])
def test_one_train_on_a_stiff_supply_has_the_classic_structure(stiff, method):
    case, tuned = stiff
    case = case.with_optimizer(method=method)
    settings = case.optimizer
    result = optimize.optimize(case, start=tuned.trajectory)
    # The default method must reach a stationary point; the paper's CG may
    # stall on the kink where braking alone lifts the line to squeeze_end_V
    # (no other train takes the regeneration), and is held to the rest.
    assert result.converged or (method == "exact_cg" and result.status == "stalled"), result.stop_reason
    # Converged says how: a small projected gradient, or a kink no probe crosses
    # downhill; and then that it is a local minimum by its curvature.
    if result.converged and method == "algorithm3":
        # Step (g) met; its message says whether at a fixed point. One train
        # on a stiff supply: the frozen voltages are nearly the run's own, so
        # the frozen projected gradient it names is the exact gradient's.
        assert result.stop_reason.startswith("voltages and J' settled (step (g))"), result.stop_reason
        named = re.search(r"is (\S+) of J'", result.stop_reason)
        if named is None:
            assert "at a fixed point" in result.stop_reason and result.stationarity <= settings.stationarity_rtol
        else:
            assert float(named.group(1)) == pytest.approx(result.stationarity, rel=0.05)
    if result.converged and method != "algorithm3":
        first_order, _, second_order = result.stop_reason.partition("; ")
        assert first_order in optimize.STATIONARY
        assert second_order.startswith("a local minimum")
        if first_order == "stationary":
            assert result.stationarity <= settings.stationarity_rtol
    assert result.terminal_position_error_m <= settings.position_tolerance_m
    assert result.terminal_speed_error_mps <= settings.speed_tolerance_mps
    # No worse than the best bang-coast-brake run (0.2 %, the bound).
    best_simple = energy.totals(case, tuned.trajectory)["energy_MJ"]
    assert result.energy_MJ <= best_simple * 1.002
    # Structure: full traction first, coasting (or holding) in the middle,
    # braking at the end; never braking then powering again.
    u = result.u[0, :case.step_of(case.trains[0].run_time_s)]
    tenth = len(u) // 10
    assert u[:tenth].mean() > 0.95
    middle = u[3 * tenth:7 * tenth]
    assert np.abs(middle).max() < 0.1
    assert u[-tenth // 2:].mean() < -0.8
    first_brake = np.flatnonzero(u < -0.05)[0]
    assert np.all(u[first_brake:] < 0.05)


@pytest.mark.parametrize("method", ["exact_cg", "lbfgsb"])
def test_a_run_its_budget_stops_says_so_and_what_to_raise(stiff, method):
    """A run stopped by its iteration budget is max_iterations, never
    stalled: the stiff line needs hundreds of iterations, not 40. Each
    subproblem takes half of what is left, so two outer iterations leave a
    quarter of the budget unspent; the run still ended for want of them."""
    case, tuned = stiff
    short = case.with_optimizer(method=method, max_iterations=40, max_outer_iterations=2)
    result = optimize.optimize(short, start=tuned.trajectory)
    assert result.status == "max_iterations", result.stop_reason
    assert result.iterations <= 40
    assert "raise optimizer.max_iterations" in result.stop_reason


def test_a_train_applies_only_the_net_of_its_traction_and_brake_commands(stiff):
    """Commands that power and brake at once in the same interval run as
    their net u = a - b, so they are the same point of J' as the netted
    commands, and no step applies both."""
    case, _ = stiff
    problem = optimize.Problem(case)
    x = np.random.default_rng(2).random(2 * problem.size)
    netted = problem.net(x)
    assert np.all(np.minimum(netted[:problem.size], netted[problem.size:]) == 0.0)
    together, apart = problem.run(x), problem.run(netted)
    assert problem.objective(together, problem.penalty) == problem.objective(apart, problem.penalty)
    assert not ((together.traction_command > 0.0) & (together.brake_command > 0.0)).any()


def test_every_method_lowers_the_paper_case_energy_from_the_baseline():
    """t_s = 90 s on a coarse grid: a short budget must still improve J by
    several percent with every method, on target. (How the methods compare
    at full resolution is tests/regression's.)"""
    spec = study.load(HERE.parent.parent / "studies" / "paper_cases.yaml").scenarios[0]
    resolved = dict(spec.resolved, numerics={"time_step_s": 0.5})
    case = model.case_model(config.validate_scenario(resolved))
    tuned = baseline.tune(case)
    start = energy.totals(case, tuned.trajectory)["energy_MJ"]
    energies = {}
    for method in optimize.METHODS:
        result = optimize.optimize(case.with_optimizer(method=method, control_interval_s=2.0, max_iterations=400),
                                   start=tuned.trajectory)
        assert result.terminal_position_error_m <= 1.0
        energies[method] = result.energy_MJ
    assert all(value < 0.95 * start for value in energies.values()), (start, energies)


def test_every_method_the_schema_allows_is_implemented():
    allowed = typing.get_args(config.Optimizer.model_fields["method"].annotation)
    assert len(allowed) >= 3 and set(allowed) == set(optimize.METHODS)


def test_a_warm_start_stretched_to_other_intervals_keeps_each_trains_run_curve_in_shape():
    """Two trains of 4 and 2 intervals, fitted to 8 and 2: the first's
    commands, a ramp over its run, stay that ramp at the new interval
    centres; the second's are as they were; the terminal terms kept. Counts
    that agree give the start itself."""
    terminal = layout.Terminal(*(np.full(2, float(i)) for i in range(4)))
    a = np.array([0.125, 0.375, 0.625, 0.875, 0.3, 0.0])
    b = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.6])
    start = optimize.WarmStart(np.concatenate([a, b]), (4, 2), terminal)
    assert start.fitted((4, 2)) is start
    fitted = start.fitted((8, 2))
    assert fitted.intervals_per_train == (8, 2) and fitted.terminal is terminal
    centres = (np.arange(8) + 0.5) / 8
    np.testing.assert_allclose(fitted.commands[:8], np.clip(centres, 0.125, 0.875))
    np.testing.assert_allclose(fitted.commands[8:10], [0.3, 0.0])
    np.testing.assert_allclose(fitted.commands[10:], [0.0] * 8 + [0.0, 0.6])


def test_a_warm_start_at_the_optimum_stays_there_and_one_that_does_not_fit_is_refused():
    """Started from its own converged optimum and multipliers, L-BFGS-B
    ends converged at once, no higher; one from the optimum to the baseline
    driver would end above its start; a warm start whose control intervals
    do not fit the case is refused (the runner starts such a scenario cold)."""
    spec = study.load(HERE.parent.parent / "studies" / "paper_cases.yaml").scenarios[0]
    resolved = dict(spec.resolved, numerics={"time_step_s": 0.5})
    case = model.case_model(config.validate_scenario(resolved)).with_optimizer(method="lbfgsb", control_interval_s=4.0)
    cold = optimize.optimize(case)
    assert cold.converged
    warm = optimize.optimize(case, warm=cold.warm_start())
    assert warm.converged
    assert warm.iterations <= 0.2 * cold.iterations
    assert warm.energy_MJ <= cold.energy_MJ * (1 + 1e-6)
    # Its J may end a few joules above the start's where the terminal gaps
    # moved (above_the_start); the baseline driver, 5 % above, is above.
    problem = optimize.Problem(case)
    assert not optimize.above_the_start(problem, cold.trajectory, warm.trajectory, warm.terminal)
    assert optimize.above_the_start(problem, cold.trajectory, baseline.tune(case).trajectory, warm.terminal)
    finer = optimize.Problem(case.with_optimizer(control_interval_s=2.0))
    misfit = optimize.WarmStart(np.zeros(2 * finer.size), finer.intervals_per_train, cold.terminal)
    assert not optimize.warm_start_fits(case, misfit)
    with pytest.raises(ValueError, match="does not fit"):
        optimize.optimize(case, warm=misfit)


# Interval commands where the lbfgsb run of robustness line 6 (6 trains, a
# weak feeding; scenario 50cfa740e843 under its old 10 000-iteration cap)
# ended when the traction cut's search started each trial from the last
# trial's voltages: there Newton could end on another branch, and step 78's
# share was 0.5608 or 0.5236 for commands 1e-7 apart.
CUT_SHARE_JUMP = HERE / "cut_share_jump_commands.npy"


def robustness_line(number):
    """The case of line ``number`` (from 0) of studies/robustness.yaml: by
    its place, since a scenario id changes with anything in its config."""
    return study.load(HERE.parents[1] / "studies" / "robustness.yaml").scenarios[number].case


def runs_either_side(number, stored, h):
    """The forward runs of a robustness line at stored commands moved by +-h
    along a random direction of the commands inside their bounds."""
    problem = optimize.Problem(robustness_line(number))
    x = np.load(stored)
    inside = (x > 1e-6) & (x < 1.0 - 1e-6)
    direction = np.random.default_rng(0).standard_normal(x.size) * inside
    return problem, problem.run(x + h * direction), problem.run(x - h * direction)


def test_the_traction_cut_share_moves_continuously_where_it_once_jumped():
    _, up, down = runs_either_side(6, CUT_SHARE_JUMP, 1e-7)
    cut = (up.traction_scale < 1.0) | (down.traction_scale < 1.0)
    assert cut.sum() > 100
    assert np.abs(up.traction_scale - down.traction_scale).max() < 1e-4


# Interval commands where the lbfgsb run of robustness line 2 (4 trains, two
# substations side by side; b1ea87dfda9d under the old cap) stalled off
# target on its speed.
ISLAND_BRANCH = HERE / "island_branch_commands.npy"


def test_the_circuit_takes_the_same_branch_for_neighbouring_commands():
    """Where robustness line 2's run stalled, step 670 has two solutions:
    the substations feeding at E, or the trains 250-270 V higher with the
    substations blocked and the braking train squeezing. Newton
    started from the last step's voltages kept either branch, and commands
    1e-9 apart ran on different ones for many steps."""
    problem, up, down = runs_either_side(2, ISLAND_BRANCH, 1e-9)
    blocked = (up.substation_voltage_V >= problem.case.kernels.feeding.substation_emf_V[:, None]).all(axis=0)
    regenerating = (up.power_W < 0.0).any(axis=0)
    assert (blocked & regenerating).sum() > 100
    assert np.abs(up.voltage_V - down.voltage_V).max() < 1e-3
    assert np.abs(up.speed_mps[:, -1] - down.speed_mps[:, -1]).max() < 1e-6


# Interval commands where the lbfgsb run of robustness line 19 (6 trains)
# ended its second subproblem, main 6fd2696: every substation blocked or at
# its corner at step 1036, the line nearly floating.
SETTLED_CORNER = HERE / "settled_corner_commands.npy"


def test_a_nearly_floating_line_stays_on_its_branch_for_neighbouring_commands():
    """At step 1036 Newton circles a solution microvolts from a substation's
    E without meeting its tolerance. Taken as unsolved, the step's retry
    from the squeezing band ran it 250 V higher, and commands moved 1e-8
    along three trains' descent directions ran 261 V apart for 13 steps,
    J' 410 kJ apart where the gradient predicted -0.7 kJ. Settled
    (kernels.circuit.CIRCUIT_SETTLED), every such move changes J' as the
    gradient says."""
    problem = optimize.Problem(robustness_line(19))
    x = np.load(SETTLED_CORNER)
    here = problem.run(x)
    assert (here.substation_voltage_V[:, 1036] < 1510.0).all()  # the branch at E, not the squeezing band's
    grad = problem.gradient(here, problem.penalty)
    descent = -optimize.projected_gradient(x, grad)
    for block in problem.blocks():
        direction = np.zeros_like(descent)
        direction[block] = descent[block] / np.abs(descent[block]).max()
        moved = problem.run(x + 1e-8 * direction)
        assert np.abs(moved.voltage_V - here.voltage_V).max() < 0.1
        change = problem.objective(moved, problem.penalty) - problem.objective(here, problem.penalty)
        assert change == pytest.approx(1e-8 * float(grad @ direction), rel=0.01)


FOLD = HERE / "fold_commands.npz"


def test_past_a_fold_of_the_circuit_a_descent_is_found_where_every_whole_direction_jumps():
    """Robustness line 19 where its second subproblem ended (when a step's
    motion was its energy root; moved 3e-8 along its descent back onto the
    fold once the step was integrated segment by segment). At step 1035
    five trains' regeneration just matches the sixth's draw, and the branch
    with substation 1 feeding just below E is at its fold: a 1e-8 move
    along the descent direction drops the line from the squeezing band
    (1750 V, every substation blocked) to E, and J' jumps by 6.6 kJ, along
    each train's part of it too. The direction's part after that step
    moves J' as the gradient says, and kink_descent finds a step along it
    that lowers J' where, not asked to step past folds, it finds none."""
    problem = optimize.Problem(robustness_line(19))
    stored = np.load(FOLD)
    x = stored["commands"]
    terminal = layout.Terminal(*(stored[name] for name in layout.Terminal._fields))
    here = problem.run(x)
    value = problem.objective(here, terminal)
    grad = problem.gradient(here, terminal)
    descent = -optimize.projected_gradient(x, grad)
    across = problem.run(x + 1e-8 * descent / np.abs(descent).max())
    assert (across.substation_voltage_V[:, 1035] < 1510.0).all()
    assert (here.substation_voltage_V[:, 1035] > 1740.0).all()
    assert problem.objective(across, terminal) - value > 6e3
    part, held = optimize.past_the_jumps(problem, x, here.voltage_V, descent, 1e-8)
    np.testing.assert_array_equal(held, problem.command_steps() <= 1035)
    assert not part[held].any() and part[~held].any()
    direction = part / np.abs(part).max()
    moved = problem.run(x + 1e-8 * direction)
    change = problem.objective(moved, terminal) - value
    assert change == pytest.approx(1e-8 * float(grad @ direction), rel=0.01)
    assert optimize.kink_descent(problem, x, terminal, value, grad, problem.settings)[0] is None
    better, held = optimize.kink_descent(problem, x, terminal, value, grad, problem.settings, past_folds=True)
    assert better is not None and held.any()
    np.testing.assert_array_equal(better[held], x[held])
    assert problem.objective(problem.run(better), terminal) < value - 1e3


def test_a_start_far_off_target_is_optimised_to_below_the_baseline_driver():
    """From the baseline driver's commands plus noise (sd 0.05), robustness
    line 14 (97b4f0657fce under the old cap) starts 1.7 m and more off
    target, where J' is some 1600 times its optimum's. L-BFGS-B's gtol was
    relative to that start, so it stopped after 19 iterations at a projected
    gradient of 0.14 of J', and the run was "converged" at 218 MJ, above the
    baseline's 203 MJ. 800 iterations, not the line's 40 000: there it is
    still descending, at 172.0 MJ (at 2000, 126.6 MJ; converging, near the
    line's 106 MJ, took this test 490 s on a 2-core machine)."""
    case = robustness_line(14).with_optimizer(max_iterations=800)
    problem = optimize.Problem(case)
    driven = baseline.tune(case).trajectory
    x = problem.average(driven.traction_command, driven.brake_command)
    noisy = np.clip(x + 0.05 * np.random.default_rng(3).standard_normal(x.size), 0.0, 1.0)
    result = optimize.optimize(case, warm=optimize.WarmStart(noisy, problem.intervals_per_train, problem.penalty))
    assert result.status in ("converged", "max_iterations"), result.stop_reason
    assert result.iterations > 500
    assert result.energy_MJ < energy.substation_energy_MJ(case, driven)


def baseline_commands(problem):
    """The tuned baseline driver's interval commands, where a cold run starts."""
    driven = baseline.tune(problem.case).trajectory
    return problem.average(driven.traction_command, driven.brake_command)


def test_the_arrival_gradients_are_the_derivatives_of_each_arrival():
    """Central differences of each train's terminal position and speed
    along a random direction, against arrival_gradients (each of robustness
    line 7's two trains is a group: they run together), at the baseline
    commands with 0.02 more traction everywhere (so no interval coasts,
    where the netting has its kink). The first train stands still before
    its arrival time: its speed does not move. The differences agree to
    2.5e-5 at h from 1e-5 to 1e-7; the rest is the adjoint's known residual
    through the traction cut, not round-off."""
    case = robustness_line(7)
    problem = optimize.Problem(case)
    x = baseline_commands(problem)
    x[:problem.size] = np.clip(x[:problem.size] + 0.02, 0.0, 1.0)
    groups = optimize.arrival_gradients(problem, x)
    assert [group for group, _, _ in groups] == [[0], [1]]
    direction = np.random.default_rng(8).standard_normal(x.size)
    h = 1e-6
    (gap_up, speed_up), (gap_down, speed_down) = (problem.terminal_gaps(problem.run(x + sign * h * direction))
                                                  for sign in (1.0, -1.0))
    for [j], position, speed in groups:
        assert abs(position @ direction) > 10.0  # the arrival does move
        assert (gap_up[j] - gap_down[j]) / (2 * h) == pytest.approx(position @ direction, rel=1e-4)
        assert (speed_up[j] - speed_down[j]) / (2 * h) == pytest.approx(speed @ direction, rel=1e-4, abs=1e-9)
    assert not groups[0][2].any() and abs(groups[1][2] @ direction) > 1.0


def test_trains_that_never_run_at_once_share_an_adjoint_and_no_others_do():
    """A day of the headway study (smoke form): 390 trains in as many groups
    as run at once at the busiest moment, and no two of a group overlap."""
    case = study.load(HERE.parents[1] / "studies" / "headway_sweep.yaml", smoke=True).scenarios[0].case
    groups = optimize.running_together(case)
    runs = [(t.departure_s, t.arrival_s) for t in case.trains]
    assert sorted(j for g in groups for j in g) == list(range(len(runs)))
    for group in groups:
        spans = sorted(runs[j] for j in group)
        assert all(end <= start for (_, end), (start, _) in zip(spans, spans[1:]))
    busiest = max(sum(start <= t < end for start, end in runs) for t, _ in runs)
    assert len(groups) == busiest < len(runs)


def test_the_paper_trains_keep_the_papers_weights_and_a_long_graded_run_gets_softer_ones():
    """The reference sensitivity is the paper trains' (within 5 %), so their
    weights are eqn (11)'s; robustness line 7's first train (6 km in 468 s,
    grades to -27 permille) is some 50 times as sensitive."""
    sensitivities = []
    for spec in study.load(HERE.parents[1] / "studies" / "paper_cases.yaml").scenarios[:9:3]:
        problem = optimize.Problem(spec.case)
        x = baseline_commands(problem)
        weights = optimize.scaled_penalty(problem, x)
        np.testing.assert_array_equal(weights.position_weight_J_per_m2, problem.penalty.position_weight_J_per_m2)
        np.testing.assert_array_equal(weights.speed_weight_J_per_mps2, problem.penalty.speed_weight_J_per_mps2)
        groups = optimize.arrival_gradients(problem, x)  # each train alone: they run together
        sensitivities.append([max(np.linalg.norm(g[kind]) for _, *g in groups)  # 1 s: the Euclidean norm
                              for kind in range(2)])
    assert np.max(sensitivities, axis=0) / np.array(optimize._PAPER_SENSITIVITY) == pytest.approx([1, 1], abs=0.05)

    case = robustness_line(7)
    problem = optimize.Problem(case)
    x = baseline_commands(problem)
    weights = optimize.scaled_penalty(problem, x)
    share = weights.position_weight_J_per_m2 / problem.penalty.position_weight_J_per_m2
    assert share[0] <= 1e-2 and share[1] < 1.0


def test_a_long_graded_run_converges_in_a_budget_the_papers_weights_crawl_in():
    """Robustness line 7 at 1500 iterations: under the paper's weights, the
    terminal penalty's stiffness along the first train's 6 km run made
    L-BFGS-B crawl, and the run stopped at 515 MJ (it needed 38 090
    iterations to converge at 307.3 MJ). With weights scaled to its
    sensitivity it converges, near that optimum and below the baseline."""
    case = robustness_line(7)
    case = dataclasses.replace(case, optimizer=case.optimizer.model_copy(update={"max_iterations": 1500}))
    result = optimize.optimize(case)
    assert result.converged, result.stop_reason
    assert result.energy_MJ < result.start_energy_MJ
    assert result.energy_MJ < 1.01 * 307.26  # the 40 000-iteration optimum under the paper's weights


def test_soft_weights_that_lead_onto_a_jump_start_again_then_give_way_to_the_papers():
    """The augmented Lagrangian around an inner solver that never moves and
    calls every point a kink (what L-BFGS-B does on a jump of J': robustness
    line 19, where its soft weights led a train to crest a hump at walking
    pace). Off target, the second subproblem is not a tenth nearer it than
    the first: the run starts again from its first commands with the
    multipliers it has learned (on line 5 that converges, at 590.7 MJ).
    Trapped again, it starts again with the paper's weights and no
    multipliers, then raises the weights as before. Before, it raised them
    tenfold in every outer iteration, to 1e10 and more, and stalled. From
    the first trap on, the inner solver is asked to step past the circuit's
    folds."""
    case = robustness_line(7)
    problem = optimize.Problem(case)
    x = 0.9 * baseline_commands(problem)  # short of the stop
    soft = optimize.scaled_penalty(problem, x)
    given = []
    folds = []

    def stuck(problem, z, terminal, settings, budget, past_folds):
        given.append((z.copy(), terminal))
        folds.append(past_folds)
        traj = problem.run(z)
        return z, traj, problem.objective(traj, terminal), problem.gradient(traj, terminal), 1, optimize.AT_A_KINK

    optimize._exact(case, optimize.WarmStart(x, problem.intervals_per_train, soft), "lbfgsb", stuck)
    assert len(given) == case.optimizer.max_outer_iterations == 8
    assert folds == [False, False] + [True] * 6  # once trapped, kink_descent steps past the folds
    paper = problem.penalty
    weights = [terminal.position_weight_J_per_m2 for _, terminal in given]
    multipliers = [terminal.position_multiplier_J_per_m for _, terminal in given]
    for k in range(4):  # soft: the first two subproblems, then again from the start with what they learned
        np.testing.assert_array_equal(weights[k], soft.position_weight_J_per_m2)
    assert not multipliers[0].any() and multipliers[1].all()
    np.testing.assert_array_equal(multipliers[2], multipliers[1])
    assert np.array_equal(given[2][0], given[0][0]) and np.array_equal(given[4][0], given[0][0])
    assert not multipliers[4].any()
    for k in range(4, 8):  # then the paper's, raised tenfold from the second on when the error does not halve
        np.testing.assert_allclose(weights[k], paper.position_weight_J_per_m2 * 10.0 ** max(0, k - 5))


@pytest.mark.parametrize(("departure_s", "inner_steps"), [(65.0, 1), (40.0, 3)])
def test_algorithm3_with_diminishing_steps_meets_step_g_where_the_plain_scheme_cycles(departure_s, inner_steps):
    """The paper case at paper grade. At t_s = 65 s the plain scheme cycles
    round a fold of the circuit (voltages jumping by 250-350 V) to its
    3000-iteration cap; diminishing steps with the terminal multipliers moved
    meet step (g) and the terminal tolerances (measured: 1532 iterations,
    287.58 MJ). At 40 s those too run to the cap (337.04 MJ), and meet step
    (g) with three CG steps per train at each frozen circuit
    (algorithm3_inner_steps; measured: 1729 iterations, 334.71 MJ), though
    still short of a fixed point, as the stop reason says."""
    (spec,) = [s for s in study.load(HERE.parents[1] / "studies" / "paper_cases.yaml").scenarios
               if s.resolved["optimizer"]["method"] == "algorithm3"
               and s.parameters["trains[1].departure_s"] == departure_s]
    case = spec.case.with_optimizer(algorithm3_steps="diminishing", algorithm3_inner_steps=inner_steps,
                                    max_iterations=3000)
    result = optimize.optimize(case)
    assert result.status == "converged", result.stop_reason
    assert result.max_voltage_change_V <= case.optimizer.voltage_tolerance_V
    assert result.terminal_position_error_m <= case.optimizer.position_tolerance_m
    assert result.terminal_speed_error_mps <= case.optimizer.speed_tolerance_mps
    assert result.iterations < 3000


def test_a_saddle_the_curvature_check_finds_is_left_downhill(stiff, monkeypatch):
    """The augmented Lagrangian's plumbing round the check: an inner solver
    that never moves and calls every point a kink, from the tuned driver's
    commands (on target); the check (its own closed-form tests:
    test_curvature.py) stands in here, calling the first two points saddles
    with a "lower" point (a copy of the point: a real move would take the
    train off target, into the multiplier updates), then a minimum. The
    next subproblem starts at each such point, and the run converges there
    saying it left two saddles."""
    case, tuned = stiff
    problem = optimize.Problem(case)
    x = problem.average(tuned.trajectory.traction_command, tuned.trajectory.brake_command)
    given, lower = [], []

    def stuck(problem, z, terminal, settings, budget, past_folds):
        given.append(z.copy())
        traj = problem.run(z)
        return z, traj, problem.objective(traj, terminal), problem.gradient(traj, terminal), 1, optimize.AT_A_KINK

    def check(problem, z, terminal, value, settings):
        if len(lower) == 2:
            return curvature.Curvature(-1.0, 1, 1, None)
        lower.append(z.copy())
        return curvature.Curvature(-1.0, 1, 0, lower[-1])

    monkeypatch.setattr(exact, "curvature_check", check)
    start = optimize.WarmStart(x, problem.intervals_per_train, problem.penalty)
    result = optimize._exact(case, start, "lbfgsb", stuck)
    assert len(given) == 3
    np.testing.assert_array_equal(given[1], lower[0])
    np.testing.assert_array_equal(given[2], lower[1])
    assert result.status == "converged", result.stop_reason
    assert result.stop_reason.endswith("after leaving 2 saddles")
    assert result.least_curvature_J == -1.0
