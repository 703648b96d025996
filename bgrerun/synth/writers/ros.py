"""ROS 1 and ROS 2 messages through the rosbags typestores (ROS 2 Humble, ROS 1 Noetic plus
``tf2_msgs/TFMessage``), so schemas carry the concatenated ``.msg`` text ROS tools write."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from bgrerun.synth.writers.messages import (
    FIELD_TYPES,
    Cloud,
    Encoded,
    Info,
    Payload,
    Pose,
    Poses,
    Raw,
    Schema,
    Text,
    calibration,
    split_stamp,
)

# ROS type names (rosbags' normalised spelling) for each pose / points type.
ROS_TYPE = {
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
COVARIANCE_DIAGONAL = 1e-4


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


class RosEncoder:
    """ROS 1 or ROS 2 messages through a rosbags typestore."""

    def __init__(self, *, ros1: bool) -> None:
        self.ros1 = ros1
        self.ts = _ros1_typestore() if ros1 else _ros2_typestore()
        self.message_encoding = "ros1" if ros1 else "cdr"
        self.t = self.ts.types

    def typename(self, type_key: str) -> str:
        return ROS_TYPE[type_key]

    def msgdef(self, type_key: str) -> tuple[str, str]:
        """Message definition text and its md5 (ROS 1) or definition hash."""
        text, md5 = self.ts.generate_msgdef(
            self.typename(type_key), ros_version=1 if self.ros1 else 2
        )
        return str(text), str(md5)

    def schema(self, type_key: str) -> Schema:
        name = self.typename(type_key)
        if self.ros1:
            name = name.replace("/msg/", "/")
        return Schema(
            name, "ros1msg" if self.ros1 else "ros2msg", self.msgdef(type_key)[0].encode()
        )

    def _header(self, stamp: int, frame_id: str, seq: int) -> Any:
        sec, nsec = split_stamp(stamp)
        time = self.t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if self.ros1:
            return self.t["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id=frame_id)
        return self.t["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def _quat(self, p: Pose) -> Any:
        x, y, z, w = p.quat_xyzw
        return self.t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def _pose(self, p: Pose) -> Any:
        x, y, z = p.position
        return self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=x, y=y, z=z), orientation=self._quat(p)
        )

    def _covariance(self) -> NDArray[np.float64]:
        return np.eye(6, dtype=np.float64).reshape(36) * COVARIANCE_DIAGONAL

    def _transform(self, p: Pose, seq: int) -> Any:
        x, y, z = p.position
        return self.t["geometry_msgs/msg/TransformStamped"](
            header=self._header(p.stamp, p.frame_id, seq),
            child_frame_id=p.child_frame_id,
            transform=self.t["geometry_msgs/msg/Transform"](
                translation=self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                rotation=self._quat(p),
            ),
        )

    def _pose_stamped(self, p: Pose, seq: int) -> Any:
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=self._header(p.stamp, p.frame_id, seq), pose=self._pose(p)
        )

    def message(self, type_key: str, payload: Payload, seq: int) -> Any:
        """The rosbags message object for ``payload``."""
        t = self.t
        if type_key == "PoseStamped" and isinstance(payload, Pose):
            return self._pose_stamped(payload, seq)
        if type_key == "PoseWithCovarianceStamped" and isinstance(payload, Pose):
            return t["geometry_msgs/msg/PoseWithCovarianceStamped"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                pose=t["geometry_msgs/msg/PoseWithCovariance"](
                    pose=self._pose(payload), covariance=self._covariance()
                ),
            )
        if type_key == "Odometry" and isinstance(payload, Pose):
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
        if type_key == "TransformStamped" and isinstance(payload, Pose):
            return self._transform(payload, seq)
        if type_key == "TFMessage" and isinstance(payload, Poses):
            return t["tf2_msgs/msg/TFMessage"](
                transforms=[self._transform(p, seq) for p in payload.poses]
            )
        if type_key == "Path" and isinstance(payload, Poses):
            return t["nav_msgs/msg/Path"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                poses=[self._pose_stamped(p, i) for i, p in enumerate(payload.poses)],
            )
        if type_key == "PointCloud2" and isinstance(payload, Cloud):
            return t["sensor_msgs/msg/PointCloud2"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                height=payload.height,
                width=payload.width,
                fields=[
                    t["sensor_msgs/msg/PointField"](
                        name=f.name, offset=f.offset, datatype=FIELD_TYPES[f.kind][1], count=1
                    )
                    for f in payload.fields
                ],
                is_bigendian=payload.big_endian,
                point_step=payload.point_step,
                row_step=payload.point_step * payload.width,
                data=np.frombuffer(payload.data, dtype=np.uint8),
                is_dense=payload.dense,
            )
        if type_key == "String" and isinstance(payload, Text):
            return t["std_msgs/msg/String"](data=payload.text)
        if type_key == "CompressedImage" and isinstance(payload, Encoded):
            return t["sensor_msgs/msg/CompressedImage"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                format=payload.format, data=np.frombuffer(payload.data, dtype=np.uint8))
        if type_key == "Image" and isinstance(payload, Raw):
            return t["sensor_msgs/msg/Image"](
                header=self._header(payload.stamp, payload.frame_id, seq),
                height=payload.height, width=payload.width, encoding=payload.encoding,
                is_bigendian=0, step=payload.step,
                data=np.frombuffer(payload.data, dtype=np.uint8))
        if type_key == "CameraInfo" and isinstance(payload, Info):
            c = payload.intrinsics
            k, r, pm = calibration(c)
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

    def encode(self, type_key: str, payload: Payload, seq: int) -> bytes:
        msg = self.message(type_key, payload, seq)
        name = self.typename(type_key)
        if self.ros1:
            return bytes(self.ts.serialize_ros1(msg, name))
        return bytes(self.ts.serialize_cdr(msg, name, little_endian=True))
