"""Giving freed memory back to the system.

:func:`release_free_heap` asks the C allocator to return the memory it keeps freed
(``malloc_trim(0)`` of the GNU C library: a read leaves tens of MB freed but resident in the
heap, below the arrays it keeps); elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from collections.abc import Callable
from functools import cache
from typing import cast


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
