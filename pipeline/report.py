"""Figures and report.md from a study's result folder.

A study folder ``results/<study>/`` holds ``summary.parquet`` (one row per
scenario), ``trains.parquet`` (one row per scenario, train and time step),
``substations.parquet`` and ``sections.parquet`` (one row per scenario, train
and section of its route). Every ``plot_*`` function takes one of those tables,
returns its ``Figure`` and, given ``path``, also saves it as a PNG.

Figures are built from ``matplotlib.figure.Figure`` rather than pyplot, so no
figure is registered globally: nothing leaks between calls and nothing has to
be closed.
"""
from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.cm import ScalarMappable  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import CenteredNorm, LinearSegmentedColormap  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from pipeline import findings, io, tables  # noqa: E402

DPI = 110
MPS_TO_KMH = 3.6
W_TO_MW = 1e-6
J_TO_MJ = 1e-6
S_TO_MIN = 1.0 / 60.0
M_TO_KM = 1e-3
# Diverging about 0 W: regenerating (< 0) blue, motoring (> 0) red; grey at 0 rather than
# RdBu's white, so coasting and dwelling stay visible on a white background.
POWER_CMAP = LinearSegmentedColormap.from_list(
    "power", ["#053061", "#4393c3", "#b4b4b4", "#d6604d", "#67001f"])
# Steps this close to a train's first departure or last arrival count as running [s].
TIME_TOLERANCE_S = 1e-6
# Half a part per billion of tau: steps that land on 0 or 1 up to rounding count as running.
TAU_TOLERANCE = 1e-9
# More tick labels than this on the breakdown's axis overlap; show every k-th.
MAX_TICK_LABELS = 50
# A step at which no train draws or returns more than this is one of an idle
# line [W], and a train with |u| below COAST_U coasts [-]. A coasting train
# on an idle line carries no current at any pantograph voltage from the
# no-load EMF up to the squeeze end, so the circuit solve lands on either end
# as the sign of a vanishing u flips: its voltage is not drawn.
IDLE_POWER_W = 1e3
COAST_U = 1e-3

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

SUMMARY_COLUMNS = (
    "status", "method", "energy_MJ", "baseline_energy_MJ", "iterations",
    "terminal_position_error_m", "terminal_speed_error_mps", "wall_s",
)
# Format specs for the report's table; other floats use FLOAT_FORMAT.
COLUMN_FORMATS = {
    "energy_MJ": ".3f",
    "baseline_energy_MJ": ".3f",
    "terminal_position_error_m": ".2g",
    "terminal_speed_error_mps": ".2g",
    "wall_s": ".1f",
    "min_substation_voltage_V": ".0f",
    "traction_energy_MJ": ".3f",
    "aux_energy_MJ": ".3f",
    "regen_delivered_MJ": ".3f",
    "regen_squeezed_MJ": ".3f",
    "position_m": ".1f",
    "energy_drawn_MJ": ".3f",
    "peak_power_MW": ".3f",
    "energy_in_MJ": ".3f",
    "energy_out_MJ": ".3f",
    "soc_start": ".3f",
    "soc_low": ".3f",
    "soc_high": ".3f",
    "gap_to_best_percent": ".2f",
}
# The per-train energy table's terms, summed over each train's sections [MJ].
TRAIN_ENERGY_COLUMNS = ("traction_energy_MJ", "aux_energy_MJ", "regen_delivered_MJ", "regen_squeezed_MJ")
FLOAT_FORMAT = ".6g"


# ---------------------------------------------------------------- tables


def read_study_metadata(summary_path: str | Path) -> dict:
    """The ``runcurve`` JSON of a summary table's Parquet metadata.

    Parameters
    ----------
    summary_path : str or Path
        Path of ``summary.parquet``.

    Returns
    -------
    dict
        At least ``study`` and ``parameters`` when the writer stored them;
        empty when the key is absent or not valid JSON.
    """
    try:
        value = io.read_record(Path(summary_path))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return {}
    return value if isinstance(value, dict) else {}


