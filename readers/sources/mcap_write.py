"""Segments written as an MCAP in bgrerun's default layout, with a CDR encoder of our own.

What ``bgrerun convert`` writes (``docs/input-layout.md``):

  ``/sfm/<seg>/camera_pose``  ``geometry_msgs/msg/PoseStamped``, one message per pose,
                              ``header.frame_id`` = the segment's frame, the poses as given
  ``/sfm/<seg>/points``       ``sensor_msgs/msg/PointCloud2``, once, at the segment's last
                              stamp: float64 ``x, y, z`` (point step 24), one row, dense

ROS 2 profile, CDR little-endian payloads, ``ros2msg`` schemas holding the ROS 2 Humble
definitions (the concatenated ``.msg`` text ROS tools write), zstd chunks of 1 MiB, every
message stamped with its pose's stamp (log and publish time). The two messages are encoded
here, vectorised per segment (every pose message of a segment has the same size), so the
runtime needs neither rosbags nor a ROS installation; the tests check the bytes against
rosbags' serializer and read the files back with ``mcap-ros2-support`` and our readers.
The output is byte for byte what the test writers (:mod:`bgrerun.synth.writers`) write
for ``layout="mcap-ros2", cloud_layout="xyz64"``.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Sequence
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from readers.records import SegmentTrack

__all__ = [
    "POINT_CLOUD2_SCHEMA",
    "POSE_STAMPED_SCHEMA",
    "LayoutError",
    "encode_point_cloud2",
    "encode_pose_stamped",
    "write_default_mcap",
]

_SEP = "=" * 80 + "\n"
_HEADER_DEF = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_TIME_DEF = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"

POSE_STAMPED_SCHEMA = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + _SEP + _HEADER_DEF + _SEP + _TIME_DEF
    + _SEP + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n"
    "geometry_msgs/Quaternion orientation\n" + _SEP
    + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n" + _SEP
    + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
)
"""``geometry_msgs/msg/PoseStamped``, ROS 2 Humble, as a ``ros2msg`` schema."""

POINT_CLOUD2_SCHEMA = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n"
    "bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"
    + _SEP + _HEADER_DEF + _SEP + _TIME_DEF + _SEP
    + "MSG: sensor_msgs/PointField\nuint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\n"
    "uint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\n"
    "string name\nuint32 offset\nuint8 datatype\nuint32 count\n"
)
"""``sensor_msgs/msg/PointCloud2``, ROS 2 Humble, as a ``ros2msg`` schema."""

LIBRARY = "bgrerun-writers"
_CHUNK = 1024 * 1024
_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little-endian
_FLOAT64 = 8  # sensor_msgs/PointField.FLOAT64
_MAX_SEC = 2**31 - 1  # builtin_interfaces/Time.sec is an int32


class LayoutError(ValueError):
    """The segments cannot be written in the default layout (a name that is not a topic
    name part, two segments with one name or one frame, a stamp a ROS 2 time cannot hold)."""


class _Cdr:
    """A little-endian CDR body; alignment is relative to the end of the encapsulation."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def _align(self, n: int) -> None:
        self.buf.extend(b"\x00" * (-(len(self.buf) - 4) % n))

    def u8(self, v: int) -> None:
        self.buf.append(v & 0xFF)

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf.extend(struct.pack("<I", v))

    def i32(self, v: int) -> None:
        self._align(4)
        self.buf.extend(struct.pack("<i", v))

    def string(self, text: str) -> None:
        raw = text.encode()
        self.u32(len(raw) + 1)
        self.buf.extend(raw + b"\x00")

    def octets(self, data: bytes) -> None:
        self.u32(len(data))
        self.buf.extend(data)

    def header(self, stamp: int, frame_id: str) -> None:
        self.i32(stamp // 1_000_000_000)
        self.u32(stamp % 1_000_000_000)
        self.string(frame_id)


def encode_pose_stamped(stamps_ns: NDArray[np.int64], frame_id: str,
                        position: NDArray[np.float64],
                        quat_xyzw: NDArray[np.float64]) -> list[bytes]:
    """One CDR ``geometry_msgs/msg/PoseStamped`` per row, all with ``frame_id``."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    frame = frame_id.encode() + b"\x00"
    head = 4 + 4 + 4 + len(frame)  # sec, nanosec, string length, string (relative offsets)
    pad = -head % 8
    size = 4 + head + pad + 7 * 8
    n = int(stamps.shape[0])
    rows = np.zeros((n, size), dtype=np.uint8)
    rows[:, :4] = np.frombuffer(_ENCAPSULATION, dtype=np.uint8)
    rows[:, 4:8] = (stamps // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    rows[:, 8:12] = (stamps % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)
    rows[:, 12:16] = np.frombuffer(struct.pack("<I", len(frame)), dtype=np.uint8)
    rows[:, 16:16 + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
    start = 4 + head + pad
    values = np.concatenate([np.asarray(position, dtype="<f8").reshape(n, 3),
                             np.asarray(quat_xyzw, dtype="<f8").reshape(n, 4)], axis=1)
    rows[:, start:] = np.ascontiguousarray(values).view(np.uint8).reshape(n, 56)
    return [bytes(r) for r in rows]


def encode_point_cloud2(stamp_ns: int, frame_id: str, points: NDArray[np.float64]) -> bytes:
    """One CDR ``sensor_msgs/msg/PointCloud2``: ``(P, 3)`` points as float64 ``x, y, z``,
    one row, little-endian, ``is_dense`` true (no padding cells; the points are written as
    given, non-finite values included)."""
    pts = np.ascontiguousarray(np.asarray(points, dtype="<f8").reshape(-1, 3))
    n = int(pts.shape[0])
    c = _Cdr()
    c.header(int(stamp_ns), frame_id)
    c.u32(1)
    c.u32(n)
    c.u32(3)
    for k, name in enumerate("xyz"):
        c.string(name)
        c.u32(8 * k)
        c.u8(_FLOAT64)
        c.u32(1)
    c.u8(0)  # is_bigendian
    c.u32(24)
    c.u32(24 * n)
    c.octets(pts.tobytes())
    c.u8(1)  # is_dense
    return bytes(c.buf)


def _check(segments: Sequence[SegmentTrack]) -> None:
    names: set[str] = set()
    frames: set[str] = set()
    for seg in segments:
        if not _NAME_RE.match(seg.name):
            msg = f"segment name {seg.name!r}: only letters, digits, '_' and '-' are allowed"
            raise LayoutError(msg)
        if seg.name in names:
            msg = f"segment name {seg.name!r} appears twice"
            raise LayoutError(msg)
        names.add(seg.name)
        frame = seg.frame_id or seg.name
        if frame in frames:
            msg = f"segment {seg.name!r}: frame id {frame!r} is used by another segment"
            raise LayoutError(msg)
        if frame == "camera":
            msg = f"segment {seg.name!r}: frame id {frame!r} equals the camera frame"
            raise LayoutError(msg)
        frames.add(frame)
        if not np.issubdtype(seg.stamps_ns.dtype, np.integer):
            msg = (f"segment {seg.name!r}: stamps_ns must be integer nanoseconds, "
                   f"got {seg.stamps_ns.dtype}")
            raise LayoutError(msg)
        if seg.stamps_ns.size and int(seg.stamps_ns.min()) < 0:
            msg = f"segment {seg.name!r}: negative stamp {int(seg.stamps_ns.min())}"
            raise LayoutError(msg)
        if seg.stamps_ns.size and int(seg.stamps_ns.max()) // 1_000_000_000 > _MAX_SEC:
            msg = (f"segment {seg.name!r}: stamp {int(seg.stamps_ns.max())} is beyond what a "
                   "ROS 2 time holds (int32 seconds)")
            raise LayoutError(msg)


def write_default_mcap(handle: IO[bytes], segments: Sequence[SegmentTrack], *,
                       library: str = LIBRARY) -> None:
    """Write ``segments`` to the open binary ``handle`` as an MCAP in the default layout.

    Messages of all topics are merged in stamp order (ties: pose topics, then points, each
    in segment order), as a recorder would. Raises :class:`LayoutError` before writing
    anything when the segments cannot be written so.
    """
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    segs = list(segments)
    _check(segs)
    stamps = [np.asarray(s.stamps_ns).astype(np.int64) for s in segs]
    nonempty = [t for t in stamps if t.shape[0]]
    fallback = min((int(t.min()) for t in nonempty), default=0)
    # streams: (topic, schema, times, payloads)
    streams: list[tuple[str, str, NDArray[np.int64], list[bytes]]] = []
    for seg, t in zip(segs, stamps, strict=True):
        frame = seg.frame_id or seg.name
        streams.append((f"/sfm/{seg.name}/camera_pose", "PoseStamped", t,
                        encode_pose_stamped(t, frame, seg.position, seg.quat_xyzw)))
    for seg, t in zip(segs, stamps, strict=True):
        if seg.points.shape[0] == 0:
            continue
        at = int(t[-1]) if t.shape[0] else fallback
        streams.append((f"/sfm/{seg.name}/points", "PointCloud2",
                        np.array([at], dtype=np.int64),
                        [encode_point_cloud2(at, seg.frame_id or seg.name, seg.points)]))
    writer: Any = McapWriter(handle, chunk_size=_CHUNK, compression=CompressionType.ZSTD)
    writer.start(profile="ros2", library=library)
    schemas: dict[str, int] = {}
    channels: list[int] = []
    for topic, kind, _, _ in streams:
        if kind not in schemas:
            text = POSE_STAMPED_SCHEMA if kind == "PoseStamped" else POINT_CLOUD2_SCHEMA
            type_name = ("geometry_msgs/msg/PoseStamped" if kind == "PoseStamped"
                         else "sensor_msgs/msg/PointCloud2")
            schemas[kind] = writer.register_schema(name=type_name, encoding="ros2msg",
                                                   data=text.encode())
        channels.append(int(writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schemas[kind], metadata={})))
    if streams:
        times = np.concatenate([s[2] for s in streams])
        which = np.concatenate([np.full(s[2].shape[0], k) for k, s in enumerate(streams)])
        local = np.concatenate([np.arange(s[2].shape[0]) for s in streams])
        for j in np.lexsort((local, which, times)):
            k, i = int(which[j]), int(local[j])
            at_ns = int(times[j])
            writer.add_message(channels[k], log_time=at_ns, data=streams[k][3][i],
                               publish_time=at_ns)
    writer.finish()
