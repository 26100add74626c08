"""The generated reference pages of the docs site, written at build time.

A MkDocs hook (``hooks:`` in mkdocs.yml): :func:`on_files` adds three pages
made from the code itself, so they cannot drift from it:

- ``reference/study_keys.md``: every key of a study file, with its type,
  unit, default and description, from the pydantic schema
  (:func:`yaml_reference`);
- ``reference/cli.md``: ``python -m pipeline --help`` and each command's,
  and the Makefile's targets (:func:`cli_reference`);
- ``reference/tables.md``: every result table's columns, dtypes and units,
  from ``pipeline/output/tables.py`` (:func:`tables_reference`);

and :func:`on_page_markdown` puts ``make bench``'s results into the
performance page, where ``results/bench/bench.json`` exists.

The generators need only the project's own packages (tests/docs calls them
without the docs extras); MkDocs is imported inside the hook alone.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import typing
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------------------
# Study keys, from pipeline.config


def _anchor(title: str) -> str:
    """The id of a section of the keys page: lower case, word characters and hyphens."""
    return re.sub(r"[^a-z0-9_-]+", "-", title.lower()).strip("-")


def _cell(text: str) -> str:
    """``text`` made safe for one cell of a Markdown table."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", " ".join(str(text).split()))  # Sphinx roles as code
    return text.replace("|", "\\|").replace("<", "&lt;")


# A unit closes a description ("... [km/h]." or "... [km/h]; none for ..."),
# after a space, so that an index such as trains[*] is none.
_UNIT = re.compile(r"\s\[([^\[\],]+)\](?=\.?$|;)")


def split_unit(description: str) -> tuple[str, str]:
    """(unit, description without it) of a Field description; unit '' where it gives none."""
    matches = list(_UNIT.finditer(description))
    if not matches:
        return "", description
    match = matches[-1]
    return match.group(1), (description[:match.start()] + description[match.end():]).strip()


