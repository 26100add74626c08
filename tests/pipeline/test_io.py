"""Result files: tables joined a few at a time give what pandas gives."""
import os

import pandas as pd

from pipeline.output import io


def test_tables_joined_a_few_at_a_time_are_the_pandas_concatenation(tmp_path, monkeypatch):
    """Three parts, one of them empty and one whose column holds ints where
    the others hold floats (a swept value written as 90 in one scenario and
    80.5 in another): the joined table is pandas' concatenation, in its
    dtypes, with the record given, written in several groups of rows."""
    monkeypatch.setattr(io, "ROWS_PER_GROUP", 2)
    frames = [pd.DataFrame({"scenario_id": pd.array(["a", "a", "a"], dtype="string"), "x": [1.0, 2.0, 3.0],
                            "n": pd.array([1, None, 3], dtype="Int64")}),
              pd.DataFrame({"scenario_id": pd.array([], dtype="string"), "x": pd.Series([], dtype=float),
                            "n": pd.array([], dtype="Int64")}),
              pd.DataFrame({"scenario_id": pd.array(["b"], dtype="string"), "x": [4.0],
                            "n": pd.array([4], dtype="Int64")})]
    paths = []
    for i, frame in enumerate(frames):
        paths.append(tmp_path / f"part{i}.parquet")
        io.write_table(frame, paths[-1], {"scenario_ids": [str(i)]})
    io.concat_tables(paths, tmp_path / "joined.parquet", {"scenario_ids": ["0", "1", "2"]})
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "joined.parquet"),
                                  pd.concat(frames, ignore_index=True), check_exact=True)
    assert io.read_record(tmp_path / "joined.parquet") == {"scenario_ids": ["0", "1", "2"]}
    unlike = [frame.assign(x=frame["x"].astype(int)) if i == 0 else frame for i, frame in enumerate(frames)]
    io.write_table(unlike[0], paths[0], {"scenario_ids": ["0"]})
    io.concat_tables(paths, tmp_path / "joined.parquet", {"scenario_ids": ["0", "1", "2"]})
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "joined.parquet"),
                                  pd.concat(unlike, ignore_index=True), check_exact=True)
    assert not list(tmp_path.glob("*.tmp"))


def test_a_written_file_has_the_permissions_of_the_umask(tmp_path):
    """A result is readable as any file its user writes: the rename of the
    temporary file keeps the temporary's mode, and mkstemp's is 0600."""
    old = os.umask(0o022)
    try:
        io.write_table(pd.DataFrame({"x": [1.0]}), tmp_path / "t.parquet", {})
    finally:
        os.umask(old)
    assert (tmp_path / "t.parquet").stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["t.parquet"]
