"""A line from CSV tables (pipeline.importers.line_csv): the same scenario as the YAML
lists, and every bad table refused with its file, row, column and value."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from pipeline import cli, config
from pipeline.importers import line_csv
from pipeline.run import runner
from pipeline.study import json_schema
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "base" / "ko_miyatake_2006.yaml"

TRAINS = ("trains:\n"
          "  - {name: train_1, origin_m: 0.0, destination_m: 2180.0, departure_s: 0.0}\n"
          "  - {name: train_2, origin_m: 2180.0, destination_m: 0.0, departure_s: 90.0}\n")
# The same line twice: as YAML lists and as the CSV tables below.
YAML_LINE = ("line:\n"
             "  grade_permille: [{start_m: 0.0, value: 0.0}, {start_m: 800.0, value: 2.5},\n"
             "                   {start_m: 1500.0, value: -3.5}]\n"
             "  speed_limit_kmh: [{start_m: 0.0, value: 100.0}, {start_m: 1900.0, value: 90.0}]\n"
             "  stations: [{name: A, position_m: 0.0}, {name: B, position_m: 1200.0},"
             " {name: C, position_m: 2180.0}]\n"
             "feeding:\n"
             "  substations: [{position_m: 0.0, emf_V: 1500.0, resistance_ohm: 0.05},\n"
             "                {position_m: 2180.0, emf_V: 1500.0, resistance_ohm: 0.06}]\n")
CSV_LINE = ("line:\n"
            "  grades_csv: lines/grades.csv\n"
            "  speed_limits_csv: lines/limits.csv\n"
            "  stations_csv: lines/stations.csv\n"
            "feeding:\n"
            "  substations_csv: lines/substations.csv\n")
TABLES = {
    "grades.csv": "position_m,grade_permille\n0.0,0.0\n800.0,2.5\n1500,-3.5\n",
    # columns in another order, spaces around cells, a BOM, CRLF and blank rows at the end
    "limits.csv": "\ufeffspeed_limit_kmh, position_m\r\n100, 0\r\n90.0, 1900.0\r\n\r\n,\r\n",
    "stations.csv": "name,position_m\nA,0\nB,1200\nC,2180\n",
    "substations.csv": "position_m,emf_V,resistance_ohm\n0,1500,0.05\n2180,1500,0.06\n",
}
KEY_OF = {"grades.csv": "grades_csv", "limits.csv": "speed_limits_csv", "stations.csv": "stations_csv",
          "substations.csv": "substations_csv"}


@pytest.fixture
def folder(tmp_path):
    """A study folder: the paper's base file under base/, the tables under lines/."""
    (tmp_path / "base").mkdir()
    shutil.copy(BASE, tmp_path / "base" / BASE.name)
    (tmp_path / "lines").mkdir()
    for name, text in TABLES.items():
        (tmp_path / "lines" / name).write_text(text, newline="")
    return tmp_path


def _study(folder: Path, body: str, name: str = "study.yaml") -> Path:
    path = folder / name
    path.write_text(f"base: base/{BASE.name}\n" + body + TRAINS)
    return path


def _table(folder: Path, name: str, content: str | bytes) -> Path:
    """``lines/<name>`` holding ``content``, and a study reading it as its kind of table."""
    path = folder / "lines" / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, newline="")
    block = "feeding" if name == "substations.csv" else "line"
    return _study(folder, f"{block}:\n  {KEY_OF[name]}: lines/{name}\n")


def _problems(path: Path) -> list[str]:
    with pytest.raises(config.StudyError) as raised:
        study.read_study(path)
    return raised.value.problems


def _in_order(text: str, fragments: list[str]) -> None:
    at = 0
    for fragment in fragments:
        found = text.find(fragment, at)
        assert found >= 0, f"{fragment!r} not in (after {at}): {text}"
        at = found + len(fragment)


# --- the round trip ---------------------------------------------------------

def test_csv_tables_give_the_yaml_lists(folder):
    from_csv = study.read_study(_study(folder, CSV_LINE, "csv.yaml"))
    from_yaml = study.read_study(_study(folder, YAML_LINE, "yaml.yaml"))
    assert from_csv == from_yaml
    assert not any(key.endswith("_csv") for block in ("line", "feeding") for key in from_csv[block])
    assert from_csv["line"]["speed_limit_kmh"] == [{"start_m": 0.0, "value": 100.0},
                                                   {"start_m": 1900.0, "value": 90.0}]
    assert from_csv["line"]["stations"][1] == {"name": "B", "position_m": 1200.0}


