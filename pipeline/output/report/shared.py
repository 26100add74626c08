"""What every room of the report uses: unit factors, tolerances, the swept
parameters and their labels, saving a figure, the best scenario, and
markdown tables."""
from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from pipeline.output import io

DPI = 110
MPS_TO_KMH = 3.6
W_TO_MW = 1e-6
J_TO_MJ = 1e-6
S_TO_MIN = 1.0 / 60.0
M_TO_KM = 1e-3
# Steps this close to a train's first departure or last arrival count as running [s].
TIME_TOLERANCE_S = 1e-6
# Half a part per billion of tau: steps that land on 0 or 1 up to rounding count as running.
TAU_TOLERANCE = 1e-9
# More tick labels than this on the breakdown's axis overlap; show every k-th.
MAX_TICK_LABELS = 50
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
FLOAT_FORMAT = ".6g"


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
    """Save ``figure`` as a PNG at ``path`` (parent folders created), whole or
    not at all (io.atomic_write); no-op for None."""
    if path is None:
        return
    path = Path(path)
    # through a temporary name, whose suffix is not the format's
    io.atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=DPI, format=path.suffix.lstrip(".")))


def _column(summary: pd.DataFrame, column: str) -> np.ndarray:
    """A summary column [MJ], NaN (failed rows) and absent (older tables) as 0."""
    values = summary[column] if column in summary else pd.Series(0.0, index=summary.index)
    return np.nan_to_num(values.to_numpy(dtype=float), nan=0.0)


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


def best_scenario(summary: pd.DataFrame) -> pd.Series | None:
    """The converged scenario with the lowest ``energy_MJ``, or None."""
    converged = summary[(summary["status"] == "converged")
                        & np.isfinite(summary["energy_MJ"].to_numpy(dtype=float))]
    if converged.empty:
        return None
    return converged.loc[converged["energy_MJ"].idxmin()]


def time_step_s(time_s: pd.Series) -> float:
    """The time step [s]: the median spacing of the distinct times, NaN for fewer than two."""
    steps = np.diff(np.unique(time_s.to_numpy(dtype=float)))
    return float(np.median(steps)) if steps.size else math.nan