def parameter_columns(summary: pd.DataFrame, declared: Sequence[str] | None = None) -> list[str]:
    """The swept-parameter columns of a summary table, in table order.

    Parameters
    ----------
    summary : DataFrame
        The study's summary table.
    declared : sequence of str, optional
        Parameter names from the table's metadata. Without them, a column is a
        parameter when its name is a dotted path (contains '.' or '[').

    Returns
    -------
    list of str
    """
    if declared is not None:
        wanted = set(declared)
        return [c for c in summary.columns if c in wanted]
    return [c for c in summary.columns if "." in c or "[" in c]


def is_numeric_parameter(column: pd.Series) -> bool:
    """True for a numeric, non-boolean column: one an energy curve can run along."""
    return pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_bool_dtype(column)


LABEL_CHARACTERS = 40  # a swept block (a whole line, as JSON) is cut to this in labels


def format_value(value: object) -> str:
    """A parameter value as text: floats without trailing zeros, long text cut short."""
    if isinstance(value, float | np.floating):
        return f"{value:g}"
    text = str(value)
    return text if len(text) <= LABEL_CHARACTERS else text[:LABEL_CHARACTERS - 3] + "..."


def scenario_labels(summary: pd.DataFrame, parameters: Sequence[str]) -> list[str]:
    """One short label per row: its parameter values, or its scenario id
    (also where a whole block is swept, stored as JSON text)."""
    blocks = any(summary[p].astype(str).str.startswith(("[", "{")).any() for p in parameters)
    if not parameters or blocks:
        return [str(s) for s in summary["scenario_id"]]
    return [", ".join(format_value(v) for v in row)
            for row in summary[list(parameters)].itertuples(index=False)]


def describe_parameters(row: pd.Series, parameters: Sequence[str]) -> str:
    """'name=value, ...' for one summary row, or '' without parameters."""
    return ", ".join(f"{p}={format_value(row[p])}" for p in parameters)


def safe_name(text: str) -> str:
    """A file-name-safe version of a column name or id: 'trains[1].departure_s' ->
    'trains_1_departure_s'."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_") or "unnamed"


def save_figure(figure: Figure, path: str | Path | None) -> None:
    """Save ``figure`` as a PNG at ``path`` (parent folders created); no-op for None."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)


# ---------------------------------------------------------------- figures


def normalised_time(trains: pd.DataFrame) -> pd.Series:
    """Tau = (t - departure) / run time, 0 at departure and 1 at the scheduled arrival.

    Parameters
    ----------
    trains : DataFrame
        Rows with ``time_s``, ``departure_s`` and ``run_time_s`` [s].

    Returns
    -------
    Series
        Normalised time [-].
    """
    return (trains["time_s"] - trains["departure_s"]) / trains["run_time_s"]


def running_steps(trains: pd.DataFrame) -> pd.Series:
    """True at the steps that start within their section's run, from its
    departure up to (not at) its arrival: the step starting at the arrival
    is the train's first at a stand.

    Parameters
    ----------
    trains : DataFrame
        Rows with ``time_s``, ``departure_s`` and ``run_time_s`` [s] (those
        of each step's section).

    Returns
    -------
    Series of bool
    """
    time, departure = trains["time_s"], trains["departure_s"]
    return (time >= departure - TIME_TOLERANCE_S) & (time < departure + trains["run_time_s"] - TIME_TOLERANCE_S)


def idle_line(trains: pd.DataFrame) -> pd.Series:
    """True at the steps at which no train of the scenario draws or returns
    more than ``IDLE_POWER_W``, for each row of ``trains`` (``time_s``,
    ``power_W`` [W], and ``scenario_id`` where several scenarios are held)."""
    keys = [trains[c] for c in ("scenario_id", "time_s") if c in trains]
    return trains["power_W"].abs().groupby(keys).transform("max") < IDLE_POWER_W


def drawn_voltage(trains: pd.DataFrame) -> pd.Series:
    """Each row's pantograph voltage [V] where the figures draw it, NaN
    elsewhere: only at running steps (:func:`running_steps`), and not where
    the train coasts (|u| < ``COAST_U``) on an idle line (:func:`idle_line`),
    where the circuit leaves its voltage anywhere from the no-load EMF to the
    squeeze end. Standing, or out of the circuit, a train's row holds the
    line's voltage at its position, or the substations' no-load voltage.

    Parameters
    ----------
    trains : DataFrame
        Rows of ``trains.parquet``: ``time_s``, ``departure_s``,
        ``run_time_s`` [s], ``u`` [-], ``power_W`` [W], ``voltage_V`` [V],
        and all trains of a scenario at each step (for the idle line).

    Returns
    -------
    Series
        ``voltage_V``, masked.
    """
    coasting_on_idle_line = (trains["u"].abs() < COAST_U) & idle_line(trains)
    return trains["voltage_V"].where(running_steps(trains) & ~coasting_on_idle_line)


