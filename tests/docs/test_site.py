"""The docs site without building it: no page links to a file that is not
there, the nav lists every page, and the generated reference pages
(docs/gen_reference.py, called directly) list every schema field and every
table column. `make docs` builds the site itself, strictly."""
from __future__ import annotations

import importlib.util
import re
import typing
from pathlib import Path

import pytest
import yaml
from pydantic import BaseModel

from pipeline import config
from pipeline.output import tables
from pipeline.study import json_schema

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _generator()
PAGES = sorted(DOCS.rglob("*.md"))
# [text](target) and ![alt](target), the target up to a space (a title) or the closing parenthesis
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _prose(markdown: str) -> str:
    """``markdown`` without its fenced code blocks and inline code, where a link is no link."""
    markdown = re.sub(r"^\s*(```|~~~).*?^\s*\1", "", markdown, flags=re.MULTILINE | re.DOTALL)
    return re.sub(r"`[^`\n]*`", "", markdown)


def relative_links(markdown: str) -> list[str]:
    """The targets of the relative links of a page, without their anchors."""
    targets = []
    for target in LINK.findall(_prose(markdown)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith(("#", "/")):
            continue  # a URL, mailto:, an anchor on the page itself, or an absolute path
        targets.append(target.split("#", 1)[0])
    return targets


def _missing(page: Path, markdown: str, generated: bool = True) -> list[str]:
    """The relative links of ``page`` to no file; with ``generated``, a page the
    site generates (docs/gen_reference.py) counts as there."""
    made = {(DOCS / uri).resolve() for uri in GEN.PAGES} if generated else set()
    return [target for target in relative_links(markdown)
            if not (page.parent / target).exists() and (page.parent / target).resolve() not in made]


def test_the_link_finder_finds_links_and_skips_code():
    text = ("See [the model](model.md#2-the-dc-feeding-circuit-eqn-9) and ![a figure](img/a.png \"title\"),\n"
            "[a site](https://example.org), [here](#below), `[not](a_link.md)`\n"
            "```python\nx = [1](2)\n```\n")
    assert relative_links(text) == ["model.md", "img/a.png"]


def test_the_pages_are_found():
    assert DOCS / "index.md" in PAGES and DOCS / "model.md" in PAGES and len(PAGES) >= 15


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(DOCS)) for p in PAGES])
def test_no_page_links_to_a_missing_file(page):
    assert _missing(page, page.read_text()) == []


def test_the_readme_links_only_to_files_that_exist():
    readme = ROOT / "README.md"
    links = relative_links(readme.read_text())
    assert any(link.startswith("docs/") for link in links)
    # read on its own, not in the site: the generated pages are not there
    assert _missing(readme, readme.read_text(), generated=False) == []


@pytest.mark.parametrize("uri", sorted(GEN.PAGES))
def test_no_generated_page_links_to_a_missing_file(uri):
    assert _missing(DOCS / uri, GEN.PAGES[uri]()) == []


