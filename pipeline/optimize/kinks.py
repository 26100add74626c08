"""Stationarity on [0, 1] and at J''s kinks and jumps.

The projected gradient and its measure of stationarity (``projected_gradient``,
``projected_steps``, ``stationarity``); ``kink_descent``, which probes for a
decrease where the gradient's solver found none, and ``past_the_jumps``,
which keeps a direction short of the circuit's folds; ``STATIONARY``, the
two stop reasons a converged run may have, one of them ``AT_A_KINK``.
"""
from __future__ import annotations

import numpy as np

from kernels import layout
from pipeline import config
from pipeline.optimize.problem import Problem

_AT_BOUND = 1e-9  # a command this close to a bound is on it (solvers leave round-off)

# The two ways a run is stationary: its projected gradient is below
# stationarity_rtol, or it sits at a kink of J' where the gradient from one
# side promises a decrease that no probe step finds (kink_descent).
AT_A_KINK = "stationary at a kink (no probe step lowers J')"
STATIONARY = ("stationary", AT_A_KINK)


def projected_gradient(x: np.ndarray, g: np.ndarray, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """The gradient with the parts that would push x out of [low, high] removed."""
    return np.where(((x <= low + _AT_BOUND) & (g > 0.0)) | ((x >= high - _AT_BOUND) & (g < 0.0)), 0.0, g)


def projected_steps(x: np.ndarray, g: np.ndarray, value: float, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """|clip(x - g / |J'|, low, high) - x| per command: the projected
    gradient of J' relative to |J'| (L-BFGS-B's own measure). Commands a
    hair off a bound count by that hair. [-]"""
    return np.abs(np.clip(x - g / max(abs(value), 1e-300), low, high) - x)


def stationarity(x: np.ndarray, g: np.ndarray, value: float) -> float:
    """The largest projected step: no command moved within its range could
    lower J' by more than this share of J', to first order. [-]"""
    return float(np.max(projected_steps(x, g, value), initial=0.0))


def kink_descent(problem: Problem, x: np.ndarray, terminal: layout.Terminal, value: float, grad: np.ndarray,
                 settings: config.Optimizer, past_folds: bool = False, probes: int = 16,
                 steps: tuple[float, ...] = (1e-2, 1e-3, 1e-4)) -> tuple[np.ndarray | None, np.ndarray]:
    """A point that lowers J' where the gradient's solver found none, or
    None if J' is stationary there; and which commands the solver's next
    run should hold (those before a jump of J' it stepped past, which that
    run's first step would cross again).

    Stationary means: neither the projected steepest-descent direction nor
    its part for each train or storage alone (moving the largest command by
    each of ``steps``), nor each of the ``probes`` commands with the largest
    projected gradient (moved by 1e-3), nor (with ``past_folds``) the
    direction's part past the circuit's jumps (past_the_jumps, moved down
    to 1e-6) lowers J' by more than stationarity_rtol of itself per unit
    of command moved. Optima sit
    on kinks of J' (a substation's current just at zero while another train
    takes all of the regeneration, a train just at the squeezing band),
    where the gradient from one side is not the slope the other side sees,
    and at the circuit's folds, where J' jumps. This is local: other runs
    can end at other such points."""
    tolerance = settings.stationarity_rtol * abs(value)

    def lowers(trial: np.ndarray) -> bool:
        moved = float(np.max(np.abs(trial - x)))
        return moved > 0.0 and value - problem.objective(problem.run(trial), terminal) > tolerance * moved

    descent = -projected_gradient(x, grad)
    free = np.zeros(x.size, dtype=bool)
    # The whole direction, then each train's and each storage's part of it
    # alone: a kink in one train's commands stops the whole direction, not
    # another's descent (the runs: docs/optimiser_speed.md).
    blocks = problem.blocks()
    for block in (slice(None), *(blocks if len(blocks) > 1 else ())):  # one train alone is the whole
        part = np.zeros_like(descent)
        part[block] = descent[block]
        largest = float(np.max(np.abs(part), initial=0.0))
        if largest <= 0.0:
            continue
        for step in steps:
            trial = np.clip(x + step * part / largest, 0.0, 1.0)
            if lowers(trial):
                return trial, free
    measure = projected_steps(x, grad, value)
    for i in np.argsort(-measure)[:probes]:
        if measure[i] <= settings.stationarity_rtol:
            break
        trial = x.copy()
        trial[i] = np.clip(x[i] - 1e-3 * np.sign(grad[i]), 0.0, 1.0)
        if lowers(trial):
            return trial, free
    # Past the jumps, each train's part alone: the jumps one train's commands
    # reach are not all of the others', and a step along the sum of the parts
    # crosses none of them either, to first order. Looked for at each step's
    # own size: a fold 1e-7 away is no jump at 1e-8. Some 200 runs each time,
    # so only where the caller asks: always on, runs crawl along folds for
    # little (the runs: docs/optimiser_speed.md).
    if not past_folds:
        return None, free
    voltage = problem.run(x).voltage_V
    for step in (*steps, 1e-5, 1e-6):
        past = np.zeros_like(descent)
        held = np.ones(x.size, dtype=bool)
        jumped = False
        for block in blocks:
            part = np.zeros_like(descent)
            part[block] = descent[block]
            part, before = past_the_jumps(problem, x, voltage, part, step)
            jumped = jumped or bool(before.any())
            past += part
            held[block] = before[block]
        largest = float(np.max(np.abs(past), initial=0.0))
        if jumped and largest > 0.0:  # with no jump, probed above
            trial = np.clip(x + step * past / largest, 0.0, 1.0)
            if lowers(trial):
                return trial, held
    return None, free


# A train's voltage moved this much by a probe step of kink_descent has
# jumped branch: well above what a probe step that changes no branch moves
# it, well below a jump into the squeezing band (docs/optimiser_speed.md).
_JUMP_V = 50.0


def past_the_jumps(problem: Problem, x: np.ndarray, voltage: np.ndarray, direction: np.ndarray,
                   move: float, tries: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """``direction`` at commands x (whose run has the trains' voltages
    ``voltage``) with the commands up to the last step where a move along
    it (its largest command by ``move``) jumps the circuit to another branch
    removed, so that J' is smooth along what is left (zero if no such part
    is found in ``tries`` runs); and which commands were removed.

    Where the regeneration of some trains just matches the draw of others,
    the line has two solutions: the substations feeding just below E, or
    all of them blocked and the surplus holding the line in the squeezing
    band. At the fold where the first disappears the voltage jumps by
    hundreds of volts, and the trains' traction with it: J' jumps by
    kilojoules, and an optimum sits at the edge, where every step along a
    train's descent, however small, raises J'. The commands after the jump
    do not reach it."""
    step_of = problem.command_steps()
    after = -1
    for _ in range(tries):
        held = step_of <= after
        part = np.where(held, 0.0, direction)
        largest = float(np.max(np.abs(part), initial=0.0))
        if largest <= 0.0:
            break
        moved = problem.run(np.clip(x + move * part / largest, 0.0, 1.0)).voltage_V
        jumped = np.nonzero(np.max(np.abs(moved - voltage), axis=0) > _JUMP_V)[0]
        if jumped.size == 0:
            return part, held
        after = int(jumped[0])
    return np.zeros_like(direction), np.ones(x.size, dtype=bool)
