"""Hostile and odd input, run as a user would (each case a fresh subprocess): the rows of
issue 17 (:mod:`tests.hostile.corpus`) through every command, and a property-based fuzz
suite that mangles a valid recording of every container the readers accept.

Every case must end in exit 0 or 2 (the importer: 0, 2 or 66), with exactly one
``bgrerun: error: ...`` line on error, within a wall time and peak memory bound measured on
the subprocess (:mod:`tests.hostile.probe`), nothing written on error, and the input's
bytes unchanged.

CI runs every row and a fixed-seed sample of the fuzz suite (``derandomize``, about a
minute). The long run draws fresh cases::

    BGRERUN_FUZZ_EXAMPLES=2000 BGRERUN_FUZZ_SEED=random python -m pytest tests/hostile -m fuzz
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bgrerun.synth.writers import COMPRESSIONS, write_recording
from tests.hostile import corpus
from tests.hostile.probe import COMMANDS, Outcome, argv, digest, run

pytestmark = pytest.mark.hostile

# No wall-clock bound here (timings flake on a shared machine and belong to
# benchmarks/bench_hostile.py): a run that hangs is killed at 30 s and fails on its exit
# status; a bomb that is inflated instead of refused fails on its peak memory.
ROW_MB = 200.0
FUZZ_MB = 400.0


def _check(command: str, out: Outcome, outputs: Path, before: str, path: Path, *,
           allowed: tuple[int, ...]) -> None:
    assert not out.killed, f"{command}: killed ({out.killed}); stderr {out.stderr[-3:]}"
    assert out.code in allowed, f"{command}: exit {out.code}; stderr {out.stderr[-5:]}"
    left = sorted(p.name for p in outputs.iterdir())
    if out.code == 2:
        assert len(out.stderr) == 1, f"{command}: {out.stderr}"
        assert out.stderr[0].startswith("bgrerun: error: "), out.stderr
        assert left == [], f"{command} left {left} behind"
    if command == "importer" and out.code != 0:
        assert out.stdout_bytes == 0, "the importer wrote to its RRD stream and failed"
    assert digest(path) == before, f"{command} changed its input"


# ---------------------------------------------------------------------------- the rows


@pytest.fixture(scope="module")
def rows_dir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="bgrerun-rows-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.mark.parametrize("row", corpus.ROWS, ids=[r.name for r in corpus.ROWS])
def test_row(row: corpus.Row, rows_dir: Path) -> None:
    src = rows_dir / f"in-{corpus.ROWS.index(row)}"
    src.mkdir()
    path = row.build(src)
    before = digest(path)
    for command in COMMANDS:
        outputs = rows_dir / f"out-{corpus.ROWS.index(row)}-{command}"
        outputs.mkdir()
        out = run(argv(command, path, outputs), timeout=30.0, max_mb=1000.0)
        if command == "importer":
            want: tuple[int, ...] = (row.importer,)
        else:
            want = (2,) if row.expect == "error" else (0,)
        _check(command, out, outputs, before, path, allowed=want)
        if row.expect == "error":
            assert out.peak_mb < ROW_MB, f"{command}: {out.peak_mb:.0f} MB"
            if command != "importer" or out.code == 2:
                assert os.fsdecode(path) in out.line() or path.name in out.line(), out.line()
                assert row.says in out.line()
        if row.expect == "warning" and command in ("inspect", "analyze"):
            text = out.stderr + out.stdout_head.splitlines()
            assert any(row.warning in ln and "missing" in ln for ln in text), text[-5:]
    shutil.rmtree(src, ignore_errors=True)


def test_output_paths_never_touch_the_input(tmp_path: Path) -> None:
    """The table's output-path rows (done on main by bgrerun/outputs.py), checked once
    through the subprocess probe: the input named as an output, a file in a bag directory,
    a FIFO, /proc and a path under a file."""
    src = corpus.valid(tmp_path, "mcap-ros2")
    bag = corpus.valid(tmp_path, "ros2bag-sqlite3")
    fifo = corpus.fifo(tmp_path, ".json")
    db3 = next(bag.glob("*.db3"))
    import sys
    py = [sys.executable, "-m", "bgrerun.cli.main"]
    cases = [
        [*py, "analyze", str(src), "--json", str(src)],
        [*py, "analyze", str(src), "--rrd", str(src)],
        [*py, "inspect", str(src), "--json", str(src)],
        [*py, "analyze", str(bag), "--json", str(db3)],
        [*py, "analyze", str(src), "--json", str(fifo)],
        [*py, "analyze", str(src), "--json", "/proc/x.json"],
        [*py, "analyze", str(src), "--rrd", "/proc/x.rrd"],
        [*py, "analyze", str(src), "--json", "/dev/full"],
        [*py, "analyze", str(src), "--json", str(src / "sub" / "x.json")],
        [*py, "analyze", str(src), "--json", str(tmp_path / "o.json"), "--rrd",
         str(tmp_path / "nodir" / "x.rrd")],
    ]
    before = {p: digest(p) for p in (src, bag, fifo)}
    for cmd in cases:
        out = run(cmd, timeout=30.0)
        assert out.code == 2, (cmd, out.stderr)
        assert len(out.stderr) == 1, (cmd, out.stderr)
        assert {p: digest(p) for p in (src, bag, fifo)} == before, cmd
    assert not (tmp_path / "o.json").exists()


# ---------------------------------------------------------------------------- the fuzz suite

CONTAINERS: tuple[tuple[str, str], ...] = (
    *((layout, compression) for layout, comps in COMPRESSIONS.items() for compression in comps),
    ("ros2bag-sqlite3-db3", "none"),
)
"""Every layout the writers make, with each of its compressions, and a bare ``.db3``."""


@pytest.fixture(scope="module")
def originals() -> Iterator[dict[tuple[str, str], Path]]:
    d = Path(tempfile.mkdtemp(prefix="bgrerun-fuzz-"))
    segs = corpus.segments()
    made: dict[tuple[str, str], Path] = {}
    for layout, compression in CONTAINERS:
        name = f"{layout}-{compression}"
        if layout == "ros2bag-sqlite3-db3":
            bag = write_recording(d / name, segs, layout="ros2bag-sqlite3")
            made[(layout, compression)] = next(bag.glob("*.db3"))
            continue
        suffix = {"ros1bag": ".bag"}.get(layout, "" if layout.startswith("ros2bag") else ".mcap")
        fox = layout in ("mcap-json", "mcap-protobuf")
        made[(layout, compression)] = write_recording(
            d / f"{name}{suffix}", segs, layout=layout, compression=compression,
            pose_type="PoseInFrame" if fox else "PoseStamped",
            points_type="PointCloud" if fox else "PointCloud2",
            chunk_size=8192 if not layout.startswith("ros2bag") else None)
    yield made
    shutil.rmtree(d, ignore_errors=True)


def _target(path: Path) -> Path:
    """The file to mangle: the recording itself, or a file of a bag directory."""
    if path.is_file():
        return path
    files = sorted(p for p in path.iterdir() if p.is_file())
    return files[0] if files else path


MUTATIONS = ("truncate", "flip", "zero", "huge_length", "duplicate", "metadata")


@st.composite
def mangles(draw: st.DrawFn) -> tuple[tuple[str, str], str, list[tuple[float, int]], str]:
    container = draw(st.sampled_from(CONTAINERS))
    kind = draw(st.sampled_from(MUTATIONS))
    spots = draw(st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)),
                          min_size=1, max_size=8))
    command = draw(st.sampled_from(COMMANDS))
    return container, kind, spots, command


def _mangle(data: bytearray, kind: str, spots: list[tuple[float, int]]) -> bytearray:
    n = len(data)
    where = [min(n - 1, int(f * n)) for f, _ in spots]
    if kind == "truncate":
        return data[: where[0]]
    if kind == "flip":
        for w, (_, b) in zip(where, spots, strict=True):
            data[w] ^= b or 0x01
        return data
    if kind == "zero":
        a, b = sorted((where[0], where[-1] if len(where) > 1 else min(n, where[0] + 4096)))
        data[a:b] = bytes(b - a)
        return data
    if kind == "huge_length":  # a length field read as 2**32-1 or 2**64-1
        for w, (_, b) in zip(where, spots, strict=True):
            width = 8 if b & 1 else 4
            data[w : w + width] = b"\xff" * width
        return data
    if kind == "duplicate":
        a, b = sorted((where[0], where[-1]))
        return data[:b] + data[a:b] + data[b:]
    return data


def _examples() -> int:
    return int(os.environ.get("BGRERUN_FUZZ_EXAMPLES", "30"))


@pytest.mark.fuzz
@settings(max_examples=_examples(), deadline=None,
          derandomize=os.environ.get("BGRERUN_FUZZ_SEED", "") != "random",
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                 HealthCheck.data_too_large])
@given(case=mangles())
def test_fuzz(case: tuple[tuple[str, str], str, list[tuple[float, int]], str],
              originals: dict[tuple[str, str], Path]) -> None:
    container, kind, spots, command = case
    work = Path(tempfile.mkdtemp(prefix="bgrerun-fuzzcase-"))
    try:
        orig = originals[container]
        path = work / orig.name
        if orig.is_dir():
            shutil.copytree(orig, path)
        else:
            shutil.copy2(orig, path)
        if kind == "metadata" and path.is_dir():
            target = path / "metadata.yaml"
        elif kind == "metadata":
            kind = "flip"
            target = path
        else:
            target = _target(path)
        if kind == "metadata":
            text = bytearray(target.read_bytes())
            target.write_bytes(bytes(_mangle(text, "flip", spots)))
        else:
            target.write_bytes(bytes(_mangle(bytearray(target.read_bytes()), kind, spots)))
        before = digest(path)
        outputs = work / "out"
        outputs.mkdir()
        out = run(argv(command, path, outputs), timeout=30.0, max_mb=1000.0)
        allowed = (0, 2, 66) if command == "importer" else (0, 2)
        _check(command, out, outputs, before, path, allowed=allowed)
        assert out.peak_mb < FUZZ_MB, f"{command} {container} {kind}: {out.peak_mb:.0f} MB"
    finally:
        shutil.rmtree(work, ignore_errors=True)


def test_batch_takes_odd_names_and_special_files(tmp_path: Path) -> None:
    """``batch`` over a non-UTF-8 name, a FIFO and a link loop: no traceback, the odd name
    analysed (and skipped when run again), the others failed rows saying why."""
    import sys

    from bgrerun.batch.index import read_index

    src = tmp_path / "in"
    src.mkdir()
    odd = corpus.odd_name(src)
    fifo = corpus.fifo(src, ".mcap")
    loop = corpus.self_link(src)
    before = {p: digest(p) for p in (odd, fifo, loop)}
    cmd = [sys.executable, "-m", "bgrerun.cli.main", "batch", os.fsdecode(odd), os.fsdecode(fifo),
           os.fsdecode(loop), "--out", str(tmp_path / "out"), "--jobs", "1"]
    first = run(cmd, timeout=60.0)
    assert first.code in (0, 1), first.stderr[-5:]
    assert not any("Traceback" in ln for ln in first.stderr), first.stderr[-8:]
    rows = read_index(tmp_path / "out" / "index.parquet")
    assert rows[os.path.abspath(odd)].error is None
    assert "FIFO" in str(rows[os.path.abspath(fifo)].error)
    assert "link loop" in str(rows[os.path.abspath(loop)].error)
    again = run(cmd, timeout=60.0)
    assert not any("Traceback" in ln for ln in again.stderr), again.stderr[-8:]
    assert any("skipped (already in the index): 1" in ln  # the odd name; the others retry
               for ln in again.stdout_head.splitlines()), again.stdout_head[-500:]
    assert {p: digest(p) for p in (odd, fifo, loop)} == before


def test_big_attachment_is_skipped_not_held(tmp_path: Path) -> None:
    """An MCAP attachment (a video, say) is CRC-checked in blocks and skipped: reading the
    file costs no memory for it; a byte flipped inside it is still a CRC error."""
    import sys

    from mcap.writer import Writer

    path = tmp_path / "attached.mcap"
    blob = np.random.default_rng(0).integers(0, 256, size=96 << 20, dtype=np.uint8).tobytes()
    with path.open("wb") as f:
        w = Writer(f, enable_data_crcs=True)
        w.start(profile="ros2", library="test")
        w.add_attachment(create_time=0, log_time=0, name="video.mp4",
                         media_type="video/mp4", data=blob)
        w.finish()
    cmd = [sys.executable, "-m", "bgrerun.cli.main", "inspect", str(path)]
    ok = run(cmd, timeout=60.0)
    assert ok.code == 0, ok.stderr
    assert ok.peak_mb < 150, ok.peak_mb  # the interpreter is about 40 MB; the blob 96 MB
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    bad = run(cmd, timeout=60.0)
    assert bad.code == 2, bad.stderr
    assert "CRC" in bad.line()
