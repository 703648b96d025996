"""Writers: a set of segments into every recording layout the readers must ingest.

Used by the tests, the benchmarks and the demo to produce recordings with a known content
(``docs/input-layout.md``). One public function, :func:`write_recording`, writes the
:class:`~readers.records.SegmentTrack` records given to it into

==================== =================================================================
layout               container
==================== =================================================================
``mcap-ros2``        MCAP, ``ros2`` profile, CDR payloads, ``ros2msg`` schemas
``mcap-ros1``        MCAP, ``ros1`` profile, ROS 1 payloads, ``ros1msg`` schemas
``mcap-json``        MCAP, JSON payloads, ``jsonschema`` schemas named ``foxglove.*``
``mcap-protobuf``    MCAP, protobuf payloads, ``protobuf`` (FileDescriptorSet) schemas
``ros1bag``          ROS 1 bag (``rosbags.rosbag1.Writer``)
``ros2bag-sqlite3``  ROS 2 bag directory, sqlite3 storage, ``metadata.yaml``
``ros2bag-mcap``     ROS 2 bag directory, MCAP storage, ``metadata.yaml``
==================== =================================================================

Message definitions come from the rosbags typestores (ROS 2 Humble, ROS 1 Noetic plus
``tf2_msgs/TFMessage``), so the schemas carry the concatenated ``.msg`` text that ROS tools
write, and third-party readers (rosbags, ``mcap_ros1``, ``mcap_ros2``, Rerun) decode them.

Nothing here imports from ``bgrerun``.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from foxglove_schemas_protobuf import (
    CameraCalibration_pb2,
    CompressedImage_pb2,
    FrameTransform_pb2,
    FrameTransforms_pb2,
    PackedElementField_pb2,
    PointCloud_pb2,
    Pose_pb2,
    PoseInFrame_pb2,
    PosesInFrame_pb2,
    Quaternion_pb2,
    RawImage_pb2,
    Vector3_pb2,
)
from google.protobuf import timestamp_pb2
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from numpy.typing import NDArray
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from readers.records import F64, I64, CameraIntrinsics, SegmentTrack

__all__ = [
    "CLOUD_LAYOUTS",
    "COMPRESSIONS",
    "FOXGLOVE_LAYOUTS",
    "FOXGLOVE_POINTS_TYPES",
    "FOXGLOVE_POSE_TYPES",
    "LAYOUTS",
    "POINTS_TYPES",
    "POSE_TYPES",
    "ROS_LAYOUTS",
    "ROS_POINTS_TYPES",
    "ROS_POSE_TYPES",
    "Video",
    "combinations",
    "write_recording",
]

ROS_LAYOUTS: tuple[str, ...] = (
    "mcap-ros2",
    "mcap-ros1",
    "ros1bag",
    "ros2bag-sqlite3",
    "ros2bag-mcap",
)
"""Layouts that carry ROS messages."""

FOXGLOVE_LAYOUTS: tuple[str, ...] = ("mcap-json", "mcap-protobuf")
"""Layouts that carry foxglove schemas."""

LAYOUTS: tuple[str, ...] = ROS_LAYOUTS + FOXGLOVE_LAYOUTS
"""Every layout :func:`write_recording` writes."""

ROS_POSE_TYPES: tuple[str, ...] = (
    "PoseStamped",
    "Odometry",
    "PoseWithCovarianceStamped",
    "TransformStamped",
    "TFMessage",
    "Path",
)
"""Pose message types of the ROS layouts."""

FOXGLOVE_POSE_TYPES: tuple[str, ...] = (
    "PoseInFrame",
    "PosesInFrame",
    "FrameTransform",
    "FrameTransforms",
)
"""Pose message types of the foxglove layouts."""

POSE_TYPES: tuple[str, ...] = ROS_POSE_TYPES + FOXGLOVE_POSE_TYPES
"""Every pose type."""

ROS_POINTS_TYPES: tuple[str, ...] = ("PointCloud2", "none")
"""Points message types of the ROS layouts (``none``: no points topic)."""

FOXGLOVE_POINTS_TYPES: tuple[str, ...] = ("PointCloud", "none")
"""Points message types of the foxglove layouts (``none``: no points topic)."""

POINTS_TYPES: tuple[str, ...] = ("PointCloud2", "PointCloud", "none")
"""Every points type."""

CLOUD_LAYOUTS: tuple[str, ...] = ("xyz32", "xyzi-padded", "xyz64")
"""Point field layouts: float32 ``x, y, z`` (step 12); float32 ``x, y, z``, 4 padding bytes,
float32 ``intensity``, uint16 ``ring``, float64 ``time`` (step 32, a lidar-like cloud);
float64 ``x, y, z`` (step 24)."""

COMPRESSIONS: Mapping[str, tuple[str, ...]] = {
    "mcap-ros2": ("zstd", "lz4", "none"),
    "mcap-ros1": ("zstd", "lz4", "none"),
    "mcap-json": ("zstd", "lz4", "none"),
    "mcap-protobuf": ("zstd", "lz4", "none"),
    "ros1bag": ("none", "bz2", "lz4"),
    "ros2bag-sqlite3": ("none", "zstd"),
    "ros2bag-mcap": ("none", "zstd"),
}
"""Compressions per layout; the first one is the default (``compression=None``)."""

POSE_DIRECTIONS: tuple[str, ...] = ("camera-in-segment", "segment-in-camera")

_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_LIBRARY = "bgrerun-writers"

# ROS type names (rosbags' normalised spelling) for each pose / points type.
_ROS_TYPE = {
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "Odometry": "nav_msgs/msg/Odometry",
    "PoseWithCovarianceStamped": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "TransformStamped": "geometry_msgs/msg/TransformStamped",
    "TFMessage": "tf2_msgs/msg/TFMessage",
    "Path": "nav_msgs/msg/Path",
    "PointCloud2": "sensor_msgs/msg/PointCloud2",
    "String": "std_msgs/msg/String",
    "CompressedImage": "sensor_msgs/msg/CompressedImage",
    "Image": "sensor_msgs/msg/Image",
    "CameraInfo": "sensor_msgs/msg/CameraInfo",
}
_TOPIC_SUFFIX = {
    "PoseStamped": "camera_pose",
    "PoseInFrame": "camera_pose",
    "Odometry": "odom",
    "PoseWithCovarianceStamped": "pose_cov",
    "TransformStamped": "transform",
    "Path": "path",
    "PosesInFrame": "path",
}
_TF_TYPES = frozenset({"TFMessage", "FrameTransform", "FrameTransforms"})

# Point field datatypes: (numpy kind, ROS PointField.datatype, foxglove NumericType).
_FIELD_TYPES: dict[str, tuple[str, int, int]] = {
    "f4": ("f4", 7, 7),
    "f8": ("f8", 8, 8),
    "u2": ("u2", 4, 3),
}
# name, offset, datatype key; point step
_CLOUD_FIELDS: dict[str, tuple[tuple[tuple[str, int, str], ...], int]] = {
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
_ORGANISED_HEIGHT = 4
_NAN_EVERY = 5  # organised clouds: every 5th cell is a NaN point
_COVARIANCE_DIAGONAL = 1e-4


def combinations() -> Iterator[tuple[str, str, str]]:
    """Every valid ``(layout, pose_type, points_type)`` combination, in a stable order."""
    for layout in LAYOUTS:
        foxglove = layout in FOXGLOVE_LAYOUTS
        poses = FOXGLOVE_POSE_TYPES if foxglove else ROS_POSE_TYPES
        points = FOXGLOVE_POINTS_TYPES if foxglove else ROS_POINTS_TYPES
        for pose_type in poses:
            for points_type in points:
                yield layout, pose_type, points_type


# --------------------------------------------------------------------------------------
# Neutral messages: what to write, before any encoding.


@dataclass(frozen=True, slots=True)
class _Pose:
    """One pose sample, or one transform ``frame_id -> child_frame_id``."""

    stamp: int
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class _Poses:
    """Several poses in one message (Path, PosesInFrame, TFMessage, FrameTransforms)."""

    stamp: int
    frame_id: str
    poses: tuple[_Pose, ...]


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    offset: int
    kind: str  # key of _FIELD_TYPES


@dataclass(frozen=True, slots=True)
class _Cloud:
    stamp: int
    frame_id: str
    height: int
    width: int
    fields: tuple[_Field, ...]
    point_step: int
    big_endian: bool
    dense: bool
    data: bytes


@dataclass(frozen=True, slots=True)
class _Text:
    stamp: int
    text: str


@dataclass(frozen=True, slots=True)
class _Encoded:
    stamp: int
    frame_id: str
    format: str
    data: bytes


@dataclass(frozen=True, slots=True)
class _Raw:
    stamp: int
    frame_id: str
    width: int
    height: int
    encoding: str
    step: int
    data: bytes


@dataclass(frozen=True, slots=True)
class _Info:
    stamp: int
    frame_id: str
    intrinsics: CameraIntrinsics


_Payload = _Pose | _Poses | _Cloud | _Text | _Encoded | _Raw | _Info


@dataclass(frozen=True, eq=False)
class Video:
    """A camera's images to write beside the segments (every layout carries them).

    ROS layouts: ``sensor_msgs/CompressedImage`` on ``image_topic``,
    ``sensor_msgs/CameraInfo`` on ``info_topic`` (one per frame, as a camera driver
    publishes), ``sensor_msgs/Image`` (``mono8``) on ``mask_topic``. Foxglove layouts:
    ``foxglove.CompressedImage``, ``foxglove.CameraCalibration``, ``foxglove.RawImage``.
    Frames are built on demand while writing (one in memory at a time).

    Attributes
    ----------
    stamps_ns:
        ``(F,)`` the frames' stamps.
    intrinsics:
        The camera's (no distortion).
    image:
        ``image(i)``: frame ``i`` encoded (``format``, e.g. JPEG bytes).
    mask:
        ``mask(i)``: frame ``i``'s label image, ``(height, width)`` uint8; ``None``: no masks.
    raw:
        ``raw(i)``: frame ``i`` as ``(height, width, 3)`` uint8 RGB; when given, the images are
        written raw (``sensor_msgs/Image`` / ``foxglove.RawImage``, ``rgb8``) instead of
        ``image(i)``'s encoded bytes.
    mask_png:
        Write the masks as PNG (``CompressedImage``) instead of raw ``mono8``.
    """

    stamps_ns: I64
    intrinsics: CameraIntrinsics
    image: Callable[[int], bytes]
    mask: Callable[[int], NDArray[np.uint8]] | None = None
    raw: Callable[[int], NDArray[np.uint8]] | None = None
    mask_png: bool = False
    image_topic: str = "/camera/image/compressed"
    info_topic: str = "/camera/camera_info"
    mask_topic: str = "/camera/mask"
    frame_id: str = "camera"
    format: str = "jpeg"

    def streams(self, *, foxglove: bool) -> list[_Stream]:
        """The topics to write."""
        times = np.asarray(self.stamps_ns, dtype=np.int64)
        intr = self.intrinsics

        raw = self.raw
        raw_type = "RawImage" if foxglove else "Image"

        def image(i: int) -> _Payload:
            if raw is not None:
                px = np.ascontiguousarray(raw(i), dtype=np.uint8)
                h, w = px.shape[:2]
                return _Raw(int(times[i]), self.frame_id, w, h, "rgb8", 3 * w, px.tobytes())
            return _Encoded(int(times[i]), self.frame_id, self.format, self.image(i))

        def info(i: int) -> _Payload:
            return _Info(int(times[i]), self.frame_id, intr)

        out = [
            _Stream(self.image_topic, raw_type if raw is not None else "CompressedImage", times,
                    image),
            _Stream(self.info_topic, "CameraCalibration" if foxglove else "CameraInfo",
                    times, info),
        ]
        mask = self.mask
        if mask is not None:
            def label(i: int) -> _Payload:
                m = np.ascontiguousarray(mask(i), dtype=np.uint8)
                h, w = m.shape
                if self.mask_png:
                    return _Encoded(int(times[i]), self.frame_id, "png", _png(m))
                return _Raw(int(times[i]), self.frame_id, w, h, "mono8", w, m.tobytes())

            out.append(_Stream(self.mask_topic, "CompressedImage" if self.mask_png
                               else raw_type, times, label))
        return out


def _png(gray: NDArray[np.uint8]) -> bytes:
    """A ``(H, W)`` uint8 image as PNG (zlib, no filter: readers need no image library)."""
    import struct
    import zlib

    h, w = gray.shape
    rows = np.concatenate([np.zeros((h, 1), np.uint8), gray], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    head = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(rows, 6))
            + chunk(b"IEND", b""))


@dataclass(frozen=True, slots=True)
class _Stream:
    """One topic: its type, the log time of each message, and how to build message ``i``."""

    topic: str
    type_key: str  # a pose type, a points type, or "String"
    times: I64
    make: Callable[[int], _Payload]
    latching: bool = False


def _calibration(c: CameraIntrinsics) -> tuple[F64, F64, F64]:
    """``K`` (9), ``R`` (9), ``P`` (12), row-major, of a distortion-free pinhole."""
    k = np.array([c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0])
    r = np.eye(3).reshape(9)
    p = np.array([c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    return k, r, p


def _split_stamp(stamp: int) -> tuple[int, int]:
    return stamp // 1_000_000_000, stamp % 1_000_000_000


# --------------------------------------------------------------------------------------
# Encoders: neutral message -> schema and payload bytes.


@dataclass(frozen=True, slots=True)
class _Schema:
    name: str
    encoding: str
    data: bytes


class _Encoder(Protocol):
    message_encoding: str

    def schema(self, type_key: str) -> _Schema: ...

    def encode(self, type_key: str, payload: _Payload, seq: int) -> bytes: ...


@cache
def _ros2_typestore() -> Any:
    return get_typestore(Stores.ROS2_HUMBLE)


@cache
def _ros1_typestore() -> Any:
    ts = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in ts.fielddefs:
        ts.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    return ts


class _RosEncoder:
    """ROS 1 or ROS 2 messages through a rosbags typestore."""

    def __init__(self, *, ros1: bool) -> None:
        self.ros1 = ros1
        self.ts = _ros1_typestore() if ros1 else _ros2_typestore()
        self.message_encoding = "ros1" if ros1 else "cdr"
        self.t = self.ts.types

    def typename(self, type_key: str) -> str:
        return _ROS_TYPE[type_key]

    def msgdef(self, type_key: str) -> tuple[str, str]:
        """Message definition text and its md5 (ROS 1) or definition hash."""
        text, md5 = self.ts.generate_msgdef(
            self.typename(type_key), ros_version=1 if self.ros1 else 2
        )
        return str(text), str(md5)

    def schema(self, type_key: str) -> _Schema:
        name = self.typename(type_key)
        if self.ros1:
            name = name.replace("/msg/", "/")
        return _Schema(
            name, "ros1msg" if self.ros1 else "ros2msg", self.msgdef(type_key)[0].encode()
        )

    def _header(self, stamp: int, frame_id: str, seq: int) -> Any:
        sec, nsec = _split_stamp(stamp)
        time = self.t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if self.ros1:
            return self.t["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id=frame_id)
        return self.t["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def _quat(self, p: _Pose) -> Any:
        x, y, z, w = p.quat_xyzw
        return self.t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def _pose(self, p: _Pose) -> Any:
        x, y, z = p.position
        return self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=x, y=y, z=z), orientation=self._quat(p)
        )

    def _covariance(self) -> NDArray[np.float64]:
        return np.eye(6, dtype=np.float64).reshape(36) * _COVARIANCE_DIAGONAL

    def _transform(self, p: _Pose, seq: int) -> Any:
        x, y, z = p.position
        return self.t["geometry_msgs/msg/TransformStamped"](
            header=self._header(p.stamp, p.frame_id, seq),
            child_frame_id=p.child_frame_id,
            transform=self.t["geometry_msgs/msg/Transform"](
                translation=self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                rotation=self._quat(p),
            ),
        )

    def _pose_stamped(self, p: _Pose, seq: int) -> Any:
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=self._header(p.stamp, p.frame_id, seq), pose=self._pose(p)
        )

    def message(self, type_key: str, payload: _Payload, seq: int) -> Any:
        """The rosbags message object for ``payload``."""
        t = self.t
        if type_key == "PoseStamped" and isinstance(payload, _Pose):
            return self._pose_stamped(payload, seq)
        if type_key == "PoseWithCovarianceStamped" and isinstance(payload, _Pose):
            return t["geometry_msgs/msg/PoseWithCovarianceStamped"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                pose=t["geometry_msgs/msg/PoseWithCovariance"](
                    pose=self._pose(payload), covariance=self._covariance()
                ),
            )
        if type_key == "Odometry" and isinstance(payload, _Pose):
            zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            return t["nav_msgs/msg/Odometry"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                child_frame_id=payload.child_frame_id,
                pose=t["geometry_msgs/msg/PoseWithCovariance"](
                    pose=self._pose(payload), covariance=self._covariance()
                ),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                    covariance=self._covariance(),
                ),
            )
        if type_key == "TransformStamped" and isinstance(payload, _Pose):
            return self._transform(payload, seq)
        if type_key == "TFMessage" and isinstance(payload, _Poses):
            return t["tf2_msgs/msg/TFMessage"](
                transforms=[self._transform(p, seq) for p in payload.poses]
            )
        if type_key == "Path" and isinstance(payload, _Poses):
            return t["nav_msgs/msg/Path"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                poses=[self._pose_stamped(p, i) for i, p in enumerate(payload.poses)],
            )
        if type_key == "PointCloud2" and isinstance(payload, _Cloud):
            return t["sensor_msgs/msg/PointCloud2"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                height=payload.height,
                width=payload.width,
                fields=[
                    t["sensor_msgs/msg/PointField"](
                        name=f.name, offset=f.offset, datatype=_FIELD_TYPES[f.kind][1], count=1
                    )
                    for f in payload.fields
                ],
                is_bigendian=payload.big_endian,
                point_step=payload.point_step,
                row_step=payload.point_step * payload.width,
                data=np.frombuffer(payload.data, dtype=np.uint8),
                is_dense=payload.dense,
            )
        if type_key == "String" and isinstance(payload, _Text):
            return t["std_msgs/msg/String"](data=payload.text)
        if type_key == "CompressedImage" and isinstance(payload, _Encoded):
            return t["sensor_msgs/msg/CompressedImage"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                format=payload.format, data=np.frombuffer(payload.data, dtype=np.uint8))
        if type_key == "Image" and isinstance(payload, _Raw):
            return t["sensor_msgs/msg/Image"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                height=payload.height, width=payload.width, encoding=payload.encoding,
                is_bigendian=0, step=payload.step,
                data=np.frombuffer(payload.data, dtype=np.uint8))
        if type_key == "CameraInfo" and isinstance(payload, _Info):
            c = payload.intrinsics
            k, r, pm = _calibration(c)
            mats = {"D": np.asarray(c.distortion, dtype=np.float64), "K": k, "R": r, "P": pm}
            return t["sensor_msgs/msg/CameraInfo"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                height=c.height, width=c.width, distortion_model=c.model or "plumb_bob",
                **{(name if self.ros1 else name.lower()): v for name, v in mats.items()},
                binning_x=0, binning_y=0,
                roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                          width=0, do_rectify=False))
        msg = f"internal: cannot encode {type(payload).__name__} as {type_key}"
        raise AssertionError(msg)

    def encode(self, type_key: str, payload: _Payload, seq: int) -> bytes:
        msg = self.message(type_key, payload, seq)
        name = self.typename(type_key)
        if self.ros1:
            return bytes(self.ts.serialize_ros1(msg, name))
        return bytes(self.ts.serialize_cdr(msg, name, little_endian=True))


# foxglove JSON schemas, built from the same blocks as foxglove's published jsonschema files.
def _js_time(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        "description": description,
    }


def _js_xyz(title: str, keys: str) -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": {k: {"type": "number"} for k in keys},
    }


_JS_VECTOR3 = _js_xyz("foxglove.Vector3", "xyz")
_JS_QUATERNION = _js_xyz("foxglove.Quaternion", "xyzw")
_JS_POSE = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _JS_VECTOR3, "orientation": _JS_QUATERNION},
}
_JS_FRAME_TRANSFORM_PROPS = {
    "timestamp": _js_time("Timestamp of transform"),
    "parent_frame_id": {"type": "string"},
    "child_frame_id": {"type": "string"},
    "translation": _JS_VECTOR3,
    "rotation": _JS_QUATERNION,
}
_NUMERIC_TYPES = (
    "UNKNOWN",
    "UINT8",
    "INT8",
    "UINT16",
    "INT16",
    "UINT32",
    "INT32",
    "FLOAT32",
    "FLOAT64",
)


def _json_schema(type_key: str) -> dict[str, Any]:
    props: dict[str, Any]
    if type_key == "PoseInFrame":
        props = {
            "timestamp": _js_time("Timestamp of pose"),
            "frame_id": {"type": "string"},
            "pose": _JS_POSE,
        }
    elif type_key == "PosesInFrame":
        props = {
            "timestamp": _js_time("Timestamp of pose"),
            "frame_id": {"type": "string"},
            "poses": {"type": "array", "items": _JS_POSE},
        }
    elif type_key == "FrameTransform":
        props = _JS_FRAME_TRANSFORM_PROPS
    elif type_key == "FrameTransforms":
        props = {
            "transforms": {
                "type": "array",
                "items": {
                    "title": "foxglove.FrameTransform",
                    "type": "object",
                    "properties": _JS_FRAME_TRANSFORM_PROPS,
                },
            }
        }
    elif type_key == "PointCloud":
        field = {
            "title": "foxglove.PackedElementField",
            "type": "object",
            "properties": {
                "name": {"type": "string"},
                "offset": {"type": "integer", "minimum": 0},
                "type": {
                    "title": "foxglove.NumericType",
                    "oneOf": [{"title": t, "const": i} for i, t in enumerate(_NUMERIC_TYPES)],
                },
            },
        }
        props = {
            "timestamp": _js_time("Timestamp of point cloud"),
            "frame_id": {"type": "string"},
            "pose": _JS_POSE,
            "point_stride": {"type": "integer", "minimum": 0},
            "fields": {"type": "array", "items": field},
            "data": {"type": "string", "contentEncoding": "base64"},
        }
    elif type_key == "CompressedImage":
        props = {
            "timestamp": _js_time("Timestamp of image"),
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
        }
    elif type_key == "RawImage":
        props = {
            "timestamp": _js_time("Timestamp of image"),
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "encoding": {"type": "string"},
            "step": {"type": "integer", "minimum": 0},
            "data": {"type": "string", "contentEncoding": "base64"},
        }
    elif type_key == "CameraCalibration":
        numbers = {"type": "array", "items": {"type": "number"}}
        props = {
            "timestamp": _js_time("Timestamp of calibration data"),
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "distortion_model": {"type": "string"},
            "D": numbers,
            "K": {**numbers, "minItems": 9, "maxItems": 9},
            "R": {**numbers, "minItems": 9, "maxItems": 9},
            "P": {**numbers, "minItems": 12, "maxItems": 12},
        }
    else:  # pragma: no cover - guarded by option validation
        msg = f"internal: no JSON schema for {type_key}"
        raise AssertionError(msg)
    return {
        "title": f"foxglove.{type_key}",
        "$comment": "foxglove schema (https://github.com/foxglove/schemas), as written by bgrerun",
        "type": "object",
        "properties": props,
    }


def _js_stamp(stamp: int) -> dict[str, int]:
    sec, nsec = _split_stamp(stamp)
    return {"sec": sec, "nsec": nsec}


def _js_pose(p: _Pose) -> dict[str, Any]:
    return {
        "position": dict(zip("xyz", p.position, strict=True)),
        "orientation": dict(zip("xyzw", p.quat_xyzw, strict=True)),
    }


def _js_transform(p: _Pose) -> dict[str, Any]:
    return {
        "timestamp": _js_stamp(p.stamp),
        "parent_frame_id": p.frame_id,
        "child_frame_id": p.child_frame_id,
        "translation": dict(zip("xyz", p.position, strict=True)),
        "rotation": dict(zip("xyzw", p.quat_xyzw, strict=True)),
    }


_IDENTITY = _Pose(0, "", "", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


class _JsonEncoder:
    """foxglove schemas as JSON (``jsonschema`` schemas, ``json`` messages)."""

    message_encoding = "json"

    def schema(self, type_key: str) -> _Schema:
        return _Schema(
            f"foxglove.{type_key}", "jsonschema", json.dumps(_json_schema(type_key)).encode()
        )

    def encode(self, type_key: str, payload: _Payload, seq: int) -> bytes:
        del seq
        obj: dict[str, Any]
        if type_key == "PoseInFrame" and isinstance(payload, _Pose):
            obj = {
                "timestamp": _js_stamp(payload.stamp),
                "frame_id": payload.frame_id,
                "pose": _js_pose(payload),
            }
        elif type_key == "PosesInFrame" and isinstance(payload, _Poses):
            obj = {
                "timestamp": _js_stamp(payload.stamp),
                "frame_id": payload.frame_id,
                "poses": [_js_pose(p) for p in payload.poses],
            }
        elif type_key == "FrameTransform" and isinstance(payload, _Pose):
            obj = _js_transform(payload)
        elif type_key == "FrameTransforms" and isinstance(payload, _Poses):
            obj = {"transforms": [_js_transform(p) for p in payload.poses]}
        elif type_key == "PointCloud" and isinstance(payload, _Cloud):
            obj = {
                "timestamp": _js_stamp(payload.stamp),
                "frame_id": payload.frame_id,
                "pose": _js_pose(_IDENTITY),
                "point_stride": payload.point_step,
                "fields": [
                    {"name": f.name, "offset": f.offset, "type": _FIELD_TYPES[f.kind][2]}
                    for f in payload.fields
                ],
                "data": base64.b64encode(payload.data).decode("ascii"),
            }
        elif type_key == "CompressedImage" and isinstance(payload, _Encoded):
            obj = {"timestamp": _js_stamp(payload.stamp), "frame_id": payload.frame_id,
                   "data": base64.b64encode(payload.data).decode("ascii"),
                   "format": payload.format}
        elif type_key == "RawImage" and isinstance(payload, _Raw):
            obj = {"timestamp": _js_stamp(payload.stamp), "frame_id": payload.frame_id,
                   "width": payload.width, "height": payload.height,
                   "encoding": payload.encoding, "step": payload.step,
                   "data": base64.b64encode(payload.data).decode("ascii")}
        elif type_key == "CameraCalibration" and isinstance(payload, _Info):
            c = payload.intrinsics
            k, r, pm = _calibration(c)
            obj = {"timestamp": _js_stamp(payload.stamp), "frame_id": payload.frame_id,
                   "width": c.width, "height": c.height,
                   "distortion_model": c.model or "plumb_bob", "D": list(c.distortion),
                   "K": k.tolist(), "R": r.tolist(), "P": pm.tolist()}
        else:  # pragma: no cover - guarded by option validation
            msg = f"internal: cannot encode {type(payload).__name__} as {type_key}"
            raise AssertionError(msg)
        return json.dumps(obj, separators=(",", ":")).encode()


class _ProtobufEncoder:
    """foxglove schemas as protobuf (``foxglove_schemas_protobuf``)."""

    message_encoding = "protobuf"

    def __init__(self) -> None:
        self.classes: dict[str, Any] = {
            "PoseInFrame": PoseInFrame_pb2.PoseInFrame,
            "PosesInFrame": PosesInFrame_pb2.PosesInFrame,
            "FrameTransform": FrameTransform_pb2.FrameTransform,
            "FrameTransforms": FrameTransforms_pb2.FrameTransforms,
            "PointCloud": PointCloud_pb2.PointCloud,
            "CompressedImage": CompressedImage_pb2.CompressedImage,
            "RawImage": RawImage_pb2.RawImage,
            "CameraCalibration": CameraCalibration_pb2.CameraCalibration,
        }
        self.timestamp = timestamp_pb2.Timestamp
        self.pose = Pose_pb2.Pose
        self.vector3 = Vector3_pb2.Vector3
        self.quaternion = Quaternion_pb2.Quaternion
        self.field: Any = PackedElementField_pb2.PackedElementField

    def schema(self, type_key: str) -> _Schema:
        cls = self.classes[type_key]
        fds = FileDescriptorSet()
        seen: set[str] = set()

        def add(fd: Any) -> None:
            if fd.name in seen:
                return
            seen.add(fd.name)
            for dep in fd.dependencies:
                add(dep)
            fd.CopyToProto(fds.file.add())

        add(cls.DESCRIPTOR.file)
        return _Schema(str(cls.DESCRIPTOR.full_name), "protobuf", fds.SerializeToString())

    def _stamp(self, stamp: int) -> Any:
        sec, nsec = _split_stamp(stamp)
        return self.timestamp(seconds=sec, nanos=nsec)

    def _pose(self, p: _Pose) -> Any:
        x, y, z = p.position
        qx, qy, qz, qw = p.quat_xyzw
        return self.pose(
            position=self.vector3(x=x, y=y, z=z),
            orientation=self.quaternion(x=qx, y=qy, z=qz, w=qw),
        )

    def _transform(self, p: _Pose) -> Any:
        x, y, z = p.position
        qx, qy, qz, qw = p.quat_xyzw
        return self.classes["FrameTransform"](
            timestamp=self._stamp(p.stamp),
            parent_frame_id=p.frame_id,
            child_frame_id=p.child_frame_id,
            translation=self.vector3(x=x, y=y, z=z),
            rotation=self.quaternion(x=qx, y=qy, z=qz, w=qw),
        )

    def encode(self, type_key: str, payload: _Payload, seq: int) -> bytes:
        del seq
        cls = self.classes[type_key]
        if type_key == "PoseInFrame" and isinstance(payload, _Pose):
            msg = cls(
                timestamp=self._stamp(payload.stamp),
                frame_id=payload.frame_id,
                pose=self._pose(payload),
            )
        elif type_key == "PosesInFrame" and isinstance(payload, _Poses):
            msg = cls(
                timestamp=self._stamp(payload.stamp),
                frame_id=payload.frame_id,
                poses=[self._pose(p) for p in payload.poses],
            )
        elif type_key == "FrameTransform" and isinstance(payload, _Pose):
            msg = self._transform(payload)
        elif type_key == "FrameTransforms" and isinstance(payload, _Poses):
            msg = cls(transforms=[self._transform(p) for p in payload.poses])
        elif type_key == "PointCloud" and isinstance(payload, _Cloud):
            msg = cls(
                timestamp=self._stamp(payload.stamp),
                frame_id=payload.frame_id,
                pose=self._pose(_IDENTITY),
                point_stride=payload.point_step,
                fields=[
                    self.field(name=f.name, offset=f.offset, type=_FIELD_TYPES[f.kind][2])
                    for f in payload.fields
                ],
                data=payload.data,
            )
        elif type_key == "CompressedImage" and isinstance(payload, _Encoded):
            msg = cls(timestamp=self._stamp(payload.stamp), frame_id=payload.frame_id,
                      data=payload.data, format=payload.format)
        elif type_key == "RawImage" and isinstance(payload, _Raw):
            msg = cls(timestamp=self._stamp(payload.stamp), frame_id=payload.frame_id,
                      width=payload.width, height=payload.height, encoding=payload.encoding,
                      step=payload.step, data=payload.data)
        elif type_key == "CameraCalibration" and isinstance(payload, _Info):
            c = payload.intrinsics
            k, r, pm = _calibration(c)
            msg = cls(timestamp=self._stamp(payload.stamp), frame_id=payload.frame_id,
                      width=c.width, height=c.height,
                      distortion_model=c.model or "plumb_bob", D=list(c.distortion),
                      K=k.tolist(), R=r.tolist(), P=pm.tolist())
        else:  # pragma: no cover - guarded by option validation
            text = f"internal: cannot encode {type(payload).__name__} as {type_key}"
            raise AssertionError(text)
        return bytes(msg.SerializeToString())


# --------------------------------------------------------------------------------------
# Sinks: containers.


class _Sink(Protocol):
    def channel(self, stream: _Stream) -> int: ...

    def write(self, channel: int, log_time: int, data: bytes) -> None: ...

    def close(self) -> None: ...

    def abort(self) -> None: ...


class _McapSink:
    def __init__(
        self,
        path: Path,
        encoder: _Encoder,
        *,
        profile: str,
        compression: str,
        chunk_size: int | None,
        summary: bool,
    ) -> None:
        self.encoder = encoder
        self.file = path.open("xb")
        kinds = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        extra: dict[str, Any] = {}
        if not summary:
            extra = {
                "index_types": IndexType.NONE,
                "repeat_channels": False,
                "repeat_schemas": False,
                "use_statistics": False,
                "use_summary_offsets": False,
            }
        self.writer: Any = McapWriter(
            self.file,
            chunk_size=chunk_size if chunk_size is not None else 1024 * 1024,
            compression=kinds[compression],
            **extra,
        )
        self.writer.start(profile=profile, library=_LIBRARY)
        self.schemas: dict[str, int] = {}
        self.ros1 = isinstance(encoder, _RosEncoder) and encoder.ros1

    def channel(self, stream: _Stream) -> int:
        if stream.type_key not in self.schemas:
            s = self.encoder.schema(stream.type_key)
            self.schemas[stream.type_key] = self.writer.register_schema(
                name=s.name, encoding=s.encoding, data=s.data
            )
        metadata: dict[str, str] = {}
        if isinstance(self.encoder, _RosEncoder) and self.ros1:
            metadata = {"md5sum": self.encoder.msgdef(stream.type_key)[1], "callerid": "/bgrerun"}
            if stream.latching:
                metadata["latching"] = "1"
        return int(
            self.writer.register_channel(
                topic=stream.topic,
                message_encoding=self.encoder.message_encoding,
                schema_id=self.schemas[stream.type_key],
                metadata=metadata,
            )
        )

    def write(self, channel: int, log_time: int, data: bytes) -> None:
        self.writer.add_message(channel, log_time=log_time, data=data, publish_time=log_time)

    def close(self) -> None:
        self.writer.finish()
        self.file.close()

    def abort(self) -> None:
        self.file.close()


class _Ros1BagSink:
    def __init__(
        self, path: Path, encoder: _RosEncoder, *, compression: str, chunk_size: int | None
    ) -> None:
        self.encoder = encoder
        self.writer = Bag1Writer(path)
        if compression != "none":
            fmt = {"bz2": Bag1Writer.CompressionFormat.BZ2, "lz4": Bag1Writer.CompressionFormat.LZ4}
            self.writer.set_compression(fmt[compression])
        if chunk_size is not None:
            self.writer.chunk_threshold = chunk_size
        self.writer.open()
        self.connections: list[Any] = []

    def channel(self, stream: _Stream) -> int:
        text, md5 = self.encoder.msgdef(stream.type_key)
        conn = self.writer.add_connection(
            stream.topic,
            self.encoder.typename(stream.type_key),
            msgdef=text,
            md5sum=md5,
            callerid="/bgrerun",
            latching=1 if stream.latching else None,
        )
        self.connections.append(conn)
        return len(self.connections) - 1

    def write(self, channel: int, log_time: int, data: bytes) -> None:
        self.writer.write(self.connections[channel], log_time, data)

    def close(self) -> None:
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


class _Ros2BagSink:
    def __init__(
        self, path: Path, encoder: _RosEncoder, *, storage: str, compression: str, version: int
    ) -> None:
        self.encoder = encoder
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Bag2Writer(path, version=version, storage_plugin=plugin)  # type: ignore[arg-type]
        if compression == "zstd":
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            self.writer.set_compression(mode, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections: list[Any] = []

    def channel(self, stream: _Stream) -> int:
        qos: list[Any] = []
        if stream.latching:
            qos = [
                Qos(
                    QosHistory.KEEP_LAST,
                    1,
                    QosReliability.RELIABLE,
                    QosDurability.TRANSIENT_LOCAL,
                    QosTime(0, 0),
                    QosTime(0, 0),
                    QosLiveliness.AUTOMATIC,
                    QosTime(0, 0),
                    avoid_ros_namespace_conventions=False,
                )
            ]
        conn = self.writer.add_connection(
            stream.topic,
            self.encoder.typename(stream.type_key),
            typestore=self.encoder.ts,
            offered_qos_profiles=qos,
        )
        self.connections.append(conn)
        return len(self.connections) - 1

    def write(self, channel: int, log_time: int, data: bytes) -> None:
        self.writer.write(self.connections[channel], log_time, data)

    def close(self) -> None:
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


# --------------------------------------------------------------------------------------
# Geometry and clouds.


def _invert(quat_xyzw: F64, position: F64) -> tuple[F64, F64]:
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


def _cloud(
    points: F64,
    *,
    stamp: int,
    frame_id: str,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
) -> _Cloud:
    """Pack ``(P, 3)`` points into a cloud message body (see :func:`write_recording`)."""
    specs, step = _CLOUD_FIELDS[cloud_layout]
    order = ">" if big_endian else "<"
    dtype = np.dtype(
        {
            "names": [name for name, _, _ in specs],
            "formats": [order + _FIELD_TYPES[kind][0] for _, _, kind in specs],
            "offsets": [offset for _, offset, _ in specs],
            "itemsize": step,
        }
    )
    n = int(points.shape[0])
    if organised:
        height = _ORGANISED_HEIGHT
        needed = (n // (_NAN_EVERY - 1)) * _NAN_EVERY + n % (_NAN_EVERY - 1)
        width = max(1, -(-needed // height))
        cells = np.arange(height * width)
        valid = cells % _NAN_EVERY != _NAN_EVERY - 1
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
    return _Cloud(
        stamp=stamp,
        frame_id=frame_id,
        height=height,
        width=width,
        fields=tuple(_Field(name, offset, kind) for name, offset, kind in specs),
        point_step=step,
        big_endian=big_endian,
        dense=bool(valid.all()),
        data=arr.tobytes(),
    )


# --------------------------------------------------------------------------------------
# Staging: write beside the target, rename on success.


@contextmanager
def _staging(target: Path, *, overwrite: bool) -> Iterator[Path]:
    if (target.exists() or target.is_symlink()) and not overwrite:
        msg = f"{target} exists already (pass overwrite=True to replace it)"
        raise FileExistsError(msg)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        staged = tmpdir / target.name
        yield staged
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif staged.is_dir() and (target.exists() or target.is_symlink()):
            target.unlink()
        os.replace(staged, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


# --------------------------------------------------------------------------------------
# Options.


def _check_options(
    segments: Sequence[SegmentTrack],
    *,
    layout: str,
    pose_type: str,
    points_type: str,
    camera_frame: str,
    points_repeat: int,
    points_split: bool,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
    compression: str | None,
    pose_direction: str,
    chunk_size: int | None,
    mcap_summary: bool,
    tf_static_segments: Collection[str],
    ros2bag_version: int,
    pose_topics: Mapping[str, str],
    points_topics: Mapping[str, str],
) -> str:
    """Validate the options; return the compression to use."""

    def bad(text: str) -> ValueError:
        return ValueError(text)

    if layout not in LAYOUTS:
        raise bad(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    foxglove = layout in FOXGLOVE_LAYOUTS
    if pose_type not in POSE_TYPES:
        raise bad(f"unknown pose type {pose_type!r}; expected one of {', '.join(POSE_TYPES)}")
    if points_type not in POINTS_TYPES:
        raise bad(f"unknown points type {points_type!r}; expected one of {', '.join(POINTS_TYPES)}")
    family = "foxglove schemas" if foxglove else "ROS messages"
    poses = FOXGLOVE_POSE_TYPES if foxglove else ROS_POSE_TYPES
    points = FOXGLOVE_POINTS_TYPES if foxglove else ROS_POINTS_TYPES
    if pose_type not in poses:
        raise bad(
            f"pose type {pose_type!r} cannot be written to layout {layout!r}, which carries "
            f"{family} only; expected one of {', '.join(poses)}"
        )
    if points_type not in points:
        raise bad(
            f"points type {points_type!r} cannot be written to layout {layout!r}, which carries "
            f"{family} only; expected one of {', '.join(points)}"
        )
    if cloud_layout not in CLOUD_LAYOUTS:
        raise bad(
            f"unknown cloud layout {cloud_layout!r}; expected one of {', '.join(CLOUD_LAYOUTS)}"
        )
    if points_type == "PointCloud" and big_endian:
        raise bad(
            "foxglove.PointCloud data is little-endian by definition; big_endian needs PointCloud2"
        )
    if points_type == "PointCloud" and organised:
        raise bad("foxglove.PointCloud has no rows; organised needs PointCloud2")
    if points_repeat < 1:
        raise bad(f"points_repeat must be at least 1, got {points_repeat}")
    if pose_direction not in POSE_DIRECTIONS:
        raise bad(
            f"unknown pose direction {pose_direction!r}; "
            f"expected one of {', '.join(POSE_DIRECTIONS)}"
        )
    allowed = COMPRESSIONS[layout]
    chosen = allowed[0] if compression is None else compression
    if chosen not in allowed:
        raise bad(
            f"compression {compression!r} is not available for layout {layout!r}; "
            f"expected one of {', '.join(allowed)}"
        )
    if chunk_size is not None:
        if layout.startswith("ros2bag"):
            raise bad(f"chunk_size cannot be set for layout {layout!r} (rosbags fixes it)")
        if chunk_size < 1:
            raise bad(f"chunk_size must be positive, got {chunk_size}")
    if not mcap_summary and not layout.startswith("mcap"):
        raise bad(f"mcap_summary=False needs an MCAP layout, got {layout!r}")
    if ros2bag_version not in (8, 9):
        raise bad(f"ros2bag_version must be 8 or 9, got {ros2bag_version}")
    if not camera_frame:
        raise bad("camera_frame must not be empty")
    names: set[str] = set()
    frames: set[str] = set()
    for seg in segments:
        if not _NAME_RE.match(seg.name):
            raise bad(f"segment name {seg.name!r}: only letters, digits, '_' and '-' are allowed")
        if seg.name in names:
            raise bad(f"segment name {seg.name!r} appears twice")
        names.add(seg.name)
        frame = seg.frame_id or seg.name
        if frame in frames:
            raise bad(f"segment {seg.name!r}: frame id {frame!r} is used by another segment")
        if frame == camera_frame:
            raise bad(f"segment {seg.name!r}: frame id {frame!r} equals the camera frame")
        frames.add(frame)
        if not np.issubdtype(seg.stamps_ns.dtype, np.integer):
            raise bad(
                f"segment {seg.name!r}: stamps_ns must be integer nanoseconds, "
                f"got {seg.stamps_ns.dtype}"
            )
        if seg.stamps_ns.size and int(seg.stamps_ns.min()) < 0:
            raise bad(f"segment {seg.name!r}: negative stamp {int(seg.stamps_ns.min())}")
        if points_split and points_type != "none" and 0 < seg.points.shape[0] < points_repeat:
            raise bad(
                f"segment {seg.name!r}: cannot split {seg.points.shape[0]} points "
                f"into {points_repeat} clouds"
            )
    for label, mapping in (("pose_topics", pose_topics), ("points_topics", points_topics)):
        unknown = set(mapping) - names
        if unknown:
            raise bad(f"{label} names unknown segments: {', '.join(sorted(unknown))}")
    if tf_static_segments:
        if pose_type not in _TF_TYPES:
            raise bad(f"tf_static_segments needs a TF pose type ({', '.join(sorted(_TF_TYPES))})")
        unknown = set(tf_static_segments) - names
        if unknown:
            raise bad(f"tf_static_segments names unknown segments: {', '.join(sorted(unknown))}")
    if pose_topics and pose_type in _TF_TYPES:
        raise bad("pose_topics does not apply to TF pose types (use tf_topic)")
    return chosen


# --------------------------------------------------------------------------------------
# Streams.


@dataclass(frozen=True, slots=True)
class _Track:
    """A segment as it is written: its frame and its (possibly inverted) poses."""

    seg: SegmentTrack
    frame: str
    stamps: I64
    quat: F64
    pos: F64

    def pose(self, i: int, child: str) -> _Pose:
        x, y, z = (float(v) for v in self.pos[i])
        qx, qy, qz, qw = (float(v) for v in self.quat[i])
        return _Pose(int(self.stamps[i]), self.frame, child, (x, y, z), (qx, qy, qz, qw))

    def poses(self, child: str) -> tuple[_Pose, ...]:
        return tuple(self.pose(i, child) for i in range(self.stamps.shape[0]))


def _single_stream(topic: str, type_key: str, track: _Track, child: str) -> _Stream:
    return _Stream(topic, type_key, track.stamps, lambda i: track.pose(i, child))


def _batch_stream(topic: str, type_key: str, track: _Track, child: str, stamp: int) -> _Stream:
    return _Stream(
        topic,
        type_key,
        np.array([stamp], dtype=np.int64),
        lambda _i: _Poses(stamp, track.frame, track.poses(child)),
    )


def _tf_stream(
    topic: str, type_key: str, tracks: Sequence[tuple[_Track, str]], *, group: bool, latching: bool
) -> _Stream:
    """Transforms of several tracks on one TF topic, one message per stamp or per transform."""
    stamps = np.concatenate([t.stamps for t, _ in tracks]).astype(np.int64)
    which = np.concatenate([np.full(t.stamps.shape[0], k) for k, (t, _) in enumerate(tracks)])
    row = np.concatenate([np.arange(t.stamps.shape[0]) for t, _ in tracks])
    order = np.lexsort((row, which, stamps))
    stamps, which, row = stamps[order], which[order], row[order]
    if group and type_key != "FrameTransform":
        times, starts = np.unique(stamps, return_index=True)
        ends = np.append(starts[1:], stamps.shape[0])
    else:
        times = stamps
        starts = np.arange(stamps.shape[0])
        ends = starts + 1

    def make(i: int) -> _Payload:
        items = tuple(
            tracks[int(which[j])][0].pose(int(row[j]), tracks[int(which[j])][1])
            for j in range(int(starts[i]), int(ends[i]))
        )
        if type_key == "FrameTransform":
            return items[0]
        return _Poses(int(times[i]), "", items)

    return _Stream(topic, type_key, times.astype(np.int64), make, latching=latching)


def _points_stream(
    topic: str,
    type_key: str,
    track: _Track,
    *,
    fallback: int,
    repeat: int,
    split: bool,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
) -> _Stream:
    n = track.stamps.shape[0]
    if n:
        idx = [round((j + 1) * (n - 1) / repeat) for j in range(repeat)]
        times = track.stamps[idx].astype(np.int64)
    else:
        times = np.full(repeat, fallback, dtype=np.int64)
    pts = np.asarray(track.seg.points, dtype=np.float64)
    parts = np.array_split(pts, repeat) if split else [pts] * repeat

    def make(i: int) -> _Payload:
        return _cloud(
            parts[i],
            stamp=int(times[i]),
            frame_id=track.frame,
            cloud_layout=cloud_layout,
            big_endian=big_endian,
            organised=organised,
        )

    return _Stream(topic, type_key, times, make)


def _topic(prefix: str, name: str, suffix: str) -> str:
    base = prefix.rstrip("/")
    return f"{base}/{name}/{suffix}"


# --------------------------------------------------------------------------------------
# The public function.


def write_recording(
    path: str | Path,
    segments: Sequence[SegmentTrack],
    *,
    layout: str = "mcap-ros2",
    pose_type: str = "PoseStamped",
    points_type: str = "PointCloud2",
    camera_frame: str = "camera",
    points_repeat: int = 1,
    points_split: bool = False,
    cloud_layout: str = "xyz32",
    big_endian: bool = False,
    organised: bool = False,
    compression: str | None = None,
    pose_direction: str = "camera-in-segment",
    topic_prefix: str = "/sfm",
    pose_topics: Mapping[str, str] | None = None,
    points_topics: Mapping[str, str] | None = None,
    tf_topic: str = "/tf",
    tf_static_topic: str = "/tf_static",
    tf_static_segments: Collection[str] = (),
    tf_group_by_stamp: bool = True,
    distractors: bool = False,
    chunk_size: int | None = None,
    mcap_summary: bool = True,
    ros2bag_version: int = 9,
    overwrite: bool = False,
    video: Video | None = None,
) -> Path:
    """Write ``segments`` as a multi-body SfM recording in one of :data:`LAYOUTS`.

    The output is staged in a hidden temporary directory beside ``path`` and renamed onto
    ``path`` only once complete: a failure never leaves a partial recording behind.

    Parameters
    ----------
    path:
        Target file (MCAP, ROS 1 bag) or directory (ROS 2 bag, holding ``metadata.yaml``
        and ``<name>.db3`` or ``<name>.mcap``). Its parent must exist.
    segments:
        The segments to write, in this order. ``name`` is used in topic names,
        ``frame_id`` (or ``name`` if empty) as ``header.frame_id`` / foxglove ``frame_id``
        and as the TF parent frame. ``pose_topic`` / ``points_topic`` are ignored (see
        ``pose_topics``, ``points_topics``). Empty ``points`` mean no points topic for the
        segment. Values are written as given (non-finite values and non-unit
        quaternions included, for bad-input tests); stamps must be non-negative integers.
    layout:
        ``mcap-ros2`` (ROS 2 Humble definitions, ``ros2msg`` schemas, CDR little-endian),
        ``mcap-ros1`` (ROS 1 Noetic definitions, ``ros1msg``, channel metadata ``md5sum``),
        ``mcap-json`` / ``mcap-protobuf`` (foxglove schemas), ``ros1bag``,
        ``ros2bag-sqlite3``, ``ros2bag-mcap``.
    pose_type:
        ROS layouts: ``PoseStamped`` (``<prefix>/<seg>/camera_pose``), ``Odometry``
        (``.../odom``, ``pose.pose``, ``child_frame_id`` = camera frame),
        ``PoseWithCovarianceStamped`` (``.../pose_cov``), ``TransformStamped``
        (``.../transform``, ``child_frame_id`` = camera frame), ``TFMessage`` (on
        ``tf_topic``: parent = segment frame, child = camera frame), ``Path``
        (``.../path``: one message holding all poses, each a PoseStamped with its own
        stamp; the Path's stamp is the segment's last stamp). Foxglove layouts:
        ``PoseInFrame`` (``.../camera_pose``), ``PosesInFrame`` (``.../path``, one message,
        stamped with the last stamp; the schema has no per-pose stamps),
        ``FrameTransform`` (on ``tf_topic``, one transform per message) and
        ``FrameTransforms`` (on ``tf_topic``). Covariances are ``1e-4`` on the diagonal,
        twists zero.
    points_type:
        ``PointCloud2`` (ROS layouts), ``PointCloud`` (foxglove layouts: identity ``pose``)
        or ``none``; topic ``<prefix>/<seg>/points``.
    camera_frame:
        Child frame id of the camera (TF, TransformStamped, Odometry).
    points_repeat:
        Number of clouds per segment, stamped at the segment stamps with indices
        ``round((j + 1) (N - 1) / points_repeat)``, ``j = 0..points_repeat-1`` (one cloud:
        at the last stamp).
    points_split:
        With ``points_repeat > 1``: ``False`` repeats the whole cloud in every message
        (latest = union = all points); ``True`` splits the points, in order, into
        ``points_repeat`` consecutive parts (``numpy.array_split``), so that their union is
        all points and the latest is the last part.
    cloud_layout:
        ``xyz32`` (float32 ``x, y, z``, point step 12), ``xyzi-padded`` (float32 ``x, y, z``
        at 0, 4, 8, padding, float32 ``intensity`` at 16, uint16 ``ring`` at 20, float64
        ``time`` at 24, point step 32) or ``xyz64`` (float64, point step 24).
    big_endian:
        PointCloud2 only: ``is_bigendian`` true, field data byte-swapped.
    organised:
        PointCloud2 only: a 4-row cloud (``height`` 4, ``is_dense`` false) where every 5th
        cell, and the padding cells at the end, are NaN points; the valid cells hold the
        points in order, so dropping NaN points gives the input points back.
    compression:
        MCAP layouts: ``zstd`` (default), ``lz4``, ``none`` (chunk compression).
        ``ros1bag``: ``none`` (default), ``bz2``, ``lz4``. ``ros2bag-sqlite3``: ``none``
        (default) or ``zstd`` (per-message); ``ros2bag-mcap``: ``none`` (default) or
        ``zstd`` (MCAP chunks).
    pose_direction:
        ``camera-in-segment`` writes the poses as given; ``segment-in-camera`` writes their
        inverses (world-to-camera, COLMAP-style), with frame ids and parent/child
        unchanged, to test readers' ``--pose-direction``.
    topic_prefix:
        Prefix of the per-segment topics (``/sfm``).
    pose_topics, points_topics:
        Per segment name, a topic replacing the default pose / points topic (explicit
        mapping tests). Pose topics do not apply to TF pose types.
    tf_topic, tf_static_topic:
        TF topics for ``TFMessage``, ``FrameTransform`` and ``FrameTransforms``.
    tf_static_segments:
        Names of segments whose transforms go to ``tf_static_topic`` (latched / transient
        local) instead of ``tf_topic``.
    tf_group_by_stamp:
        ``TFMessage`` / ``FrameTransforms``: one message per distinct stamp holding every
        segment's transform at that stamp (as a TF broadcaster does); ``False``: one
        transform per message.
    distractors:
        Add what real recordings carry besides the segments: a ``world -> base_link``
        transform on ``tf_topic`` at the first segment's stamps (``TFMessage`` for ROS
        layouts, ``FrameTransforms`` if that is the pose type, else ``FrameTransform``)
        and, in ROS layouts, ``/sfm/status`` (``std_msgs/String``) at each segment's first
        stamp.
    chunk_size:
        MCAP chunk size, ROS 1 bag chunk threshold, in bytes (default 1 MiB); not
        settable for ROS 2 bags.
    mcap_summary:
        ``False`` writes an MCAP without summary section (no index, no statistics).
    ros2bag_version:
        ``metadata.yaml`` version, 8 or 9.
    overwrite:
        Replace an existing ``path``; otherwise :class:`FileExistsError`.
    video:
        A camera's images, intrinsics and segment masks to write too (:class:`Video`).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        Unknown option values or impossible combinations (foxglove types in a ROS layout,
        ``big_endian`` with foxglove ``PointCloud``, bad segment names, ...).
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

    Notes
    -----
    Every message is stamped with its segment's stamps (integer nanoseconds; MCAP log and
    publish time, ROS bag time = the message stamp), and messages of all topics are
    written merged in stamp order (ties: pose topics, TF, points, others; each in segment
    order), as a recorder would. Segments keep their own stamps; nothing is resampled.
    Non-finite values in ``mcap-json`` come out as the ``NaN`` / ``Infinity`` tokens of
    Python's ``json``.
    """
    target = Path(path)
    segs = list(segments)
    pose_map = dict(pose_topics or {})
    points_map = dict(points_topics or {})
    static = set(tf_static_segments)
    chosen = _check_options(
        segs,
        layout=layout,
        pose_type=pose_type,
        points_type=points_type,
        camera_frame=camera_frame,
        points_repeat=points_repeat,
        points_split=points_split,
        cloud_layout=cloud_layout,
        big_endian=big_endian,
        organised=organised,
        compression=compression,
        pose_direction=pose_direction,
        chunk_size=chunk_size,
        mcap_summary=mcap_summary,
        tf_static_segments=static,
        ros2bag_version=ros2bag_version,
        pose_topics=pose_map,
        points_topics=points_map,
    )
    foxglove = layout in FOXGLOVE_LAYOUTS

    tracks: list[_Track] = []
    for seg in segs:
        quat = np.asarray(seg.quat_xyzw, dtype=np.float64)
        pos = np.asarray(seg.position, dtype=np.float64)
        if pose_direction == "segment-in-camera":
            quat, pos = _invert(quat, pos)
        stamps = np.asarray(seg.stamps_ns).astype(np.int64)
        tracks.append(_Track(seg, seg.frame_id or seg.name, stamps, quat, pos))
    nonempty = [t for t in tracks if t.stamps.shape[0]]
    fallback = min((int(t.stamps.min()) for t in nonempty), default=0)

    streams: list[_Stream] = []
    tf_entries: dict[bool, list[tuple[_Track, str]]] = {False: [], True: []}
    for track in tracks:
        name = track.seg.name
        if pose_type in _TF_TYPES:
            tf_entries[name in static].append((track, camera_frame))
            continue
        topic = pose_map.get(name) or _topic(topic_prefix, name, _TOPIC_SUFFIX[pose_type])
        if pose_type in ("Path", "PosesInFrame"):
            last = int(track.stamps.max()) if track.stamps.shape[0] else fallback
            streams.append(_batch_stream(topic, pose_type, track, camera_frame, last))
        else:
            streams.append(_single_stream(topic, pose_type, track, camera_frame))

    tf_type = (
        pose_type if pose_type in _TF_TYPES else ("FrameTransform" if foxglove else "TFMessage")
    )
    if distractors and nonempty:
        first = nonempty[0]
        n = first.stamps.shape[0]
        world = _Track(
            first.seg,
            "world",
            first.stamps,
            np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
            np.tile([1.0, 0.0, 0.5], (n, 1)),
        )
        tf_entries[False].insert(0, (world, "base_link"))
    for is_static, entries in tf_entries.items():
        if entries:
            streams.append(
                _tf_stream(
                    tf_static_topic if is_static else tf_topic,
                    tf_type,
                    entries,
                    group=tf_group_by_stamp,
                    latching=is_static,
                )
            )

    if points_type != "none":
        for track in tracks:
            if track.seg.points.shape[0] == 0:
                continue
            name = track.seg.name
            streams.append(
                _points_stream(
                    points_map.get(name) or _topic(topic_prefix, name, "points"),
                    points_type,
                    track,
                    fallback=fallback,
                    repeat=points_repeat,
                    split=points_split,
                    cloud_layout=cloud_layout,
                    big_endian=big_endian,
                    organised=organised,
                )
            )

    if distractors and not foxglove and nonempty:
        firsts = sorted((int(t.stamps.min()), k) for k, t in enumerate(tracks) if t.stamps.shape[0])
        texts = [f"tracking {tracks[k].seg.name}" for _, k in firsts]
        streams.append(
            _Stream(
                "/sfm/status",
                "String",
                np.array([s for s, _ in firsts], dtype=np.int64),
                lambda i: _Text(firsts[i][0], texts[i]),
            )
        )

    if video is not None:
        streams.extend(video.streams(foxglove=foxglove))

    topics = [s.topic for s in streams]
    duplicated = sorted({t for t in topics if topics.count(t) > 1})
    if duplicated:
        msg = f"several streams would share topic(s) {', '.join(duplicated)}"
        raise ValueError(msg)

    with _staging(target, overwrite=overwrite) as staged:
        _write_streams(
            staged,
            streams,
            layout=layout,
            compression=chosen,
            chunk_size=chunk_size,
            mcap_summary=mcap_summary,
            ros2bag_version=ros2bag_version,
        )
    return target


def _open_sink(
    path: Path,
    *,
    layout: str,
    compression: str,
    chunk_size: int | None,
    mcap_summary: bool,
    ros2bag_version: int,
) -> tuple[_Sink, _Encoder]:
    if layout in ("mcap-ros2", "mcap-ros1"):
        ros1 = layout == "mcap-ros1"
        ros = _RosEncoder(ros1=ros1)
        sink: _Sink = _McapSink(
            path,
            ros,
            profile="ros1" if ros1 else "ros2",
            compression=compression,
            chunk_size=chunk_size,
            summary=mcap_summary,
        )
        return sink, ros
    if layout in FOXGLOVE_LAYOUTS:
        enc: _Encoder = _JsonEncoder() if layout == "mcap-json" else _ProtobufEncoder()
        sink = _McapSink(
            path,
            enc,
            profile="",
            compression=compression,
            chunk_size=chunk_size,
            summary=mcap_summary,
        )
        return sink, enc
    if layout == "ros1bag":
        ros = _RosEncoder(ros1=True)
        return _Ros1BagSink(path, ros, compression=compression, chunk_size=chunk_size), ros
    ros = _RosEncoder(ros1=False)
    storage = "mcap" if layout == "ros2bag-mcap" else "sqlite3"
    sink = _Ros2BagSink(
        path, ros, storage=storage, compression=compression, version=ros2bag_version
    )
    return sink, ros


def _write_streams(
    path: Path,
    streams: Sequence[_Stream],
    *,
    layout: str,
    compression: str,
    chunk_size: int | None,
    mcap_summary: bool,
    ros2bag_version: int,
) -> None:
    sink, encoder = _open_sink(
        path,
        layout=layout,
        compression=compression,
        chunk_size=chunk_size,
        mcap_summary=mcap_summary,
        ros2bag_version=ros2bag_version,
    )
    try:
        channels = [sink.channel(s) for s in streams]
        if streams:
            times = np.concatenate([s.times for s in streams])
            which = np.concatenate([np.full(s.times.shape[0], k) for k, s in enumerate(streams)])
            local = np.concatenate([np.arange(s.times.shape[0]) for s in streams])
            for j in np.lexsort((local, which, times)):
                k, i = int(which[j]), int(local[j])
                stream = streams[k]
                data = encoder.encode(stream.type_key, stream.make(i), i)
                sink.write(channels[k], int(times[j]), data)
    except BaseException:
        sink.abort()
        raise
    sink.close()
