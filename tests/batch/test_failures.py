"""Bad recordings, unexpected exceptions and dying workers are recorded in their rows; the
batch goes on."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from bgrerun.batch.engines import LocalEngine
from bgrerun.batch.index import read_index
from bgrerun.batch.run import run_batch
from bgrerun.options import AnalysisOptions
from tests.batch.helpers import Fleet


@pytest.fixture
def mixed(fleet: Fleet, tmp_path: Path) -> dict[str, Path]:
    d = tmp_path / "in"
    d.mkdir()
    good = d / "good.mcap"
    shutil.copy(fleet.paths[0], good)
    data = good.read_bytes()
    (d / "truncated.mcap").write_bytes(data[: len(data) // 3])
    (d / "text.bag").write_text("not a bag\n")
    (d / "empty.mcap").write_bytes(b"")
    shutil.copy(fleet.paths[1], d / "good2.bag")
    return {p.stem: p for p in sorted(d.iterdir())}


def test_bad_recordings_do_not_stop_the_batch(mixed: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "out"
    done = run_batch([mixed["good"].parent], out=out, jobs=2)
    assert done.total == 5
    assert done.analysed == 5
    assert done.failed == 3
    rows = {Path(r.path).stem: r for r in done.rows}
    for ok in ("good", "good2"):
        assert rows[ok].error is None
        assert rows[ok].decided is not None
        assert (out / str(rows[ok].analysis_json)).is_file()
    for bad in ("truncated", "text", "empty"):
        row = rows[bad]
        assert row.error_type == "ReaderError", row
        assert row.error is not None
        assert "\n" not in row.error
        assert str(mixed[bad]) in row.error
        assert row.analysis_json is None
        assert row.decided is None
        assert row.content_sha256 is not None
    assert "truncated" in str(rows["truncated"].error)
    text = done.summary.read_text()
    assert "## Failures (3)" in text
    assert "truncated.mcap" in text
    # The recording's own errors are final: a rerun does not retry them.
    assert run_batch([mixed["good"].parent], out=out, jobs=2).analysed == 0


def test_unexpected_exceptions_are_recorded_with_their_type(
        mixed: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from bgrerun.batch import jobs, worker

    def boom(path: str, *args: object, **kwargs: object) -> object:
        msg = f"something broke on\n{Path(path).name}"
        raise ZeroDivisionError(msg)

    monkeypatch.setattr(worker, "analyze", boom)
    job = jobs.Job(path=str(mixed["good"]), name="good-x", container="mcap",
                   out_dir=str(tmp_path), options=AnalysisOptions(),
                   options_sha256="0" * 64)
    outcome = worker.process_job(job)
    assert outcome.row.error == "ZeroDivisionError: something broke on good.mcap"
    assert outcome.row.error_type == "ZeroDivisionError"
    assert outcome.row.content_sha256 is not None
    # Not final: a later batch retries it.
    assert not jobs.reusable(outcome.row, job)


def test_a_dying_worker_costs_one_row(mixed: dict[str, Path], fleet: Fleet,
                                      tmp_path: Path) -> None:
    d = mixed["good"].parent
    shutil.copy(fleet.paths[2], d / "crash.mcap")
    shutil.copy(fleet.paths[0], d / "raise.mcap")
    from tests.batch.helpers import crash_or_process

    engine = LocalEngine(2, func=crash_or_process)  # type: ignore[arg-type]
    out = tmp_path / "out"
    done = run_batch([d], out=out, engine=engine)
    rows = {Path(r.path).stem: r for r in done.rows}
    assert done.total == 7
    assert rows["crash"].error_type == "WorkerDied"
    assert "died" in str(rows["crash"].error)
    assert rows["raise"].error_type == "RuntimeError"
    assert rows["raise"].error == "RuntimeError: the engine saw this"
    assert rows["good"].error is None
    assert rows["good2"].error is None
    assert rows["truncated"].error_type == "ReaderError"
    # Everything else got its row although the pool broke on the way.
    assert sorted(read_index(out / "index.parquet")) == sorted(str(p) for p in rows_paths(d))


def rows_paths(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.suffix in {".mcap", ".bag"})
