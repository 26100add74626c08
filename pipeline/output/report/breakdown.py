"""Where each scenario's energy goes: its sources against its sinks, and
where its regeneration went."""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from pipeline.output.report.shared import MAX_TICK_LABELS, _column, parameter_columns, save_figure, scenario_labels

# Sources against sinks differing by more than this get the difference printed [MJ].
BALANCE_TOLERANCE_MJ = 1e-3
# Pairs of bars labelled with their total [MJ] up to this many scenarios; beyond, the labels overlap.
MAX_TOTAL_LABELS = 12
# Regeneration is on both sides of the flow (made from traction work, fed back
# to the line), so both of its segments take this colour.
REGENERATION_COLOR = "#55a868"
# The flow's terms, bottom to top: legend label -> colour (energy_flows gives the heights).
SOURCE_COLORS = {
    "drawn from the substations": "#4c72b0",
    "discharged by the storages": "#64b5cd",
    "potential energy released (downhill)": "#8c8c8c",
    "kinetic energy released": "#b8b8b8",
    "regeneration delivered to the line": REGENERATION_COLOR,
}
SINK_COLORS = {
    "substation loss": "#c44e52",
    "line loss": "#dd8452",
    "inverter loss": "#937860",
    "returned to the grid (inverters)": "#da8bc3",
    "charged into the storages": "#64b5cd",
    "auxiliary": "#ccb974",
    "motor losses": "#f2c14e",
    "traction work → running resistance": "#8172b3",
    "traction work → potential energy (uphill)": "#8c8c8c",
    "traction work → kinetic energy gained": "#b8b8b8",
    "traction work → mechanical brake": "#6b4c3b",
    "traction work → electric brake's conversion loss": "#a5d6a7",
    "traction work → regenerated into the line": REGENERATION_COLOR,
}
# Drawn hatched over the mechanical brake's segment: the part of it the
# electric brake would have regenerated, had squeezing not cut it.
SQUEEZED_LABEL = "of which squeezed regeneration (hatched)"
# Where the regenerated energy went, bottom to top: the electric brake's
# output split into what reached the line and what squeezing cut. Storages
# charge only above their charge_above_V, above every EMF (pipeline.config),
# so what they draw is regeneration.
REGENERATION_TERMS = (
    ("to_trains_and_line_MJ", "to other trains and line losses"),
    ("storage_charged_MJ", "stored (storages charged)"),
    ("returned_to_grid_MJ", "returned to the grid (inverters)"),
    ("inverter_loss_MJ", "inverter loss"),
    ("regen_squeezed_MJ", "squeezed"),
)


def _positive(values: np.ndarray) -> np.ndarray:
    return np.maximum(values, 0.0)


def energy_flows(summary: pd.DataFrame) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Each scenario's energy as sources and sinks [MJ], bottom to top,
    labelled as in ``SOURCE_COLORS`` and ``SINK_COLORS``.

    Two balances of pipeline.model.energy make the sides equal. The circuit's: what
    enters the line (drawn_MJ, storage_discharged_MJ, regen_delivered_MJ)
    leaves it (substation_loss_MJ, line_loss_MJ, inverter_loss_MJ,
    returned_to_grid_MJ, storage_charged_MJ, aux_energy_MJ and
    traction_energy_MJ at the pantographs), to the circuit solve's
    tolerance. The trains': traction_work_MJ (traction_energy_MJ less the
    motor losses) goes into brake_work_MJ, resistance_work_MJ, grade_work_MJ
    and kinetic_energy_change_MJ, to round-off (kinetic_balance_MJ); the
    brake work is mechanical_brake_MJ, the regeneration delivered and the
    electric brake's conversion loss (the rest). A net release of potential
    or kinetic energy (a change < 0) is a source. The regeneration is on
    both sides: made from traction work, it re-enters the line.

    Parameters
    ----------
    summary : DataFrame
        The study's summary table; NaN (failed rows) and absent columns count as 0.

    Returns
    -------
    sources, sinks : dict of str to ndarray
        Label -> one value per row [MJ].
    """
    def column(name: str) -> np.ndarray:
        return _column(summary, name)

    grade, kinetic = column("grade_work_MJ"), column("kinetic_energy_change_MJ")
    regenerated = column("regen_delivered_MJ")
    sources = dict(zip(SOURCE_COLORS, (
        column("drawn_MJ"), column("storage_discharged_MJ"), _positive(-grade), _positive(-kinetic),
        regenerated)))
    sinks = dict(zip(SINK_COLORS, (
        column("substation_loss_MJ"), column("line_loss_MJ"), column("inverter_loss_MJ"),
        column("returned_to_grid_MJ"), column("storage_charged_MJ"), column("aux_energy_MJ"),
        column("traction_energy_MJ") - column("traction_work_MJ"), column("resistance_work_MJ"),
        _positive(grade), _positive(kinetic), column("mechanical_brake_MJ"),
        column("brake_work_MJ") - column("mechanical_brake_MJ") - regenerated, regenerated)))
    return sources, sinks


def flow_mismatch_MJ(summary: pd.DataFrame) -> np.ndarray:
    """Sources less sinks of each row's energy flow [MJ]: zero up to the
    circuit solve's tolerance."""
    sources, sinks = energy_flows(summary)
    return sum(sources.values()) - sum(sinks.values())