# The run curves' panels: (quantity of a train's rows, axis label, a step's
# value rather than a state at its start, so not drawn at the arrival).
RUN_CURVE_PANELS = (
    (lambda rows: rows["speed_mps"] * MPS_TO_KMH, "speed [km/h]", False),
    (lambda rows: rows["u"], "control u [-]", True),
    (lambda rows: rows["drawn_voltage_V"], "pantograph voltage [V]\n(running, not coasting on an idle line)", True),
    (lambda rows: rows["current_A"], "line current [A]", True),
)


def plot_run_curves(trains: pd.DataFrame, *, title: str = "", path: str | Path | None = None) -> Figure:
    """Speed, control, pantograph voltage and line current of every train
    against normalised time, like Ko & Miyatake (2006), Figure 3.

    Parameters
    ----------
    trains : DataFrame
        One scenario's rows of ``trains.parquet``: ``train``, ``section``,
        ``time_s`` [s], ``departure_s`` [s], ``run_time_s`` [s],
        ``speed_mps`` [m/s], ``u`` [-], ``voltage_V`` [V], ``current_A`` [A],
        ``power_W`` [W]. Only steps with 0 <= tau <= 1 are drawn, one line per
        train and section of its route (a train's in its colour, the legend
        naming it once); the steps' values (u, voltage, current) up to the
        arrival, not at it, and the voltage as :func:`drawn_voltage` masks it.
    title : str
        Figure title.
    path : str or Path, optional
        Where to save the PNG.

    Returns
    -------
    Figure
        Four stacked axes sharing the tau axis.
    """
    if "scenario_id" in trains and trains["scenario_id"].nunique() > 1:
        raise ValueError("plot_run_curves: expected one scenario's rows, got scenarios "
                         f"{sorted(trains['scenario_id'].unique())}")
    figure = Figure(figsize=(7.5, 8.5), layout="constrained")
    axes = figure.subplots(4, 1, sharex=True)
    tau = normalised_time(trains)
    marked = trains.assign(tau=tau, drawn_voltage_V=drawn_voltage(trains), _before_arrival=tau < 1 - TAU_TOLERANCE)
    running = marked[(tau >= -TAU_TOLERANCE) & (tau <= 1 + TAU_TOLERANCE)]
    sections = running["section"] if "section" in running else pd.Series(0, index=running.index)
    for index, name in enumerate(pd.unique(trains["train"])):
        own = running[running["train"] == name]
        for number, (_, rows) in enumerate(own.groupby(sections[own.index], sort=True)):
            rows = rows.sort_values("tau")
            for ax, (quantity, _, per_step) in zip(axes, RUN_CURVE_PANELS):
                values = quantity(rows)
                ax.plot(rows["tau"], values.where(rows["_before_arrival"]) if per_step else values,
                        color=f"C{index % 10}", label=str(name) if number == 0 else "_nolegend_", linewidth=1.2)
    for ax, (_, label, _) in zip(axes, RUN_CURVE_PANELS):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[1].set_ylim(-1.1, 1.1)
    axes[3].axhline(0.0, color="0.5", linewidth=0.8)  # below zero: regenerating
    axes[-1].set_xlim(0.0, 1.0)
    axes[-1].set_xlabel("normalised time τ = (t − departure) / run time [-]")
    axes[0].legend(title="train", loc="best", fontsize="small")
    if title:
        figure.suptitle(title)
    save_figure(figure, path)
    return figure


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


def _column(summary: pd.DataFrame, column: str) -> np.ndarray:
    """A summary column [MJ], NaN (failed rows) and absent (older tables) as 0."""
    values = summary[column] if column in summary else pd.Series(0.0, index=summary.index)
    return np.nan_to_num(values.to_numpy(dtype=float), nan=0.0)


def _positive(values: np.ndarray) -> np.ndarray:
    return np.maximum(values, 0.0)


