"""Where the recording's arrays live (:mod:`readers.heap`): returning freed heap memory is a
no-op where the C library has no ``malloc_trim``; the segments' arrays read from a file sit
in one shared block outside the heap, with the values the decoders gave, and a process
forked afterwards counts none of it as resident until it reads it."""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import readers.api as readers_api
from bgrerun.synth.writers import write_recording
from readers import heap
from readers.api import open_recording
from readers.records import SegmentTrack
from tests.readers.conftest import make_segment


def _block(a: np.ndarray) -> object:
    """The object at the end of ``a``'s base chain (what owns its memory)."""
    base: object = a
    while True:
        nxt = base.obj if isinstance(base, memoryview) else getattr(base, "base", None)
        if nxt is None:
            return base
        base = nxt


def test_release_free_heap_is_a_no_op_without_malloc_trim(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    heap._malloc_trim.cache_clear()
    try:
        monkeypatch.setattr(sys, "platform", "darwin")
        assert heap._malloc_trim() is None
        assert heap.release_free_heap() is False
        heap._malloc_trim.cache_clear()
        monkeypatch.setattr(sys, "platform", "linux")

        class NoTrim:  # a C library without malloc_trim (musl)
            def __init__(self, name: str) -> None:
                self.name = name

            def __getattr__(self, attr: str) -> object:
                raise AttributeError(attr)

        monkeypatch.setattr(heap.ctypes, "CDLL", NoTrim)
        assert heap.release_free_heap() is False
        heap._malloc_trim.cache_clear()

        def missing(name: str) -> object:
            raise OSError(f"{name}: cannot open shared object file")

        monkeypatch.setattr(heap.ctypes, "CDLL", missing)
        assert heap.release_free_heap() is False
    finally:
        heap._malloc_trim.cache_clear()
    monkeypatch.undo()
    # glibc (this machine's Linux): the real call
    if sys.platform.startswith("linux") and os.confstr("CS_GNU_LIBC_VERSION"):
        assert heap.release_free_heap() is True


def test_outside_heap_copies_every_array_into_one_block() -> None:
    rng = np.random.default_rng(3)
    arrays = [rng.integers(0, 2**62, size=1001), rng.normal(size=(1001, 4)),
              np.zeros((0, 3)), rng.normal(size=(7, 3))[:, ::-1],  # not C order
              np.arange(5, dtype=np.int32)]
    out = heap.outside_heap(arrays)
    assert len(out) == len(arrays)
    blocks = set()
    for a, b in zip(arrays, out, strict=True):
        assert b.dtype == a.dtype
        assert b.shape == a.shape
        np.testing.assert_array_equal(b, a)
        assert b.flags.c_contiguous
        assert b.flags.writeable
        assert not np.shares_memory(a, b)
        if b.size:
            assert b.ctypes.data % heap.ALIGN == 0
            blocks.add(id(_block(b)))
            assert isinstance(_block(b), mmap.mmap)
    assert len(blocks) == 1
    assert [x.shape for x in heap.outside_heap([np.zeros(0), np.zeros((0, 3))])] == [(0,), (0, 3)]


@pytest.fixture(scope="module")
def recording_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[SegmentTrack]]:
    rng = np.random.default_rng(11)
    segments = [make_segment(rng, name, 30_000, npoints=500) for name in ("a", "b", "c")]
    path = tmp_path_factory.mktemp("heap") / "r.mcap"
    return write_recording(path, segments, layout="mcap-ros2"), segments


def test_the_segments_read_sit_outside_the_heap_with_the_decoded_values(
        recording_file: tuple[Path, list[SegmentTrack]], monkeypatch: pytest.MonkeyPatch
) -> None:
    path, _ = recording_file
    rec = open_recording(path)
    assert len(rec.segments) == 3
    owners = {id(_block(a)) for s in rec.segments
              for a in (s.stamps_ns, s.quat_xyzw, s.position, s.points)}
    assert len(owners) == 1
    assert isinstance(_block(rec.segments[0].position), mmap.mmap)
    # the values are the decoders' own, bit for bit
    monkeypatch.setattr(readers_api, "_outside_heap", tuple)
    plain = open_recording(path)
    assert not isinstance(_block(plain.segments[0].position), mmap.mmap)
    for s, p in zip(rec.segments, plain.segments, strict=True):
        assert s.name == p.name
        for f in ("stamps_ns", "quat_xyzw", "position", "points"):
            a, b = getattr(s, f), getattr(p, f)
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)


def _resident_kb() -> int:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS"))


def _sums(segments: tuple[SegmentTrack, ...]) -> float:
    return sum(float(np.sum(s.position)) + float(np.sum(s.quat_xyzw)) for s in segments)


def _child_growth(segments: tuple[SegmentTrack, ...], out: mp.SimpleQueue) -> None:  # type: ignore[type-arg]
    _sums(tuple(s.__class__(s.name, "", None, "", s.stamps_ns[:5], s.quat_xyzw[:5],
                            s.position[:5]) for s in segments))  # the code's own pages first
    before = _resident_kb()
    total = _sums(segments)
    out.put((_resident_kb() - before, total))


@pytest.mark.skipif(not sys.platform.startswith("linux")
                    or "fork" not in mp.get_all_start_methods(), reason="Linux fork accounting")
@pytest.mark.parametrize("outside", [True, False])
def test_a_forked_process_counts_the_recording_only_once_it_reads_it(
        recording_file: tuple[Path, list[SegmentTrack]], monkeypatch: pytest.MonkeyPatch,
        outside: bool) -> None:
    """The scorer's workers are forked after the read and never read the recording: its
    pages must not be in their resident sets (the heap's would be, read or not)."""
    path, _ = recording_file
    if not outside:
        monkeypatch.setattr(readers_api, "_outside_heap", tuple)
    rec = open_recording(path)
    size_kb = sum(s.position.nbytes + s.quat_xyzw.nbytes for s in rec.segments) // 1024
    ctx = mp.get_context("fork")
    out: mp.SimpleQueue = ctx.SimpleQueue()  # type: ignore[type-arg]
    child = ctx.Process(target=_child_growth, args=(rec.segments, out))
    child.start()
    grown_kb, total = out.get()
    child.join()
    assert child.exitcode == 0
    assert total == _sums(rec.segments)
    if outside:  # reading them maps them: at least 90 % of their pages
        assert grown_kb >= 0.9 * size_kb
    else:  # heap pages: already counted at the fork
        assert grown_kb < 0.5 * size_kb
