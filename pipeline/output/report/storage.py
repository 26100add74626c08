"""The wayside storages: state of charge over time and the energy each
took in and gave out."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from pipeline.output.report.shared import M_TO_KM, S_TO_MIN, save_figure, scenario_labels


def plot_storage_soc(storages: pd.DataFrame, summary: pd.DataFrame, parameters: Sequence[str], *,
                     path: str | Path | None = None) -> Figure:
    """State of charge of every storage over time, one line per scenario and storage.

    Parameters
    ----------
    storages : DataFrame
        Rows of ``storages.parquet``: ``scenario_id``, ``storage``,
        ``time_s`` [s], ``position_m`` [m], ``soc`` [-].
    summary : DataFrame
        The study's summary, for the scenarios' labels.
    parameters : sequence of str
        Swept columns used for the labels.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        One axes, SOC [-] against time [min].
    """
    labels = dict(zip(summary["scenario_id"], scenario_labels(summary, parameters)))
    figure = Figure(figsize=(9.0, 5.0), layout="constrained")
    ax = figure.subplots()
    rank = {scenario_id: i for i, scenario_id in enumerate(summary["scenario_id"])}
    groups = sorted(storages.groupby(["scenario_id", "storage"], sort=False),
                    key=lambda group: (rank.get(group[0][0], len(rank)), group[0][1]))
    for (scenario_id, index), rows in groups:  # in the summary's order
        rows = rows.sort_values("time_s")
        position_km = float(rows["position_m"].iloc[0]) * M_TO_KM
        ax.plot(rows["time_s"] * S_TO_MIN, rows["soc"], linewidth=1.0,
                label=f"{labels.get(scenario_id, scenario_id)}: storage {index} at {position_km:.2f} km")
    ax.set_xlabel("time [min]")
    ax.set_ylabel("state of charge [-]")
    ax.grid(True, alpha=0.3)
    figure.legend(loc="outside right upper", fontsize="x-small")
    save_figure(figure, path)
    return figure


def storage_energy_table(storages: pd.DataFrame, summary: pd.DataFrame,
                         parameters: Sequence[str]) -> pd.DataFrame:
    """Per scenario (in the summary's order) and storage: its position [m],
    the energy it took in from the line and gave out to it [MJ], and its SOC
    at the start and the lowest and highest it reached [-]."""
    labels = dict(zip(summary["scenario_id"], scenario_labels(summary, parameters)))
    by_storage = storages.sort_values("time_s").groupby(["scenario_id", "storage"], sort=False)
    table = pd.DataFrame({
        "position_m": by_storage["position_m"].first(),
        "energy_in_MJ": by_storage["energy_in_MJ"].sum(),
        "energy_out_MJ": by_storage["energy_out_MJ"].sum(),
        "soc_start": by_storage["soc"].first(),
        "soc_low": by_storage["soc"].min(),
        "soc_high": by_storage["soc"].max(),
    }).reset_index()
    rank = {scenario_id: i for i, scenario_id in enumerate(summary["scenario_id"])}
    table = table.sort_values(["scenario_id", "storage"], key=lambda c: c.map(rank) if c.name == "scenario_id"
                              else c, ignore_index=True)
    table.insert(0, "scenario", table.pop("scenario_id").map(labels))
    return table
