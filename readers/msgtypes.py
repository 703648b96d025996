"""The message types the readers understand, and how a type name is spelt.

Every type name is normalised to the ROS 2 spelling (``geometry_msgs/msg/PoseStamped``);
foxglove schemas keep their dotted names (``foxglove.PoseInFrame``).
"""

from __future__ import annotations

from typing import Literal

Kind = Literal["pose", "transform", "tf", "path", "points"]
"""What a type carries.

``pose``: one camera pose per message; ``transform``: one (parent, child) transform per
message; ``tf``: a list of transforms per message; ``path``: a whole trajectory in one
message; ``points``: a point cloud.
"""

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
PATH = "nav_msgs/msg/Path"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
FG_POSE_IN_FRAME = "foxglove.PoseInFrame"
FG_POSES_IN_FRAME = "foxglove.PosesInFrame"
FG_FRAME_TRANSFORM = "foxglove.FrameTransform"
FG_FRAME_TRANSFORMS = "foxglove.FrameTransforms"
FG_POINT_CLOUD = "foxglove.PointCloud"

KINDS: dict[str, Kind] = {
    POSE_STAMPED: "pose",
    POSE_COV_STAMPED: "pose",
    ODOMETRY: "pose",
    FG_POSE_IN_FRAME: "pose",
    TRANSFORM_STAMPED: "transform",
    FG_FRAME_TRANSFORM: "transform",
    TF_MESSAGE: "tf",
    FG_FRAME_TRANSFORMS: "tf",
    PATH: "path",
    FG_POSES_IN_FRAME: "path",
    POINTCLOUD2: "points",
    FG_POINT_CLOUD: "points",
}

ROS_TYPES = frozenset(
    {POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY, TRANSFORM_STAMPED, TF_MESSAGE, PATH, POINTCLOUD2}
)
FOXGLOVE_TYPES = frozenset(
    {FG_POSE_IN_FRAME, FG_POSES_IN_FRAME, FG_FRAME_TRANSFORM, FG_FRAME_TRANSFORMS, FG_POINT_CLOUD}
)

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
FG_COMPRESSED_IMAGE = "foxglove.CompressedImage"
FG_RAW_IMAGE = "foxglove.RawImage"
FG_CAMERA_CALIBRATION = "foxglove.CameraCalibration"

ImageKind = Literal["encoded", "raw", "camera_info"]
"""What an image-side type carries: an encoded image (JPEG, PNG...), a raw pixel array,
or a camera's intrinsics."""

IMAGE_KINDS: dict[str, ImageKind] = {
    COMPRESSED_IMAGE: "encoded",
    FG_COMPRESSED_IMAGE: "encoded",
    IMAGE: "raw",
    FG_RAW_IMAGE: "raw",
    CAMERA_INFO: "camera_info",
    FG_CAMERA_CALIBRATION: "camera_info",
}
"""Image and intrinsics types (kept apart from :data:`KINDS`: they never make segments)."""

PREFERENCE: dict[str, int] = {
    POSE_STAMPED: 0,
    FG_POSE_IN_FRAME: 0,
    POSE_COV_STAMPED: 1,
    TRANSFORM_STAMPED: 2,
    FG_FRAME_TRANSFORM: 2,
    PATH: 3,
    FG_POSES_IN_FRAME: 3,
    ODOMETRY: 4,
    TF_MESSAGE: 5,
    FG_FRAME_TRANSFORMS: 5,
}
"""Lower is preferred when two pose topics describe the same segment."""

SHORT: dict[str, str] = {
    POSE_STAMPED: "PoseStamped",
    POSE_COV_STAMPED: "PoseWithCovarianceStamped",
    ODOMETRY: "Odometry",
    TRANSFORM_STAMPED: "TransformStamped",
    TF_MESSAGE: "TFMessage",
    PATH: "Path",
    POINTCLOUD2: "PointCloud2",
    FG_POSE_IN_FRAME: "PoseInFrame",
    FG_POSES_IN_FRAME: "PosesInFrame",
    FG_FRAME_TRANSFORM: "FrameTransform",
    FG_FRAME_TRANSFORMS: "FrameTransforms",
    FG_POINT_CLOUD: "PointCloud",
    IMAGE: "Image",
    COMPRESSED_IMAGE: "CompressedImage",
    CAMERA_INFO: "CameraInfo",
    FG_COMPRESSED_IMAGE: "CompressedImage",
    FG_RAW_IMAGE: "RawImage",
    FG_CAMERA_CALIBRATION: "CameraCalibration",
}


def normalise_type(name: str) -> str:
    """ROS 2 spelling of a type name.

    ``geometry_msgs/PoseStamped`` (ROS 1) and ``geometry_msgs/msg/PoseStamped`` both give
    the latter; ``foxglove.PoseInFrame`` and other names without a slash stay as they are.
    """
    name = name.strip()
    parts = name.split("/")
    if len(parts) == 2 and parts[0] and parts[1]:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def kind_of(type_name: str) -> Kind | None:
    """The kind of a (normalised) type, or ``None`` for types the readers ignore."""
    return KINDS.get(type_name)


def image_kind(type_name: str) -> ImageKind | None:
    """The image-side kind of a (normalised) type, or ``None``."""
    return IMAGE_KINDS.get(type_name)


def short_name(type_name: str) -> str:
    """``PoseStamped`` for ``geometry_msgs/msg/PoseStamped`` and so on."""
    return SHORT.get(type_name, type_name.rsplit("/", 1)[-1].rsplit(".", 1)[-1])
