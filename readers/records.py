"""Frozen records that cross from the readers into the scorer, the report and the CLI.

Conventions (the same everywhere in bgrerun):

- times are ``int`` nanoseconds (``numpy.int64`` arrays);
- quaternions are ``x, y, z, w`` (ROS, scipy, Rerun), unit norm;
- a segment's pose is the camera in the segment's frame: ``X_seg = R(q) X_cam + position``;
- all coordinates are ``float64``.

Nothing here imports from ``bgrerun``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

PoseDirection = Literal["camera-in-segment", "segment-in-camera"]
PointsMode = Literal["latest", "union"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic (channel) of a recording, as ``bgrerun inspect`` lists it.

    Attributes
    ----------
    topic:
        Topic name as stored (ROS 1 bags may have names without a leading slash).
    type:
        Message type in ROS 2 spelling (``geometry_msgs/msg/PoseStamped``) or the
        foxglove schema name (``foxglove.PoseInFrame``).
    encoding:
        Message encoding: ``cdr``, ``ros1``, ``json`` or ``protobuf``.
    count:
        Number of messages on the topic.
    """

    topic: str
    type: str
    encoding: str
    count: int


@dataclass(frozen=True, slots=True)
class SegmentSpec:
    """An explicit segment mapping: ``--segment NAME=POSE_TOPIC[,POINTS_TOPIC]``."""

    name: str
    pose_topic: str
    points_topic: str | None = None


@dataclass(frozen=True, slots=True)
class ReadOptions:
    """How to turn a recording into segments.

    Attributes
    ----------
    segments:
        Explicit mapping; empty means auto-detection (``docs/input-layout.md``).
    camera_frame:
        Child frame of the camera in TF (``/tf``, ``/tf_static``).
    pose_direction:
        ``camera-in-segment`` (the default) or ``segment-in-camera`` (COLMAP style,
        world-to-camera); the latter is inverted on reading.
    points_mode:
        When a points topic carries several clouds: use the ``latest`` one, or the ``union``.
    fps:
        Frame rate for inputs whose poses carry no stamps (COLMAP models: frame index from
        the image name; KITTI trajectories: pose index); ``None``: the stamps come from the
        input (times file, ``timestamps.txt``, image names).
    max_inflate_ratio, max_inflate_bytes:
        How far one compressed unit (chunk, message, file) may inflate: a declared or
        actual size above ``max_inflate_ratio`` times its compressed size (1 MiB at least)
        or above ``max_inflate_bytes`` is refused as a decompression bomb
        (:mod:`readers.sources.inflate`).
    image_topic:
        The video to show (default: found by convention, :mod:`readers.images`).
    mask_topic:
        The segment masks (label images) to show (default: found by convention).
    mask_labels:
        ``(segment, label value)`` pairs of the masks (default: the segment's 1-based
        position in the recording's order).
    """

    segments: tuple[SegmentSpec, ...] = ()
    camera_frame: str = "camera"
    pose_direction: PoseDirection = "camera-in-segment"
    points_mode: PointsMode = "latest"
    fps: float | None = None
    max_inflate_ratio: float = 1000.0
    max_inflate_bytes: int = 1 << 30
    image_topic: str | None = None
    mask_topic: str | None = None
    mask_labels: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True, eq=False)
class SegmentTrack:
    """One motion segment: the camera's pose in the segment's reconstruction, and its points.

    Attributes
    ----------
    name:
        Segment name (letters, digits, ``_``, ``-``).
    pose_topic:
        Topic the poses came from (for TF: ``/tf``).
    points_topic:
        Topic the points came from, or ``None``.
    frame_id:
        The segment's frame id as written in the recording.
    stamps_ns:
        ``(N,)`` int64, strictly increasing.
    quat_xyzw:
        ``(N, 4)`` float64, unit quaternions, camera orientation in the segment frame.
    position:
        ``(N, 3)`` float64, camera centre in the segment frame.
    points:
        ``(P, 3)`` float64, the segment's 3D points in its frame (``P`` may be 0).
    """

    name: str
    pose_topic: str
    points_topic: str | None
    frame_id: str
    stamps_ns: I64
    quat_xyzw: F64
    position: F64
    points: F64 = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        n = self.stamps_ns.shape[0]
        if self.stamps_ns.shape != (n,):
            msg = f"segment {self.name!r}: stamps_ns must be (N,), got {self.stamps_ns.shape}"
            raise ValueError(msg)
        if self.quat_xyzw.shape != (n, 4):
            msg = f"segment {self.name!r}: quat_xyzw must be ({n}, 4), got {self.quat_xyzw.shape}"
            raise ValueError(msg)
        if self.position.shape != (n, 3):
            msg = f"segment {self.name!r}: position must be ({n}, 3), got {self.position.shape}"
            raise ValueError(msg)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            msg = f"segment {self.name!r}: points must be (P, 3), got {self.points.shape}"
            raise ValueError(msg)

    @property
    def frames(self) -> int:
        """Number of pose samples."""
        return int(self.stamps_ns.shape[0])


