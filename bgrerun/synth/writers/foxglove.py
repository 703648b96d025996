"""foxglove schemas as JSON (``jsonschema`` schemas built from the blocks of foxglove's
published files) and as protobuf (``foxglove_schemas_protobuf``)."""

from __future__ import annotations

import base64
import json
from typing import Any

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

from bgrerun.synth.writers.messages import (
    FIELD_TYPES,
    IDENTITY,
    Cloud,
    Encoded,
    Info,
    Payload,
    Pose,
    Poses,
    Raw,
    Schema,
    calibration,
    split_stamp,
)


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
    sec, nsec = split_stamp(stamp)
    return {"sec": sec, "nsec": nsec}


def _js_pose(p: Pose) -> dict[str, Any]:
    return {
        "position": dict(zip("xyz", p.position, strict=True)),
        "orientation": dict(zip("xyzw", p.quat_xyzw, strict=True)),
    }


def _js_transform(p: Pose) -> dict[str, Any]:
    return {
        "timestamp": _js_stamp(p.stamp),
        "parent_frame_id": p.frame_id,
        "child_frame_id": p.child_frame_id,
        "translation": dict(zip("xyz", p.position, strict=True)),
        "rotation": dict(zip("xyzw", p.quat_xyzw, strict=True)),
    }




class JsonEncoder:
    """foxglove schemas as JSON (``jsonschema`` schemas, ``json`` messages)."""

    message_encoding = "json"

    def schema(self, type_key: str) -> Schema:
        return Schema(
            f"foxglove.{type_key}", "jsonschema", json.dumps(_json_schema(type_key)).encode()
        )

    def encode(self, type_key: str, payload: Payload, seq: int) -> bytes:
        del seq
        obj: dict[str, Any]
        if type_key == "PoseInFrame" and isinstance(payload, Pose):
            obj = {
                "timestamp": _js_stamp(payload.stamp),
                "frame_id": payload.frame_id,
                "pose": _js_pose(payload),
            }
        elif type_key == "PosesInFrame" and isinstance(payload, Poses):
            obj = {
                "timestamp": _js_stamp(payload.stamp),
                "frame_id": payload.frame_id,
                "poses": [_js_pose(p) for p in payload.poses],
            }
        elif type_key == "FrameTransform" and isinstance(payload, Pose):
            obj = _js_transform(payload)
        elif type_key == "FrameTransforms" and isinstance(payload, Poses):
            obj = {"transforms": [_js_transform(p) for p in payload.poses]}
        elif type_key == "PointCloud" and isinstance(payload, Cloud):
            obj = {
                "timestamp": _js_stamp(payload.stamp),
                "frame_id": payload.frame_id,
                "pose": _js_pose(IDENTITY),
                "point_stride": payload.point_step,
                "fields": [
                    {"name": f.name, "offset": f.offset, "type": FIELD_TYPES[f.kind][2]}
                    for f in payload.fields
                ],
                "data": base64.b64encode(payload.data).decode("ascii"),
            }
        elif type_key == "CompressedImage" and isinstance(payload, Encoded):
            obj = {"timestamp": _js_stamp(payload.stamp), "frame_id": payload.frame_id,
                   "data": base64.b64encode(payload.data).decode("ascii"),
                   "format": payload.format}
        elif type_key == "RawImage" and isinstance(payload, Raw):
            obj = {"timestamp": _js_stamp(payload.stamp), "frame_id": payload.frame_id,
                   "width": payload.width, "height": payload.height,
                   "encoding": payload.encoding, "step": payload.step,
                   "data": base64.b64encode(payload.data).decode("ascii")}
        elif type_key == "CameraCalibration" and isinstance(payload, Info):
            c = payload.intrinsics
            k, r, pm = calibration(c)
            obj = {"timestamp": _js_stamp(payload.stamp), "frame_id": payload.frame_id,
                   "width": c.width, "height": c.height,
                   "distortion_model": c.model or "plumb_bob", "D": list(c.distortion),
                   "K": k.tolist(), "R": r.tolist(), "P": pm.tolist()}
        else:  # pragma: no cover - guarded by option validation
            msg = f"internal: cannot encode {type(payload).__name__} as {type_key}"
            raise AssertionError(msg)
        return json.dumps(obj, separators=(",", ":")).encode()


