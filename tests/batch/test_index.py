"""One batch over the fleet: the index (schema, contents, pandas/DuckDB), the outputs and
their names, the summary; results equal to analysing each recording alone."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from bgrerun import __version__
from bgrerun.batch.index import (
    INDEX_SCHEMA_NAME,
    IndexRow,
    criterion_columns,
    index_schema,
    read_index,
)
from bgrerun.batch.run import BatchResult, run_batch
from bgrerun.core.criteria import CRITERIA
from tests.batch.helpers import Fleet


@pytest.fixture(scope="module")
def done(fleet: Fleet, tmp_path_factory: pytest.TempPathFactory) -> BatchResult:
    out = tmp_path_factory.mktemp("batch") / "out"
    # A directory, a glob and a bag directory given twice (once through the glob).
    return run_batch([fleet.root / "day1", str(fleet.root / "day2" / "*"),
                      fleet.root / "day2" / "stairs_sqlite"], out=out, jobs=2)


def test_every_recording_has_one_row(done: BatchResult, fleet: Fleet) -> None:
    assert done.total == len(fleet.paths)
    assert sorted(r.path for r in done.rows) == sorted(fleet.paths)
    assert done.analysed == len(fleet.paths)
    assert done.skipped == 0
    assert done.failed == 0
    assert not done.interrupted
    assert sorted(read_index(done.index)) == sorted(fleet.paths)


def test_schema(done: BatchResult) -> None:
    table = pq.read_table(done.index)
    assert table.schema.equals(index_schema(), check_metadata=True)
    assert table.schema.metadata[b"bgrerun.schema"] == INDEX_SCHEMA_NAME.encode()
    # the row's fields, its picks as one criterion_<name> column per criterion
    fields = [f.name for f in dataclasses.fields(IndexRow) if f.name != "picks"]
    assert sorted(table.column_names) == sorted([*fields, *criterion_columns()])
    assert table.column("path").to_pylist() == sorted(table.column("path").to_pylist())


def test_rows_match_analysing_each_recording_alone(done: BatchResult) -> None:
    from bgrerun import analyze

    for row in done.rows:
        doc = analyze(row.path).to_json()
        assert row.error is None, row.error
        assert row.background == doc["background"]
        assert row.decided == doc["decided"]
        assert row.pick == doc["pick"]
        assert row.confidence == pytest.approx(doc["confidence"], abs=0.0)
        assert row.segments == tuple(s["name"] for s in doc["segments"])
        assert row.segment_count == len(doc["segments"])
        assert row.segment_frames == tuple(s["frames"] for s in doc["segments"])
        assert row.frames == max(row.segment_frames)
        assert row.criteria() == {c: doc["criteria"][c]["background"] for c in CRITERIA}
        assert row.bgrerun_version == __version__
        assert row.runtime_s > 0
        assert len(row.content_sha256 or "") == 64
        assert len(row.options_sha256) == 64


def test_content_hash_of_files_and_bag_directories(done: BatchResult) -> None:
    from bgrerun.annotate.annotation import content_sha256

    by_container = {r.container for r in done.rows}
    assert by_container == {"mcap", "ros1bag", "ros2bag"}
    for row in done.rows:
        assert row.content_sha256 == content_sha256(row.path)
        size = (sum(p.stat().st_size for p in Path(row.path).rglob("*") if p.is_file())
                if os.path.isdir(row.path) else os.path.getsize(row.path))
        assert row.size_bytes == size


def test_outputs_have_stable_distinct_names(done: BatchResult) -> None:
    names = [r.name for r in done.rows]
    assert len(set(names)) == len(names)
    twins = [r for r in done.rows if os.path.basename(r.path) == "x.mcap"]
    assert len(twins) == 2
    assert all(r.name.startswith("x-") for r in twins)
    for row in done.rows:
        assert row.analysis_json == f"recordings/{row.name}.analysis.json"
        doc = json.loads((done.out / row.analysis_json).read_text())
        assert doc["schema"] == "bgrerun.analysis/1"
        assert doc["input"] == row.path
        assert row.rrd is None
        assert row.annotated is None
    assert not [p for p in done.out.rglob(".*") if p.name.endswith(".tmp")]


def test_pandas_reads_the_index(done: BatchResult) -> None:
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(done.index)
    assert len(df) == len(done.rows)
    assert set(df["container"]) == {"mcap", "ros1bag", "ros2bag"}
    assert df["error"].isna().all()
    assert df["confidence"].between(0, 1).all()
    assert list(df.loc[df["path"] == done.rows[0].path, "segments"].iloc[0]) == list(
        done.rows[0].segments or ())
    assert df["runtime_s"].dtype.kind == "f"


def test_duckdb_reads_the_index(done: BatchResult) -> None:
    duckdb = pytest.importorskip("duckdb")
    con = duckdb.connect()
    n, ok = con.execute(
        "SELECT count(*), count(*) FILTER (WHERE error IS NULL) FROM read_parquet(?)",
        [str(done.index)]).fetchone()
    assert (n, ok) == (len(done.rows), len(done.rows))
    seg = con.execute("SELECT segments FROM read_parquet(?) ORDER BY path LIMIT 1",
                      [str(done.index)]).fetchone()[0]
    assert seg == list(sorted(done.rows, key=lambda r: r.path)[0].segments or ())


def test_summary_file_and_text(done: BatchResult) -> None:
    text = done.summary.read_text()
    assert text == done.summary_text  # under 20 of each kind: nothing capped
    assert text.startswith(f"# bgrerun batch: {len(done.rows)} recordings")
    assert "## Verdicts" in text
    assert "failed: 0" in text
    assert "## Failures" not in text


def test_index_names_the_scorers_criteria() -> None:
    from bgrerun.batch import index as batch_index
    from bgrerun.core import criteria

    assert batch_index.criteria() == criteria.CRITERIA
    assert batch_index.criterion_columns() == tuple(f"criterion_{c}" for c in criteria.CRITERIA)