def regeneration_terms(summary: pd.DataFrame) -> dict[str, np.ndarray]:
    """Where the regeneration went [MJ]: what the inverters took (returned
    plus their loss) and what the storages drew came from the line, the rest
    of what reached the line fed other trains or its losses."""
    taken = (_column(summary, "returned_to_grid_MJ") + _column(summary, "inverter_loss_MJ")
             + _column(summary, "storage_charged_MJ"))
    delivered = _column(summary, "regen_delivered_MJ")
    return {label: (delivered - taken if column == "to_trains_and_line_MJ" else _column(summary, column))
            for column, label in REGENERATION_TERMS}


def plot_scenario_bars(summary: pd.DataFrame, terms: dict[str, np.ndarray], *, ylabel: str,
                       parameters: Sequence[str] | None = None, marks: dict[str, np.ndarray] | None = None,
                       path: str | Path | None = None) -> Figure:
    """One stacked bar per scenario of ``terms`` (label -> heights), with
    ``marks`` (label -> values) as black diamonds; failed rows get empty bars
    and their status in the tick label.

    Parameters
    ----------
    summary : DataFrame
        The study's summary table.
    terms : dict of str to ndarray
        Bar segments, bottom to top [MJ].
    ylabel : str
    parameters : sequence of str, optional
        Swept columns used for the tick labels; by default those named by a
        dotted path; without any, the scenario ids.
    marks : dict of str to ndarray, optional
        Values drawn as markers on each bar [MJ].
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        One axes with one bar per scenario.
    """
    parameters = parameter_columns(summary) if parameters is None else list(parameters)
    count = len(summary)
    positions = np.arange(count)
    # Wide enough for a bar per scenario, capped so 150 scenarios stay on one page.
    figure = Figure(figsize=(min(max(7.0, 3.0 + 0.13 * count), 24.0), 6.0), layout="constrained")
    ax = figure.subplots()
    bottom = np.zeros(count)
    for index, (label, heights) in enumerate(terms.items()):
        ax.bar(positions, heights, bottom=bottom, width=0.8, color=f"C{index}", label=label)
        bottom += heights
    for label, values in (marks or {}).items():
        ax.plot(positions, values, "D", color="black", markersize=4, linestyle="none", label=label)
    tallest = max([float(np.max(bottom, initial=0.0)),
                   *(float(np.nanmax(v, initial=0.0)) for v in (marks or {}).values())])
    # Explicit: zero-height segments on top of a stack are sticky edges that
    # would stop autoscaling's margin, so the tallest bar would touch the top.
    ax.set_ylim(min(0.0, float(np.min(bottom, initial=0.0))) * 1.05, (tallest if tallest > 0 else 1.0) * 1.05)
    labels = [label if status == "converged" else f"{label} [{status}]"
              for label, status in zip(scenario_labels(summary, parameters), summary["status"])]
    step = max(1, math.ceil(count / MAX_TICK_LABELS))
    ax.set_xticks(positions[::step], labels[::step], rotation=90, fontsize="small")
    ax.set_xlim(-0.6, count - 0.4)
    ax.set_xlabel(", ".join(parameters) if parameters else "scenario")
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.3)
    handles, names = ax.get_legend_handles_labels()
    # Reversed, so the legend reads top to bottom like the stack.
    figure.legend(handles[::-1], names[::-1], loc="outside right upper", fontsize="small")
    save_figure(figure, path)
    return figure


