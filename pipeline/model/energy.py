"""Energy accounting of a simulated run (docs/model.md sec. 3), in MJ, and its terminal errors.

Every power is held over its step, like the forces in the kernels, so each
term is a plain sum of power times dt, and the mechanical terms balance the
kinetic energy exactly (see ``kinetic_balance_MJ``).
"""
from __future__ import annotations

import numpy as np

from kernels import layout
from pipeline.model.case import CaseModel, TrainModel

MJ = 1e-6


def substation_energy_MJ(case: CaseModel, traj: layout.Trajectory) -> float:
    """J of eqn (1): energy drawn at the substation sources, less the credit
    for what their inverters return to the grid, plus the price of what the
    run takes out of the wayside storages (storage_end_price_MJ) [MJ]."""
    return drawn_MJ(case, traj) - credited_MJ(case, traj) + storage_end_price_MJ(case, traj)


def storage_power_W(traj: layout.Trajectory) -> np.ndarray:
    """Power each storage draws from the line, e I: > 0 charging, < 0 discharging (S, K). [W]"""
    return traj.storage_voltage_V * traj.storage_current_A


def storage_held_change_MJ(case: CaseModel, traj: layout.Trajectory) -> np.ndarray:
    """Energy each storage holds more at the end than at the start, C (SOC_K - SOC_0) (S,) [MJ]."""
    return MJ * case.storages.capacity_J * (traj.storage_soc[:, -1] - traj.storage_soc[:, 0])


def storage_end_price_MJ(case: CaseModel, traj: layout.Trajectory) -> float:
    """What J charges for the energy the run takes out of the storages: each
    MJ less at the end as the substation energy that would put it back at
    the line, the storage's discharge efficiency of it (credited alike for
    a MJ more) [MJ]. Zero without storages, and when each SOC ends where it
    started."""
    return -float(np.sum(case.storages.discharge_efficiency * storage_held_change_MJ(case, traj)))


def storage_energies(case: CaseModel, traj: layout.Trajectory) -> dict[str, np.ndarray]:
    """Per storage (S,) [MJ]: drawn from the line (charged), fed into it
    (discharged), lost converting (charge and discharge), the change of
    what it holds (charged - discharged - loss), and its end price in J.
    Charged and discharged are what went through each path: a commanded
    storage doing both in one step counts both (and both losses)."""
    charged = MJ * case.dt_s * traj.storage_charging_W.sum(axis=1)
    discharged = MJ * case.dt_s * traj.storage_discharging_W.sum(axis=1)
    eta_c, eta_d = case.storages.charge_efficiency, case.storages.discharge_efficiency
    return {
        "storage_charged_MJ": charged,
        "storage_discharged_MJ": discharged,
        "storage_loss_MJ": (1.0 - eta_c) * charged + (1.0 / eta_d - 1.0) * discharged,
        "storage_held_change_MJ": storage_held_change_MJ(case, traj),
        "storage_end_price_MJ": -eta_d * storage_held_change_MJ(case, traj),
    }


def drawn_MJ(case: CaseModel, traj: layout.Trajectory) -> float:
    """Energy the substations' sources deliver [MJ]."""
    current = np.maximum(traj.substation_current_A, 0.0)
    return MJ * case.dt_s * float(np.sum(case.substation_emf_V[:, None] * current))


def inverter_power_W(traj: layout.Trajectory) -> np.ndarray:
    """Power each substation's inverter takes from the line, e |I| where I < 0 (M, K). [W]"""
    return traj.substation_voltage_V * np.maximum(-traj.substation_current_A, 0.0)


def _inverter_MJ(case: CaseModel, traj: layout.Trajectory, share: np.ndarray) -> float:
    """``share`` (M,) of the energy the inverters take from the line [MJ]."""
    return MJ * case.dt_s * float(np.sum(share[:, None] * inverter_power_W(traj)))


def returned_MJ(case: CaseModel, traj: layout.Trajectory) -> float:
    """Energy the inverters return to the grid: their efficiency of what they take [MJ]."""
    return _inverter_MJ(case, traj, case.inverters.efficiency)


