"""A line's profiles, stations and substations from CSV tables, as study keys.

For data kept in a spreadsheet: instead of the YAML lists, a study file may
name CSV files (relative to the file that names them)::

    line:
      grades_csv: lines/grades.csv            # position_m, grade_permille
      speed_limits_csv: lines/limits.csv      # position_m, speed_limit_kmh
      stations_csv: lines/stations.csv        # name, position_m
    feeding:
      substations_csv: lines/substations.csv  # position_m, emf_V, resistance_ohm

Each file's first row names its columns, exactly those (in any order); each
further row is one point of the profile (holding from its position to the
next row's, as ``start_m`` does), one station or one substation, positions
strictly increasing down the table. A UTF-8 byte-order mark (Excel's "CSV
UTF-8") and blank rows at the end are accepted. The tables are read when the
study is (:func:`apply_line_csv`, from ``study._read_with_bases``), so what a
run records is the lists they became, not the file names.
"""
from __future__ import annotations

import csv
import difflib
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline import config

# More bad cells than this in one table are one "and N more" line: a file
# of the wrong kind would otherwise print a line per cell.
MAX_PROBLEMS_PER_TABLE = 20


@dataclass(frozen=True)
class Table:
    """One kind of CSV table and the study key it becomes.

    Attributes
    ----------
    block : str
        The study block holding the key, ``"line"`` or ``"feeding"``.
    key : str
        The key naming the CSV file, e.g. ``"grades_csv"``.
    target : str
        The list key the table becomes, e.g. ``"grade_permille"``.
    columns : tuple of str
        The header's column names, in the order the docs give them.
    text_columns : tuple of str
        Columns read as text (station names); the others are numbers.
    item : callable
        One row's values by column name -> one item of the target list.
    what : str
        What a row is, for the JSON schema's description.
    """
    block: str
    key: str
    target: str
    columns: tuple[str, ...]
    text_columns: tuple[str, ...]
    item: Callable[[dict[str, Any]], dict[str, Any]]
    what: str


TABLES = (
    Table("line", "grades_csv", "grade_permille", ("position_m", "grade_permille"), (),
          lambda row: {"start_m": row["position_m"], "value": row["grade_permille"]},
          "one point of the grade profile per row, holding from its position to the next row's"),
    Table("line", "speed_limits_csv", "speed_limit_kmh", ("position_m", "speed_limit_kmh"), (),
          lambda row: {"start_m": row["position_m"], "value": row["speed_limit_kmh"]},
          "one point of the speed-limit profile per row, holding from its position to the next row's"),
    Table("line", "stations_csv", "stations", ("name", "position_m"), ("name",),
          lambda row: {"name": row["name"], "position_m": row["position_m"]},
          "one station per row"),
    Table("feeding", "substations_csv", "substations", ("position_m", "emf_V", "resistance_ohm"), (),
          lambda row: {"position_m": row["position_m"], "emf_V": row["emf_V"],
                       "resistance_ohm": row["resistance_ohm"]},
          "one rectifier substation per row (without inverter: give those in YAML)"),
)
BLOCKS = tuple(dict.fromkeys(t.block for t in TABLES))
_SCHEMA_DEFS = {"line": "Line", "feeding": "Feeding"}  # block -> its $defs entry in studies/schema.json


def apply_line_csv(raw: dict, study_path: Path | str) -> dict:
    """``raw`` with every CSV key replaced by the list its table holds.

    Parameters
    ----------
    raw : dict
        One study file's mapping, before its base files are merged: each
        file's CSV paths are relative to that file.
    study_path : Path or str
        The file ``raw`` was read from, for relative paths and messages.

    Returns
    -------
    dict
        A new mapping; ``raw`` itself is not changed.

    Raises
    ------
    config.StudyError
        With every problem of every table: an unknown ``*_csv`` key, a CSV key
        beside the list it replaces, a missing or unreadable file, a bad
        header or a bad cell (by row, as a spreadsheet numbers them, and column).
    """
    resolved, problems = dict(raw), []
    for block in BLOCKS:
        mapping = raw.get(block)
        if not isinstance(mapping, dict) or not any(str(k).endswith("_csv") for k in mapping):
            continue  # not a mapping: the schema refuses it
        resolved[block], found = _resolve_block(block, mapping, Path(study_path))
        problems += found
    if problems:
        raise config.StudyError(problems)
    return resolved


