"""The layouts, message types and compressions :func:`~bgrerun.synth.writers.write_recording`
writes, and the validation of its options. No third-party library."""

from __future__ import annotations

import re
from collections.abc import Collection, Iterator, Mapping, Sequence

import numpy as np

from readers.records import SegmentTrack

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

NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
LIBRARY = "bgrerun-writers"

TOPIC_SUFFIX = {
    "PoseStamped": "camera_pose",
    "PoseInFrame": "camera_pose",
    "Odometry": "odom",
    "PoseWithCovarianceStamped": "pose_cov",
    "TransformStamped": "transform",
    "Path": "path",
    "PosesInFrame": "path",
}
TF_TYPES = frozenset({"TFMessage", "FrameTransform", "FrameTransforms"})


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
# Options.


def check_options(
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
        if not NAME_RE.match(seg.name):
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
        if pose_type not in TF_TYPES:
            raise bad(f"tf_static_segments needs a TF pose type ({', '.join(sorted(TF_TYPES))})")
        unknown = set(tf_static_segments) - names
        if unknown:
            raise bad(f"tf_static_segments names unknown segments: {', '.join(sorted(unknown))}")
    if pose_topics and pose_type in TF_TYPES:
        raise bad("pose_topics does not apply to TF pose types (use tf_topic)")
    return chosen
