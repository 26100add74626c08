"""docs/model.md names the function that computes each equation: every name it
gives must exist, and no file of the repository cites anything outside it."""
from __future__ import annotations

import importlib
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BOOK = (ROOT / "docs" / "model.md").read_text()
# `kernels.train.advance_on_line`, `pipeline.optimize.Problem.net`, `pipeline.model.passing`
NAMES = sorted(set(re.findall(r"`((?:kernels|pipeline)(?:\.[A-Za-z_][A-Za-z0-9_]*)+)`", BOOK)))


def resolve(dotted: str) -> object:
    """The module, or attribute of the longest importable module prefix, that ``dotted`` names."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            value = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            value = getattr(value, name)
        return value
    raise ModuleNotFoundError(dotted)


def test_the_book_names_functions():
    assert len(NAMES) >= 40


@pytest.mark.parametrize("dotted", NAMES)
def test_every_name_in_the_book_exists(dotted):
    resolve(dotted)


@pytest.mark.parametrize("path", ["tests/pipeline/test_network_cases.py", "studies/base/ko_miyatake_2006.yaml",
                                  "docs/paper_reproduction.md"])
def test_files_the_book_points_to_exist(path):
    assert path in BOOK and (ROOT / path).is_file()


def test_no_tracked_file_cites_the_shared_folder():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    citing = [name for name in tracked.split() if name.endswith((".py", ".md", ".yaml"))
              and re.search(r"MODEL\.md|\.\./shared/", (ROOT / name).read_text(errors="replace"))
              and name != "tests/docs/test_model_book.py"]
    assert citing == []