def _resolve_block(block: str, mapping: dict, study_path: Path) -> tuple[dict, list[str]]:
    """One block's mapping with its CSV keys resolved, and the problems found."""
    resolved, problems = dict(mapping), unknown_csv_keys(block, mapping, study_path)
    for table in (t for t in TABLES if t.block == block and t.key in mapping):
        name = resolved.pop(table.key)
        where = f"{study_path}: {block}.{table.key}"
        if table.target in mapping:
            problems.append(f"{where}: give {block}.{table.key} or {block}.{table.target}, not both "
                            f"(got {name!r} and a {block}.{table.target} list)")
        elif not isinstance(name, str) or not name.strip():
            problems.append(f"{where}: must be the name of a CSV file (got {name!r})")
        elif not (study_path.parent / name).is_file():
            what = "is not a file" if (study_path.parent / name).exists() else "no such file"
            problems.append(f"{where}: {what}: {name!r} (looked for {study_path.parent / name})")
        else:
            try:
                resolved[table.target] = read_table(study_path.parent / name, table)
            except config.StudyError as error:
                problems += error.problems
    return resolved, problems


def unknown_csv_keys(block: str, mapping: dict, study_path: Path | str) -> list[str]:
    """Keys of ``mapping`` ending in ``_csv`` that name no table of ``block``.

    Caught here rather than by the schema, whose did-you-mean would point a
    misspelt ``grade_csv`` at ``grade_permille``, a key of another kind.
    """
    known = [t.key for t in TABLES if t.block == block]
    problems = []
    for key in (k for k in mapping if str(k).endswith("_csv") and k not in known):
        elsewhere = [t.block for t in TABLES if t.key == key]
        close = difflib.get_close_matches(str(key), known, n=1)
        hint = (f"it belongs under {elsewhere[0]}" if elsewhere else
                f"did you mean '{close[0]}'?" if close else f"allowed: {', '.join(known)}")
        problems.append(f"{study_path}: {block}.{key}: unknown CSV key; {hint}")
    return problems


def read_table(path: Path, table: Table) -> list[dict[str, Any]]:
    """The items of the target list that the CSV file ``path`` holds.

    Parameters
    ----------
    path : Path
        The CSV file.
    table : Table
        Its kind: the columns it must have and the items it becomes.

    Returns
    -------
    list of dict
        One item per data row, in the file's order.

    Raises
    ------
    config.StudyError
        With ``path: row N, column C (cell B3): problem (got value)`` for
        every problem found: the file unreadable or not UTF-8, malformed
        quoting, a missing, unknown or repeated column, no data rows, a blank
        or ragged row, an empty cell, a number that is not finite, positions
        not strictly increasing.
    """
    rows = csv_rows(path)
    if not rows:
        raise config.StudyError([f"{path}: empty file: its first row must name the columns "
                                 f"{', '.join(table.columns)}"])
    header = rows[0]
    problems = header_problems(path, header, table)
    if problems:
        raise config.StudyError(problems)
    if len(rows) == 1:
        raise config.StudyError([f"{path}: no data rows: the table needs at least one row under its header "
                                 f"({', '.join(header)})"])
    items, problems = [], []
    for number, cells in enumerate(rows[1:], start=2):
        values, found = row_values(path, number, header, cells, table)
        problems += found
        items.append(values)
    problems += increasing_problems(path, header.index("position_m"), items)
    if problems:
        raise config.StudyError(_capped(path, problems))
    return [table.item(values) for values in items]


def csv_rows(path: Path) -> list[list[str]]:
    """The file's rows, each cell stripped of spaces, without blank rows at its end.

    Raises
    ------
    config.StudyError
        If the file cannot be read, is not UTF-8 text or is not valid CSV.
    """
    try:
        text = path.read_bytes().decode("utf-8-sig")  # -sig: Excel's "CSV UTF-8" starts with a BOM
    except UnicodeDecodeError as error:
        raise config.StudyError([f"{path}: not UTF-8 text (byte {error.start}: {error.reason}); save it as "
                                 f"'CSV UTF-8'"]) from None
    except OSError as error:
        raise config.StudyError([f"{path}: cannot read the CSV file ({error.strerror or error})"]) from None
    rows: list[list[str]] = []
    try:
        # newline="": csv itself reads \r\n and newlines inside quoted cells
        for cells in csv.reader(io.StringIO(text, newline=""), strict=True):
            rows.append([cell.strip() for cell in cells])
    except csv.Error as error:
        raise config.StudyError([f"{path}: row {len(rows) + 1}: not valid CSV ({error})"]) from None
    while rows and _blank(rows[-1]):
        rows.pop()
    return rows


def _blank(cells: list[str]) -> bool:
    """A row with no cells or only empty ones: a blank line, or ``,,`` from a spreadsheet."""
    return not any(cells)


