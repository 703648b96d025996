"""Returning freed heap memory (:mod:`readers.heap`): a no-op where the C library has no
``malloc_trim``; on glibc the pages a read freed go back to the system even where memory
still in use sits above them in the heap."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from readers import heap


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


def _resident_kb() -> int:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS"))


@pytest.mark.skipif(not sys.platform.startswith("linux")
                    or not os.confstr("CS_GNU_LIBC_VERSION"), reason="glibc's malloc_trim")
def test_release_free_heap_returns_what_was_freed_below_memory_in_use() -> None:
    """What a decoder leaves behind: many small buffers freed, a few still alive above them
    (free() alone cannot shrink the heap past those)."""
    # small arrays: their data comes from malloc's heap, not from their own mappings
    batch = [np.ones(256) for _ in range(30_000)]  # ~60 MB
    pins = [np.ones(256) for _ in range(50)]
    del batch
    before = _resident_kb()
    assert heap.release_free_heap() is True
    after = _resident_kb()
    assert before - after > 30_000, (before, after)
    assert float(sum(p.sum() for p in pins)) == 50 * 256
