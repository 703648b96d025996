"""Vectorised reading of many serialised messages at once.

A batch is one buffer (a decompressed MCAP chunk, joined sqlite blobs, ...) and, per message,
the offset and length of its payload. :class:`VecCursor` walks all messages of a batch in
step: every read gathers one field of every message with numpy, so the cost per message is
a few array elements, not a Python object. Variable-length strings move each message's
cursor by its own amount, so frame ids of different lengths need no special case.

Two flavours: ROS 2 CDR (fields aligned to their size, relative to the byte after the
4-byte encapsulation header; strings count their NUL) and ROS 1 (packed, no NUL).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from readers.records import I64

Buffer = bytes | bytearray | memoryview
U8 = NDArray[np.uint8]
I32 = NDArray[np.int32]


class DecodeError(Exception):
    """A message does not hold what its type says (internal; sinks add file and topic).

    ``index`` is the message's position in the batch, when known.
    """

    def __init__(self, what: str, index: int | None = None) -> None:
        self.what = what
        self.index = index
        super().__init__(what if index is None else f"{what} (message {index})")


def gather(buf: Buffer, pos: I64, dtype: np.dtype[Any], count: int = 1) -> NDArray[Any]:
    """``(N, count)`` values of ``dtype`` read at byte offsets ``pos`` of ``buf``.

    Offsets are grouped by their remainder modulo the item size, so each group is one
    fancy index into a typed view of the buffer (``count`` indices per message, not
    ``count * itemsize``). The caller guarantees the bytes are in range.
    """
    n = pos.shape[0]
    size = dtype.itemsize
    out = np.empty((n, count), dtype=dtype)
    if n == 0:
        return out
    total = len(buf)
    steps = np.arange(count, dtype=np.int64)
    rem = pos % size
    first = int(rem[0])
    if size == 1 or bool((rem == first).all()):
        groups: list[tuple[int, NDArray[np.bool_] | None]] = [(first, None)]
    else:
        present = np.flatnonzero(np.bincount(rem, minlength=size))
        groups = [(int(r), rem == r) for r in present]
    for r, mask in groups:
        view = np.frombuffer(buf, dtype=dtype, count=(total - r) // size, offset=r)
        sel = pos if mask is None else pos[mask]
        vals = view[((sel - r) // size)[:, None] + steps[None, :]]
        if mask is None:
            out[:] = vals
        else:
            out[mask] = vals
    return out


def unique_strings(buf: Buffer, start: I64, length: I64) -> tuple[I32, list[str]]:
    """Codes ``(N,)`` into a list of distinct UTF-8 strings read at ``start``/``length``.

    Raises
    ------
    DecodeError
        On invalid UTF-8.
    """
    n = start.shape[0]
    codes = np.zeros(n, dtype=np.int32)
    names: list[str] = []
    index: dict[str, int] = {}
    if n == 0:
        return codes, names
    a = np.frombuffer(buf, dtype=np.uint8)

    def code(raw: bytes, i: int) -> int:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as err:
            raise DecodeError(f"invalid UTF-8 in a string: {err.reason}", i) from err
        got = index.get(text)
        if got is None:
            got = index[text] = len(names)
            names.append(text)
        return got

    lengths, inverse = np.unique(length, return_inverse=True)
    for k, ln in enumerate(lengths.tolist()):
        rows = np.flatnonzero(inverse == k)
        if ln == 0:
            codes[rows] = code(b"", int(rows[0]))
            continue
        mat = a[start[rows][:, None] + np.arange(ln, dtype=np.int64)[None, :]]
        if bool((mat == mat[0]).all()):
            codes[rows] = code(mat[0].tobytes(), int(rows[0]))
            continue
        keys = np.ascontiguousarray(mat).view(np.dtype((np.void, ln))).ravel()
        uniq, inv = np.unique(keys, return_inverse=True)
        local = np.array(
            [code(u.tobytes(), int(rows[int(np.argmax(inv == j))])) for j, u in enumerate(uniq)],
            dtype=np.int32,
        )
        codes[rows] = local[inv.ravel()]
    return codes, names


class VecCursor:
    """One read position per message, moved in step.

    Parameters
    ----------
    buf:
        The batch buffer.
    start, end:
        ``(N,)`` byte offsets where each message's serialised fields start (for CDR: after
        the encapsulation header) and where it ends.
    cdr:
        ROS 2 CDR alignment and NUL-terminated strings; otherwise ROS 1 packing.
    big_endian:
        Byte order of the fields.
    """

    def __init__(
        self, buf: Buffer, start: I64, end: I64, *, cdr: bool, big_endian: bool = False
    ) -> None:
        self.buf = buf
        self.origin = start.astype(np.int64, copy=True)
        self.pos = self.origin.copy()
        self.end = end.astype(np.int64, copy=False)
        self.cdr = cdr
        self.order = ">" if big_endian else "<"

    @property
    def n(self) -> int:
        """Number of messages."""
        return int(self.pos.shape[0])

    def take(self, rows: I64) -> VecCursor:
        """A cursor over a subset of the messages (positions copied; write them back)."""
        sub = VecCursor.__new__(VecCursor)
        sub.buf = self.buf
        sub.origin = self.origin[rows]
        sub.pos = self.pos[rows]
        sub.end = self.end[rows]
        sub.cdr = self.cdr
        sub.order = self.order
        return sub

    def need(self, nbytes: I64 | int) -> None:
        """Raise :class:`DecodeError` unless every message has ``nbytes`` left."""
        over = self.pos + nbytes > self.end
        if bool(over.any()):
            raise DecodeError("message too short for its type", int(np.argmax(over)))

    def align(self, size: int) -> None:
        """CDR alignment of the next field of ``size`` bytes (no-op for ROS 1)."""
        if self.cdr and size > 1:
            rel = self.pos - self.origin
            self.pos = self.pos + (-rel) % size

    def read(self, code: str, count: int = 1) -> NDArray[Any]:
        """``(N, count)`` values of numpy type ``code`` (``u4``, ``i4``, ``f8``, ``u1``)."""
        dtype = np.dtype(self.order + code)
        self.align(dtype.itemsize)
        nbytes = dtype.itemsize * count
        self.need(nbytes)
        out = gather(self.buf, self.pos, dtype, count)
        self.pos = self.pos + nbytes
        return out

    def u32(self) -> I64:
        """``(N,)`` uint32 values as int64."""
        return self.read("u4")[:, 0].astype(np.int64)

    def i32(self) -> I64:
        """``(N,)`` int32 values as int64."""
        return self.read("i4")[:, 0].astype(np.int64)

    def skip(self, code: str, count: int) -> None:
        """Move past ``count`` values of type ``code`` (bounds checked)."""
        size = np.dtype(code).itemsize
        self.align(size)
        self.need(size * count)
        self.pos = self.pos + size * count

    def string(self) -> tuple[I64, I64]:
        """Offsets and lengths ``(N,)`` of each message's next string (without NUL)."""
        ln = self.u32()
        self.need(ln)
        start = self.pos.copy()
        self.pos = self.pos + ln
        if self.cdr:
            ln = np.maximum(ln - 1, 0)
        return start, ln

    def stamp(self, *, ros1_header: bool) -> I64:
        """A ``builtin_interfaces/Time`` (ROS 1 ``time``) as int64 nanoseconds."""
        sec = self.u32() if ros1_header else self.i32()
        nsec = self.u32()
        return sec * 1_000_000_000 + nsec

    def header(self) -> tuple[I64, tuple[I64, I64]]:
        """``std_msgs/Header``: stamps (ns) and the frame id string (offsets, lengths)."""
        ros1 = not self.cdr
        if ros1:
            self.skip("u4", 1)  # seq
        stamps = self.stamp(ros1_header=ros1)
        return stamps, self.string()
