"""Fuzz: random mutations of every shipped study are either valid or refused
with StudyError (file, dotted path, value), never a traceback.

``RUNCURVE_FUZZ`` mutants per study (default 40 in ``make test``; ``make
fuzz`` runs 500). Each mutant is loaded in smoke form, as ``validate
--smoke`` would, so the minimum-running-time checks run too.
"""
from __future__ import annotations

import copy
import math
import os
import random
from pathlib import Path

import pytest
import yaml

from pipeline import config
from pipeline.run import calibrate
from pipeline.study import loading as study

ROOT = Path(__file__).resolve().parents[2]
STUDIES = sorted((ROOT / "studies").glob("*.yaml"))
COUNT = int(os.environ.get("RUNCURVE_FUZZ", "40"))
ODD_VALUES = [None, "x", "", -1, 0, 1e12, -1e12, math.nan, math.inf, True, [], {}, [1, 2], {"a": 1}, "1.5"]


def places(node, path=()):
    """Every (path, value) below ``node``, mappings and lists included."""
    yield path, node
    if isinstance(node, dict):
        for key, value in node.items():
            yield from places(value, (*path, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield from places(value, (*path, index))


def mutate(raw: dict, rng: random.Random) -> tuple[dict, str]:
    """One random change: a value replaced by an odd one or a scaled number,
    a key dropped or added, a list item duplicated or dropped."""
    mutant = copy.deepcopy(raw)
    path, value = rng.choice([p for p in places(mutant) if p[0]])
    parent = mutant
    for part in path[:-1]:
        parent = parent[part]
    last = path[-1]
    kind = rng.choice(["odd", "scale", "drop", "add", "duplicate"])
    if kind == "scale" and isinstance(value, (int, float)) and not isinstance(value, bool):
        parent[last] = value * rng.choice([-1.0, 0.0, 0.5, 1.5, 100.0, 1e-6])
    elif kind == "drop" and isinstance(parent, dict):
        del parent[last]
    elif kind == "add" and isinstance(value, dict):
        value[rng.choice(["typo_key", "name", "model", "value", "start_m"])] = rng.choice(ODD_VALUES)
    elif kind == "duplicate" and isinstance(value, list) and value:
        value.append(copy.deepcopy(rng.choice(value)))
    else:
        kind = "odd"
        parent[last] = copy.deepcopy(rng.choice(ODD_VALUES))
    return mutant, f"{kind} at {'.'.join(map(str, path))}"


def absolute_paths(raw: dict, folder: Path) -> dict:
    """The study with its ``base`` and ``open_data`` paths made absolute, so a copy loads from anywhere."""
    raw = copy.deepcopy(raw)
    if isinstance(raw.get("base"), str):
        raw["base"] = str(folder / raw["base"])
    for key, value in raw.get("open_data", {}).items():
        raw["open_data"][key] = str(folder / value)
    return raw


@pytest.mark.parametrize("path", STUDIES, ids=[p.stem for p in STUDIES])
def test_mutated_studies_are_valid_or_refused_clearly(path, tmp_path):
    rng = random.Random(f"fuzz {path.name}")
    original = absolute_paths(yaml.safe_load(path.read_text()), path.parent)
    failures = []
    for i in range(COUNT):
        mutant, what = mutate(original, rng)
        target = tmp_path / f"mutant_{i}.yaml"
        try:
            target.write_text(yaml.safe_dump(mutant))
            if calibrate.is_calibration(target):
                calibrate.read(target)
            else:
                study.load(target, smoke=True)
        except config.StudyError as error:
            assert error.problems and all(isinstance(p, str) and p for p in error.problems), what
        except Exception as error:  # noqa: BLE001 - any other exception is the defect this test finds
            failures.append(f"{what}: {type(error).__name__}: {error}")
        finally:
            target.unlink(missing_ok=True)
    assert not failures, failures[:10]
