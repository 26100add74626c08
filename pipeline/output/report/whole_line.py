"""The whole line of one scenario (the best): the train graph, the
substations' power, the energy by train and section, and the report's
section on it."""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import CenteredNorm, LinearSegmentedColormap
from matplotlib.figure import Figure

from pipeline.output import tables
from pipeline.output.report.shared import (
    J_TO_MJ,
    M_TO_KM,
    MAX_TICK_LABELS,
    S_TO_MIN,
    TIME_TOLERANCE_S,
    W_TO_MW,
    best_scenario,
    describe_parameters,
    markdown_table,
    save_figure,
    time_step_s,
)

# Diverging about 0 W: regenerating (< 0) blue, motoring (> 0) red; grey at 0 rather than
# RdBu's white, so coasting and dwelling stay visible on a white background.
POWER_CMAP = LinearSegmentedColormap.from_list(
    "power", ["#053061", "#4393c3", "#b4b4b4", "#d6604d", "#67001f"])
# The per-train energy table's terms, summed over each train's sections [MJ].
TRAIN_ENERGY_COLUMNS = ("traction_energy_MJ", "aux_energy_MJ", "regen_delivered_MJ", "regen_squeezed_MJ")


def running_rows(trains: pd.DataFrame) -> pd.DataFrame:
    """Each train's rows from its first departure to its last arrival, dwells
    included, in time order.

    Parameters
    ----------
    trains : DataFrame
        Rows with ``train``, ``time_s`` [s], ``departure_s`` [s] and
        ``run_time_s`` [s] (those of each step's section).

    Returns
    -------
    DataFrame
        The rows kept, sorted by train (in order of appearance) and time.
    """
    names = trains["train"]
    first = trains["departure_s"].groupby(names, sort=False).transform("min")
    last = (trains["departure_s"] + trains["run_time_s"]).groupby(names, sort=False).transform("max")
    time = trains["time_s"]
    kept = trains[(time >= first - TIME_TOLERANCE_S) & (time <= last + TIME_TOLERANCE_S)]
    order = {name: i for i, name in enumerate(pd.unique(names))}
    return kept.assign(_order=kept["train"].map(order)).sort_values(["_order", "time_s"], kind="stable") \
        .drop(columns="_order")


def power_norm(power_MW: np.ndarray) -> CenteredNorm:
    """A colour scale centred at 0 MW, symmetric about the largest |power|."""
    finite = np.abs(power_MW[np.isfinite(power_MW)])
    halfrange = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    return CenteredNorm(vcenter=0.0, halfrange=halfrange)


def timetable_table(sections: pd.DataFrame) -> pd.DataFrame:
    """Per train and section: where it runs from and to [km], its departure
    as the timetable gives it and as run, the shift between them, its
    arrival as timetabled and as run, and its dwell after it [s]."""
    departure = sections["departure_s"].to_numpy(dtype=float)
    timetabled = sections["timetabled_departure_s"].to_numpy(dtype=float)
    return pd.DataFrame({
        "train": sections["train"].to_numpy(), "section": sections["section"].to_numpy(),
        "from_km": sections["origin_m"].to_numpy(dtype=float) * M_TO_KM,
        "to_km": sections["destination_m"].to_numpy(dtype=float) * M_TO_KM,
        "timetabled_departure_s": timetabled,
        "departure_s": departure,
        "shift_s": departure - timetabled,
        "timetabled_arrival_s": timetabled + timetabled_run_times_s(sections),
        "arrival_s": departure + sections["run_time_s"].to_numpy(dtype=float),
        "dwell_s": sections["dwell_s"].to_numpy(dtype=float),
    })


def timetabled_run_times_s(sections: pd.DataFrame) -> np.ndarray:
    """Each section's running time as the timetable gives it; as run for a
    study written before sections.parquet had them. [s]"""
    column = "timetabled_run_time_s" if "timetabled_run_time_s" in sections else "run_time_s"
    return sections[column].to_numpy(dtype=float)