def _nav_pages(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [page for item in node for page in _nav_pages(item)]
    if isinstance(node, dict):
        return [page for value in node.values() for page in _nav_pages(value)]
    return []


def test_the_nav_lists_every_page_and_only_pages_that_exist():
    nav = _nav_pages(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"])
    written = {str(p.relative_to(DOCS)) for p in PAGES}
    assert len(nav) == len(set(nav))
    assert set(nav) == written | set(GEN.PAGES)
    assert not written & set(GEN.PAGES), "a generated page would overwrite a written one"


# --- the generated study-key reference ------------------------------------------------------

def _schema_classes(annotation: object) -> list[type[BaseModel]]:
    """The pydantic classes an annotation holds, through lists, unions, Optional and Annotated."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [cls for arg in typing.get_args(annotation) for cls in _schema_classes(arg)]


def nested_classes(root: type[BaseModel]) -> list[type[BaseModel]]:
    """Every schema class reachable from ``root``'s fields, at any depth."""
    found: list[type[BaseModel]] = []
    todo = [root]
    while todo:
        cls = todo.pop()
        for field in cls.model_fields.values():
            for nested in _schema_classes(field.annotation):
                if nested not in found and nested is not root:
                    found.append(nested)
                    todo.append(nested)
    return found


def sections(markdown: str) -> dict[str, str]:
    """Each ``## `` section of a page by its anchor ({#id}), its text up to the next."""
    parts = re.split(r"^## .*?\{#([\w-]+)\}\s*$", markdown, flags=re.MULTILINE)
    return dict(zip(parts[1::2], parts[2::2]))


def keys_of(section: str) -> set[str]:
    return set(re.findall(r"^\| `([^`]+)` \|", section, flags=re.MULTILINE))


@pytest.fixture(scope="module")
def study_keys():
    return sections(GEN.yaml_reference())


def test_the_scenarios_nested_classes_are_found():
    names = {cls.__name__ for cls in nested_classes(config.Scenario)}
    assert {"Feeding", "Substation", "Inverter", "Storage", "Line", "Train", "Stop", "PassingPoint", "Car",
            "ParametricTraction", "ForceTable", "PowerLimited", "ParametricBrake", "JnrEmuResistance",
            "DavisResistance", "TunnelResistance", "Numerics", "BaselineDriver", "Optimizer", "DepartureWindow",
            "Timetable"} <= names


@pytest.mark.parametrize("cls", [*nested_classes(config.Scenario), config.Calibration, config.CalibrationCase,
                                 config.CalibrationParameter, config.Reference, config.Service],
                         ids=lambda cls: cls.__name__)
def test_the_key_reference_lists_every_field_of_every_schema_class(study_keys, cls):
    section = study_keys.get(cls.__name__.lower())
    assert section is not None, f"no section for {cls.__name__}"
    assert set(cls.model_fields) <= keys_of(section)
    for key in cls.model_fields:  # a row with a type, and its default or 'required'
        row = re.search(rf"^\| `{key}` \| (.*?) \| (.*?) \| (.*?) \| (.*) \|$", section, flags=re.MULTILINE)
        kind, _, default, description = row.groups()
        assert kind.strip() and default.strip() and description.strip(), row.group(0)


def test_the_key_reference_lists_every_top_level_key(study_keys):
    top = keys_of(study_keys["study-file"])
    assert set(config.Scenario.model_fields) <= top
    assert set(json_schema.study_json_schema()["properties"]) == top


def test_the_key_reference_gives_units_defaults_and_requirement(study_keys):
    rows = study_keys["numerics"]
    assert re.search(r"^\| `time_step_s` \| number > 0 \| s \| `0\.1` \|", rows, flags=re.MULTILINE)
    assert re.search(r"^\| `departure_s` \| number >= 0 or \[DepartureWindow\]\(#departurewindow\) \| s \| required \|",
                     study_keys["train"], flags=re.MULTILINE)
    assert re.search(r"^\| `max_speed_kmh` \| number > 0 or none \| km/h \| none \| .*; none for the line's",
                     study_keys["train"], flags=re.MULTILINE)


@pytest.mark.parametrize("text, unit, rest", [
    ("Departure time [s].", "s", "Departure time."),
    ("Its own top speed [km/h]; none for the line's.", "km/h", "Its own top speed; none for the line's."),
    ("Dotted path, e.g. trains[*].eta_braking.", "", "Dotted path, e.g. trains[*].eta_braking."),
    ("A step, clipped into [lower, upper].", "", "A step, clipped into [lower, upper]."),
])
def test_a_unit_is_read_from_the_end_of_a_description(text, unit, rest):
    assert GEN.split_unit(text) == (unit, rest)


# --- the other generated pages ---------------------------------------------------------------

def test_the_table_reference_lists_every_column_with_its_unit():
    page = sections(GEN.tables_reference())
    for table in (tables.SUMMARY, *tables.STEP_TABLES):
        assert set(table.columns) <= keys_of(page[table.name]), table.name
    assert re.search(r"^\| `energy_MJ` \| `float64` \| MJ \|$", page["summary"], flags=re.MULTILINE)
    assert re.search(r"^\| `speed_mps` \| `float64` \| m/s \|$", page["trains"], flags=re.MULTILINE)


def test_the_cli_reference_has_every_command_and_make_target():
    page = GEN.cli_reference()
    assert {"validate", "run", "report", "simulate", "schema"} <= set(GEN.cli_commands())
    assert "--scheduler" in page and "`make docs`" in page and "`make study`" in page


def test_the_performance_page_says_how_to_measure_without_a_bench_file(tmp_path):
    assert "make bench" in GEN.bench_section(tmp_path / "absent.json")
    (tmp_path / "bench.json").write_text('{"records": [{"case": "paper t_s = 90 s", "method": "lbfgsb", '
                                         '"wall_s": 12.5, "iterations": 1007, "converged": true}]}')
    assert "| paper t_s = 90 s | lbfgsb | 12.5 |" in GEN.bench_section(tmp_path / "bench.json")
    assert GEN.BENCH_MARK in (DOCS / "explanation" / "performance.md").read_text()
