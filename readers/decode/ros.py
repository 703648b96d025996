"""ROS message decoders (ROS 2 CDR and ROS 1), vectorised where the layout allows.

Single-pose types (PoseStamped, PoseWithCovarianceStamped, Odometry, TransformStamped) and
TFMessage decode a whole batch with :class:`~readers.decode.vector.VecCursor`; Path (one
message with many poses) is decoded with a scalar cursor; PointCloud2 is parsed per
message and its point data gathered with strided numpy views.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from readers import msgtypes as mt
from readers.decode.batch import (
    Cursor,
    PoseBatch,
    cdr_start,
    concat_batches,
    empty_batch,
)
from readers.decode.points import Cloud, ros_cloud_points
from readers.decode.vector import Buffer, DecodeError, VecCursor, unique_strings
from readers.records import I64

# ---------------------------------------------------------------------------- batches


def _cursors(buf: Buffer, offsets: I64, lengths: I64, *, cdr: bool) -> list[tuple[I64, VecCursor]]:
    """Cursors over the batch, one per byte order (CDR), with the rows each covers."""
    n = offsets.shape[0]
    end = offsets + lengths
    if not cdr:
        return [(np.arange(n, dtype=np.int64), VecCursor(buf, offsets, end, cdr=False))]
    short = lengths < 4
    if bool(short.any()):
        raise DecodeError("message shorter than its CDR header", int(np.argmax(short)))
    a = np.frombuffer(buf, dtype=np.uint8)
    kind = a[offsets].astype(np.int64) * 256 + a[offsets + 1]
    bad = (kind != 0) & (kind != 1)
    if bool(bad.any()):
        i = int(np.argmax(bad))
        raise DecodeError(f"unsupported CDR encapsulation 0x{int(kind[i]):04x}", i)
    out: list[tuple[I64, VecCursor]] = []
    for flag in (1, 0):
        rows = np.flatnonzero(kind == flag).astype(np.int64)
        if flag == 1 and rows.shape[0] == n:
            out.append((rows, VecCursor(buf, offsets + 4, end, cdr=True)))
            break
        if rows.shape[0]:
            out.append(
                (
                    rows,
                    VecCursor(
                        buf, offsets[rows] + 4, end[rows], cdr=True, big_endian=flag == 0
                    ),
                )
            )
    return out


def _single(cur: VecCursor, rows: I64, type_name: str) -> PoseBatch:
    """One pose per message: the fixed-layout types."""
    stamps, (fs, fl) = cur.header()
    child_codes = None
    child_names: list[str] | None = None
    if type_name in (mt.ODOMETRY, mt.TRANSFORM_STAMPED):
        cs, cl = cur.string()
        child_codes, child_names = unique_strings(cur.buf, cs, cl)
    vals = cur.read("f8", 7)
    if type_name == mt.POSE_COV_STAMPED:
        cur.skip("f8", 36)
    elif type_name == mt.ODOMETRY:
        cur.skip("f8", 36 + 6 + 36)
    frame, frame_names = unique_strings(cur.buf, fs, fl)
    return PoseBatch(
        msg=rows,
        stamp=stamps,
        stamped=None,
        quat=np.ascontiguousarray(vals[:, 3:7], dtype=np.float64),
        pos=np.ascontiguousarray(vals[:, 0:3], dtype=np.float64),
        frame=frame,
        frame_names=frame_names,
        child=child_codes,
        child_names=child_names,
    )


_MIN_TRANSFORM = 4 + 4 + 4 + 4 + 56  # stamp, two string lengths, 7 doubles


def _tf(cur: VecCursor, rows: I64) -> PoseBatch:
    """TFMessage: a sequence of TransformStamped per message."""
    count = cur.u32()
    room = cur.end - cur.pos
    bad = count * _MIN_TRANSFORM > room
    if bool(bad.any()):
        raise DecodeError("transform count exceeds the message size", int(np.argmax(bad)))
    parts: list[PoseBatch] = []
    top = int(count.max()) if count.shape[0] else 0
    for k in range(top):
        active = np.flatnonzero(count > k).astype(np.int64)
        sub = cur.take(active)
        part = _single(sub, rows[active], mt.TRANSFORM_STAMPED)
        part.index = np.full(active.shape[0], k, dtype=np.int64)
        cur.pos[active] = sub.pos
        parts.append(part)
    if not parts:
        return empty_batch(with_child=True)
    return concat_batches(parts)


class RosPoseDecoder:
    """Vectorised decoder of one ROS pose type (``cdr`` or ``ros1``)."""

    def __init__(self, type_name: str, *, cdr: bool) -> None:
        self.type_name = type_name
        self.cdr = cdr

    def decode(self, buf: Buffer, offsets: I64, lengths: I64) -> PoseBatch:
        """Samples of the batch."""
        parts: list[PoseBatch] = []
        for rows, cur in _cursors(buf, offsets, lengths, cdr=self.cdr):
            try:
                if self.type_name == mt.TF_MESSAGE:
                    parts.append(_tf(cur, rows))
                else:
                    parts.append(_single(cur, rows, self.type_name))
            except DecodeError as err:
                if err.index is not None:
                    raise DecodeError(err.what, int(rows[err.index])) from err
                raise
        if not parts:
            return empty_batch(with_child=self.type_name != mt.POSE_STAMPED)
        return concat_batches(parts)


# ---------------------------------------------------------------------------- per message


def _cursor(buf: Buffer, offset: int, length: int, *, cdr: bool) -> Cursor:
    if cdr:
        start, big = cdr_start(buf, offset, length)
        return Cursor(buf, start, offset + length, cdr=True, big_endian=big)
    return Cursor(buf, offset, offset + length, cdr=False)


def message_stamp(buf: Buffer, offset: int, length: int, *, cdr: bool) -> int:
    """The header stamp of a message whose first field is a ``std_msgs/Header``."""
    cur = _cursor(buf, offset, length, cdr=cdr)
    if not cdr:
        cur.u32()
    return cur.stamp()


def decode_path(buf: Buffer, offset: int, length: int, *, cdr: bool) -> PoseBatch:
    """``nav_msgs/Path``: every PoseStamped of one message, with its own stamp.

    An empty ``frame_id`` on a pose is taken from the Path's header.
    """
    cur = _cursor(buf, offset, length, cdr=cdr)
    _, path_frame = cur.header()
    count = cur.u32()
    if count * 64 > cur.end - cur.pos:
        raise DecodeError("pose count exceeds the message size")
    stamps = np.empty(count, dtype=np.int64)
    vals = np.empty((count, 7), dtype=np.float64)
    frames: list[str] = []
    table: dict[str, int] = {}
    codes = np.empty(count, dtype=np.int32)
    for i in range(count):
        stamp, frame = cur.header()
        stamps[i] = stamp
        vals[i] = cur.f64s(7)
        frame = frame or path_frame
        code = table.get(frame)
        if code is None:
            code = table[frame] = len(frames)
            frames.append(frame)
        codes[i] = code
    return PoseBatch(
        msg=np.zeros(count, dtype=np.int64),
        stamp=stamps,
        stamped=None,
        quat=np.ascontiguousarray(vals[:, 3:7]),
        pos=np.ascontiguousarray(vals[:, 0:3]),
        frame=codes,
        frame_names=frames,
        index=np.arange(count, dtype=np.int64),
    )


def decode_pointcloud2(buf: Buffer, offset: int, length: int, *, cdr: bool) -> Cloud:
    """``sensor_msgs/PointCloud2``: the finite points of one message."""
    cur = _cursor(buf, offset, length, cdr=cdr)
    stamp, frame = cur.header()
    height = cur.u32()
    width = cur.u32()
    nfields = cur.u32()
    if nfields * 9 > cur.end - cur.pos:
        raise DecodeError("field count exceeds the message size")
    fields: dict[str, tuple[int, int, int]] = {}
    for _ in range(nfields):
        name = cur.string()
        foff = cur.u32()
        dtype = cur.u8()
        fcount = cur.u32()
        fields.setdefault(name, (foff, dtype, fcount))
    big = bool(cur.u8())
    point_step = cur.u32()
    row_step = cur.u32()
    nbytes = cur.u32()
    data = cur.blob(nbytes)
    return ros_cloud_points(
        data,
        stamp=stamp,
        frame_id=frame,
        height=height,
        width=width,
        fields=fields,
        big_endian=big,
        point_step=point_step,
        row_step=row_step,
    )


PerMessage = Callable[[Buffer, int, int], PoseBatch]


def stamps_of(buf: Buffer, offsets: I64, lengths: I64, *, cdr: bool) -> NDArray[np.int64]:
    """Header stamps of a batch of messages that start with a header."""
    return np.array(
        [
            message_stamp(buf, int(o), int(n), cdr=cdr)
            for o, n in zip(offsets.tolist(), lengths.tolist(), strict=True)
        ],
        dtype=np.int64,
    )