def moved_sections(sections: pd.DataFrame) -> pd.DataFrame:
    """The sections run at another departure or arrival than the
    timetable's (a search moved a departure, a dwell or a running time);
    none for a study written before sections.parquet had the timetable's
    departures."""
    if "timetabled_departure_s" not in sections:
        return sections.iloc[:0]
    timetabled = sections["timetabled_departure_s"].to_numpy(dtype=float)
    departure = sections["departure_s"].to_numpy(dtype=float)
    arrival = departure + sections["run_time_s"].to_numpy(dtype=float)
    moved = (np.abs(departure - timetabled) > TIME_TOLERANCE_S) | (
        np.abs(arrival - timetabled - timetabled_run_times_s(sections)) > TIME_TOLERANCE_S)
    return sections[moved]


def plot_train_graph(trains: pd.DataFrame, substations: pd.DataFrame | None = None, *,
                     sections: pd.DataFrame | None = None, title: str = "",
                     path: str | Path | None = None) -> Figure:
    """Time-distance diagram of every train, coloured by its electric power.

    Parameters
    ----------
    trains : DataFrame
        One scenario's rows of ``trains.parquet``: ``train``, ``time_s`` [s],
        ``position_m`` [m], ``power_W`` [W] (> 0 motoring, < 0 regenerating),
        ``departure_s`` [s], ``run_time_s`` [s]. Each train is drawn from its
        first departure to its last arrival.
    substations : DataFrame, optional
        Rows of ``substations.parquet`` with ``substation`` and
        ``position_m`` [m]; each substation is marked by a thin horizontal line.
    sections : DataFrame, optional
        Rows of ``sections.parquet``; each section run at another departure
        than the timetable's is drawn where the timetable has it too, dotted,
        from its timetabled departure to that plus its running time.
    title : str
        Figure title.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        One axes (time [min] against position [km]) holding one
        ``LineCollection`` per train, each segment a step coloured by its
        power, and a colorbar [MW].
    """
    if "scenario_id" in trains and trains["scenario_id"].nunique() > 1:
        raise ValueError("plot_train_graph: expected one scenario's rows, got scenarios "
                         f"{sorted(trains['scenario_id'].unique())}")
    rows = running_rows(trains)
    norm = power_norm(rows["power_W"].to_numpy(dtype=float) * W_TO_MW)
    figure = Figure(figsize=(9.0, 6.0), layout="constrained")
    ax = figure.subplots()
    if substations is not None:
        for position_m in substations.drop_duplicates("substation")["position_m"]:
            ax.axhline(position_m * M_TO_KM, color="0.6", linewidth=0.6, zorder=0)
    for name, train in rows.groupby("train", sort=False):
        points = np.column_stack([train["time_s"].to_numpy(dtype=float) * S_TO_MIN,
                                  train["position_m"].to_numpy(dtype=float) * M_TO_KM])
        # Segment i runs from step i to step i+1 and carries step i's power.
        lines = LineCollection(np.stack([points[:-1], points[1:]], axis=1), cmap=POWER_CMAP, norm=norm,
                               linewidth=1.5, label=str(name))
        lines.set_array(train["power_W"].to_numpy(dtype=float)[:-1] * W_TO_MW)
        ax.add_collection(lines)
        # Upright, left of the departure, so names a headway apart do not overlap.
        rising = points[-1, 1] >= points[0, 1]
        ax.text(*points[0], str(name), fontsize="x-small", rotation=90, ha="right",
                va="bottom" if rising else "top", clip_on=True)
    moved = moved_sections(sections) if sections is not None else None
    if moved is not None and not moved.empty:
        departure = moved["timetabled_departure_s"].to_numpy(dtype=float)
        times = np.column_stack([departure, departure + timetabled_run_times_s(moved)]) * S_TO_MIN
        places = moved[["origin_m", "destination_m"]].to_numpy(dtype=float) * M_TO_KM
        timetabled = [ax.plot(time, place, linestyle=":", color="0.3", linewidth=1.0, label="as timetabled")[0]
                      for time, place in zip(times, places)]
        ax.legend(handles=timetabled[:1], loc="upper right", fontsize="small")
    ax.autoscale_view()
    figure.colorbar(ScalarMappable(norm=norm, cmap=POWER_CMAP), ax=ax,
                    label="power [MW] (> 0 motoring, < 0 regenerating)")
    ax.set_xlabel("time [min]")
    ax.set_ylabel("position [km]")
    ax.grid(True, alpha=0.3)
    if title:
        figure.suptitle(title)
    save_figure(figure, path)
    return figure