def test_csv_study_loads_to_the_yaml_scenario(folder):
    (from_csv,) = study.load(_study(folder, CSV_LINE, "csv.yaml")).scenarios
    (from_yaml,) = study.load(_study(folder, YAML_LINE, "yaml.yaml")).scenarios
    assert from_csv.scenario_id == from_yaml.scenario_id
    # what a run records (io.provenance of spec.resolved): the lists, not the file names
    assert from_csv.resolved == from_yaml.resolved


def test_the_base_files_own_lists_are_replaced_by_the_studys_tables(folder):
    raw = study.read_study(_table(folder, "grades.csv", TABLES["grades.csv"]))
    assert raw["line"]["grade_permille"][1] == {"start_m": 800.0, "value": 2.5}  # the base says level
    assert raw["line"]["speed_limit_kmh"] == [{"start_m": 0.0, "value": 100.0}]  # the base's, kept


def test_a_base_files_table_is_relative_to_the_base_file(folder):
    (folder / "base" / "grades.csv").write_text(TABLES["grades.csv"])
    (folder / "base" / "line.yaml").write_text(f"base: {BASE.name}\nline: {{grades_csv: grades.csv}}\n")
    path = folder / "study.yaml"
    path.write_text("base: base/line.yaml\n" + TRAINS)
    assert len(study.read_study(path)["line"]["grade_permille"]) == 3


def test_a_station_named_by_digits_stays_a_name(folder):
    raw = study.read_study(_table(folder, "stations.csv", "name,position_m\n1,0\n02,1200\n"))
    assert raw["line"]["stations"] == [{"name": "1", "position_m": 0.0}, {"name": "02", "position_m": 1200.0}]


def test_a_quoted_cell_may_hold_a_comma(folder):
    raw = study.read_study(_table(folder, "stations.csv", 'name,position_m\n"Bank, east",0\nB,1200\n'))
    assert raw["line"]["stations"][0]["name"] == "Bank, east"


def test_the_tables_values_go_through_the_schema(folder):
    path = _table(folder, "limits.csv", "position_m,speed_limit_kmh\n0,100\n1000,0\n")
    with pytest.raises(config.StudyError, match=r"line: speed_limit_kmh values must be > 0"):
        study.load(path)


# --- bad tables: file, row, column (and cell), value --------------------------

