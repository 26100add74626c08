"""Each scenario's run curves (speed, control, pantograph voltage, line
current against normalised time), and which steps of a train's voltage
they draw."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from pipeline.output.report.shared import MPS_TO_KMH, TAU_TOLERANCE, TIME_TOLERANCE_S, save_figure

# A step at which no train draws or returns more than this is one of an idle
# line [W], and a train with |u| below COAST_U coasts [-]. A coasting train
# on an idle line carries no current at any pantograph voltage from the
# no-load EMF up to the squeeze end, so the circuit solve lands on either end
# as the sign of a vanishing u flips: its voltage is not drawn.
IDLE_POWER_W = 1e3
COAST_U = 1e-3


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
