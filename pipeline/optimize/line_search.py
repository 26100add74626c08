"""The paper's conjugate-gradient method's pieces (exact_cg; Algorithm III's
compiled ones are kernels.best_response's):
``conjugate_direction`` (Polak-Ribiere+), ``clipped_line_search`` (Armijo
backtracking with clipping-off, then a parabola step) and ``first_step``.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numpy as np

_ARMIJO = 1e-4  # sufficient-decrease constant of the line searches


def conjugate_direction(g: np.ndarray, g_previous: np.ndarray | None, d_previous: np.ndarray | None) -> np.ndarray:
    """Polak-Ribiere+ direction, restarted to steepest descent when it does not descend."""
    if g_previous is None:
        return -g
    denominator = float(np.dot(g_previous, g_previous))
    beta = max(0.0, float(np.dot(g, g - g_previous)) / denominator) if denominator > 0 else 0.0
    d = -g + beta * d_previous
    if np.dot(d, g) >= 0.0:
        return -g
    return d


_Extra = TypeVar("_Extra")


def clipped_line_search(phi: Callable[[np.ndarray], tuple[float, _Extra]], x: np.ndarray, d: np.ndarray,
                        g: np.ndarray, value: float, first_step: float, low: float, high: float,
                        max_halvings: int = 40) -> tuple[float, np.ndarray, float, _Extra | None]:
    """Backtracking Armijo search on phi(clip(x + s d, low, high)), then one
    step to the minimum of the parabola through phi(0), phi'(0), phi(s):
    conjugate directions need near-exact line minima to stay conjugate.

    Returns (step, new x, new value, extra) where extra is phi's second
    return; step 0 when no decrease was found.
    """
    step = first_step
    slope = float(np.dot(g, d))
    for _ in range(max_halvings):
        trial = np.clip(x + step * d, low, high)
        trial_value, extra = phi(trial)
        if trial_value <= value + _ARMIJO * float(np.dot(g, trial - x)):
            curvature = trial_value - value - slope * step
            if curvature > 0.0:
                better = -0.5 * slope * step * step / curvature
                if 0.1 * step < better < 10.0 * step and abs(better - step) > 0.05 * step:
                    refined = np.clip(x + better * d, low, high)
                    refined_value, refined_extra = phi(refined)
                    if refined_value < trial_value:
                        return better, refined, refined_value, refined_extra
            return step, trial, trial_value, extra
        step *= 0.5
    return 0.0, x, value, None


def first_step(d: np.ndarray, previous_step: float) -> float:
    """Twice the last accepted step, or one that moves the largest command by 1."""
    if previous_step > 0.0:
        return 2.0 * previous_step
    largest = float(np.max(np.abs(d)))
    return 1.0 / largest if largest > 0 else 0.0