def _stack(ax: Axes, positions: np.ndarray, terms: dict[str, np.ndarray], colors: dict[str, str],
           width: float) -> dict[str, np.ndarray]:
    """Stacked bars of the terms that are not zero everywhere, in the legend
    where they show (above ``BALANCE_TOLERANCE_MJ`` somewhere); each term's
    bottoms, and the stack's tops under the key None."""
    bottoms: dict = {}
    bottom = np.zeros(len(positions))
    for label, heights in terms.items():
        bottoms[label] = bottom
        if np.any(heights != 0.0):
            shown = np.any(np.abs(heights) > BALANCE_TOLERANCE_MJ)
            ax.bar(positions, heights, bottom=bottom, width=width, color=colors[label],
                   label=label if shown else f"_{label}", edgecolor="white", linewidth=0.3)
        bottom = bottom + heights
    bottoms[None] = bottom
    return bottoms


def plot_energy_breakdown(summary: pd.DataFrame, *, parameters: Sequence[str] | None = None,
                          path: str | Path | None = None) -> Figure:
    """Where each scenario's energy goes: a pair of stacked bars, its sources
    (left) against its sinks (right), from :func:`energy_flows`, so the two
    are equally tall; where they differ by more than ``BALANCE_TOLERANCE_MJ``,
    the difference is printed above the pair. J (``energy_MJ``) is marked on
    the sources, beside what was drawn: it is less the inverters' credit and
    plus the storages' end price. Terms that are zero in every scenario are
    not drawn, and those below ``BALANCE_TOLERANCE_MJ`` not in the legend;
    failed rows get empty bars and their status in the tick label. The hatch over the mechanical brake
    is the regeneration squeezing cut (``regen_squeezed_MJ``): the
    mechanical brake took it up.

    Parameters
    ----------
    summary : DataFrame
        The study's summary table.
    parameters : sequence of str, optional
        Swept columns used for the tick labels; by default those named by a
        dotted path; without any, the scenario ids.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        One axes: the sources' bars first, then the sinks', one container
        per drawn term, and the y axis fitting the tallest bar.
    """
    parameters = parameter_columns(summary) if parameters is None else list(parameters)
    sources, sinks = energy_flows(summary)
    count = len(summary)
    positions = np.arange(count)
    width = 0.36  # each bar's; the pair's centres are 0.4 apart, so a gap shows within and between pairs
    figure = Figure(figsize=(min(max(8.0, 4.5 + 0.35 * count), 24.0), 6.0), layout="constrained")
    ax = figure.subplots()
    left, right = positions - 0.2, positions + 0.2
    inflow = _stack(ax, left, sources, SOURCE_COLORS, width)[None]
    source_handles = ax.get_legend_handles_labels()[0]
    sink_bottoms = _stack(ax, right, sinks, SINK_COLORS, width)
    outflow = sink_bottoms[None]
    brake = "traction work → mechanical brake"
    squeezed = np.clip(_column(summary, "regen_squeezed_MJ"), 0.0, sinks[brake])
    if np.any(squeezed > 0.0):
        ax.bar(right, squeezed, bottom=sink_bottoms[brake], width=width,
               color=SINK_COLORS[brake], hatch="///", edgecolor="white", linewidth=0.0, label=SQUEEZED_LABEL)
    marks = ax.plot(left, summary["energy_MJ"].to_numpy(dtype=float), "D", color="black", markersize=4,
                    linestyle="none", label="J, the objective (energy_MJ)")
    # Reversed, so each legend reads top to bottom like its stack; the hatch under its segment.
    handles = dict(zip(*ax.get_legend_handles_labels()[::-1]))
    order = [label for name in reversed(sinks) for label in ((name, SQUEEZED_LABEL) if name == brake else (name,))]
    sink_handles = [handles[label] for label in order if label in handles]
    mismatch = inflow - outflow
    top = float(np.max(np.maximum(inflow, outflow), initial=0.0))
    bottom = float(np.min(np.minimum(inflow, outflow), initial=0.0))
    for x, total, difference in zip(positions, np.maximum(inflow, outflow), mismatch):
        text = f"{total:.0f}" if count <= MAX_TOTAL_LABELS and total > 0 else ""
        if abs(difference) > BALANCE_TOLERANCE_MJ:
            text += f"\nΔ = {difference:+.3g}"
        if text:
            ax.annotate(text, (x, total), xytext=(0, 2), textcoords="offset points", ha="center",
                        va="bottom", fontsize="x-small",
                        color="C3" if abs(difference) > BALANCE_TOLERANCE_MJ else "0.2")
    # Explicit limits: zero-height segments on top of a stack are sticky edges
    # that would stop autoscaling's margin, so the tallest bar would touch the top.
    ax.set_ylim(bottom * 1.1, (top if top > 0 else 1.0) * 1.12)
    labels = [label if status == "converged" else f"{label} [{status}]"
              for label, status in zip(scenario_labels(summary, parameters), summary["status"])]
    step = max(1, math.ceil(count / MAX_TICK_LABELS))
    ax.set_xticks(positions[::step], labels[::step], rotation=90, fontsize="small")
    if count <= MAX_TOTAL_LABELS:  # each bar named under it, the scenario under the pair
        ax.set_xticks(np.concatenate([left, right]), ["in"] * count + ["out"] * count, minor=True,
                      fontsize="x-small")
        ax.tick_params(axis="x", which="major", length=0, pad=14)
    ax.set_xlim(-0.6, count - 0.4)
    ax.set_xlabel(", ".join(parameters) if parameters else "scenario")
    ax.set_ylabel("energy [MJ]")
    ax.set_title("where the energy goes: sources (in) against sinks (out), per scenario [MJ]", fontsize="medium")
    ax.grid(True, axis="y", alpha=0.3)
    figure.legend(handles=[*source_handles[::-1], *marks], title="sources (in)", loc="outside right upper",
                  fontsize="small", title_fontsize="small")
    figure.legend(handles=sink_handles, title="sinks (out)", loc="outside right lower",
                  fontsize="small", title_fontsize="small")
    save_figure(figure, path)
    return figure