def plot_substation_power(substations: pd.DataFrame, *, title: str = "",
                          path: str | Path | None = None) -> Figure:
    """Power each substation draws from its source over time.

    Parameters
    ----------
    substations : DataFrame
        One scenario's rows of ``substations.parquet``: ``substation``,
        ``time_s`` [s], ``position_m`` [m], ``power_W`` [W] (E I).
    title : str
        Figure title.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        One axes with one line [MW] per substation, labelled by its index
        and position.
    """
    figure = Figure(figsize=(9.0, 4.5), layout="constrained")
    ax = figure.subplots()
    for index, rows in substations.groupby("substation", sort=True):
        rows = rows.sort_values("time_s")
        position_km = float(rows["position_m"].iloc[0]) * M_TO_KM
        ax.plot(rows["time_s"] * S_TO_MIN, rows["power_W"] * W_TO_MW, linewidth=1.0,
                label=f"{index} at {position_km:.2f} km")
    ax.set_xlabel("time [min]")
    ax.set_ylabel("power drawn E·I [MW]")
    ax.grid(True, alpha=0.3)
    ax.legend(title="substation", fontsize="small", loc="best")
    if title:
        figure.suptitle(title)
    save_figure(figure, path)
    return figure


def stacked_energy_bars(ax: Axes, energies: pd.DataFrame, labels: Sequence[str]) -> None:
    """Traction and auxiliary energy stacked up, delivered regeneration down, one bar per row."""
    positions = np.arange(len(energies))
    traction = energies["traction_energy_MJ"].to_numpy(dtype=float)
    ax.bar(positions, traction, width=0.8, color="C3", label="traction")
    ax.bar(positions, energies["aux_energy_MJ"].to_numpy(dtype=float), bottom=traction, width=0.8,
           color="C1", label="auxiliary")
    ax.bar(positions, -energies["regen_delivered_MJ"].to_numpy(dtype=float), width=0.8, color="C0",
           label="regeneration delivered")
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    step = max(1, math.ceil(len(labels) / MAX_TICK_LABELS))
    ax.set_xticks(positions[::step], list(labels)[::step], rotation=90, fontsize="small")
    ax.set_xlim(-0.6, len(energies) - 0.4)
    ax.set_ylabel("energy [MJ]")
    ax.grid(True, axis="y", alpha=0.3)


def plot_energy_by_train_and_section(sections: pd.DataFrame, *, title: str = "",
                                     path: str | Path | None = None) -> Figure:
    """Each train's energy, and each section's summed over the trains.

    Parameters
    ----------
    sections : DataFrame
        One scenario's rows of ``sections.parquet``: ``train``, ``section``,
        ``traction_energy_MJ``, ``aux_energy_MJ``, ``regen_delivered_MJ`` [MJ].
    title : str
        Figure title.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        Two axes: one bar per train (in order of appearance), one per
        section index; traction and auxiliary energy up, regeneration
        delivered to the line down.
    """
    columns = ["traction_energy_MJ", "aux_energy_MJ", "regen_delivered_MJ"]
    by_train = sections.groupby("train", sort=False)[columns].sum()
    by_section = sections.groupby("section", sort=True)[columns].sum()
    figure = Figure(figsize=(min(max(7.0, 3.0 + 0.25 * len(by_train)), 24.0), 7.5), layout="constrained")
    train_ax, section_ax = figure.subplots(2, 1)
    stacked_energy_bars(train_ax, by_train, [str(name) for name in by_train.index])
    train_ax.set_xlabel("train (all its sections)")
    stacked_energy_bars(section_ax, by_section, [str(index) for index in by_section.index])
    section_ax.set_xlabel("section of the route (all trains)")
    train_ax.legend(fontsize="small", loc="best")
    if title:
        figure.suptitle(title)
    save_figure(figure, path)
    return figure


class WholeLine(NamedTuple):
    """The scenario the whole-line section shows and its rows of each per-step table."""
    scenario: pd.Series  # its summary row
    trains: pd.DataFrame
    substations: pd.DataFrame  # empty where the table has no power_W (written before it had)
    sections: pd.DataFrame


def whole_line_scenario(summary: pd.DataFrame) -> pd.Series | None:
    """The summary row of the scenario the whole-line section shows: the best
    converged one, else the lowest-energy one with a finite energy, else None."""
    best = best_scenario(summary)
    if best is not None:
        return best
    finite = summary[np.isfinite(summary["energy_MJ"].to_numpy(dtype=float))]
    return None if finite.empty else finite.loc[finite["energy_MJ"].idxmin()]


