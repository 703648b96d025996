"""What a pose decoder returns for one batch of messages, and a scalar cursor.

:class:`PoseBatch` holds one row per decoded pose sample (a TF message gives one row per
transform), with the index of the message it came from.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from readers.decode.vector import I32, Buffer, DecodeError
from readers.records import F64, I64


@dataclass
class PoseBatch:
    """Pose samples decoded from a batch of messages.

    Attributes
    ----------
    msg:
        ``(M,)`` int64: index of the source message (in the batch until a sink offsets it).
    stamp:
        ``(M,)`` int64 header stamps in ns.
    stamped:
        ``(M,)`` bool, ``False`` where the message carried no stamp; ``None``: all did.
    quat:
        ``(M, 4)`` float64 ``x, y, z, w`` as stored (not normalised).
    pos:
        ``(M, 3)`` float64.
    frame, frame_names:
        ``(M,)`` codes into the distinct frame ids (TF: the parent frame).
    child, child_names:
        Child frame ids (Odometry, transforms), or ``None``.
    index:
        ``(M,)`` int64 position of the pose inside its message (Path, TF), else zeros.
    """

    msg: I64
    stamp: I64
    stamped: NDArray[np.bool_] | None
    quat: F64
    pos: F64
    frame: I32
    frame_names: list[str]
    child: I32 | None = None
    child_names: list[str] | None = None
    index: I64 | None = None

    @property
    def size(self) -> int:
        """Number of samples ``M``."""
        return int(self.msg.shape[0])


class PoseDecoder(Protocol):
    """Decodes a batch of messages of one type and encoding into pose samples."""

    def decode(self, buf: Buffer, offsets: I64, lengths: I64) -> PoseBatch:
        """Samples of the messages at ``offsets`` / ``lengths`` of ``buf``."""
        ...


def remap(codes: I32, names: list[str], table: dict[str, int], out: list[str]) -> I32:
    """Translate batch-local string codes into codes of a growing global table."""
    lut = np.empty(len(names), dtype=np.int32)
    for i, name in enumerate(names):
        got = table.get(name)
        if got is None:
            got = table[name] = len(out)
            out.append(name)
        lut[i] = got
    return lut[codes] if len(names) else codes


def concat_batches(parts: list[PoseBatch]) -> PoseBatch:
    """One batch from several (codes merged, rows ordered by message then index)."""
    if len(parts) == 1:
        return parts[0]
    frame_table: dict[str, int] = {}
    frame_names: list[str] = []
    child_table: dict[str, int] = {}
    child_names: list[str] = []
    frames = [remap(p.frame, p.frame_names, frame_table, frame_names) for p in parts]
    has_child = all(p.child is not None for p in parts)
    children = (
        [
            remap(p.child, p.child_names or [], child_table, child_names)
            for p in parts
            if p.child is not None
        ]
        if has_child
        else []
    )
    msg = np.concatenate([p.msg for p in parts])
    index = np.concatenate(
        [p.index if p.index is not None else np.zeros(p.size, np.int64) for p in parts]
    )
    order = np.lexsort((index, msg))
    stamped = (
        None
        if all(p.stamped is None for p in parts)
        else np.concatenate(
            [p.stamped if p.stamped is not None else np.ones(p.size, bool) for p in parts]
        )[order]
    )
    return PoseBatch(
        msg=msg[order],
        stamp=np.concatenate([p.stamp for p in parts])[order],
        stamped=stamped,
        quat=np.concatenate([p.quat for p in parts])[order],
        pos=np.concatenate([p.pos for p in parts])[order],
        frame=np.concatenate(frames)[order],
        frame_names=frame_names,
        child=np.concatenate(children)[order] if has_child else None,
        child_names=child_names if has_child else None,
        index=index[order],
    )


def empty_batch(*, with_child: bool) -> PoseBatch:
    """A batch with no samples."""
    z = np.zeros(0, dtype=np.int64)
    return PoseBatch(
        msg=z,
        stamp=z.copy(),
        stamped=None,
        quat=np.zeros((0, 4)),
        pos=np.zeros((0, 3)),
        frame=np.zeros(0, np.int32),
        frame_names=[],
        child=np.zeros(0, np.int32) if with_child else None,
        child_names=[] if with_child else None,
        index=z.copy(),
    )


_U32 = {False: struct.Struct("<I"), True: struct.Struct(">I")}
_I32 = {False: struct.Struct("<i"), True: struct.Struct(">i")}
_U8 = struct.Struct("<B")


class Cursor:
    """A scalar reader over one message (CDR or ROS 1), for variable layouts.

    Raises :class:`DecodeError` when the message ends before a field.
    """

    def __init__(
        self, buf: Buffer, start: int, end: int, *, cdr: bool, big_endian: bool = False
    ) -> None:
        self.buf = buf
        self.origin = start
        self.pos = start
        self.end = end
        self.cdr = cdr
        self.big = big_endian
        self._f8 = "<>"[big_endian]

    def need(self, nbytes: int) -> None:
        """Raise unless ``nbytes`` remain."""
        if nbytes < 0 or self.pos + nbytes > self.end:
            raise DecodeError("message too short for its type")

    def align(self, size: int) -> None:
        """CDR alignment (no-op for ROS 1)."""
        if self.cdr and size > 1:
            self.pos += (-(self.pos - self.origin)) % size

    def u8(self) -> int:
        """One uint8 (also bool)."""
        self.need(1)
        (v,) = _U8.unpack_from(self.buf, self.pos)
        self.pos += 1
        return int(v)

    def u32(self) -> int:
        """One uint32."""
        self.align(4)
        self.need(4)
        (v,) = _U32[self.big].unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def i32(self) -> int:
        """One int32."""
        self.align(4)
        self.need(4)
        (v,) = _I32[self.big].unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def f64s(self, count: int) -> tuple[float, ...]:
        """``count`` float64 values."""
        self.align(8)
        self.need(8 * count)
        vals = struct.unpack_from(f"{self._f8}{count}d", self.buf, self.pos)
        self.pos += 8 * count
        return vals

    def string(self) -> str:
        """One string (CDR: NUL dropped)."""
        ln = self.u32()
        self.need(ln)
        raw = bytes(self.buf[self.pos : self.pos + ln])
        self.pos += ln
        if self.cdr and raw.endswith(b"\x00"):
            raw = raw[:-1]
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as err:
            raise DecodeError(f"invalid UTF-8 in a string: {err.reason}") from err

    def blob(self, ln: int) -> memoryview:
        """``ln`` raw bytes."""
        self.need(ln)
        view = memoryview(self.buf)[self.pos : self.pos + ln]
        self.pos += ln
        return view

    def stamp(self) -> int:
        """A time as int64 ns (ROS 1: unsigned seconds)."""
        sec = self.i32() if self.cdr else self.u32()
        nsec = self.u32()
        return sec * 1_000_000_000 + nsec

    def header(self) -> tuple[int, str]:
        """``std_msgs/Header``: stamp ns, frame id."""
        if not self.cdr:
            self.u32()  # seq
        stamp = self.stamp()
        return stamp, self.string()


def cdr_start(buf: Buffer, offset: int, length: int) -> tuple[int, bool]:
    """Start of the CDR body after the encapsulation header, and whether it is big-endian."""
    if length < 4:
        raise DecodeError("message shorter than its CDR header")
    kind = bytes(buf[offset : offset + 2])
    if kind == b"\x00\x01":
        return offset + 4, False
    if kind == b"\x00\x00":
        return offset + 4, True
    raise DecodeError(f"unsupported CDR encapsulation 0x{kind.hex()}")