def credited_MJ(case: CaseModel, traj: layout.Trajectory) -> float:
    """The returned energy at its credit in J [MJ]."""
    return _inverter_MJ(case, traj, case.inverters.credit * case.inverters.efficiency)


def present_steps(case: CaseModel, train: TrainModel) -> int:
    """Steps the train (section) spends in the circuit, standing or running."""
    first = min(max(case.step_of(train.present_from_s), 0), case.n_steps)
    return min(max(case.step_of(train.present_until_s), first), case.n_steps) - first


def train_energies(case: CaseModel, traj: layout.Trajectory) -> list[dict]:
    """Energy terms per train and section [MJ]."""
    dt = case.dt_s
    rows = []
    for j, train in enumerate(case.trains):
        ds = traj.mean_speed_mps[j] * dt  # distance per step [m]
        electric = traj.electric_brake_force_N[j]
        rows.append({
            "train": train.name,
            "section": train.section,
            "traction_energy_MJ": MJ * np.sum(traj.tractive_force_N[j] * ds) / train.eta_motoring,
            "aux_energy_MJ": MJ * train.aux_power_W * present_steps(case, train) * dt,
            "regen_delivered_MJ": MJ * np.sum(electric * ds) * train.eta_braking,
            "regen_squeezed_MJ": MJ * np.sum((traj.electric_brake_capacity_N[j] - electric) * ds)
            * train.eta_braking,
            "mechanical_brake_MJ": MJ * np.sum((traj.brake_force_N[j] - electric) * ds),
            "traction_work_MJ": MJ * np.sum(traj.tractive_force_N[j] * ds),
            "brake_work_MJ": MJ * np.sum(traj.brake_force_N[j] * ds),
            "resistance_work_MJ": MJ * np.sum(traj.resistance_force_N[j] * ds),
            "grade_work_MJ": MJ * np.sum(traj.grade_force_N[j] * ds),
            "kinetic_energy_change_MJ": MJ * 0.5 * train.mass_eff_kg
            * (traj.speed_mps[j, -1] ** 2 - traj.speed_mps[j, 0] ** 2),
        })
    return rows


def totals(case: CaseModel, traj: layout.Trajectory) -> dict:
    """Network terms and the sum of the train terms [MJ]."""
    dt = case.dt_s
    current = traj.substation_current_A
    drawing = np.maximum(current, 0.0)
    result = {
        "energy_MJ": substation_energy_MJ(case, traj),
        "drawn_MJ": drawn_MJ(case, traj),
        "returned_to_grid_MJ": returned_MJ(case, traj),
        "inverter_loss_MJ": _inverter_MJ(case, traj, 1.0 - case.inverters.efficiency),
        "substation_loss_MJ": MJ * dt * np.sum(case.substation_resistance_ohm[:, None] * drawing ** 2),
        "line_loss_MJ": MJ * dt * np.sum(traj.line_loss_W),
        **{key: float(np.sum(value)) for key, value in storage_energies(case, traj).items()},
    }
    for row in train_energies(case, traj):
        for key, value in row.items():
            if key not in ("train", "section"):
                result[key] = result.get(key, 0.0) + value
    result["flagged_steps"] = int(np.count_nonzero(traj.step_flags))
    return result


def terminal_gaps(case: CaseModel, traj: layout.Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """S - L [m] and v [m/s] of every train at its arrival time, (N,) each."""
    gap = np.empty(len(case.trains))
    speed = np.empty(len(case.trains))
    for j, train in enumerate(case.trains):
        k = case.step_of(train.arrival_s)
        gap[j] = traj.distance_m[j, k] - train.route_length_m
        speed[j] = traj.speed_mps[j, k]
    return gap, speed


def terminal_errors(case: CaseModel, traj: layout.Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """|s - L| [m] and |v| [m/s] of every train at its arrival time, (N,) each."""
    gap, speed = terminal_gaps(case, traj)
    return np.abs(gap), np.abs(speed)


def kinetic_balance_MJ(row: dict) -> float:
    """Traction minus brake, resistance and grade work, minus the kinetic
    energy gained: zero to round-off for the held-force step."""
    return (row["traction_work_MJ"] - row["brake_work_MJ"] - row["resistance_work_MJ"]
            - row["grade_work_MJ"] - row["kinetic_energy_change_MJ"])
