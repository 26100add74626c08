"""The methods set against each other where the method is swept: the gap
to each case's best run, where their controls differ, and Ko & Miyatake
(2006), Figure 3, as the paper draws it; and Algorithm III's stopping rule
(g) against its outer iterations, wherever it ran."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from pipeline.output.report.run_curves import RUN_CURVE_PANELS, drawn_voltage, normalised_time
from pipeline.output.report.shared import MPS_TO_KMH, TAU_TOLERANCE, format_value, save_figure, time_step_s


def method_groups(summary: pd.DataFrame, parameters: Sequence[str]) -> list[tuple[tuple, pd.DataFrame]]:
    """The summary's rows by the swept values other than the method, where
    the method is swept: each group holds the methods run on one case (only
    cases run by two methods or more: a smoke run may hold one each)."""
    if "method" not in parameters or summary["method"].nunique() < 2:
        return []
    others = [p for p in parameters if p != "method"]
    groups = [((), summary)] if not others else [
        ((key,) if not isinstance(key, tuple) else key, rows)
        for key, rows in summary.groupby(others, sort=False, dropna=False)]
    return [(key, rows) for key, rows in groups if rows["method"].nunique() > 1]


def best_run(group: pd.DataFrame) -> pd.Series:
    """The lowest-energy converged row of a case's runs, or the lowest of all if none converged."""
    converged = group[group["status"] == "converged"]
    return (converged if len(converged) else group).sort_values("energy_MJ").iloc[0]


def method_gap_table(summary: pd.DataFrame, parameters: Sequence[str]) -> pd.DataFrame:
    """Per case and method: energy, the gap to the case's lowest energy among
    converged runs (or among all if none converged), status and wall time."""
    rows = []
    others = [p for p in parameters if p != "method"]
    for key, group in method_groups(summary, parameters):
        best = best_run(group)["energy_MJ"]
        for _, row in group.iterrows():
            rows.append({**dict(zip(others, key)), "method": row["method"], "energy_MJ": row["energy_MJ"],
                         "gap_to_best_percent": 100.0 * (row["energy_MJ"] / best - 1.0),
                         "status": row["status"], "iterations": row["iterations"], "wall_s": row["wall_s"]})
    return pd.DataFrame(rows)


def plot_control_difference(summary: pd.DataFrame, trains: pd.DataFrame, parameters: Sequence[str], *,
                            path: str | Path | None = None) -> Figure | None:
    """Where the methods' run curves differ: each method's control u minus
    that of the case's best converged run, per train, against normalised
    time; one column per case. None when the method is not swept.

    Parameters
    ----------
    summary, trains : DataFrame
        The study's summary and trains tables.
    parameters : sequence of str
        The swept columns, ``method`` among them.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure or None
    """
    groups = method_groups(summary, parameters)
    if not groups:
        return None
    names = list(pd.unique(trains["train"]))
    figure = Figure(figsize=(4.0 * len(groups) + 1.5, 2.6 * len(names) + 0.8), layout="constrained")
    axes = figure.subplots(len(names), len(groups), sharex=True, sharey=True, squeeze=False)
    tau = normalised_time(trains)
    running = trains[(tau >= -TAU_TOLERANCE) & (tau <= 1 + TAU_TOLERANCE)].assign(tau=tau)
    for column, (key, group) in enumerate(groups):
        best = best_run(group)
        reference = running[running["scenario_id"] == best["scenario_id"]]
        for row, name in enumerate(names):
            ax = axes[row][column]
            base = reference[reference["train"] == name].sort_values("time_s")
            for _, other in group.iterrows():
                if other["scenario_id"] == best["scenario_id"]:
                    continue
                rows = running[(running["scenario_id"] == other["scenario_id"]) & (running["train"] == name)]
                rows = rows.sort_values("time_s")
                if len(rows) != len(base):
                    continue  # a failed run has no curves
                ax.plot(base["tau"], rows["u"].to_numpy() - base["u"].to_numpy(), linewidth=1.0,
                        label=f"{other['method']} - {best['method']}")
            ax.axhline(0.0, color="0.5", linewidth=0.8)
            ax.grid(True, alpha=0.3)
            if column == 0:
                ax.set_ylabel(f"{name}: Δu [-]")
            if row == 0:
                ax.set_title(", ".join(f"{p} = {format_value(v)}" for p, v in
                                       zip([p for p in parameters if p != "method"], key)) or "all",
                             fontsize="small")
        axes[-1][column].set_xlabel("τ [-]")
    axes[0][0].legend(fontsize="small", loc="best")
    save_figure(figure, path)
    return figure


def squeezing_band_V(resolved: dict, scenario_id: str) -> tuple[float, float] | None:
    """The first train's squeezing band in a scenario's resolved config [V], if recorded."""
    trains = resolved.get(scenario_id, {}).get("trains") or [{}]
    start, end = trains[0].get("squeeze_start_V"), trains[0].get("squeeze_end_V")
    return (float(start), float(end)) if start is not None and end is not None else None