def header_problems(path: Path, header: list[str], table: Table) -> list[str]:
    """Unnamed, unknown, repeated and missing columns of the header (row 1)."""
    allowed = ", ".join(table.columns)
    if len(header) == 1 and any(sep in header[0] for sep in ";\t"):
        return [f"{path}: row 1: one column named {header[0]!r}: the file is not separated by commas; "
                f"save it as CSV with ',' between cells (columns: {allowed})"]
    problems = []
    for j, name in enumerate(header):
        cell = f"column {_letter(j)}"
        if not name:
            problems.append(f"{path}: row 1, {cell}: a column without a name; columns: {allowed}")
        elif name not in table.columns:
            close = difflib.get_close_matches(name, table.columns, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            problems.append(f"{path}: row 1, {cell}: unknown column {name!r}; {hint}(allowed: {allowed})")
        elif header.index(name) != j:
            problems.append(f"{path}: row 1, {cell}: column {name!r} is also column {_letter(header.index(name))}")
    missing = [name for name in table.columns if name not in header]
    if missing:
        problems.append(f"{path}: row 1: missing column{'s' if len(missing) > 1 else ''} "
                        f"{', '.join(map(repr, missing))}; the header must name {allowed}")
    return problems


def row_values(path: Path, number: int, header: list[str], cells: list[str],
               table: Table) -> tuple[dict[str, Any], list[str]]:
    """One data row's values by column name (None where bad), and its problems.

    ``number`` is the row's number as a spreadsheet shows it (the header is 1).
    """
    if _blank(cells):
        return dict.fromkeys(header), [f"{path}: row {number}: blank row inside the table; delete it"]
    if len(cells) != len(header):
        return dict.fromkeys(header), [f"{path}: row {number}: {len(cells)} cells, but the header names "
                                       f"{len(header)} columns (got {cells})"]
    values, problems = {}, []
    for j, (name, cell) in enumerate(zip(header, cells)):
        where = f"{path}: row {number}, column {name} (cell {_letter(j)}{number})"
        if not cell:
            values[name] = None
            problems.append(f"{where}: empty cell")
        elif name in table.text_columns:
            values[name] = cell
        else:
            values[name] = _number(cell)
            if values[name] is None:
                comma = "; a decimal comma? write a point" if "," in cell else ""
                problems.append(f"{where}: must be a finite number{comma} (got {cell!r})")
    return values, problems


def _number(cell: str) -> float | None:
    """The cell as a finite float, or None."""
    try:
        value = float(cell)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def increasing_problems(path: Path, column: int, items: list[dict[str, Any]]) -> list[str]:
    """Rows whose position_m is not above the last good one before it.

    Rows whose position is bad are skipped: their own problem is reported.
    """
    problems, last = [], None
    for number, values in enumerate(items, start=2):
        position = values.get("position_m")
        if position is None:
            continue
        if last is not None and position <= last[1]:
            problems.append(f"{path}: row {number}, column position_m (cell {_letter(column)}{number}): "
                            f"positions must increase strictly down the table (got {position:g} after "
                            f"{last[1]:g} in row {last[0]})")
        last = number, position
    return problems


def _letter(index: int) -> str:
    """A spreadsheet's name of the column at ``index`` (0 -> A, 26 -> AA)."""
    name = ""
    index += 1
    while index:
        index, rest = divmod(index - 1, 26)
        name = chr(ord("A") + rest) + name
    return name


def _capped(path: Path, problems: list[str]) -> list[str]:
    """At most MAX_PROBLEMS_PER_TABLE problems, then how many more there are."""
    if len(problems) <= MAX_PROBLEMS_PER_TABLE:
        return problems
    more = len(problems) - MAX_PROBLEMS_PER_TABLE
    return [*problems[:MAX_PROBLEMS_PER_TABLE], f"{path}: ... and {more} more problems in this table"]


def add_to_json_schema(schema: dict) -> None:
    """Document the CSV keys in a study's JSON schema (pipeline.study.json_schema).

    They never reach the pydantic classes, being resolved when the study is
    read, but editors check files against studies/schema.json, where
    ``Line`` and ``Feeding`` forbid keys they do not list.
    """
    for table in TABLES:
        properties = schema["$defs"][_SCHEMA_DEFS[table.block]]["properties"]
        properties[table.key] = {
            "type": "string",
            "description": (f"A CSV file, relative to the study file naming it, read into {table.target} "
                            f"(give one or the other): a header row naming the columns {', '.join(table.columns)}, "
                            f"then {table.what}, positions strictly increasing."),
        }
