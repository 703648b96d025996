"""Neutral messages: what the writers write, before any encoding (poses, transforms, point
clouds, texts, images, camera calibrations), the streams that make them, and the packing of
points into a cloud body. numpy only."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from readers.records import F64, I64, CameraIntrinsics

# Point field datatypes: (numpy kind, ROS PointField.datatype, foxglove NumericType).
FIELD_TYPES: dict[str, tuple[str, int, int]] = {
    "f4": ("f4", 7, 7),
    "f8": ("f8", 8, 8),
    "u2": ("u2", 4, 3),
}
# name, offset, datatype key; point step
CLOUD_FIELDS: dict[str, tuple[tuple[tuple[str, int, str], ...], int]] = {
    "xyz32": ((("x", 0, "f4"), ("y", 4, "f4"), ("z", 8, "f4")), 12),
    "xyzi-padded": (
        (
            ("x", 0, "f4"),
            ("y", 4, "f4"),
            ("z", 8, "f4"),
            ("intensity", 16, "f4"),
            ("ring", 20, "u2"),
            ("time", 24, "f8"),
        ),
        32,
    ),
    "xyz64": ((("x", 0, "f8"), ("y", 8, "f8"), ("z", 16, "f8")), 24),
}
ORGANISED_HEIGHT = 4
NAN_EVERY = 5  # organised clouds: every 5th cell is a NaN point


# --------------------------------------------------------------------------------------
# Neutral messages: what to write, before any encoding.


@dataclass(frozen=True, slots=True)
class Pose:
    """One pose sample, or one transform ``frame_id -> child_frame_id``."""

    stamp: int
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Poses:
    """Several poses in one message (Path, PosesInFrame, TFMessage, FrameTransforms)."""

    stamp: int
    frame_id: str
    poses: tuple[Pose, ...]


@dataclass(frozen=True, slots=True)
class Field:
    name: str
    offset: int
    kind: str  # key of FIELD_TYPES


@dataclass(frozen=True, slots=True)
class Cloud:
    stamp: int
    frame_id: str
    height: int
    width: int
    fields: tuple[Field, ...]
    point_step: int
    big_endian: bool
    dense: bool
    data: bytes


@dataclass(frozen=True, slots=True)
class Text:
    stamp: int
    text: str


@dataclass(frozen=True, slots=True)
class Encoded:
    stamp: int
    frame_id: str
    format: str
    data: bytes


@dataclass(frozen=True, slots=True)
class Raw:
    stamp: int
    frame_id: str
    width: int
    height: int
    encoding: str
    step: int
    data: bytes


@dataclass(frozen=True, slots=True)
class Info:
    stamp: int
    frame_id: str
    intrinsics: CameraIntrinsics


Payload = Pose | Poses | Cloud | Text | Encoded | Raw | Info


IDENTITY = Pose(0, "", "", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))

@dataclass(frozen=True, slots=True)
class Stream:
    """One topic: its type, the log time of each message, and how to build message ``i``."""

    topic: str
    type_key: str  # a pose type, a points type, or "String"
    times: I64
    make: Callable[[int], Payload]
    latching: bool = False


def calibration(c: CameraIntrinsics) -> tuple[F64, F64, F64]:
    """``K`` (9), ``R`` (9), ``P`` (12), row-major, of a distortion-free pinhole."""
    k = np.array([c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0])
    r = np.eye(3).reshape(9)
    p = np.array([c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    return k, r, p


def split_stamp(stamp: int) -> tuple[int, int]:
    return stamp // 1_000_000_000, stamp % 1_000_000_000


# --------------------------------------------------------------------------------------
# Encoders: neutral message -> schema and payload bytes.


@dataclass(frozen=True, slots=True)
class Schema:
    name: str
    encoding: str
    data: bytes


class Encoder(Protocol):
    message_encoding: str

    def schema(self, type_key: str) -> Schema: ...

    def encode(self, type_key: str, payload: Payload, seq: int) -> bytes: ...


# --------------------------------------------------------------------------------------
# Geometry and clouds.


def invert_poses(quat_xyzw: F64, position: F64) -> tuple[F64, F64]:
    """The inverse poses: ``(N, 4)`` conjugate quaternions and ``(N, 3)`` ``-R(q)^T t``.

    The conjugate keeps the input's norm (so near-unit or zero quaternions stay so); the
    rotation of the translation uses the normalised quaternion.
    """
    conj = quat_xyzw * np.array([-1.0, -1.0, -1.0, 1.0])
    norm = np.linalg.norm(conj, axis=1, keepdims=True)
    unit = np.divide(conj, norm, out=np.zeros_like(conj), where=norm > 0)
    u, w = unit[:, :3], unit[:, 3:4]
    t = 2.0 * np.cross(u, position)
    rotated = position + w * t + np.cross(u, t)
    return conj, -rotated


def pack_cloud(
    points: F64,
    *,
    stamp: int,
    frame_id: str,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
) -> Cloud:
    """Pack ``(P, 3)`` points into a cloud message body (see :func:`write_recording`)."""
    specs, step = CLOUD_FIELDS[cloud_layout]
    order = ">" if big_endian else "<"
    dtype = np.dtype(
        {
            "names": [name for name, _, _ in specs],
            "formats": [order + FIELD_TYPES[kind][0] for _, _, kind in specs],
            "offsets": [offset for _, offset, _ in specs],
            "itemsize": step,
        }
    )
    n = int(points.shape[0])
    if organised:
        height = ORGANISED_HEIGHT
        needed = (n // (NAN_EVERY - 1)) * NAN_EVERY + n % (NAN_EVERY - 1)
        width = max(1, -(-needed // height))
        cells = np.arange(height * width)
        valid = cells % NAN_EVERY != NAN_EVERY - 1
        valid &= np.cumsum(valid) <= n
    else:
        height, width = 1, n
        valid = np.ones(n, dtype=bool)
    arr = np.zeros(height * width, dtype=dtype)
    index = np.cumsum(valid) - 1  # point index of each valid cell
    for axis, name in enumerate("xyz"):
        column = np.full(height * width, np.nan)
        column[valid] = points[:, axis]
        arr[name] = column
    names = {name for name, _, _ in specs}
    if "intensity" in names:
        arr["intensity"] = np.where(valid, (index % 100).astype(np.float64), 0.0)
    if "ring" in names:
        arr["ring"] = np.where(valid, index % 32, 0)
    if "time" in names:
        arr["time"] = np.where(valid, index * 1e-5, 0.0)
    return Cloud(
        stamp=stamp,
        frame_id=frame_id,
        height=height,
        width=width,
        fields=tuple(Field(name, offset, kind) for name, offset, kind in specs),
        point_step=step,
        big_endian=big_endian,
        dense=bool(valid.all()),
        data=arr.tobytes(),
    )
