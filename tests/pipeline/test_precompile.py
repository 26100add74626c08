"""pipeline.tools.precompile compiles the adjoint for the types a real run passes."""
from kernels.costate import objective_value, sweep_adjoint
from pipeline import optimize
from pipeline.model import baseline
from pipeline.study import loading as study
from pipeline.tools import precompile


def test_the_precompiled_adjoint_and_objective_are_the_ones_a_run_calls():
    precompile.compile_adjoint()
    compiled = (list(sweep_adjoint.signatures), list(objective_value.signatures))
    case = study.load(precompile.PAPER_CASES).scenarios[0].case
    problem = optimize.Problem(case)
    traj = baseline.tune(case).trajectory
    assert problem.gradient(traj, problem.penalty).shape == (problem.size * 2,)
    assert problem.objective(traj, problem.penalty) > 0.0
    # A run with other types would have compiled another signature.
    assert (list(sweep_adjoint.signatures), list(objective_value.signatures)) == compiled