def _number(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _bounds(node: dict) -> str:
    parts = [f"{sign} {_number(node[key])}" for key, sign in
             (("exclusiveMinimum", ">"), ("minimum", ">="), ("exclusiveMaximum", "<"), ("maximum", "<="))
             if key in node]
    return " " + ", ".join(parts) if parts else ""


class _Keys:
    """Walks the study's JSON schema from the top level, one section per
    schema class (or inline mapping), in the order a reader meets them."""

    def __init__(self, schema: dict):
        self.schema = schema
        self.defs = schema["$defs"]
        self.sections: dict[str, dict] = {}  # title -> {node, where: [paths], cls}
        self.order: list[str] = []

    def visit(self, title: str, node: dict, where: str) -> None:
        if title in self.sections:
            if where not in self.sections[title]["where"]:
                self.sections[title]["where"].append(where)
            return
        self.sections[title] = {"node": node, "where": [where]}
        self.order.append(title)
        for key, prop in node.get("properties", {}).items():
            self.reach(prop, f"{where}.{key}" if where else key, key)

    def reach(self, node: dict, path: str, key: str) -> None:
        """Visit the schema classes and inline mappings that ``node`` (the value at ``path``) holds."""
        if "$ref" in node:
            name = node["$ref"].rsplit("/", 1)[-1]
            self.visit(name, self.defs[name], path)
        for variant in node.get("oneOf", []) + node.get("anyOf", []):
            tag = ""
            if "$ref" in variant and "discriminator" in node:
                name = variant["$ref"].rsplit("/", 1)[-1]
                model = self.defs[name]["properties"][node["discriminator"]["propertyName"]]
                tag = f" with `{node['discriminator']['propertyName']}: {model.get('default', model.get('const'))}`"
            self.reach(variant, path + tag, key)
        if node.get("type") == "array" and isinstance(node.get("items"), dict):
            self.reach(node["items"], path + "[]", key)
        extra = node.get("additionalProperties")
        if isinstance(extra, dict):
            self.reach(extra, path + ".<path>", key)
        if node.get("type") == "object" and "properties" in node and "$ref" not in node:
            self.visit(self._inline_title(path), node, path)

    @staticmethod
    def _inline_title(path: str) -> str:
        return "sweep axis range" if path.endswith(".<path>") else path

    def type_of(self, node: dict, path: str = "") -> str:
        """The type of a value, as a reader of a YAML file sees it."""
        if "$ref" in node:
            name = node["$ref"].rsplit("/", 1)[-1]
            return f"[{name}](#{_anchor(name)})"
        if "const" in node:
            return f"`{node['const']}`"
        if "enum" in node:
            return " or ".join(f"`{value}`" for value in node["enum"])
        for kind in ("oneOf", "anyOf"):
            if kind in node:
                names = [self.type_of(v, path) for v in node[kind]]
                return " or ".join(dict.fromkeys(names))
        kind = node.get("type")
        if kind == "array":
            items = self.type_of(node["items"], path) if isinstance(node.get("items"), dict) else "values"
            least = f", at least {node['minItems']}" if "minItems" in node else ""
            return f"list of {items}{least}"
        if kind == "object":
            if "properties" in node:
                title = self._inline_title(path)
                return f"[a range](#{_anchor(title)})" if title == "sweep axis range" else (
                    f"mapping, [below](#{_anchor(title)})")
            extra = node.get("additionalProperties")
            if isinstance(extra, dict):
                return f"mapping to {self.type_of(extra, path + '.<path>')}"
            return "mapping"
        names = {"number": "number", "integer": "integer", "string": "text", "boolean": "true or false",
                 "null": "none"}
        return names.get(kind, "any") + _bounds(node)


def _default(cls: type | None, key: str, node: dict) -> str:
    """A key's default as it would be written in YAML; 'required' where a study must give it."""
    import yaml
    from pydantic import BaseModel

    field = getattr(cls, "model_fields", {}).get(key)
    if field is None:
        return f"`{node['default']}`" if "default" in node else "not set"
    if field.is_required():
        return "required"
    value = field.get_default(call_default_factory=True)
    if isinstance(value, BaseModel):
        return "its defaults"
    if value is None:
        return "none"
    if isinstance(value, list):
        value = [v.model_dump() if isinstance(v, BaseModel) else v for v in value]
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
    return f"`{text.removesuffix('...').strip()}`"


def _schema_class(title: str) -> type | None:
    from pipeline import config
    cls = getattr(config, title, None)
    return cls if isinstance(cls, type) and hasattr(cls, "model_fields") else None


def yaml_reference() -> str:
    """The page of every study key: one section per schema class (and the
    top level, and the inline mappings sweep and open_data), each a table of
    key, type, unit, default and description."""
    import inspect

    from pipeline import config
    from pipeline.study import json_schema

    keys = _Keys(json_schema.study_json_schema())
    top = "study file"
    keys.visit(top, keys.schema, "")
    lines = [
        "# Study files: every key",
        "",
        "Generated from the schema in `pipeline/config/` (its `Field(description=...)`s) each time",
        "the site is built; `python -m pipeline schema` prints the same schema as JSON (kept in",
        "`studies/schema.json` for editors). Unknown keys are refused with a did-you-mean, and every",
        "scenario is validated before anything runs ([how a study is read](../studies.md)).",
        "",
        "*Default*: **required** keys must be given by the study, by one of its `base` files, or (for",
        "a train's keys) by `train_defaults`; *not set* marks an optional key without a default;",
        "*its defaults* a block whose every key has one. *Unit* `-` is dimensionless.",
        "",
    ]
    for title in keys.order:
        section = keys.sections[title]
        node = section["node"]
        cls = config.Scenario if title == top else _schema_class(title)
        heading = ("Study file (top level)" if title == top else title if cls is not None or " " in title
                   else f"`{title}`")
        lines += [f"## {heading} {{#{_anchor(title)}}}", ""]
        if title != top:
            lines += ["At " + ", ".join(f"`{w}`" if "`" not in w else f"`{w.split(' with ')[0]}` with "
                                        + w.split(" with ", 1)[1] for w in section["where"]) + ".", ""]
        if title == top:
            doc = ("A study file's top-level keys: the first six are one scenario's configuration "
                   "(`pipeline.config.Scenario`), the others say how the study is built from it.")
        else:
            doc = inspect.cleandoc(cls.__doc__) if cls is not None and cls.__doc__ else node.get("description", "")
        if doc:
            lines += [_cell(doc), ""]
        lines += ["| key | type | unit | default | description |", "| --- | --- | --- | --- | --- |"]
        for key, prop in node.get("properties", {}).items():
            path = f"{section['where'][0]}.{key}" if section["where"][0] else key
            unit, text = split_unit(prop.get("description", ""))
            lines.append(f"| `{key}` | {_cell(keys.type_of(prop, path))} | {_cell(unit)} | "
                         f"{_cell(_default(cls, key, prop))} | {_cell(text)} |")
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# The command line


def _help(argv: list[str]) -> str:
    from pipeline import cli

    out = io.StringIO()
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            cli.main(argv)
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns
    return out.getvalue().rstrip()


def cli_commands() -> list[str]:
    """The commands of ``python -m pipeline``, as its usage line lists them."""
    match = re.search(r"\{([a-z,]+)\}", _help(["--help"]))
    assert match, "python -m pipeline --help lists no commands"
    return match.group(1).split(",")


def make_targets() -> list[tuple[str, str]]:
    """(target, what it does) of every Makefile target with a ``## `` comment."""
    text = (ROOT / "Makefile").read_text()
    return re.findall(r"^([a-z-]+):.*?## (.*)$", text, flags=re.MULTILINE)


def cli_reference() -> str:
    """The page of the command line: each command's --help, and the make targets."""
    lines = ["# Command line", "",
             "Generated from `pipeline/cli.py` and the `Makefile` each time the site is built.",
             "Run from the repository's root with the virtual environment's Python",
             "(`.venv/bin/python -m pipeline ...`, or `make study STUDY=<name>`).", "",
             "## `python -m pipeline`", "", "```text", _help(["--help"]), "```", ""]
    for command in cli_commands():
        lines += [f"## `python -m pipeline {command}`", "", "```text", _help([command, "--help"]), "```", ""]
    lines += ["## make targets", "",
              "`make` alone lists these and the studies. Every target builds `.venv` from",
              "`pyproject.toml` on first use and reuses it after.", "",
              "| target | what it does |", "| --- | --- |"]
    lines += [f"| `make {name}` | {_cell(text)} |" for name, text in make_targets()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# The result tables, from pipeline.output.tables

# A column's unit is in its name (pipeline/output/tables.py): the longest suffix wins.
_SUFFIX_UNITS = {"_MJ": "MJ", "_m": "m", "_s": "s", "_V": "V", "_A": "A", "_W": "W", "_N": "N",
                 "_mps": "m/s", "_kmh": "km/h", "_kg": "kg", "_ohm": "ohm"}
_ROWS = {"summary": "one row per scenario; a sweep's swept values follow `scenario_id` as columns",
         "trains": "one row per scenario, train and time step (states at the step's start)",
         "substations": "one row per scenario, substation and time step",
         "storages": "one row per scenario, wayside storage and time step (empty without storages)",
         "sections": "one row per scenario, train and section of its route (between two stops)",
         "iterations": "one row per Algorithm III scenario and outer iteration: its stopping rule (g) "
                       "(no rows for the exact methods)"}


def column_unit(name: str, dtype: str) -> str:
    """The unit a column's name carries; '-' for a number without one, '' for text."""
    if dtype == "string":
        return ""
    for suffix in sorted(_SUFFIX_UNITS, key=len, reverse=True):
        if name.endswith(suffix):
            return _SUFFIX_UNITS[suffix]
    return "-"


def _table_notes() -> dict[str, list[tuple[list[str], str]]]:
    """The comments of each table's definition in pipeline/output/tables.py: by
    table name, (the columns each comment is about, its text). A comment on a
    line is about that line's columns; one above a line, about the columns
    of that line it names, or all of them if it names none."""
    notes: dict[str, list[tuple[list[str], str]]] = {}
    table, pending = None, []
    for line in (ROOT / "pipeline" / "output" / "tables.py").read_text().splitlines():
        start = re.match(r"^[A-Z_]+ = Table\(\"(\w+)\"", line)
        if start:
            table, pending = start.group(1), []
            notes[table] = []
            continue
        if table is None:
            continue
        if line.startswith("}"):
            table = None
            continue
        stripped = line.strip()
        if stripped.startswith("#"):
            pending.append(stripped.lstrip("# "))
            continue
        columns = re.findall(r"\"(\w+)\":", line)
        code, _, comment = line.partition("#")
        if pending:  # a comment above a line: of the columns it names, else of the line's
            text = " ".join(pending)
            named = [c for c in columns if re.search(rf"\b{c}\b", text)]
            notes[table].append((named or columns, text))
            pending = []
        if comment.strip():
            notes[table].append((columns, comment.strip()))
    return notes


def tables_reference() -> str:
    """The page of the result tables: per table its rows, and each column's dtype and unit."""
    from pipeline.output import tables

    notes = _table_notes()
    lines = ["# Result tables", "",
             "Generated from `pipeline/output/tables.py` each time the site is built. `python -m pipeline run`",
             "writes them as Parquet files to `results/<study>/`; each file carries, in its Parquet",
             "metadata, the resolved configs, the scenario ids, the git revision and the package",
             "versions (`pipeline/output/io.py`). A column's unit is in its name; `-` marks a number without",
             "one (a share, a command, a count). `string` columns are text; `Int64` columns are",
             "integers that are empty where a failed scenario has none.", ""]
    for table in (tables.SUMMARY, *tables.STEP_TABLES):
        if table.name not in _ROWS:
            raise KeyError(f"docs/gen_reference.py: say what a row of the table {table.name!r} is (_ROWS)")
        lines += [f"## `{table.file}` {{#{table.name}}}", "", _ROWS[table.name][0].upper() + _ROWS[table.name][1:]
                  + ".", "", "| column | dtype | unit |", "| --- | --- | --- |"]
        lines += [f"| `{name}` | `{dtype}` | {column_unit(name, dtype)} |" for name, dtype in table.columns.items()]
        lines.append("")
        if notes.get(table.name):
            lines += ["Notes in the table's definition:", ""]
            lines += [f"- {', '.join(f'`{c}`' for c in columns)}: {_cell(text)}" for columns, text in
                      notes[table.name]]
            lines.append("")
    lines += ["The energy columns of the summary (`energy_MJ` is J, the objective) are defined",
              "term by term in [the model](../model.md#3-the-objective-eqns-1-7-11).", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Performance, from make bench's results/bench/bench.json where there is one

BENCH = ROOT / "results" / "bench" / "bench.json"
BENCH_MARK = "<!-- bench.json -->"  # where explanation/performance.md takes the table
_BENCH_COLUMNS = ("case", "method", "wall_s", "wall_min_s", "wall_max_s", "iterations", "evaluations",
                  "energy_MJ", "converged")


def bench_section(path: Path = BENCH) -> str:
    """The records of ``path`` (``make bench``) as a Markdown table, or how to
    make them where the file is absent or unreadable."""
    import json

    try:
        records = json.loads(Path(path).read_text())["records"]
    except (OSError, ValueError, KeyError, TypeError):
        return ("No `results/bench/bench.json` was there when this page was built. `make bench` measures "
                "and writes it (the cases above; `BENCH_ARGS=\"--robustness --phase-sweep --scale\"` adds "
                "the whole studies and the scale grid, which take long), and the next `make docs` shows "
                "it here.")

    def cell(value: object) -> str:
        if isinstance(value, float):
            return f"{value:.4g}"
        return "" if value is None else _cell(str(value))

    lines = [f"From `results/bench/bench.json` as it was when this page was built ({len(records)} records; "
             "medians over the repeats, wall times in s on the machine `make bench` ran on):", "",
             "| " + " | ".join(_BENCH_COLUMNS) + " |", "|" + " --- |" * len(_BENCH_COLUMNS)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in _BENCH_COLUMNS) + " |" for r in records
              if isinstance(r, dict)]
    return "\n".join(lines) + "\n"


def on_page_markdown(markdown: str, page: typing.Any, config: typing.Any, files: typing.Any) -> str:
    """MkDocs hook: the benchmark table into the performance page."""
    if page.file.src_uri == "explanation/performance.md":
        return markdown.replace(BENCH_MARK, bench_section())
    return markdown


PAGES: dict[str, typing.Callable[[], str]] = {
    "reference/study_keys.md": yaml_reference,
    "reference/cli.md": cli_reference,
    "reference/tables.md": tables_reference,
}


def on_files(files: typing.Any, config: typing.Any) -> typing.Any:
    """MkDocs hook: add the generated pages to the site's files."""
    from mkdocs.structure.files import File

    for uri, generate in PAGES.items():
        files.append(File.generated(config, uri, content=generate()))
    return files
