"""The paper's qualitative findings, measured on a study's tables.

Ko & Miyatake (2006, sec. 4) read their optimal run curves as: the first
train brakes while the second accelerates when the phase is right
(t_s = 90 s); braking is moderated at high speed, where full electric
braking would push the line into squeezing; energy rises as t_s moves from
90 to 65 to 40 s. Each function returns the number behind one of these.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

KMH = 1.0 / 3.6


def reference_table(summary: pd.DataFrame, reference: dict) -> pd.DataFrame:
    """Each scenario keyed by the reference parameter beside the published energy."""
    parameter = reference["parameter"]
    published = {float(k): v for k, v in reference["energy_MJ"].items()}
    rows = summary[summary[parameter].astype(float).isin(published)].copy()
    rows["reference_energy_MJ"] = rows[parameter].astype(float).map(published)
    rows["residual_percent"] = 100.0 * (rows["energy_MJ"] / rows["reference_energy_MJ"] - 1.0)
    columns = [parameter, *[c for c in ("method",) if c in rows and c != parameter],
               "status", "energy_MJ", "reference_energy_MJ", "residual_percent", "wall_s"]
    return rows[columns].reset_index(drop=True)


def _train(trains: pd.DataFrame, scenario_id: str, train: str) -> pd.DataFrame:
    return trains[(trains["scenario_id"] == scenario_id) & (trains["train"] == train)].set_index("time_s")


def braking_overlap_s(trains: pd.DataFrame, scenario_id: str, braking: str,
                      accelerating: str) -> tuple[float, float, float]:
    """Seconds during which ``braking`` brakes while moving and
    ``accelerating`` is in its acceleration phase (from its departure until
    it first reaches 95 % of its peak speed), and the length of each."""
    a = _train(trains, scenario_id, braking)
    b = _train(trains, scenario_id, accelerating).reindex(a.index)
    dt = float(np.median(np.diff(a.index.to_numpy())))
    brakes = (a["u"] < 0) & (a["speed_mps"] > 0)
    departure = float(b["departure_s"].iloc[0])
    reached = b.index[(b.index >= departure) & (b["speed_mps"] >= 0.95 * b["speed_mps"].max())]
    end = float(reached[0]) if len(reached) else departure
    accelerates = (b.index >= departure) & (b.index < end)
    return float((brakes & accelerates).sum() * dt), float(brakes.sum() * dt), end - departure


def braking_command(trains: pd.DataFrame, scenario_id: str, train: str, speed_mps: float) -> tuple[float, float]:
    """Mean braking command -u above and below a speed, over braking steps. [-]"""
    a = _train(trains, scenario_id, train)
    braking = (a["u"] < 0) & (a["speed_mps"] > 0)
    fast = braking & (a["speed_mps"] > speed_mps)
    slow = braking & (a["speed_mps"] <= speed_mps)
    mean = lambda mask: float(-a.loc[mask, "u"].mean()) if mask.any() else float("nan")  # noqa: E731
    return mean(fast), mean(slow)


def peak_speed_kmh(trains: pd.DataFrame, scenario_id: str, train: str) -> float:
    return float(_train(trains, scenario_id, train)["speed_mps"].max() / KMH)


def rises_along(table: pd.DataFrame, parameter: str, order: list[float]) -> bool:
    """Energy strictly rises along the given parameter values."""
    energies = [float(table.loc[table[parameter].astype(float) == value, "energy_MJ"].iloc[0])
                for value in order]
    return all(b > a for a, b in zip(energies, energies[1:]))


def findings_lines(summary: pd.DataFrame, trains: pd.DataFrame, reference: dict,
                   resolved: dict) -> list[str]:
    """Markdown bullets with the numbers behind each finding, per method."""
    parameter = reference["parameter"]
    order = sorted((float(k) for k in reference["energy_MJ"]), reverse=True)
    methods = summary["method"].unique() if "method" in summary else [None]
    lines = []
    for method in methods:
        rows = summary if method is None else summary[summary["method"] == method]
        label = f"`{method}`: " if method else ""
        usable = rows.dropna(subset=["energy_MJ"])
        if set(order) <= set(usable[parameter].astype(float)):
            energies = ", ".join(f"{usable.loc[usable[parameter].astype(float) == v, 'energy_MJ'].iloc[0]:.1f}"
                                 for v in order)
            verdict = "rises" if rises_along(usable, parameter, order) else "does NOT rise"
            lines.append(f"- {label}energy {verdict} as {parameter} goes "
                         f"{' -> '.join(f'{v:g}' for v in order)}: {energies} MJ")
        for _, row in usable[usable[parameter].astype(float).isin(order)].iterrows():
            sid = row["scenario_id"]
            first, second = resolved[sid]["trains"][0], resolved[sid]["trains"][1]
            corner = first["electric_brake"].get("constant_force_until_kmh", np.nan) * KMH
            overlap, braking, accelerating = braking_overlap_s(trains, sid, first["name"], second["name"])
            fast, slow = braking_command(trains, sid, first["name"], corner)
            lines.append(
                f"- {label}{parameter} = {row[parameter]:g}: {first['name']} brakes for {braking:.0f} s, "
                f"{overlap:.0f} s of it during {second['name']}'s {accelerating:.0f} s acceleration "
                f"phase; its mean braking "
                f"command is {fast:.2f} above the electric-brake corner ({corner / KMH:.0f} km/h) and "
                f"{slow:.2f} below; peak speed {peak_speed_kmh(trains, sid, first['name']):.1f} km/h")
    return lines
