"""Forward simulation of a case for given controls or the driver's rule."""
from __future__ import annotations

import numpy as np

from kernels import layout
from kernels.integrate import simulate
from pipeline.model import CaseModel


def run(case: CaseModel, u: np.ndarray | None = None,
        driver: layout.Driver | None = None) -> layout.Trajectory:
    """Simulate every train with the circuit solved at each step.

    Parameters
    ----------
    case : CaseModel
    u : (N, K) array, optional
        Controls to replay. [-]
    driver : kernels.layout.Driver, optional
        Set points for trains whose controls come from the baseline rule.
    """
    n = len(case.trains)
    traj = case.empty_trajectory()
    if u is not None:
        if u.shape != traj.u.shape:
            raise ValueError(f"u must have shape {traj.u.shape} (got {u.shape})")
        traj.u[:] = u
    if driver is None:
        driver = layout.Driver(np.zeros(n, dtype=bool), np.zeros(n), np.zeros(n), np.ones(n))
    simulate(case.kernel_trains(), case.kernel_feeding(), case.kernel_line(),
             case.kernel_numerics(), driver, traj)
    return traj
