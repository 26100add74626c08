"""Result files: Parquet tables carrying their provenance, written atomically.

Every Parquet file holds, under the schema metadata key ``runcurve``, a JSON
record with the study, the resolved config of each scenario in it, their ids,
the git revision and the package versions, so a table found on its own still
says exactly what made it.
"""
from __future__ import annotations

import json
import os
import subprocess
import uuid
from collections.abc import Callable, Sequence
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

METADATA_KEY = b"runcurve"
PACKAGES = ("runcurve", "numpy", "scipy", "numba", "pandas", "pyarrow", "pydantic", "matplotlib")
REPO = Path(__file__).resolve().parents[2]


@lru_cache(maxsize=1)
def git_revision() -> str:
    """HEAD of the checkout the code runs from, '+dirty' if it has changes."""
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


@lru_cache(maxsize=1)
def package_versions() -> dict:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def provenance(study: str, scenarios: dict, **extra: object) -> dict:
    """The metadata record: ``scenarios`` maps scenario id -> resolved config."""
    return {"study": study, "scenario_ids": list(scenarios), "resolved": scenarios,
            "git_revision": git_revision(), "package_versions": package_versions(), **extra}


class WriteError(OSError):
    """A result file that could not be written (a full disk, a file-size
    limit, no permission): ``filename`` is the file meant, not the temporary
    one it was written through."""

    def __str__(self) -> str:
        return f"{self.filename}: cannot write ({self.strerror})"


def _reason(error: OSError) -> str:
    # pyarrow's message wraps the system's ("Error writing bytes to file. Detail: [errno 28] ...")
    return os.strerror(error.errno) if error.errno else (error.strerror or str(error))


def atomic_write(path: Path, write: Callable[[str], object]) -> None:
    """Call ``write`` on a temporary file in the same folder, then rename it
    to ``path``, so a crash or a full disk leaves either the old file or the
    new one, never half of one. Raises WriteError naming ``path``."""
    path = Path(path)
    temporary = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # A fresh name, the file made by ``write`` itself: mkstemp's file is
        # private (0600), and the rename would carry that onto every result.
        temporary = str(path.parent / f".{path.name}.{uuid.uuid4().hex}.tmp")
        write(temporary)
        os.replace(temporary, path)
    except BaseException as error:
        if temporary is not None:
            Path(temporary).unlink(missing_ok=True)
        if isinstance(error, OSError) and not isinstance(error, WriteError):
            raise WriteError(error.errno, _reason(error), str(path)) from error
        raise


def write_table(frame: pd.DataFrame, path: Path, record: dict) -> None:
    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[METADATA_KEY] = json.dumps(record, sort_keys=True, default=str).encode()
    atomic_write(Path(path), lambda tmp: pq.write_table(table.replace_schema_metadata(meta), tmp))


ROWS_PER_GROUP = 1 << 18  # rows gathered before each write of concat_tables: some 40 MB of a trains table
# and tables: each part's, however few its rows, holds some 70 kB (its
# columns' buffers), so one-row summaries gathered whole took 70 MB a thousand.
TABLES_PER_GROUP = 512


class _Unlike(Exception):
    """Tables of one name whose columns' types differ (a swept value an int in one, a float in another)."""


def concat_tables(sources: Sequence[Path], path: Path, record: dict) -> None:
    """The Parquet tables at ``sources``, one after another, as one table at
    ``path`` carrying ``record``: as pandas would concatenate them, but read
    and written a few at a time without pandas, so memory does not grow with
    their number (the trains table of 10 000 small scenarios is some 7
    million rows). Sources whose columns' types differ are joined by pandas."""
    schema = pq.read_schema(sources[0])
    meta = dict(schema.metadata or {})
    meta[METADATA_KEY] = json.dumps(record, sort_keys=True, default=str).encode()
    schema = schema.with_metadata(meta)

    def write(temporary: str) -> None:
        # The record goes into the file once, from the writer's schema: the
        # parts keep their own (a study's record grows with its scenarios,
        # some 24 MB for 10 000, and a copy a group of rows added up).
        with pq.ParquetWriter(temporary, schema) as writer:
            gathered: list[pa.Table] = []
            rows = 0
            for source in sources:
                with pq.ParquetFile(source) as part:
                    table = part.read()
                if not table.schema.equals(schema, check_metadata=False):
                    raise _Unlike(source)
                gathered.append(table)
                rows += table.num_rows
                if rows >= ROWS_PER_GROUP or len(gathered) >= TABLES_PER_GROUP:
                    writer.write_table(pa.concat_tables(gathered))
                    gathered, rows = [], 0
            if gathered:
                writer.write_table(pa.concat_tables(gathered))

    try:
        atomic_write(Path(path), write)
    except _Unlike:
        write_table(pd.concat([pd.read_parquet(s) for s in sources], ignore_index=True), path, record)


def read_record(path: Path) -> dict:
    """The ``runcurve`` metadata record of a Parquet file."""
    meta = pq.read_schema(path).metadata or {}
    return json.loads(meta.get(METADATA_KEY, b"{}"))


def write_arrays(path: Path, **arrays: np.ndarray) -> None:
    """Named arrays as one .npz file, written whole or not at all."""
    def write(temporary: str) -> None:
        with open(temporary, "wb") as handle:  # a handle, so numpy does not add ".npz" to the name
            np.savez(handle, **arrays)
    atomic_write(Path(path), write)


def write_text(path: Path, text: str) -> None:
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))


# libyaml's emitter where PyYAML was built with it: the pure-Python one took
# 7 of the 33 s that assembling a study of 1000 scenarios took (resolved.yaml).
_SAFE_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def write_yaml(path: Path, data: dict | list) -> None:
    write_text(path, yaml.dump(data, Dumper=_SAFE_DUMPER, sort_keys=False))
