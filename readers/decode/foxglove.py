"""foxglove schemas (PoseInFrame, PosesInFrame, FrameTransform(s), PointCloud) in JSON or
protobuf.

JSON messages are parsed with :mod:`json` (``data`` base64, times ``{sec, nsec}``);
protobuf messages with classes built from the schema's own ``FileDescriptorSet``, so the
file, not an installed package, defines the layout. One Python object per message: these
encodings have no fixed layout to vectorise.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Callable
from typing import Any

import numpy as np

from readers import msgtypes as mt
from readers.decode.batch import PoseBatch, empty_batch
from readers.decode.points import Cloud, foxglove_cloud_points
from readers.decode.vector import Buffer, DecodeError
from readers.records import I64

Parsed = Any
"""A parsed message: a ``dict`` (JSON) or a protobuf message."""


# ---------------------------------------------------------------------------- parsing


def json_parser() -> Callable[[Buffer], Parsed]:
    """Parser of JSON payloads."""

    def parse(raw: Buffer) -> Parsed:
        try:
            obj = json.loads(bytes(raw))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise DecodeError(f"invalid JSON: {err}") from err
        if not isinstance(obj, dict):
            raise DecodeError("JSON message is not an object")
        return obj

    return parse


def protobuf_parser(schema_name: str, schema_data: bytes) -> Callable[[Buffer], Parsed]:
    """Parser of protobuf payloads, from the schema's serialised ``FileDescriptorSet``."""
    from google.protobuf.descriptor_pb2 import FileDescriptorProto, FileDescriptorSet
    from google.protobuf.descriptor_pool import DescriptorPool
    from google.protobuf.message import DecodeError as PbDecodeError
    from google.protobuf.message_factory import GetMessageClass

    try:
        fds = FileDescriptorSet.FromString(schema_data)
        pool = DescriptorPool()
        by_name = {fd.name: fd for fd in fds.file}

        def add(fd: FileDescriptorProto) -> None:
            for dep in fd.dependency:
                if dep in by_name:
                    add(by_name.pop(dep))
            pool.Add(fd)

        while by_name:
            add(by_name.popitem()[1])
        cls = GetMessageClass(pool.FindMessageTypeByName(schema_name))
    except (PbDecodeError, KeyError, TypeError, ValueError) as err:
        raise DecodeError(f"unusable protobuf schema {schema_name!r}: {err}") from err

    def parse(raw: Buffer) -> Parsed:
        try:
            return cls.FromString(bytes(raw))
        except (PbDecodeError, RuntimeError, ValueError) as err:
            raise DecodeError(f"invalid protobuf message: {err}") from err

    return parse


def _field(obj: Parsed, name: str) -> Any:
    if isinstance(obj, dict):
        return obj.get(name)
    return getattr(obj, name)


def _present(obj: Parsed, name: str) -> bool:
    if isinstance(obj, dict):
        return obj.get(name) is not None
    try:
        return bool(obj.HasField(name))
    except ValueError:
        return True


def _time(obj: Parsed, name: str) -> int | None:
    """A time field in ns, or ``None`` if absent."""
    if not _present(obj, name):
        return None
    t = _field(obj, name)
    if isinstance(t, dict):
        sec = t.get("sec", 0)
        nsec = t.get("nsec", t.get("nanosec", 0))
    elif isinstance(t, int | float):
        return int(t)
    else:
        sec, nsec = t.seconds, t.nanos
    if not isinstance(sec, int | float) or not isinstance(nsec, int | float):
        raise DecodeError(f"{name} is not a time")
    return int(sec) * 1_000_000_000 + int(nsec)


def _num(obj: Parsed, name: str, default: float) -> float:
    if obj is None:
        return default
    v = _field(obj, name)
    if v is None:
        return default
    if not isinstance(v, int | float):
        raise DecodeError(f"{name} is not a number: {v!r}")
    return float(v)


def _vec(obj: Parsed) -> tuple[float, float, float]:
    return (_num(obj, "x", 0.0), _num(obj, "y", 0.0), _num(obj, "z", 0.0))


def _quat(obj: Parsed) -> tuple[float, float, float, float]:
    if obj is None:
        return (0.0, 0.0, 0.0, 1.0)
    return (_num(obj, "x", 0.0), _num(obj, "y", 0.0), _num(obj, "z", 0.0), _num(obj, "w", 1.0))


def _str(obj: Parsed, name: str) -> str:
    v = _field(obj, name)
    if v is None:
        return ""
    if not isinstance(v, str):
        raise DecodeError(f"{name} is not a string")
    return v


def _pose(obj: Parsed) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    if obj is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    return _vec(_field(obj, "position")), _quat(_field(obj, "orientation"))


def _bytes(obj: Parsed, name: str) -> bytes:
    v = _field(obj, name)
    if v is None:
        return b""
    if isinstance(v, bytes):
        return v
    if isinstance(v, str):
        try:
            return base64.b64decode(v, validate=True)
        except (binascii.Error, ValueError) as err:
            raise DecodeError(f"{name} is not valid base64") from err
    if isinstance(v, list):
        return bytes(v)
    raise DecodeError(f"{name} is not bytes")


def _seq(obj: Parsed, name: str) -> list[Any]:
    v = _field(obj, name)
    if v is None:
        return []
    if isinstance(obj, dict) and not isinstance(v, list):
        raise DecodeError(f"{name} is not a list")
    return list(v)


# ---------------------------------------------------------------------------- poses