def whole_line_rows(summary: pd.DataFrame, trains: pd.DataFrame, substations: pd.DataFrame,
                    sections: pd.DataFrame) -> WholeLine | None:
    """The whole-line section's scenario and rows; None when no scenario has
    a finite energy or it has no rows in ``sections`` (a study written
    before sections.parquet existed)."""
    scenario = whole_line_scenario(summary)
    if scenario is None:
        return None
    scenario_id = scenario["scenario_id"]
    rows = [table[table["scenario_id"] == scenario_id] for table in (trains, substations, sections)]
    if rows[2].empty:
        return None
    if "power_W" not in rows[1]:
        rows[1] = tables.SUBSTATIONS.frame([])
    return WholeLine(scenario, *rows)


def train_energy_table(sections: pd.DataFrame) -> pd.DataFrame:
    """Per train (in order of appearance): its number of sections and its
    energy terms [MJ] summed over them."""
    by_train = sections.groupby("train", sort=False)
    table = by_train[list(TRAIN_ENERGY_COLUMNS)].sum()
    table.insert(0, "sections", by_train.size())
    return table.reset_index()


def substation_energy_table(substations: pd.DataFrame) -> pd.DataFrame:
    """Per substation: its position [m], the energy drawn from its source,
    sum(power_W) * dt [MJ] (each power held over its step), and its peak power [MW]."""
    dt_s = time_step_s(substations["time_s"])
    by_substation = substations.groupby("substation", sort=True)
    return pd.DataFrame({
        "position_m": by_substation["position_m"].first(),
        "energy_drawn_MJ": by_substation["power_W"].sum() * dt_s * J_TO_MJ,
        "peak_power_MW": by_substation["power_W"].max() * W_TO_MW,
    }).reset_index()


def write_whole_line_figures(figures_dir: Path, line: WholeLine, title: str) -> list[Path]:
    """The whole-line figures of one scenario: train graph, substation power
    (each where its table has rows) and energy by train and section."""
    written = []
    substations = None if line.substations.empty else line.substations
    if not line.trains.empty:
        path = figures_dir / "whole_line_train_graph.png"
        plot_train_graph(line.trains, substations, sections=line.sections, title=title, path=path)
        written.append(path)
    if substations is not None:
        path = figures_dir / "whole_line_substation_power.png"
        plot_substation_power(substations, title=title, path=path)
        written.append(path)
    path = figures_dir / "whole_line_energy_by_train_and_section.png"
    plot_energy_by_train_and_section(line.sections, title=title, path=path)
    written.append(path)
    return written


def whole_line_lines(line: WholeLine, parameters: Sequence[str], figures: Sequence[str]) -> list[str]:
    """The report's whole-line section; ``figures`` are the embedded figures' markdown."""
    scenario = line.scenario
    described = describe_parameters(scenario, parameters)
    which = ("the lowest-energy converged one" if scenario["status"] == "converged"
             else f"the lowest-energy one ({scenario['status']}; none converged)")
    counts = (f"{line.sections['train'].nunique()} trains, {len(line.sections)} sections, "
              f"{line.substations['substation'].nunique()} substations")
    lines = ["## Whole line (best scenario)", "",
             f"Scenario `{scenario['scenario_id']}`" + (f" ({described})" if described else "")
             + f", {which}: {counts}.", "",
             *(f + "\n" for f in figures),
             "Energy per train, summed over its sections [MJ]:", "",
             markdown_table(train_energy_table(line.sections)), ""]
    moved = moved_sections(line.sections)
    if not moved.empty:
        lines += [f"The timetable as run: {moved['train'].nunique()} train(s) depart or arrive at other times "
                  "than the study's timetable gives (free departures, dwells or running times; dotted in the "
                  "train graph). Times [s], places [km]:", "", markdown_table(timetable_table(line.sections)), ""]
    if not line.substations.empty:
        table = substation_energy_table(line.substations)
        lines += ["Energy drawn at each substation's source, sum(power_W) · dt [MJ], and its peak power [MW]:",
                  "", markdown_table(table), "",
                  f"Drawn in all: {table['energy_drawn_MJ'].sum():.3f} MJ "
                  f"(energy_MJ of the summary: {scenario['energy_MJ']:.3f} MJ).", ""]
    return lines
