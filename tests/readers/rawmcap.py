"""Hand-made MCAP files for edge cases the writers do not produce on purpose (unsorted stamps,
big-endian CDR, frame ids of varying length, ...)."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

from mcap.writer import CompressionType, Writer

POSE_STAMPED_MSG = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    "================================================================================\n"
    "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
    "================================================================================\n"
    "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    "================================================================================\n"
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
)


def pose_stamped_cdr(
    stamp_ns: int,
    frame: str,
    pos: Sequence[float],
    quat: Sequence[float],
    *,
    big_endian: bool = False,
) -> bytes:
    """A ROS 2 ``geometry_msgs/PoseStamped`` in CDR (either byte order)."""
    o = ">" if big_endian else "<"
    raw = frame.encode() + b"\x00"
    body = struct.pack(f"{o}iII", stamp_ns // 10**9, stamp_ns % 10**9, len(raw)) + raw
    body += b"\x00" * ((-len(body)) % 8)
    body += struct.pack(f"{o}7d", *pos, *quat)
    return (b"\x00\x00" if big_endian else b"\x00\x01") + b"\x00\x00" + body


def write_pose_mcap(
    path: Path,
    topics: dict[str, list[bytes]],
    *,
    log_times: dict[str, list[int]] | None = None,
    compression: CompressionType = CompressionType.ZSTD,
    type_name: str = "geometry_msgs/msg/PoseStamped",
    schema: str = POSE_STAMPED_MSG,
) -> Path:
    """One channel per topic, payloads as given, log times 1, 2, 3, ... unless given."""
    with path.open("wb") as f:
        w = Writer(f, compression=compression)
        w.start(profile="ros2", library="tests")
        sid = w.register_schema(type_name, "ros2msg", schema.encode())
        t = 0
        for topic, payloads in topics.items():
            cid = w.register_channel(topic, "cdr", sid)
            for i, data in enumerate(payloads):
                t += 1
                lt = log_times[topic][i] if log_times else t
                w.add_message(cid, log_time=lt, data=data, publish_time=lt)
        w.finish()
    return path
