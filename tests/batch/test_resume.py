"""Reruns: nothing is redone that the index already answers; changed content, options,
missing outputs and --force are redone."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from bgrerun.batch.index import read_index
from bgrerun.batch.run import run_batch
from bgrerun.options import AnalysisOptions
from tests.batch.helpers import Fleet, copy_fleet


def _mtimes(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "recordings").iterdir()}


@pytest.fixture
def mine(fleet: Fleet, tmp_path: Path) -> Fleet:
    return copy_fleet(fleet, tmp_path / "fleet")


def test_second_run_does_nothing_and_is_fast(mine: Fleet, tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_batch([mine.root], out=out, jobs=2)
    assert first.analysed == len(mine.paths)
    before_rows = read_index(out / "index.parquet")
    before = _mtimes(out)
    t0 = time.monotonic()
    second = run_batch([mine.root], out=out, jobs=2)
    took = time.monotonic() - t0
    assert (second.analysed, second.skipped, second.failed) == (0, len(mine.paths), 0)
    assert took < 1.0, f"a batch with nothing to do took {took:.2f} s"
    assert _mtimes(out) == before
    assert read_index(out / "index.parquet") == before_rows
    assert second.rows == first.rows
    assert "skipped (already in the index): 5" in second.summary.read_text()


def test_what_is_redone(mine: Fleet, tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_batch([mine.root], out=out, jobs=2)
    rows = read_index(out / "index.parquet")
    touched, changed, lost = mine.paths[0], mine.paths[1], mine.paths[2]

    # Same content, new mtime: hashed again, found unchanged, not analysed again.
    os.utime(touched, ns=(time.time_ns(), time.time_ns() + 10**9))
    # New content.
    import numpy as np

    from bgrerun.synth.generators import make_scene
    from readers.writers import write_recording

    scene = make_scene("driving", rng=np.random.default_rng(9), noise="realistic", frames=80)
    write_recording(changed, scene.recording.segments, layout="ros1bag", overwrite=True)
    # An output deleted.
    (out / str(rows[lost].analysis_json)).unlink()
    before = _mtimes(out)

    again = run_batch([mine.root], out=out, jobs=2)
    assert again.analysed == 2
    assert again.skipped == len(mine.paths) - 2
    now = read_index(out / "index.parquet")
    assert now[touched].content_sha256 == rows[touched].content_sha256
    assert now[touched].stat_key != rows[touched].stat_key
    assert now[touched].runtime_s == rows[touched].runtime_s  # the old row, not redone
    assert now[changed].content_sha256 != rows[changed].content_sha256
    assert now[changed].segments != rows[changed].segments
    assert (out / str(now[lost].analysis_json)).is_file()
    after = _mtimes(out)
    assert after[f"{rows[touched].name}.analysis.json"] == before[
        f"{rows[touched].name}.analysis.json"]
    untouched = set(mine.paths) - {touched, changed, lost}
    assert all(now[p] == rows[p] for p in untouched)


def test_other_options_and_force_redo_everything(mine: Fleet, tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_batch([mine.root], out=out, jobs=2)
    other = run_batch([mine.root], out=out, jobs=2, options=AnalysisOptions(seed=1))
    assert other.analysed == len(mine.paths)
    assert {r.options_sha256 for r in other.rows} != {r.options_sha256 for r in first.rows}
    forced = run_batch([mine.root], out=out, jobs=2, options=AnalysisOptions(seed=1),
                       force=True)
    assert forced.analysed == len(mine.paths)
    assert [r.background for r in forced.rows] == [r.background for r in other.rows]


def test_asking_for_more_outputs_redoes_only_what_lacks_them(mine: Fleet,
                                                             tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_batch([mine.paths[0]], out=out, jobs=1)
    more = run_batch([mine.paths[0], mine.paths[1]], out=out, jobs=2, annotate=True)
    assert more.analysed == 2
    for row in more.rows:
        assert row.annotated is not None
        assert (out / row.annotated).is_file()
    suffixes = sorted(Path(str(r.annotated)).name.split(".", 1)[1] for r in more.rows)
    assert suffixes == ["annotated.mcap", "sidecar.mcap"]
    again = run_batch([mine.paths[0], mine.paths[1]], out=out, jobs=2, annotate=True)
    assert again.analysed == 0
    # Without --annotate the rows still answer.
    assert run_batch([mine.paths[0]], out=out, jobs=1).analysed == 0


def test_rows_of_other_recordings_stay_in_the_index(mine: Fleet, tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_batch([mine.root / "day1"], out=out, jobs=2)
    second = run_batch([mine.root / "day2"], out=out, jobs=2)
    assert second.total == 3
    assert sorted(read_index(out / "index.parquet")) == sorted(mine.paths)
    assert "3 recordings" in second.summary.read_text()


def test_what_a_row_answers(tmp_path: Path) -> None:
    from dataclasses import replace

    from bgrerun import __version__
    from bgrerun.batch.index import IndexRow
    from bgrerun.batch.jobs import Job, reusable
    from bgrerun.options import AnalysisOptions

    (tmp_path / "recordings").mkdir()
    (tmp_path / "recordings" / "r-1.analysis.json").write_text("{}")
    job = Job(path="/x/r.mcap", name="r-1", container="mcap", out_dir=str(tmp_path),
              options=AnalysisOptions(), options_sha256="o")
    row = IndexRow(path="/x/r.mcap", name="r-1", container="mcap", options_sha256="o",
                   bgrerun_version=__version__, analysis_json="recordings/r-1.analysis.json")
    assert reusable(row, job)
    assert not reusable(replace(row, options_sha256="other"), job)
    assert not reusable(replace(row, bgrerun_version="0.0.0"), job)
    assert not reusable(row, replace(job, rrd=True))
    assert not reusable(replace(row, analysis_json="recordings/gone.json"), job)
    failed = replace(row, analysis_json=None, error="bad", error_type="ReaderError")
    assert reusable(failed, replace(job, rrd=True))  # the recording's own error is final
    assert reusable(replace(failed, error_type="ScoringError"), job)
    for retried in ("WorkerDied", "OSError", "AnnotateError", "ReportError", "KeyError"):
        assert not reusable(replace(failed, error_type=retried), job)


def test_options_hash_follows_the_mapping_file_content(tmp_path: Path) -> None:
    from bgrerun.options import AnalysisOptions

    mapping = tmp_path / "m.toml"
    mapping.write_text("[segments]\n")
    a = AnalysisOptions(mapping=str(mapping)).digest()
    assert a == AnalysisOptions(mapping=str(mapping)).digest()
    assert a != AnalysisOptions().digest()
    assert AnalysisOptions(seed=1).digest() != AnalysisOptions().digest()
    mapping.write_text("[segments]\n# changed\n")
    assert AnalysisOptions(mapping=str(mapping)).digest() != a
