"""``--engine ray`` on a local Ray instance gives the index ``--engine local`` gives."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from bgrerun.batch.index import IndexRow, read_index
from bgrerun.batch.run import run_batch
from tests.batch.helpers import Fleet

pytest.importorskip("ray")


def _comparable(row: IndexRow) -> IndexRow:
    return dataclasses.replace(row, runtime_s=0.0)


def _doc(path: Path) -> dict[str, object]:
    doc: dict[str, object] = json.loads(path.read_text())
    doc.pop("seconds")
    return doc


def test_ray_gives_the_index_of_the_process_pool(fleet: Fleet, tmp_path: Path) -> None:
    import ray

    bad = tmp_path / "in" / "bad.bag"
    bad.parent.mkdir()
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\1" * 64)
    inputs = [fleet.root, bad]
    local = run_batch(inputs, out=tmp_path / "local", jobs=2)
    viaray = run_batch(inputs, out=tmp_path / "ray", jobs=2, engine="ray")
    assert viaray.engine == "ray"
    assert not ray.is_initialized()  # the instance started for the batch is shut down
    assert viaray.analysed == local.analysed == len(fleet.paths) + 1
    a = {p: _comparable(r) for p, r in read_index(local.index).items()}
    b = {p: _comparable(r) for p, r in read_index(viaray.index).items()}
    assert a == b
    assert b[str(bad)].error_type == "ReaderError"
    for row in local.rows:
        if row.analysis_json is not None:
            assert _doc(local.out / row.analysis_json) == _doc(viaray.out / row.analysis_json)
    # A rerun on Ray skips everything too.
    assert run_batch(inputs, out=tmp_path / "ray", jobs=2, engine="ray").analysed == 0