GRADES = "position_m,grade_permille\n"
# kind -> (table file, its content, fragments its one message holds in order;
# {csv} is the table's path)
BAD = {
    "a word for a number": ("grades.csv", GRADES + "0,0\n500,steep\n",
                            ["{csv}: row 3, column grade_permille (cell B3): must be a finite number",
                             "(got 'steep')"]),
    "NaN": ("grades.csv", GRADES + "0,0\n500,nan\n", ["{csv}: row 3, column grade_permille (cell B3)",
                                                      "finite number", "(got 'nan')"]),
    "an infinite position": ("grades.csv", GRADES + "0,0\ninf,1\n",
                             ["{csv}: row 3, column position_m (cell A3)", "finite number", "(got 'inf')"]),
    "a decimal comma": ("grades.csv", GRADES + '0,0\n500,"1,5"\n',
                        ["{csv}: row 3, column grade_permille (cell B3)", "decimal comma", "(got '1,5')"]),
    "an empty cell": ("grades.csv", GRADES + "0,0\n500,\n",
                      ["{csv}: row 3, column grade_permille (cell B3): empty cell"]),
    "an empty station name": ("stations.csv", "name,position_m\nA,0\n  ,1200\n",
                              ["{csv}: row 3, column name (cell A3): empty cell"]),
    "a bad substation resistance": ("substations.csv", "position_m,emf_V,resistance_ohm\n0,1500,0.05 ohm\n",
                                    ["{csv}: row 2, column resistance_ohm (cell C2)", "(got '0.05 ohm')"]),
    "a repeated position": ("grades.csv", GRADES + "0,0\n500,1\n500,2\n",
                            ["{csv}: row 4, column position_m (cell A4): positions must increase strictly",
                             "(got 500 after 500 in row 3)"]),
    "a position going back": ("limits.csv", "position_m,speed_limit_kmh\n0,100\n900,80\n300,60\n",
                              ["{csv}: row 4, column position_m (cell A4)", "(got 300 after 900 in row 3)"]),
    "stations out of order": ("stations.csv", "name,position_m\nA,0\nC,2180\nB,1200\n",
                              ["{csv}: row 4, column position_m (cell B4)", "(got 1200 after 2180 in row 3)"]),
    "a row too long": ("grades.csv", GRADES + "0,0\n500,1,2\n",
                       ["{csv}: row 3: 3 cells, but the header names 2 columns", "(got ['500', '1', '2'])"]),
    "a row too short": ("substations.csv", "position_m,emf_V,resistance_ohm\n0,1500\n",
                        ["{csv}: row 2: 2 cells, but the header names 3 columns", "(got ['0', '1500'])"]),
    "a blank row inside": ("grades.csv", GRADES + "0,0\n\n500,1\n", ["{csv}: row 3: blank row inside the table"]),
    "a header only": ("grades.csv", GRADES + "\n\n", ["{csv}: no data rows", "position_m, grade_permille"]),
    "an empty file": ("grades.csv", "", ["{csv}: empty file", "position_m, grade_permille"]),
    "blank lines only": ("limits.csv", "\n\n", ["{csv}: empty file", "position_m, speed_limit_kmh"]),
    "an unknown column": ("grades.csv", "position_m,grade_permille,comment\n0,0,flat\n",
                          ["{csv}: row 1, column C: unknown column 'comment'",
                           "(allowed: position_m, grade_permille)"]),
    "a column without a name": ("grades.csv", "position_m,grade_permille,\n0,0,\n",
                                ["{csv}: row 1, column C: a column without a name",
                                 "columns: position_m, grade_permille"]),
    "a column twice": ("stations.csv", "name,position_m,name\nA,0,B\n",
                       ["{csv}: row 1, column C: column 'name' is also column A"]),
    "a column without its unit": ("limits.csv", "position_m,speed_limit\n0,100\n",
                                  ["{csv}: row 1, column B: unknown column 'speed_limit'",
                                   "did you mean 'speed_limit_kmh'?", "(allowed: position_m, speed_limit_kmh)",
                                   "{csv}: row 1: missing column 'speed_limit_kmh'"]),
    "a missing column": ("substations.csv", "position_m,emf_V\n0,1500\n",
                         ["{csv}: row 1: missing column 'resistance_ohm'",
                          "the header must name position_m, emf_V, resistance_ohm"]),
    "semicolons for commas": ("grades.csv", "position_m;grade_permille\n0;0\n",
                              ["{csv}: row 1: one column named 'position_m;grade_permille'",
                               "not separated by commas"]),
    "not UTF-8": ("stations.csv", "name,position_m\nZürich,0\n".encode("cp1252"),
                  ["{csv}: not UTF-8 text (byte 17", "CSV UTF-8"]),
    "a quote left open": ("grades.csv", GRADES + '0,0\n"500,1\n', ["{csv}: row 3: not valid CSV"]),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_a_bad_table_is_refused_with_its_file_row_column_and_value(kind, folder):
    name, content, fragments = BAD[kind]
    csv_path = folder / "lines" / name
    problems = _problems(_table(folder, name, content))
    assert all(p.startswith(f"{csv_path}: ") for p in problems), problems
    _in_order("\n".join(problems), [f.format(csv=csv_path) for f in fragments])


def test_every_bad_cell_of_every_table_is_reported_at_once(folder):
    (folder / "lines" / "grades.csv").write_text(GRADES + "0,x\n500,\n")
    (folder / "lines" / "substations.csv").write_text("position_m,emf_V,resistance_ohm\n0,1500,-\n")
    problems = _problems(_study(folder, CSV_LINE))
    assert [p.split(": ")[1] for p in problems] == [
        "row 2, column grade_permille (cell B2)", "row 3, column grade_permille (cell B3)",
        "row 2, column resistance_ohm (cell C2)"]


def test_a_table_of_bad_cells_is_cut_short(folder):
    problems = _problems(_table(folder, "grades.csv", GRADES + "".join(f"{k},x\n" for k in range(50))))
    assert len(problems) == line_csv.MAX_PROBLEMS_PER_TABLE + 1
    assert problems[-1].endswith(f"... and {50 - line_csv.MAX_PROBLEMS_PER_TABLE} more problems in this table")


# --- bad keys: the study file and the key -------------------------------------

def test_a_missing_table_names_the_key_and_where_it_looked(folder):
    path = _study(folder, "line: {grades_csv: lines/no_such.csv}\n")
    (problem,) = _problems(path)
    assert problem == (f"{path}: line.grades_csv: no such file: 'lines/no_such.csv' "
                       f"(looked for {folder / 'lines' / 'no_such.csv'})")


def test_a_folder_for_a_table(folder):
    (problem,) = _problems(_study(folder, "feeding: {substations_csv: lines}\n"))
    assert "feeding.substations_csv: is not a file: 'lines'" in problem


def test_an_unreadable_table(folder, monkeypatch):
    def refuse(path):
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(Path, "read_bytes", refuse)
    (problem,) = _problems(_table(folder, "grades.csv", TABLES["grades.csv"]))
    assert problem == f"{folder / 'lines' / 'grades.csv'}: cannot read the CSV file (Permission denied)"


def test_a_table_name_that_is_not_text(folder):
    (problem,) = _problems(_study(folder, "line: {stations_csv: 3}\n"))
    assert problem.endswith("line.stations_csv: must be the name of a CSV file (got 3)")


def test_a_table_beside_the_list_it_replaces_is_refused_naming_both(folder):
    path = _study(folder, "line:\n  grades_csv: lines/grades.csv\n  grade_permille: [{start_m: 0.0, value: 1.0}]\n")
    (problem,) = _problems(path)
    assert problem == (f"{path}: line.grades_csv: give line.grades_csv or line.grade_permille, not both "
                       f"(got 'lines/grades.csv' and a line.grade_permille list)")


@pytest.mark.parametrize("block, key, hint", [
    ("line", "grade_csv", "did you mean 'grades_csv'?"),
    ("line", "substations_csv", "it belongs under feeding"),
    ("feeding", "storages_csv", "allowed: substations_csv"),
])
def test_an_unknown_csv_key(folder, block, key, hint):
    path = _study(folder, f"{block}: {{{key}: lines/grades.csv}}\n")
    assert _problems(path) == [f"{path}: {block}.{key}: unknown CSV key; {hint}"]


# --- the command line ---------------------------------------------------------

def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): (p.read_bytes() if p.is_file() else None) for p in folder.rglob("*")}


