"""``rrd=True`` / ``annotate=True``: a Rerun report and an annotated MCAP (sidecar for bags)
per recording, named after the recording, written atomically."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from bgrerun.batch.run import run_batch
from tests.batch.helpers import Fleet, temporaries


def _topics(path: Path) -> set[str]:
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return {c.topic for c in summary.channels.values()}


def test_reports_and_annotations(fleet: Fleet, tmp_path: Path) -> None:
    mcap, bag = fleet.paths[0], fleet.paths[3]  # an MCAP and a ROS 2 bag directory
    out = tmp_path / "out"
    done = run_batch([mcap, bag], out=out, jobs=2, rrd=True, annotate=True)
    assert done.failed == 0, [r.error for r in done.rows]
    rows = {r.path: r for r in done.rows}
    for path, kind in ((mcap, "annotated"), (bag, "sidecar")):
        row = rows[path]
        assert row.rrd == f"recordings/{row.name}.rrd"
        assert row.annotated == f"recordings/{row.name}.{kind}.mcap"
        rrd = out / row.rrd
        assert rrd.stat().st_size > 1000
        assert rrd.read_bytes()[:4] == b"RRF2"
        topics = _topics(out / row.annotated)
        assert {"/bgrerun/analysis", "/bgrerun/evidence"} <= topics
        if kind == "annotated":
            assert any(t.startswith("/sfm/") for t in topics)  # a copy of the recording
        else:
            assert not any(t.startswith("/sfm/") for t in topics)
        doc = json.loads((out / str(row.analysis_json)).read_text())
        assert doc["background"] == row.background
    assert not temporaries(out)
    # Everything is there: a rerun with the same outputs does nothing.
    assert run_batch([mcap, bag], out=out, jobs=2, rrd=True, annotate=True).analysed == 0
    # A lost report is redone.
    (out / str(rows[bag].rrd)).unlink()
    again = run_batch([mcap, bag], out=out, jobs=2, rrd=True)
    assert (again.analysed, again.skipped) == (1, 1)
    assert (out / str(rows[bag].rrd)).is_file()
    redone = {r.path: r for r in again.rows}[bag]
    assert redone.annotated == rows[bag].annotated  # same analysis: the sidecar still counts
    assert run_batch([mcap, bag], out=out, jobs=2, annotate=True).analysed == 0


def test_outputs_of_changed_content_are_not_kept(fleet: Fleet, tmp_path: Path) -> None:
    import shutil

    src = tmp_path / "rec.mcap"
    shutil.copy(fleet.paths[0], src)
    out = tmp_path / "out"
    first = run_batch([src], out=out, jobs=1, rrd=True).rows[0]
    shutil.copy(fleet.paths[2], src)  # another recording at the same path
    second = run_batch([src], out=out, jobs=1).rows[0]
    assert second.content_sha256 != first.content_sha256
    assert second.rrd is None
    assert not (out / str(first.rrd)).exists()  # the old report is gone, not left stale
    src.write_bytes(b"broken")
    third = run_batch([src], out=out, jobs=1).rows[0]
    assert third.error_type == "ReaderError"
    assert not list((out / "recordings").iterdir())