def plot_paper_figure(summary: pd.DataFrame, trains: pd.DataFrame, parameters: Sequence[str],
                      resolved: dict | None = None, *, path: str | Path | None = None) -> Figure | None:
    """Ko & Miyatake (2006), Figure 3, as the paper draws it: one column per
    case, both trains on one axis of tau = t / T (T the whole horizon, so one
    train's braking and the other's acceleration line up as they happen),
    speed, control u and pantograph voltage, the squeezing band shaded; the
    case's best converged run solid, Algorithm III dashed. None when the
    method is not swept.

    A train's voltage is drawn while it runs (:func:`drawn_voltage`): not
    before its departure or after its arrival, where the tables hold the
    line's voltage at its position or, out of the circuit, the no-load
    voltage; nor where it coasts on an idle line, where the voltage sits at
    either the highest EMF or the squeeze end as a vanishing u changes sign.
    A lone regenerating train whose braking is all squeezed holds its line
    at the squeeze end, and is drawn there.

    Parameters
    ----------
    summary, trains : DataFrame
        The study's summary and trains tables.
    parameters : sequence of str
        The swept columns, ``method`` among them.
    resolved : dict, optional
        Scenario id -> resolved config (the tables' metadata), for the band.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure or None
    """
    groups = method_groups(summary, parameters)
    if not groups:
        return None
    figure = Figure(figsize=(4.2 * len(groups) + 1.2, 8.0), layout="constrained")
    axes = figure.subplots(3, len(groups), sharex=True, sharey="row", squeeze=False)
    names = list(pd.unique(trains["train"]))
    others = [p for p in parameters if p != "method"]
    for column, (key, group) in enumerate(groups):
        best = best_run(group)
        drawn = [(best, "-")] + [(row, "--") for _, row in group.iterrows() if row["method"] == "algorithm3"
                                 and row["scenario_id"] != best["scenario_id"]]
        for run, style in drawn:
            rows = trains[trains["scenario_id"] == run["scenario_id"]]
            horizon = rows["time_s"].max() + time_step_s(rows["time_s"])
            rows = rows.assign(drawn_voltage_V=drawn_voltage(rows))
            for index, name in enumerate(names):
                own = rows[rows["train"] == name].sort_values("time_s")
                tau = own["time_s"] / horizon
                for ax, values in zip(axes[:, column],
                                      (own["speed_mps"] * MPS_TO_KMH, own["u"], own["drawn_voltage_V"])):
                    ax.plot(tau, values, style, color=f"C{index}", linewidth=1.1,
                            label=f"{name}, {run['method']}")
        band = squeezing_band_V(resolved or {}, best["scenario_id"])
        if band is not None:
            axes[2, column].axhspan(*band, color="0.85", label="squeezing band")
        axes[0, column].set_title(", ".join(f"{p} = {format_value(v)}" for p, v in zip(others, key)) or "all",
                                  fontsize="small")
        axes[2, column].set_xlabel("τ = t / T [-]")
        axes[1, column].set_ylim(-1.1, 1.1)
    for ax, label in zip(axes[:, 0], ("speed [km/h]", "control u [-]", RUN_CURVE_PANELS[2][1])):
        ax.set_ylabel(label)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    axes[2, -1].legend(fontsize="x-small", loc="best")
    save_figure(figure, path)
    return figure


def plot_stopping_rule(iterations: pd.DataFrame, summary: pd.DataFrame, parameters: Sequence[str], *,
                       path: str | Path | None = None) -> Figure | None:
    """Algorithm III's step (g) made visible: the largest voltage change
    between outer iterations [V] (log scale) and J' [MJ] against the outer
    iteration, a line per scenario. None without Algorithm III rows.

    Parameters
    ----------
    iterations, summary : DataFrame
        The study's iterations and summary tables.
    parameters : sequence of str
        The swept columns, for the legend.
    path : str or Path, optional
        Where to save the figure.
    """
    if iterations.empty:
        return None
    others = [p for p in parameters if p != "method"]
    described = summary.set_index("scenario_id")
    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    voltage_axis, objective_axis = fig.subplots(1, 2)
    for scenario_id, rows in iterations.groupby("scenario_id", sort=False):
        label = ", ".join(f"{p} = {format_value(described.loc[scenario_id, p])}" for p in others) or str(scenario_id)
        voltage_axis.semilogy(rows["iteration"], rows["max_voltage_change_V"].clip(lower=1e-6), lw=0.8,
                              label=label)
        objective_axis.plot(rows["iteration"], rows["objective_MJ"], lw=0.8, label=label)
    voltage_axis.set(xlabel="outer iteration", ylabel="largest voltage change [V]",
                     title="Algorithm III, step (g): the voltages")
    # The first iterations' J' can be many times the rest (the penalty far off target).
    low, high = iterations["objective_MJ"].min(), iterations["objective_MJ"].quantile(0.98)
    objective_axis.set(xlabel="outer iteration", ylabel="J' [MJ]", title="and J'",
                       ylim=(low - 0.02 * (high - low), high + 0.02 * (high - low)))
    voltage_axis.legend(fontsize="small")
    if path is not None:
        save_figure(fig, path)
    return fig
