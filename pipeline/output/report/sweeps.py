"""Energy against each swept parameter."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pipeline.output.report.shared import format_value, parameter_columns, save_figure


def grouping_columns(summary: pd.DataFrame, parameter: str, parameters: Sequence[str]) -> list[str]:
    """Other swept columns that vary at a fixed value of ``parameter``.

    A column zipped with ``parameter`` is fixed by it, so it would give one
    point per line; such columns are left out.
    """
    others = [p for p in parameters if p != parameter and p in summary]
    return [c for c in others
            if summary.groupby(parameter, dropna=False)[c].nunique(dropna=False).max() > 1]


def plot_energy_against(summary: pd.DataFrame, parameter: str, *,
                        parameters: Sequence[str] | None = None,
                        path: str | Path | None = None) -> Figure:
    """Optimised and baseline energy against one swept parameter.

    Parameters
    ----------
    summary : DataFrame
        The study's summary table; rows without a finite ``energy_MJ`` [MJ]
        (failed scenarios) are left out.
    parameter : str
        The swept column for the x axis.
    parameters : sequence of str, optional
        All swept columns; by default those named by a dotted path. One line
        is drawn per combination of the others that vary independently of
        ``parameter`` (e.g. ``optimizer.method``).
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        One axes: solid lines for ``energy_MJ``, dashed for
        ``baseline_energy_MJ``, hollow markers where the optimiser did not
        converge.
    """
    if parameter not in summary:
        raise ValueError(f"plot_energy_against: no column {parameter!r} "
                         f"(have {list(summary.columns)})")
    parameters = parameter_columns(summary) if parameters is None else list(parameters)
    groups = grouping_columns(summary, parameter, parameters)
    finite = summary[np.isfinite(summary["energy_MJ"].to_numpy(dtype=float))]
    figure = Figure(figsize=(7.0, 4.5), layout="constrained")
    ax = figure.subplots()
    grouped = finite.groupby(groups, dropna=False, sort=True) if groups else [((), finite)]
    for index, (key, rows) in enumerate(grouped):
        rows = rows.sort_values(parameter)
        color = f"C{index % 10}"
        label = ", ".join(f"{c}={format_value(v)}" for c, v in zip(groups, key)) or "optimised"
        x = rows[parameter]
        ax.plot(x, rows["energy_MJ"], color=color, label=label)
        ax.plot(x, rows["baseline_energy_MJ"], color=color, linestyle="--", linewidth=1.0)
        converged = (rows["status"] == "converged").to_numpy()
        ax.plot(x[converged], rows["energy_MJ"][converged], "o", color=color)
        ax.plot(x[~converged], rows["energy_MJ"][~converged], "o", color=color,
                markerfacecolor="none")
    style_handles = [
        Line2D([], [], color="0.3", label="optimised energy"),
        Line2D([], [], color="0.3", linestyle="--", label="baseline energy"),
        Line2D([], [], color="0.3", marker="o", linestyle="none", markerfacecolor="none",
               label="not converged"),
    ]
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=(handles if groups else []) + style_handles, fontsize="small", loc="best")
    ax.set_xlabel(parameter)
    ax.set_ylabel("energy at the substations [MJ]")
    ax.grid(True, alpha=0.3)
    save_figure(figure, path)
    return figure