def energy_flows(summary: pd.DataFrame) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Each scenario's energy as sources and sinks [MJ], bottom to top,
    labelled as in ``SOURCE_COLORS`` and ``SINK_COLORS``.

    Two balances of pipeline.energy make the sides equal. The circuit's: what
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


def plot_train_graph(trains: pd.DataFrame, substations: pd.DataFrame | None = None, *,
                     title: str = "", path: str | Path | None = None) -> Figure:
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


# ---------------------------------------------------------------- report


def select_run_curve_scenarios(summary: pd.DataFrame, available: set[str],
                               max_count: int | None) -> list[str]:
    """Scenario ids to draw run curves for.

    All scenarios with trajectories when ``max_count`` is None or large
    enough; otherwise the lowest- and highest-energy ones and evenly spaced
    ones between, in order of energy, then failed ones if room is left.
    """
    rows = summary[summary["scenario_id"].isin(available)]
    if max_count is None or max_count >= len(rows):
        return list(rows["scenario_id"])
    if max_count <= 0:
        return []
    finite = np.isfinite(rows["energy_MJ"].to_numpy(dtype=float))
    ranked = list(rows[finite].sort_values("energy_MJ", kind="stable")["scenario_id"])
    if max_count >= len(ranked):
        return ranked + list(rows[~finite]["scenario_id"])[: max_count - len(ranked)]
    # Spacing (n-1)/(k-1) >= 1, so rounded positions are distinct and include both ends.
    picks = np.rint(np.linspace(0, len(ranked) - 1, max_count)).astype(int)
    return [ranked[i] for i in picks]