class _Rows:
    """Growing columns of pose samples."""

    def __init__(self) -> None:
        self.msg: list[int] = []
        self.index: list[int] = []
        self.stamp: list[int] = []
        self.stamped: list[bool] = []
        self.vals: list[tuple[float, ...]] = []
        self.frame: list[int] = []
        self.child: list[int] = []
        self.frames: dict[str, int] = {}
        self.children: dict[str, int] = {}

    def add(
        self,
        msg: int,
        index: int,
        stamp: int | None,
        frame: str,
        child: str | None,
        pose: tuple[tuple[float, float, float], tuple[float, float, float, float]],
    ) -> None:
        self.msg.append(msg)
        self.index.append(index)
        self.stamp.append(0 if stamp is None else stamp)
        self.stamped.append(stamp is not None)
        self.vals.append(pose[0] + pose[1])
        self.frame.append(self.frames.setdefault(frame, len(self.frames)))
        if child is not None:
            self.child.append(self.children.setdefault(child, len(self.children)))

    def batch(self, *, with_child: bool) -> PoseBatch:
        if not self.msg:
            return empty_batch(with_child=with_child)
        vals = np.array(self.vals, dtype=np.float64).reshape(-1, 7)
        stamped = np.array(self.stamped, dtype=bool)
        return PoseBatch(
            msg=np.array(self.msg, dtype=np.int64),
            stamp=np.array(self.stamp, dtype=np.int64),
            stamped=None if bool(stamped.all()) else stamped,
            quat=np.ascontiguousarray(vals[:, 3:7]),
            pos=np.ascontiguousarray(vals[:, 0:3]),
            frame=np.array(self.frame, dtype=np.int32),
            frame_names=list(self.frames),
            child=np.array(self.child, dtype=np.int32) if with_child else None,
            child_names=list(self.children) if with_child else None,
            index=np.array(self.index, dtype=np.int64),
        )


def _transform(obj: Parsed) -> tuple[str, str, tuple[Any, Any]]:
    return (
        _str(obj, "parent_frame_id"),
        _str(obj, "child_frame_id"),
        (_vec(_field(obj, "translation")), _quat(_field(obj, "rotation"))),
    )


class FoxglovePoseDecoder:
    """Decoder of foxglove pose types (one parsed object per message)."""

    def __init__(self, type_name: str, parse: Callable[[Buffer], Parsed]) -> None:
        self.type_name = type_name
        self.parse = parse

    def decode(self, buf: Buffer, offsets: I64, lengths: I64) -> PoseBatch:
        """Samples of the batch (PosesInFrame: see :func:`poses_in_frame`)."""
        rows = _Rows()
        view = memoryview(buf)
        tn = self.type_name
        for i, (o, n) in enumerate(zip(offsets.tolist(), lengths.tolist(), strict=True)):
            try:
                obj = self.parse(view[o : o + n])
                if tn == mt.FG_POSE_IN_FRAME:
                    rows.add(i, 0, _time(obj, "timestamp"), _str(obj, "frame_id"), None,
                             _pose(_field(obj, "pose")))
                elif tn == mt.FG_FRAME_TRANSFORM:
                    parent, child, pose = _transform(obj)
                    rows.add(i, 0, _time(obj, "timestamp"), parent, child, pose)
                elif tn == mt.FG_FRAME_TRANSFORMS:
                    for k, tr in enumerate(_seq(obj, "transforms")):
                        parent, child, pose = _transform(tr)
                        rows.add(i, k, _time(tr, "timestamp"), parent, child, pose)
                elif tn == mt.FG_POSES_IN_FRAME:
                    stamp = _time(obj, "timestamp")
                    frame = _str(obj, "frame_id")
                    for k, p in enumerate(_seq(obj, "poses")):
                        rows.add(i, k, stamp, frame, None, _pose(p))
                else:  # pragma: no cover - the registry only builds known types
                    raise DecodeError(f"no decoder for {tn}")
            except DecodeError as err:
                raise DecodeError(err.what, i) from err
            except (AttributeError, TypeError, ValueError) as err:
                raise DecodeError(f"malformed {mt.short_name(tn)}: {err}", i) from err
        return rows.batch(with_child=tn in (mt.FG_FRAME_TRANSFORM, mt.FG_FRAME_TRANSFORMS))


def message_time(parse: Callable[[Buffer], Parsed], raw: Buffer) -> int | None:
    """The ``timestamp`` of a foxglove message (``None`` if absent)."""
    return _time(parse(raw), "timestamp")


def decode_point_cloud(parse: Callable[[Buffer], Parsed], raw: Buffer) -> Cloud:
    """A ``foxglove.PointCloud`` message."""
    obj = parse(raw)
    try:
        fields: dict[str, tuple[int, int]] = {}
        for f in _seq(obj, "fields"):
            name = _str(f, "name")
            ftype = _field(f, "type")
            if isinstance(ftype, str):
                ftype = {"UINT8": 1, "INT8": 2, "UINT16": 3, "INT16": 4, "UINT32": 5,
                         "INT32": 6, "FLOAT32": 7, "FLOAT64": 8}.get(ftype, 0)
            fields.setdefault(name, (int(_num(f, "offset", 0)), int(ftype or 0)))
        position, quat = _pose(_field(obj, "pose"))
        stamp = _time(obj, "timestamp")
        return foxglove_cloud_points(
            _bytes(obj, "data"),
            stamp=0 if stamp is None else stamp,
            frame_id=_str(obj, "frame_id"),
            point_stride=int(_num(obj, "point_stride", 0)),
            fields=fields,
            position=position,
            quat_xyzw=quat,
        )
    except (AttributeError, TypeError, ValueError) as err:
        raise DecodeError(f"malformed PointCloud: {err}") from err