def plot_regeneration(summary: pd.DataFrame, *, parameters: Sequence[str] | None = None,
                      path: str | Path | None = None) -> Figure:
    """Where each scenario's regenerated energy went (regeneration_terms)."""
    return plot_scenario_bars(summary, regeneration_terms(summary), ylabel="regenerated energy [MJ]",
                              parameters=parameters, path=path)


def balance_lines(summary: pd.DataFrame) -> list[str]:
    """The energy breakdown's caption: what its two bars are, and how far
    the two sides of each scenario's flow differ (:func:`flow_mismatch_MJ`)."""
    lines = ["Where each scenario's energy goes, in MJ: the left bar the sources (drawn from the substations, "
             "storages discharged, regeneration delivered to the line), the right bar the sinks (losses, "
             "auxiliary, and the traction work by where it went, regeneration fed back included)."]
    mismatch = flow_mismatch_MJ(summary)
    finite = np.isfinite(summary["energy_MJ"].to_numpy(dtype=float)) if "energy_MJ" in summary else \
        np.zeros(len(summary), dtype=bool)
    if not finite.any():
        return lines
    worst = int(np.argmax(np.where(finite, np.abs(mismatch), -1.0)))
    largest = f"{mismatch[worst]:+.2g} MJ (`{summary['scenario_id'].iloc[worst]}`)"
    off = finite & (np.abs(mismatch) > BALANCE_TOLERANCE_MJ)
    if off.any():
        lines[0] += (f" In {int(off.sum())} of {int(finite.sum())} scenarios the two sides differ by more "
                     f"than {BALANCE_TOLERANCE_MJ:g} MJ, at most by {largest}: the difference is printed above "
                     "the pair.")
    else:
        lines[0] += f" The two sides balance in every scenario, to {largest} at most."
    return lines