def test_validate_and_run_refuse_a_bad_table_before_compute(folder, capsys, monkeypatch):
    (folder / "lines" / "grades.csv").write_text(GRADES + "0,0\n500,steep\n")
    path = _study(folder, CSV_LINE)
    monkeypatch.chdir(folder)  # a results/ written relative to the working folder would land here
    computed = []
    monkeypatch.setattr(runner, "warm_up", lambda specs: computed.append(specs))
    monkeypatch.setattr(runner, "run_scenario", lambda spec: computed.append(spec))
    before = _snapshot(folder)
    for command in (["validate", str(path)], ["run", str(path), "--executor", "serial"]):
        assert cli.main(command) == 2, command
        captured = capsys.readouterr()
        assert captured.out == "" and "Traceback" not in captured.err
        assert captured.err == (f"{folder / 'lines' / 'grades.csv'}: row 3, column grade_permille (cell B3): "
                                f"must be a finite number (got 'steep')\n")
    assert computed == []
    assert _snapshot(folder) == before  # no results/ either


# --- the JSON schema editors check study files against ----------------------

def test_the_csv_keys_are_in_the_json_schema():
    generated = json_schema.study_json_schema()["$defs"]
    stored = json.loads((ROOT / "studies" / "schema.json").read_text())["$defs"]
    for table in line_csv.TABLES:
        block = {"line": "Line", "feeding": "Feeding"}[table.block]
        entry = generated[block]["properties"][table.key]
        assert entry["type"] == "string" and ", ".join(table.columns) in entry["description"]
        assert stored[block]["properties"][table.key] == entry