@dataclass(frozen=True, slots=True)
class SegmentDetection:
    """What segment discovery made of one candidate, and why.

    ``taken`` candidates became a :class:`SegmentTrack`; the others say in ``reason``
    why not (wrong type, no camera frame, too few samples, ...).
    """

    name: str | None
    pose_topic: str | None
    points_topic: str | None
    taken: bool
    reason: str
    frames: int = 0
    points: int = 0


@dataclass(frozen=True, slots=True)
class Provenance:
    """Where a recording came from.

    ``container`` is one of ``mcap``, ``ros1bag``, ``ros2bag``; ``profile`` tells the
    flavour (``ros2``, ``ros1``, ``json``, ``protobuf``, ``sqlite3``, ``mcap``, ...).
    """

    path: str
    container: str
    profile: str
    topics: tuple[TopicInfo, ...]
    start_ns: int | None
    end_ns: int | None


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the video's camera, for projecting points into its images.

    From ``sensor_msgs/CameraInfo``, ``foxglove.CameraCalibration`` or a COLMAP
    ``cameras`` file. Pixel coordinates follow OpenCV / ROS: ``u = fx X/Z + cx``,
    ``v = fy Y/Z + cy`` in the camera's optical frame (x right, y down, z forward).

    Attributes
    ----------
    width, height:
        Image size in pixels.
    fx, fy, cx, cy:
        Focal lengths and principal point, pixels.
    model:
        Distortion model as the source names it (``plumb_bob``, ``OPENCV``, ``pinhole``...).
    distortion:
        Its coefficients (empty: none).
    frame_id:
        The camera frame the intrinsics belong to.
    source:
        Topic or file they were read from.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "pinhole"
    distortion: tuple[float, ...] = ()
    frame_id: str = ""
    source: str | None = None


ImageRole = Literal["image", "mask", "camera_info"]


@dataclass(frozen=True, slots=True)
class ImageTopic:
    """One image-side topic (``bgrerun inspect`` lists them; nothing of the pixels is kept).

    Attributes
    ----------
    topic, type:
        As stored (type in ROS 2 spelling or the foxglove schema name).
    role:
        ``image`` (video), ``mask`` (segment label images) or ``camera_info`` (intrinsics).
    count:
        Messages on the topic.
    frame_id:
        The camera frame its messages are in.
    encoding:
        ``jpeg``, ``png`` or the raw pixel encoding (``rgb8``, ``mono8``...); for
        intrinsics, the distortion model.
    width, height:
        Pixels (raw images and intrinsics; an encoded image: its camera's), 0 if unknown.
    bad:
        Frames that cannot be shown (a warning names the first ones).
    camera_info:
        The intrinsics topic of its camera, or ``None``.
    """

    topic: str
    type: str
    role: ImageRole
    count: int
    frame_id: str
    encoding: str
    width: int
    height: int
    bad: int = 0
    camera_info: str | None = None


@dataclass(frozen=True, eq=False)
class Recording:
    """A whole multi-body recording as the scorer sees it.

    ``intrinsics`` are the video camera's, when the recording carries them (``None``
    otherwise); the scorer never needs them, the report's camera view does. ``images``
    lists the image-side topics; ``video_topic`` and ``mask_topic`` are those the report
    shows (the images are streamed from the file then, never held here), ``mask_labels``
    the ``(label value, segment)`` pairs of the masks.
    """

    provenance: Provenance
    segments: tuple[SegmentTrack, ...]
    detections: tuple[SegmentDetection, ...] = ()
    warnings: tuple[str, ...] = ()
    intrinsics: CameraIntrinsics | None = None
    images: tuple[ImageTopic, ...] = ()
    video_topic: str | None = None
    mask_topic: str | None = None
    mask_labels: tuple[tuple[int, str], ...] = ()

    def segment(self, name: str) -> SegmentTrack:
        """The segment called ``name`` (``KeyError`` if absent)."""
        for s in self.segments:
            if s.name == name:
                return s
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        """Segment names, in recording order."""
        return tuple(s.name for s in self.segments)
