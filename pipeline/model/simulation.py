"""Forward simulation of a case for given commands or the driver's rule."""
from __future__ import annotations

import numpy as np

from kernels import layout
from kernels.integrate import simulate
from pipeline.model.case import CaseModel


def split_control(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's u in [-1, 1] as traction and brake commands, each in [0, 1]."""
    return np.maximum(u, 0.0), np.maximum(-u, 0.0)


def run(case: CaseModel, traction: np.ndarray | None = None, brake: np.ndarray | None = None,
        driver: layout.Driver | None = None, storage_charge: np.ndarray | None = None,
        storage_discharge: np.ndarray | None = None) -> layout.Trajectory:
    """Simulate every train with the circuit solved at each step.

    Parameters
    ----------
    case : CaseModel
    traction, brake : (N, K) arrays, optional
        Commands to replay, each in [0, 1] (zero where not given). [-]
    driver : kernels.layout.Driver, optional
        Set points for trains whose commands come from the baseline rule.
    storage_charge, storage_discharge : (S, K) arrays, optional
        Commands of the storages whose control is optimised, each in [0, 1]
        (zero where not given; read only for those storages). [-]
    """
    traj = case.empty_trajectory()
    for given, out in ((traction, traj.traction_command), (brake, traj.brake_command),
                       (storage_charge, traj.storage_charge_command),
                       (storage_discharge, traj.storage_discharge_command)):
        if given is not None:
            if given.shape != out.shape:
                raise ValueError(f"commands must have shape {out.shape} (got {given.shape})")
            out[:] = given
    return replay(case, traj, driver)


def replay(case: CaseModel, traj: layout.Trajectory, driver: layout.Driver | None = None) -> layout.Trajectory:
    """run() on ``traj`` (from case.empty_trajectory) with its commands already written."""
    if driver is None:
        driver = no_driver(case)
    k = case.kernels
    simulate(k.trains, k.feeding, k.line, k.numerics, driver, traj)
    return traj


def no_driver(case: CaseModel) -> layout.Driver:
    """Every train replays its commands: the driver's rule is off."""
    n = len(case.trains)
    return layout.Driver(np.zeros(n, dtype=bool), np.zeros(n), np.zeros(n), np.ones(n))
