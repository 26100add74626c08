"""Fill numba's cache in two processes at once: ``python -m pipeline.tools.precompile``.

One process compiles every kernel in some 130-145 s on a 2-core machine,
by numba's compile events: the forward sweep about 85 s, the adjoint sweep
about 48 s, J' and the rest some 30 s (the events overlap a little), and
both sweeps again on complex numbers (Problem.hessian_vector). make test's
two workers each compiled all of it, side by side. Here a second process
compiles the adjoint sweep, J' and the complex sweeps from their signatures
(they need no run), while this one runs the forward sweep and then every
method once (runner.warm_up), finding the adjoint and J' in the cache.
Afterwards every process loads the kernels from the cache.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numba

from kernels.costate import objective_value, sweep_adjoint
from kernels.integrate import simulate
from pipeline import config, optimize
from pipeline.model import simulation
from pipeline.model.case import case_model
from pipeline.run import runner
from pipeline.study import loading, sweep

PAPER_CASES = Path(__file__).resolve().parents[2] / "studies" / "paper_cases.yaml"


def signature(args: tuple) -> tuple:
    return tuple(numba.typeof(arg) for arg in args)


def compile_adjoint() -> None:
    """sweep_adjoint and objective_value compiled for the paper case's types
    (the same for every case), neither run: the case is built without
    loading.load, whose schedule check would compile the forward sweep here too."""
    _, raw = sweep.expand(loading.read_study(PAPER_CASES), str(PAPER_CASES))[0]
    case = case_model(config.validate_scenario(config.apply_train_defaults(raw)))
    problem = optimize.Problem(case)
    traj = case.empty_trajectory()
    sweep_adjoint.compile(signature(problem.adjoint_args(traj, problem.penalty)))
    objective_value.compile(signature(problem.objective_args(traj, problem.penalty)))
    # Both sweeps again on complex numbers, for Problem.hessian_vector.
    tangent = case.empty_trajectory(complex)
    k = case.kernels
    simulate.compile(signature((k.trains, k.feeding, k.line, k.numerics, simulation.no_driver(case), tangent)))
    sweep_adjoint.compile(signature(problem.adjoint_args(tangent, problem.penalty)))


def main(argv: list[str] | None = None) -> int:
    if numba.config.DISABLE_JIT:
        return 0  # nothing is compiled
    if (argv if argv is not None else sys.argv[1:]) == ["adjoint"]:
        compile_adjoint()
        return 0
    helper = subprocess.Popen([sys.executable, "-m", "pipeline.tools.precompile", "adjoint"])
    try:
        runner.warm_up(loading.load(PAPER_CASES).scenarios[:1])
    finally:
        code = helper.wait()
    if code != 0:
        print(f"pipeline.tools.precompile: compiling the adjoint failed (exit {code})", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