def markdown_cell(value: object, column: str) -> str:
    """One table cell: NaN as '–', floats by COLUMN_FORMATS, '|' escaped."""
    if value is None or (isinstance(value, float | np.floating) and math.isnan(value)):
        return "–"
    if isinstance(value, float | np.floating):
        return format(value, COLUMN_FORMATS.get(column, FLOAT_FORMAT))
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(table: pd.DataFrame) -> str:
    """A pipe table of ``table``, header from its column names."""
    header = "| " + " | ".join(markdown_cell(c, "") for c in table.columns) + " |"
    rule = "| " + " | ".join("---" for _ in table.columns) + " |"
    body = ["| " + " | ".join(markdown_cell(v, c) for v, c in zip(row, table.columns)) + " |"
            for row in table.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def summary_table(summary: pd.DataFrame, parameters: Sequence[str],
                  substations: pd.DataFrame) -> pd.DataFrame:
    """The report's per-scenario table: id, parameters, outcome and costs."""
    columns = ["scenario_id", *parameters, *(c for c in SUMMARY_COLUMNS if c in summary and c not in parameters)]
    table = summary[columns].copy()
    lowest = substations.groupby("scenario_id")["voltage_V"].min()
    table["min_substation_voltage_V"] = table["scenario_id"].map(lowest).astype(float)
    return table


def best_scenario(summary: pd.DataFrame) -> pd.Series | None:
    """The converged scenario with the lowest ``energy_MJ``, or None."""
    converged = summary[(summary["status"] == "converged")
                        & np.isfinite(summary["energy_MJ"].to_numpy(dtype=float))]
    if converged.empty:
        return None
    return converged.loc[converged["energy_MJ"].idxmin()]


def best_scenario_line(summary: pd.DataFrame, parameters: Sequence[str]) -> str:
    """The report's sentence naming the lowest-energy converged scenario."""
    best = best_scenario(summary)
    if best is None:
        return "No scenario converged, so none is named as the lowest-energy one."
    described = describe_parameters(best, parameters)
    line = f"Lowest-energy converged scenario: `{best['scenario_id']}`"
    line += f" ({described})" if described else ""
    line += f", {best['energy_MJ']:.3f} MJ"
    baseline = best.get("baseline_energy_MJ", float("nan"))
    if np.isfinite(baseline) and baseline > 0:
        saving = 100.0 * (1.0 - best["energy_MJ"] / baseline)
        line += f" (baseline {baseline:.3f} MJ, {saving:.1f} % less)"
    return line + "."


def status_counts_line(summary: pd.DataFrame) -> str:
    """'3 scenarios: 2 converged, 1 error.' (counts by status)"""
    counts = summary["status"].value_counts(sort=False)
    parts = ", ".join(f"{n} {status}" for status, n in counts.items())
    noun = "scenario" if len(summary) == 1 else "scenarios"
    return f"{len(summary)} {noun}: {parts}."


def failure_lines(summary: pd.DataFrame) -> list[str]:
    """One bullet per scenario that did not converge, with its message."""
    failed = summary[summary["status"] != "converged"]
    return [f"- `{row['scenario_id']}` ({row['status']}): "
            f"{markdown_cell(row.get('message', ''), 'message') or '(no message)'}"
            for _, row in failed.iterrows()]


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


def time_step_s(time_s: pd.Series) -> float:
    """The time step [s]: the median spacing of the distinct times, NaN for fewer than two."""
    steps = np.diff(np.unique(time_s.to_numpy(dtype=float)))
    return float(np.median(steps)) if steps.size else math.nan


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
        plot_train_graph(line.trains, substations, title=title, path=path)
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
    if not line.substations.empty:
        table = substation_energy_table(line.substations)
        lines += ["Energy drawn at each substation's source, sum(power_W) · dt [MJ], and its peak power [MW]:",
                  "", markdown_table(table), "",
                  f"Drawn in all: {table['energy_drawn_MJ'].sum():.3f} MJ "
                  f"(energy_MJ of the summary: {scenario['energy_MJ']:.3f} MJ).", ""]
    return lines


def write_figures(study_dir: Path, summary: pd.DataFrame, trains: pd.DataFrame,
                  parameters: Sequence[str], max_run_curve_figures: int | None,
                  line: WholeLine | None = None, resolved: dict | None = None,
                  storages: pd.DataFrame | None = None) -> dict[str, list[Path]]:
    """Every figure of a study under ``study_dir/figures``, grouped for the
    report; the whole-line ones where ``line`` is given, the storages' SOC
    where ``storages`` has rows."""
    figures_dir = study_dir / "figures"
    written: dict[str, list[Path]] = {"energy": [], "breakdown": [], "methods": [], "whole_line": [],
                                      "run_curves": [], "storage": []}
    if storages is not None and not storages.empty:
        path = figures_dir / "storage_soc.png"
        plot_storage_soc(storages, summary, parameters, path=path)
        written["storage"].append(path)
    for parameter in parameters:
        if is_numeric_parameter(summary[parameter]):
            path = figures_dir / f"energy_vs_{safe_name(parameter)}.png"
            plot_energy_against(summary, parameter, parameters=parameters, path=path)
            written["energy"].append(path)
    path = figures_dir / "energy_breakdown.png"
    plot_energy_breakdown(summary, parameters=parameters, path=path)
    written["breakdown"].append(path)
    path = figures_dir / "regeneration.png"
    plot_regeneration(summary, parameters=parameters, path=path)
    written["breakdown"].append(path)
    path = figures_dir / "control_difference.png"
    if plot_control_difference(summary, trains, parameters, path=path) is not None:
        written["methods"] = [path]
        path = figures_dir / "paper_figure_3.png"
        plot_paper_figure(summary, trains, parameters, resolved, path=path)
        written["methods"].insert(0, path)
    if line is not None:
        described = describe_parameters(line.scenario, parameters)
        title = f"{line.scenario['scenario_id']}" + (f": {described}" if described else "")
        written["whole_line"] = write_whole_line_figures(figures_dir, line, title)
    by_scenario = dict(tuple(trains.groupby("scenario_id", sort=False)))
    chosen = select_run_curve_scenarios(summary, set(by_scenario), max_run_curve_figures)
    rows = summary.set_index("scenario_id")
    for scenario_id in chosen:
        described = describe_parameters(rows.loc[scenario_id], parameters)
        path = figures_dir / f"run_curves_{safe_name(str(scenario_id))}.png"
        plot_run_curves(by_scenario[scenario_id], path=path,
                        title=f"{scenario_id}" + (f": {described}" if described else ""))
        written["run_curves"].append(path)
    return written


def reference_lines(metadata: dict, summary: pd.DataFrame, trains: pd.DataFrame) -> list[str]:
    """Sections setting the results beside a study's published reference."""
    reference = metadata.get("reference")
    if not reference:
        return []
    table = findings.reference_table(summary, reference)
    return ["## Against the reference", "", f"Reference: {reference['source']}.", "",
            markdown_table(table), "",
            "## The reference's findings, measured", "",
            *findings.findings_lines(summary, trains, reference, metadata.get("resolved", {})), ""]


def report_text(study: str, summary: pd.DataFrame, parameters: Sequence[str],
                substations: pd.DataFrame, figures: dict[str, list[Path]], study_dir: Path,
                extra: Sequence[str] = (), line: WholeLine | None = None,
                storages: pd.DataFrame | None = None) -> str:
    """The whole of report.md; ``extra`` lines go after the summary table,
    the storages' section (where ``storages`` has rows) after the energy
    breakdown, the whole-line section (where ``line`` is given) before the
    run curves."""
    def embed(path: Path) -> str:
        return f"![{path.stem}]({path.relative_to(study_dir).as_posix()})"

    def figure_section(key: str, heading: str) -> list[str]:
        return [heading, "", *(embed(p) + "\n" for p in figures.get(key, []))] if figures.get(key) else []

    lines = [f"# runcurve study report: {study}", "",
             f"Study: **{study}**", "",
             status_counts_line(summary), "",
             best_scenario_line(summary, parameters), "",
             "## Scenarios", "",
             markdown_table(summary_table(summary, parameters, substations)), "", *extra]
    failures = failure_lines(summary)
    if failures:
        lines += ["## Scenarios that did not converge", "", *failures, ""]
    gaps = method_gap_table(summary, parameters)
    if len(gaps):
        lines += ["## Methods against the best converged run of each case", "", markdown_table(gaps), ""]
        lines += [embed(p) + "\n" for p in figures.get("methods", [])]
    lines += figure_section("energy", "## Energy against the swept parameters")
    if figures.get("breakdown"):
        lines += ["## Energy breakdown", "", *balance_lines(summary), "",
                  *(embed(p) + "\n" for p in figures["breakdown"])]
    if storages is not None and not storages.empty:
        lines += ["## Wayside storages", "",
                  "Energy each storage took in from the line and gave out to it [MJ], and its state of charge:",
                  "", markdown_table(storage_energy_table(storages, summary, parameters)), "",
                  *(embed(p) + "\n" for p in figures.get("storage", []))]
    if line is not None:
        lines += whole_line_lines(line, parameters, [embed(p) for p in figures.get("whole_line", [])])
    lines += figure_section("run_curves", "## Run curves")
    return "\n".join(lines).rstrip("\n") + "\n"


def write_report(study_dir: str | Path, *, max_run_curve_figures: int | None = None) -> Path:
    """Figures under ``study_dir/figures`` and ``study_dir/report.md`` for one study.

    Parameters
    ----------
    study_dir : str or Path
        A study's result folder holding ``summary.parquet``,
        ``trains.parquet`` and ``substations.parquet``; with
        ``sections.parquet``, the report also has a whole-line section for
        the best scenario (:func:`whole_line_rows`).
    max_run_curve_figures : int, optional
        Draw run curves for at most this many scenarios: the lowest- and
        highest-energy ones and evenly spaced ones between. All by default.

    Returns
    -------
    Path
        The path of ``report.md``.
    """
    study_dir = Path(study_dir)
    metadata = read_study_metadata(study_dir / tables.SUMMARY.file)
    summary = pd.read_parquet(study_dir / tables.SUMMARY.file)
    # A study whose every scenario failed or was infeasible has no run tables.
    trains = tables.TRAINS.read(study_dir)
    substations = tables.SUBSTATIONS.read(study_dir)
    storages = tables.STORAGES.read(study_dir)
    line = whole_line_rows(summary, trains, substations, tables.SECTIONS.read(study_dir))
    parameters = parameter_columns(summary, metadata.get("parameters"))
    study = str(metadata.get("study") or study_dir.name)
    figures = write_figures(study_dir, summary, trains, parameters, max_run_curve_figures, line,
                            metadata.get("resolved", {}), storages)
    report_path = study_dir / "report.md"
    io.write_text(report_path, report_text(study, summary, parameters, substations, figures,
                                               study_dir, reference_lines(metadata, summary, trains), line,
                                               storages))
    return report_path
