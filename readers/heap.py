"""Where a recording's arrays live, and giving freed memory back to the system.

:func:`release_free_heap` asks the C allocator to return the memory it keeps freed
(``malloc_trim(0)`` of the GNU C library: a read leaves tens of MB freed but resident in the
heap); elsewhere it does nothing. :func:`outside_heap` copies arrays into one shared
anonymous mapping: they no longer pin the heap (what is freed around them can be
returned), and a process forked later (the scorer's workers) maps only the pages of them
it reads. The heap's pages (private) are entered into each child's page tables at the
fork and counted in its resident set whether it reads them or not; a shared mapping's are
not. Physically nothing changes for pages a child only reads (copy-on-write shared them
before too); what changes is that a child's resident set no longer counts them.

The arrays stay writable (third-party code such as SciPy's rotations refuses read-only
buffers). One difference to heap memory: a process forked while they are alive shares
them, so a write there would reach its parent. Nothing forked by bgrerun writes them (the
scorer's workers read the tracks only; the batch workers start from a fork server).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import mmap
import sys
from collections.abc import Callable, Sequence
from functools import cache
from typing import cast

import numpy as np

#: Alignment of each array inside a shared block (bytes: a cache line).
ALIGN = 64


@cache
def _malloc_trim() -> Callable[[int], int] | None:
    """The C library's ``malloc_trim`` where it has one (glibc on Linux), else ``None``."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):  # musl and other C libraries: no malloc_trim
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return cast(Callable[[int], int], trim)


def release_free_heap() -> bool:
    """Return the heap's freed memory to the system (glibc's ``malloc_trim(0)``: about a
    millisecond for a heap of 100 MB). ``False`` where there is no such call (nothing done)."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True


def outside_heap(arrays: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Copies of ``arrays`` (same shapes, dtypes and values, C order) in one shared anonymous
    mapping, unmapped when the last of them is gone."""
    offsets: list[int] = []
    total = 0
    for a in arrays:
        offsets.append(total)
        total += -(-a.nbytes // ALIGN) * ALIGN
    if total == 0:
        return [np.array(a, order="C") for a in arrays]
    block = mmap.mmap(-1, total)  # MAP_SHARED | MAP_ANONYMOUS
    out: list[np.ndarray] = []
    for a, off in zip(arrays, offsets, strict=True):
        if a.size == 0:
            out.append(np.empty(a.shape, dtype=a.dtype))
            continue
        view = np.frombuffer(block, dtype=a.dtype, count=a.size, offset=off).reshape(a.shape)
        view[...] = a
        out.append(view)
    return out