class ProtobufEncoder:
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

    def schema(self, type_key: str) -> Schema:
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
        return Schema(str(cls.DESCRIPTOR.full_name), "protobuf", fds.SerializeToString())

    def _stamp(self, stamp: int) -> Any:
        sec, nsec = split_stamp(stamp)
        return self.timestamp(seconds=sec, nanos=nsec)

    def _pose(self, p: Pose) -> Any:
        x, y, z = p.position
        qx, qy, qz, qw = p.quat_xyzw
        return self.pose(
            position=self.vector3(x=x, y=y, z=z),
            orientation=self.quaternion(x=qx, y=qy, z=qz, w=qw),
        )

    def _transform(self, p: Pose) -> Any:
        x, y, z = p.position
        qx, qy, qz, qw = p.quat_xyzw
        return self.classes["FrameTransform"](
            timestamp=self._stamp(p.stamp),
            parent_frame_id=p.frame_id,
            child_frame_id=p.child_frame_id,
            translation=self.vector3(x=x, y=y, z=z),
            rotation=self.quaternion(x=qx, y=qy, z=qz, w=qw),
        )

    def encode(self, type_key: str, payload: Payload, seq: int) -> bytes:
        del seq
        cls = self.classes[type_key]
        if type_key == "PoseInFrame" and isinstance(payload, Pose):
            msg = cls(
                timestamp=self._stamp(payload.stamp),
                frame_id=payload.frame_id,
                pose=self._pose(payload),
            )
        elif type_key == "PosesInFrame" and isinstance(payload, Poses):
            msg = cls(
                timestamp=self._stamp(payload.stamp),
                frame_id=payload.frame_id,
                poses=[self._pose(p) for p in payload.poses],
            )
        elif type_key == "FrameTransform" and isinstance(payload, Pose):
            msg = self._transform(payload)
        elif type_key == "FrameTransforms" and isinstance(payload, Poses):
            msg = cls(transforms=[self._transform(p) for p in payload.poses])
        elif type_key == "PointCloud" and isinstance(payload, Cloud):
            msg = cls(
                timestamp=self._stamp(payload.stamp),
                frame_id=payload.frame_id,
                pose=self._pose(IDENTITY),
                point_stride=payload.point_step,
                fields=[
                    self.field(name=f.name, offset=f.offset, type=FIELD_TYPES[f.kind][2])
                    for f in payload.fields
                ],
                data=payload.data,
            )
        elif type_key == "CompressedImage" and isinstance(payload, Encoded):
            msg = cls(timestamp=self._stamp(payload.stamp), frame_id=payload.frame_id,
                      data=payload.data, format=payload.format)
        elif type_key == "RawImage" and isinstance(payload, Raw):
            msg = cls(timestamp=self._stamp(payload.stamp), frame_id=payload.frame_id,
                      width=payload.width, height=payload.height, encoding=payload.encoding,
                      step=payload.step, data=payload.data)
        elif type_key == "CameraCalibration" and isinstance(payload, Info):
            c = payload.intrinsics
            k, r, pm = calibration(c)
            msg = cls(timestamp=self._stamp(payload.stamp), frame_id=payload.frame_id,
                      width=c.width, height=c.height,
                      distortion_model=c.model or "plumb_bob", D=list(c.distortion),
                      K=k.tolist(), R=r.tolist(), P=pm.tolist())
        else:  # pragma: no cover - guarded by option validation
            text = f"internal: cannot encode {type(payload).__name__} as {type_key}"
            raise AssertionError(text)
        return bytes(msg.SerializeToString())
