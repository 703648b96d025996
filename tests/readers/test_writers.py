"""Round trips of ``bgrerun.synth.writers`` through independent third-party readers.

Nothing here uses our own readers: ROS bags and ROS 2 MCAP go through rosbags' ``AnyReader``,
ROS 1 MCAP through ``mcap`` + ``mcap_ros1``, foxglove JSON through ``json``, foxglove
protobuf through the schema's own FileDescriptorSet and ``foxglove_schemas_protobuf``, and
the ROS 2 MCAP through Rerun too.
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from bgrerun.synth.writers import (
    CLOUD_LAYOUTS,
    COMPRESSIONS,
    FOXGLOVE_LAYOUTS,
    LAYOUTS,
    POINTS_TYPES,
    POSE_TYPES,
    ROS_LAYOUTS,
    combinations,
    write_recording,
)
from bgrerun.synth.writers import recording as writers
from readers.records import SegmentTrack

BASE_NS = 1_700_000_000_123_456_789
PERIOD_NS = 33_366_667
SUFFIX = {
    "PoseStamped": "camera_pose",
    "PoseInFrame": "camera_pose",
    "Odometry": "odom",
    "PoseWithCovarianceStamped": "pose_cov",
    "TransformStamped": "transform",
    "Path": "path",
    "PosesInFrame": "path",
}
TF_TYPES = {"TFMessage", "FrameTransform", "FrameTransforms"}


# --------------------------------------------------------------------------------------
# Segments


def smooth(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """``(n, 3)`` smooth random walk."""
    steps = rng.normal(scale=scale, size=(n + 8, 3))
    kernel = np.hanning(9) / np.hanning(9).sum()
    vel = np.stack([np.convolve(steps[:, k], kernel, mode="valid") for k in range(3)], axis=1)
    return np.cumsum(vel[:n], axis=0)


def make_segment(
    rng: np.random.Generator, name: str, frames: np.ndarray, n_points: int, offset_ns: int = 0
) -> SegmentTrack:
    n = frames.shape[0]
    stamps = (BASE_NS + frames.astype(np.int64) * PERIOD_NS + offset_ns).astype(np.int64)
    rotvec = smooth(rng, n, 0.05) + rng.normal(size=3)
    quat = Rotation.from_rotvec(rotvec).as_quat()  # x, y, z, w
    flip = rng.random(n) < 0.3
    quat[flip] *= -1.0  # q ~ -q: writers must keep the sign as given
    position = smooth(rng, n, 0.1) + rng.normal(scale=3.0, size=3)
    points = rng.normal(scale=(4.0, 4.0, 1.5), size=(n_points, 3)) + rng.normal(size=3)
    return SegmentTrack(
        name=name,
        pose_topic="",
        points_topic=None,
        frame_id=name,
        stamps_ns=stamps,
        quat_xyzw=quat,
        position=position,
        points=points,
    )


def make_segments(seed: int = 7, *, scale: int = 1) -> list[SegmentTrack]:
    """Three segments tracked over different frames and at different rates."""
    rng = np.random.default_rng(seed)
    return [
        make_segment(rng, "background", np.arange(0, 40 * scale), 300 * scale),
        make_segment(rng, "car-1", np.arange(6, 28 * scale), 90 * scale),
        # every 2nd frame, stamps 1 ms off the others' grid
        make_segment(rng, "person_2", np.arange(15, 40 * scale, 2), 37, offset_ns=1_000_000),
    ]


@pytest.fixture(scope="module")
def segments() -> list[SegmentTrack]:
    return make_segments()


def target(tmp_path: Path, layout: str, stem: str | None = None) -> Path:
    stem = stem or f"rec-{layout}"
    if layout.startswith("mcap"):
        return tmp_path / f"{stem}.mcap"
    if layout == "ros1bag":
        return tmp_path / f"{stem}.bag"
    return tmp_path / stem


def inverse(seg: SegmentTrack) -> tuple[np.ndarray, np.ndarray]:
    """Independent inverse (scipy): ``(N, 4)`` quaternions, ``(N, 3)`` positions."""
    rot = Rotation.from_quat(seg.quat_xyzw).inv()
    return rot.as_quat(), -rot.apply(seg.position)


# --------------------------------------------------------------------------------------
# Decoding with third-party readers into one neutral shape


@dataclass
class Sample:
    topic: str
    log_time: int
    frame: str
    child: str | None
    stamp: int | None
    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]


@dataclass
class Cloud:
    topic: str
    log_time: int
    stamp: int
    frame: str
    points: np.ndarray  # (P, 3) float64, NaN points dropped
    raw: np.ndarray  # structured array of every cell
    height: int
    width: int
    dense: bool | None
    big_endian: bool


@dataclass
class Decoded:
    types: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    log_times: list[int] = field(default_factory=list)  # file order, all topics
    samples: list[Sample] = field(default_factory=list)
    clouds: list[Cloud] = field(default_factory=list)
    messages: list[tuple[str, int, Any]] = field(default_factory=list)

    def by_frame(self, frame: str) -> list[Sample]:
        return [s for s in self.samples if s.frame == frame]


def stamp_ns(t: Any) -> int:
    """Time of any flavour: rosbags (sec, nanosec), genpy (secs, nsecs), JSON, protobuf."""
    for sec, nsec in (("sec", "nanosec"), ("secs", "nsecs"), ("sec", "nsec"), ("seconds", "nanos")):
        if hasattr(t, sec) and hasattr(t, nsec):
            return int(getattr(t, sec)) * 1_000_000_000 + int(getattr(t, nsec))
    msg = f"not a time: {t!r}"
    raise AssertionError(msg)


def xyz(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def xyzw(v: Any) -> tuple[float, float, float, float]:
    return (float(v.x), float(v.y), float(v.z), float(v.w))


ROS_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FOXGLOVE_DTYPES = {1: "u1", 2: "i1", 3: "u2", 4: "i2", 5: "u4", 6: "i4", 7: "f4", 8: "f8"}


def unpack(
    data: bytes, *, names: list[str], formats: list[str], offsets: list[int], step: int, count: int
) -> tuple[np.ndarray, np.ndarray]:
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    arr = np.frombuffer(data, dtype=dtype, count=count)
    pts = np.stack([arr[a].astype(np.float64) for a in "xyz"], axis=1)
    return pts[np.isfinite(pts).all(axis=1)], arr


def add_ros(out: Decoded, topic: str, msgtype: str, msg: Any, log_time: int) -> None:
    kind = msgtype.rsplit("/", 1)[-1]
    out.messages.append((topic, log_time, msg))

    def sample(frame: str, child: str | None, stamp: int, pos: Any, quat: Any) -> None:
        out.samples.append(Sample(topic, log_time, frame, child, stamp, xyz(pos), xyzw(quat)))

    if kind == "PoseStamped":
        sample(
            msg.header.frame_id,
            None,
            stamp_ns(msg.header.stamp),
            msg.pose.position,
            msg.pose.orientation,
        )
    elif kind == "PoseWithCovarianceStamped":
        assert len(msg.pose.covariance) == 36
        p = msg.pose.pose
        sample(msg.header.frame_id, None, stamp_ns(msg.header.stamp), p.position, p.orientation)
    elif kind == "Odometry":
        p = msg.pose.pose
        sample(
            msg.header.frame_id,
            msg.child_frame_id,
            stamp_ns(msg.header.stamp),
            p.position,
            p.orientation,
        )
    elif kind == "TransformStamped":
        tr = msg.transform
        sample(
            msg.header.frame_id,
            msg.child_frame_id,
            stamp_ns(msg.header.stamp),
            tr.translation,
            tr.rotation,
        )
    elif kind == "TFMessage":
        for t in msg.transforms:
            tr = t.transform
            sample(
                t.header.frame_id,
                t.child_frame_id,
                stamp_ns(t.header.stamp),
                tr.translation,
                tr.rotation,
            )
    elif kind == "Path":
        assert stamp_ns(msg.header.stamp) == log_time
        for p in msg.poses:
            assert p.header.frame_id == msg.header.frame_id
            sample(
                p.header.frame_id,
                None,
                stamp_ns(p.header.stamp),
                p.pose.position,
                p.pose.orientation,
            )
    elif kind == "PointCloud2":
        endian = ">" if msg.is_bigendian else "<"
        assert msg.row_step == msg.point_step * msg.width
        data = bytes(msg.data)
        assert len(data) == msg.row_step * msg.height
        pts, raw = unpack(
            data,
            names=[f.name for f in msg.fields],
            formats=[endian + ROS_DTYPES[f.datatype] for f in msg.fields],
            offsets=[f.offset for f in msg.fields],
            step=msg.point_step,
            count=msg.width * msg.height,
        )
        out.clouds.append(
            Cloud(
                topic,
                log_time,
                stamp_ns(msg.header.stamp),
                msg.header.frame_id,
                pts,
                raw,
                msg.height,
                msg.width,
                bool(msg.is_dense),
                bool(msg.is_bigendian),
            )
        )
    elif kind == "String":
        pass
    else:  # pragma: no cover
        msg_ = f"unexpected type {msgtype}"
        raise AssertionError(msg_)


def add_foxglove(out: Decoded, topic: str, name: str, msg: Any, log_time: int) -> None:
    kind = name.removeprefix("foxglove.")
    out.messages.append((topic, log_time, msg))

    def sample(frame: str, child: str | None, stamp: int | None, pos: Any, quat: Any) -> None:
        out.samples.append(Sample(topic, log_time, frame, child, stamp, xyz(pos), xyzw(quat)))

    if kind == "PoseInFrame":
        sample(msg.frame_id, None, stamp_ns(msg.timestamp), msg.pose.position, msg.pose.orientation)
    elif kind == "PosesInFrame":
        assert stamp_ns(msg.timestamp) == log_time
        for p in msg.poses:
            sample(msg.frame_id, None, None, p.position, p.orientation)
    elif kind == "FrameTransform":
        sample(
            msg.parent_frame_id,
            msg.child_frame_id,
            stamp_ns(msg.timestamp),
            msg.translation,
            msg.rotation,
        )
    elif kind == "FrameTransforms":
        for t in msg.transforms:
            sample(
                t.parent_frame_id,
                t.child_frame_id,
                stamp_ns(t.timestamp),
                t.translation,
                t.rotation,
            )
    elif kind == "PointCloud":
        data = msg.data if isinstance(msg.data, bytes) else base64.b64decode(msg.data)
        assert len(data) % msg.point_stride == 0
        assert xyz(msg.pose.position) == (0.0, 0.0, 0.0)
        assert xyzw(msg.pose.orientation) == (0.0, 0.0, 0.0, 1.0)
        pts, raw = unpack(
            data,
            names=[f.name for f in msg.fields],
            formats=["<" + FOXGLOVE_DTYPES[f.type] for f in msg.fields],
            offsets=[f.offset for f in msg.fields],
            step=msg.point_stride,
            count=len(data) // msg.point_stride,
        )
        out.clouds.append(
            Cloud(
                topic,
                log_time,
                stamp_ns(msg.timestamp),
                msg.frame_id,
                pts,
                raw,
                1,
                raw.shape[0],
                None,
                False,
            )
        )
    else:  # pragma: no cover
        msg_ = f"unexpected schema {name}"
        raise AssertionError(msg_)


def namespace(obj: Any) -> Any:
    if isinstance(obj, dict):
        return SimpleNamespace(**{k: namespace(v) for k, v in obj.items()})
    if isinstance(obj, list):
        return [namespace(v) for v in obj]
    return obj


def conforms(value: Any, schema: dict[str, Any], where: str = "$") -> None:
    """A small structural check of a JSON value against a (foxglove-style) JSON schema."""
    kind = schema.get("type")
    if "oneOf" in schema:
        assert value in [s["const"] for s in schema["oneOf"]], where
    if kind == "object":
        assert isinstance(value, dict), where
        props = schema["properties"]
        assert set(value) <= set(props), f"{where}: {set(value) - set(props)}"
        for k, v in value.items():
            conforms(v, props[k], f"{where}.{k}")
    elif kind == "array":
        assert isinstance(value, list), where
        for i, v in enumerate(value):
            conforms(v, schema["items"], f"{where}[{i}]")
    elif kind == "integer":
        assert isinstance(value, int), where
        assert value >= schema.get("minimum", value), where
        assert value <= schema.get("maximum", value), where
    elif kind == "number":
        assert isinstance(value, float | int), where
    elif kind == "string":
        assert isinstance(value, str), where


def protobuf_class(name: str, data: bytes) -> Any:
    """The message class described by a ``protobuf`` schema's FileDescriptorSet alone."""
    from google.protobuf import descriptor_pool, message_factory
    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    pool = descriptor_pool.DescriptorPool()
    for fd in FileDescriptorSet.FromString(data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def read_with_rosbags(path: Path) -> Decoded:
    out = Decoded()
    with AnyReader([path]) as reader:
        for conn in reader.connections:
            out.types[conn.topic] = conn.msgtype
        for conn, log_time, raw in reader.messages():
            out.counts[conn.topic] += 1
            out.log_times.append(log_time)
            add_ros(out, conn.topic, conn.msgtype, reader.deserialize(raw, conn.msgtype), log_time)
    return out


def read_mcap(path: Path, layout: str) -> Decoded:
    out = Decoded()
    classes: dict[int, Any] = {}
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[Ros1DecoderFactory()])
        if layout == "mcap-ros1":
            stream: Iterator[Any] = reader.iter_decoded_messages(log_time_order=False)
        else:
            stream = ((s, c, m, None) for s, c, m in reader.iter_messages(log_time_order=False))
        for schema, channel, message, decoded in stream:
            assert schema is not None
            out.types[channel.topic] = schema.name
            out.counts[channel.topic] += 1
            out.log_times.append(message.log_time)
            assert message.publish_time == message.log_time
            if layout == "mcap-ros1":
                assert schema.encoding == "ros1msg"
                assert channel.message_encoding == "ros1"
                add_ros(out, channel.topic, schema.name, decoded, message.log_time)
            elif layout == "mcap-json":
                assert schema.encoding == "jsonschema"
                assert channel.message_encoding == "json"
                obj = json.loads(message.data)
                conforms(obj, json.loads(schema.data))
                add_foxglove(out, channel.topic, schema.name, namespace(obj), message.log_time)
            elif layout == "mcap-protobuf":
                assert schema.encoding == "protobuf"
                assert channel.message_encoding == "protobuf"
                if schema.id not in classes:
                    classes[schema.id] = protobuf_class(schema.name, schema.data)
                msg = classes[schema.id].FromString(message.data)
                reference = foxglove_class(schema.name).FromString(message.data)
                assert msg.SerializeToString() == reference.SerializeToString()
                add_foxglove(out, channel.topic, schema.name, reference, message.log_time)
            else:
                msg_ = f"unexpected layout {layout}"
                raise AssertionError(msg_)
    return out


def foxglove_class(name: str) -> Any:
    import importlib

    short = name.removeprefix("foxglove.")
    module = importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2")
    return getattr(module, short)


def read_back(path: Path, layout: str) -> Decoded:
    if layout in ("mcap-ros1", *FOXGLOVE_LAYOUTS):
        return read_mcap(path, layout)
    return read_with_rosbags(path)


def mcap_file_order(path: Path) -> list[int]:
    with path.open("rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


# --------------------------------------------------------------------------------------
# Expectations


def expected_topics(
    segs: Sequence[SegmentTrack], pose_type: str, points_type: str, *, points_repeat: int = 1
) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    if pose_type in TF_TYPES and segs:
        stamps = np.concatenate([s.stamps_ns for s in segs])
        grouped = pose_type != "FrameTransform"
        counts["/tf"] = int(np.unique(stamps).shape[0]) if grouped else int(stamps.shape[0])
    for s in segs:
        if pose_type in ("Path", "PosesInFrame"):
            counts[f"/sfm/{s.name}/path"] = 1
        elif pose_type not in TF_TYPES:
            counts[f"/sfm/{s.name}/{SUFFIX[pose_type]}"] = s.frames
        if points_type != "none" and s.points.shape[0]:
            counts[f"/sfm/{s.name}/points"] = points_repeat
    return dict(counts)


def check_poses(
    dec: Decoded,
    segs: Sequence[SegmentTrack],
    pose_type: str,
    *,
    direction: str = "camera-in-segment",
) -> None:
    for seg in segs:
        got = dec.by_frame(seg.frame_id)
        assert len(got) == seg.frames, seg.name
        quat, pos = seg.quat_xyzw, seg.position
        if direction == "segment-in-camera":
            quat, pos = inverse(seg)
        got_pos = np.array([s.position for s in got])
        got_quat = np.array([s.quat for s in got])
        np.testing.assert_allclose(got_pos, pos, rtol=0, atol=1e-9)
        if direction == "segment-in-camera":  # sign of an inverse is a convention: q ~ -q
            dots = np.abs(np.sum(got_quat * quat, axis=1))
            np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-9)
        else:
            np.testing.assert_allclose(got_quat, quat, rtol=0, atol=1e-9)
        if pose_type == "PosesInFrame":  # the schema has no per-pose stamps
            assert {s.log_time for s in got} == {int(seg.stamps_ns[-1])}
        else:
            np.testing.assert_array_equal([s.stamp for s in got], seg.stamps_ns)
        if pose_type in ("Path", "PosesInFrame"):
            assert {s.log_time for s in got} == {int(seg.stamps_ns[-1])}
        else:  # message log time = its stamp
            assert [s.log_time for s in got] == [s.stamp for s in got]
        if pose_type in ("Odometry", "TransformStamped", *TF_TYPES):
            assert {s.child for s in got} == {"camera"}
        if pose_type in TF_TYPES:
            assert {s.topic for s in got} == {"/tf"}
        else:
            assert {s.topic for s in got} == {f"/sfm/{seg.name}/{SUFFIX[pose_type]}"}


def expected_cloud(points: np.ndarray, cloud_layout: str) -> np.ndarray:
    if cloud_layout == "xyz64":
        return points
    return points.astype(np.float32).astype(np.float64)


def check_clouds(dec: Decoded, segs: Sequence[SegmentTrack], cloud_layout: str = "xyz32") -> None:
    for seg in segs:
        clouds = [c for c in dec.clouds if c.frame == seg.frame_id]
        if seg.points.shape[0] == 0:
            assert not clouds
            continue
        assert len(clouds) == 1
        (cloud,) = clouds
        assert cloud.topic == f"/sfm/{seg.name}/points"
        assert cloud.stamp == cloud.log_time == int(seg.stamps_ns[-1])
        np.testing.assert_array_equal(cloud.points, expected_cloud(seg.points, cloud_layout))


# --------------------------------------------------------------------------------------
# Tests


def test_constants() -> None:
    assert set(LAYOUTS) == {
        "mcap-ros2",
        "mcap-ros1",
        "mcap-json",
        "mcap-protobuf",
        "ros1bag",
        "ros2bag-sqlite3",
        "ros2bag-mcap",
    }
    assert {
        "PoseStamped",
        "Odometry",
        "PoseWithCovarianceStamped",
        "TransformStamped",
        "TFMessage",
        "Path",
        "PoseInFrame",
        "PosesInFrame",
        "FrameTransform",
        "FrameTransforms",
    } == set(POSE_TYPES)
    assert set(POINTS_TYPES) == {"PointCloud2", "PointCloud", "none"}
    combos = list(combinations())
    assert len(combos) == len(set(combos)) == 5 * 6 * 2 + 2 * 4 * 2
    assert set(COMPRESSIONS) == set(LAYOUTS)


@pytest.mark.parametrize(("layout", "pose_type", "points_type"), list(combinations()))
def test_round_trip(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, pose_type: str, points_type: str
) -> None:
    out = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        pose_type=pose_type,
        points_type=points_type,
    )
    assert out == target(tmp_path, layout)
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # nothing else left behind
    dec = read_back(out, layout)
    assert dict(dec.counts) == expected_topics(segments, pose_type, points_type)
    assert dec.log_times == sorted(dec.log_times)  # merged in stamp order
    if layout.startswith("mcap"):
        order = mcap_file_order(out)
        assert order == sorted(order)
    check_poses(dec, segments, pose_type)
    if points_type != "none":
        check_clouds(dec, segments)
    else:
        assert not dec.clouds
    if layout.startswith("ros2bag"):
        assert (out / "metadata.yaml").is_file()
        storage = "mcap" if layout.endswith("mcap") else "db3"
        assert (out / f"{out.name}.{storage}").is_file()


def test_ros2_mcap_schemas_are_ros2msg_definitions(
    tmp_path: Path, segments: list[SegmentTrack]
) -> None:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = write_recording(tmp_path / "x.mcap", segments, pose_type="Odometry")
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    header_profile = None
    with path.open("rb") as f:
        header_profile = make_reader(f).get_header().profile
    assert header_profile == "ros2"
    names = {s.name: s for s in summary.schemas.values()}
    assert set(names) == {"nav_msgs/msg/Odometry", "sensor_msgs/msg/PointCloud2"}
    for name, schema in names.items():
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == ts.generate_msgdef(name, ros_version=2)[0]
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    # a second, independent ROS 2 decoder (mcap_ros2's own msg parser), if installed
    mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(topics=["/sfm/car-1/odom"]))
    car = segments[1]
    assert len(decoded) == car.frames
    for (_, _, _, msg), q in zip(decoded, car.quat_xyzw, strict=True):
        o = msg.pose.pose.orientation
        assert (o.x, o.y, o.z, o.w) == tuple(q)


def test_ros1_definitions_and_md5(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    real_md5 = {  # the md5sums ROS 1 itself computes
        "tf2_msgs/TFMessage": "94810edda583a504dfda3829e70d7eec",
        "sensor_msgs/PointCloud2": "1158d486dd51d683ce2f1be655c3c181",
        "nav_msgs/Odometry": "cd5e73d190d741a2f92e81eda573aca7",
        "geometry_msgs/PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
    }
    for pose_type in ("TFMessage", "Odometry", "PoseStamped"):
        path = write_recording(
            tmp_path / f"{pose_type}.mcap", segments, layout="mcap-ros1", pose_type=pose_type
        )
        with path.open("rb") as f:
            reader = make_reader(f)
            assert reader.get_header().profile == "ros1"
            summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.metadata["md5sum"] == real_md5[schema.name]
        bag = write_recording(
            tmp_path / f"{pose_type}.bag", segments, layout="ros1bag", pose_type=pose_type
        )
        with AnyReader([bag]) as r:
            for conn in r.connections:
                assert conn.digest == real_md5[conn.msgtype.replace("/msg/", "/")]


@pytest.mark.parametrize("layout", ["mcap-ros2", "ros1bag", "mcap-ros1", "ros2bag-sqlite3"])
@pytest.mark.parametrize("cloud_layout", CLOUD_LAYOUTS)
@pytest.mark.parametrize(
    ("big_endian", "organised"), [(False, False), (True, False), (False, True), (True, True)]
)
def test_point_cloud2_layouts(
    tmp_path: Path,
    segments: list[SegmentTrack],
    *,
    layout: str,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
) -> None:
    path = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        cloud_layout=cloud_layout,
        big_endian=big_endian,
        organised=organised,
    )
    dec = read_back(path, layout)
    check_clouds(dec, segments, cloud_layout)
    step = {"xyz32": 12, "xyzi-padded": 32, "xyz64": 24}[cloud_layout]
    for cloud in dec.clouds:
        assert cloud.raw.dtype.itemsize == step
        assert cloud.big_endian is big_endian
        n = cloud.points.shape[0]
        if organised:
            assert cloud.height == 4
            assert cloud.dense is False
            assert cloud.width * cloud.height > n
            nan_rows = ~np.isfinite(cloud.raw["x"].astype(np.float64))
            assert nan_rows[4::5].all()  # every 5th cell is a NaN point
        else:
            assert (cloud.height, cloud.width, cloud.dense) == (1, n, True)
        if cloud_layout == "xyzi-padded":
            assert cloud.raw.dtype.names == ("x", "y", "z", "intensity", "ring", "time")
            assert cloud.raw.dtype.fields is not None
            assert cloud.raw.dtype.fields["intensity"][1] == 16
            valid = np.isfinite(cloud.raw["x"].astype(np.float64))
            np.testing.assert_array_equal(cloud.raw["ring"][valid], np.arange(n) % 32)


@pytest.mark.parametrize("layout", FOXGLOVE_LAYOUTS)
@pytest.mark.parametrize("cloud_layout", CLOUD_LAYOUTS)
def test_foxglove_point_cloud_layouts(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, cloud_layout: str
) -> None:
    path = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        pose_type="PoseInFrame",
        points_type="PointCloud",
        cloud_layout=cloud_layout,
    )
    dec = read_back(path, layout)
    check_clouds(dec, segments, cloud_layout)
    for cloud in dec.clouds:
        assert (
            cloud.raw.dtype.itemsize == {"xyz32": 12, "xyzi-padded": 32, "xyz64": 24}[cloud_layout]
        )


@pytest.mark.parametrize("layout", ["mcap-ros2", "mcap-json", "ros1bag"])
@pytest.mark.parametrize("split", [False, True])
def test_points_repeat(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, split: bool
) -> None:
    foxglove = layout in FOXGLOVE_LAYOUTS
    repeat = 3
    path = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        pose_type="PoseInFrame" if foxglove else "PoseStamped",
        points_type="PointCloud" if foxglove else "PointCloud2",
        cloud_layout="xyz64",
        points_repeat=repeat,
        points_split=split,
    )
    dec = read_back(path, layout)
    for seg in segments:
        clouds = [c for c in dec.clouds if c.frame == seg.name]
        assert len(clouds) == repeat
        n = seg.frames
        assert [c.stamp for c in clouds] == [
            int(seg.stamps_ns[round((j + 1) * (n - 1) / repeat)]) for j in range(repeat)
        ]
        assert clouds[-1].stamp == int(seg.stamps_ns[-1])
        if split:
            np.testing.assert_array_equal(np.concatenate([c.points for c in clouds]), seg.points)
            assert all(c.points.shape[0] < seg.points.shape[0] for c in clouds)
        else:
            for c in clouds:
                np.testing.assert_array_equal(c.points, seg.points)


@pytest.mark.parametrize(
    ("layout", "pose_type"),
    [
        ("mcap-ros2", "PoseStamped"),
        ("mcap-ros1", "Odometry"),
        ("ros1bag", "TFMessage"),
        ("ros2bag-mcap", "Path"),
        ("mcap-json", "PoseInFrame"),
        ("mcap-protobuf", "FrameTransforms"),
    ],
)
def test_segment_in_camera(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, pose_type: str
) -> None:
    path = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        pose_type=pose_type,
        points_type="none",
        pose_direction="segment-in-camera",
    )
    dec = read_back(path, layout)
    check_poses(dec, segments, pose_type, direction="segment-in-camera")
    # inverting what was read gives the segments back
    for seg in segments:
        got = dec.by_frame(seg.name)
        rot = Rotation.from_quat([s.quat for s in got]).inv()
        np.testing.assert_allclose(-rot.apply([s.position for s in got]), seg.position, atol=1e-9)
        dots = np.abs(np.sum(rot.as_quat() * seg.quat_xyzw, axis=1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)


@pytest.mark.parametrize(
    ("layout", "compression"), [(lay, c) for lay in LAYOUTS for c in COMPRESSIONS[lay]]
)
def test_compressions(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, compression: str
) -> None:
    foxglove = layout in FOXGLOVE_LAYOUTS
    pose_type = "PoseInFrame" if foxglove else "PoseStamped"
    points_type = "PointCloud" if foxglove else "PointCloud2"
    path = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        pose_type=pose_type,
        points_type=points_type,
        compression=compression,
    )
    dec = read_back(path, layout)
    assert dict(dec.counts) == expected_topics(segments, pose_type, points_type)
    check_poses(dec, segments, pose_type)
    if layout.startswith("mcap"):
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        used = {c.compression for c in summary.chunk_indexes}
        assert used == {"" if compression == "none" else compression}
    elif layout == "ros1bag":
        raw = path.read_bytes()
        used = {c for c in ("none", "bz2", "lz4") if b"compression=" + c.encode() in raw}
        assert used == {compression}
    else:
        meta = (path / "metadata.yaml").read_text()
        if layout == "ros2bag-sqlite3":
            assert ("compression_mode: message" in meta) == (compression == "zstd")


@pytest.mark.parametrize("layout", ["mcap-ros2", "ros1bag", "ros2bag-sqlite3", "mcap-json"])
def test_tf_static_ungrouped_and_distractors(
    tmp_path: Path, segments: list[SegmentTrack], layout: str
) -> None:
    foxglove = layout in FOXGLOVE_LAYOUTS
    pose_type = "FrameTransforms" if foxglove else "TFMessage"
    path = write_recording(
        target(tmp_path, layout),
        segments,
        layout=layout,
        pose_type=pose_type,
        points_type="none",
        tf_static_segments=["background"],
        tf_group_by_stamp=False,
        distractors=True,
    )
    dec = read_back(path, layout)
    bg, car, person = segments
    expected = {"/tf_static": bg.frames, "/tf": car.frames + person.frames + bg.frames}
    if not foxglove:
        expected["/sfm/status"] = 3
    assert dict(dec.counts) == expected
    static = [s for s in dec.samples if s.topic == "/tf_static"]
    assert {s.frame for s in static} == {"background"}
    world = dec.by_frame("world")
    assert len(world) == bg.frames
    assert {s.child for s in world} == {"base_link"}
    for seg in (car, person):
        got = dec.by_frame(seg.name)
        np.testing.assert_array_equal([s.stamp for s in got], seg.stamps_ns)
        np.testing.assert_allclose([s.position for s in got], seg.position, atol=1e-9)
    if layout == "ros1bag":
        with AnyReader([path]) as r:
            latching = {c.topic: c.ext.latching for c in r.connections}
        assert latching["/tf_static"] == 1
    if layout == "ros2bag-sqlite3":
        assert "durability: transient_local" in (path / "metadata.yaml").read_text()


def test_tf_grouped_by_stamp(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    path = write_recording(tmp_path / "tf.bag", segments, layout="ros1bag", pose_type="TFMessage")
    dec = read_back(path, "ros1bag")
    all_stamps = np.concatenate([s.stamps_ns for s in segments])
    tf = [(t, m) for topic, t, m in dec.messages if topic == "/tf"]
    assert len(tf) == np.unique(all_stamps).shape[0]
    for log_time, msg in tf:
        frames = [t.header.frame_id for t in msg.transforms]
        assert len(frames) == len(set(frames))
        assert {stamp_ns(t.header.stamp) for t in msg.transforms} == {log_time}
        expected = [s.name for s in segments if log_time in s.stamps_ns]
        assert frames == expected


def test_custom_topics_and_prefix(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    path = write_recording(
        tmp_path / "x.mcap",
        segments,
        topic_prefix="/colmap/",
        pose_topics={"car-1": "/tracker/car_pose"},
        points_topics={"background": "/map/cloud"},
        camera_frame="cam0",
        pose_type="TransformStamped",
    )
    dec = read_back(path, "mcap-ros2")
    assert set(dec.counts) == {
        "/colmap/background/transform",
        "/tracker/car_pose",
        "/colmap/person_2/transform",
        "/map/cloud",
        "/colmap/car-1/points",
        "/colmap/person_2/points",
    }
    assert {s.child for s in dec.samples} == {"cam0"}


def test_frame_id_differs_from_name(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    seg = segments[1]
    renamed = SegmentTrack(
        name=seg.name,
        pose_topic="",
        points_topic=None,
        frame_id="car_frame",
        stamps_ns=seg.stamps_ns,
        quat_xyzw=seg.quat_xyzw,
        position=seg.position,
        points=seg.points,
    )
    path = write_recording(tmp_path / "x.mcap", [segments[0], renamed])
    dec = read_back(path, "mcap-ros2")
    assert {s.topic for s in dec.by_frame("car_frame")} == {"/sfm/car-1/camera_pose"}
    assert {c.frame for c in dec.clouds} == {"background", "car_frame"}


def test_mcap_without_summary_and_small_chunks(
    tmp_path: Path, segments: list[SegmentTrack]
) -> None:
    plain = write_recording(tmp_path / "plain.mcap", segments, chunk_size=512)
    with plain.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) > 5
    bare = write_recording(tmp_path / "bare.mcap", segments, mcap_summary=False)
    with bare.open("rb") as f:
        assert make_reader(f).get_summary() is None
    with bare.open("rb") as f:
        count = sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))
    assert count == sum(expected_topics(segments, "PoseStamped", "PointCloud2").values())
    bag = write_recording(tmp_path / "small.bag", segments, layout="ros1bag", chunk_size=256)
    dec = read_back(bag, "ros1bag")
    check_poses(dec, segments, "PoseStamped")


def test_ros2bag_version_8(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    path = write_recording(tmp_path / "v8", segments, layout="ros2bag-mcap", ros2bag_version=8)
    assert "version: 8" in (path / "metadata.yaml").read_text()
    check_poses(read_back(path, "ros2bag-mcap"), segments, "PoseStamped")


def test_empty_and_degenerate_segments(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    for layout in LAYOUTS:
        foxglove = layout in FOXGLOVE_LAYOUTS
        path = write_recording(
            target(tmp_path, layout, f"empty-{layout}"),
            [],
            layout=layout,
            pose_type="PoseInFrame" if foxglove else "PoseStamped",
            points_type="PointCloud" if foxglove else "PointCloud2",
        )
        assert dict(read_back(path, layout).counts) == {}
    no_points = SegmentTrack(
        name="lonely",
        pose_topic="",
        points_topic=None,
        frame_id="lonely",
        stamps_ns=segments[0].stamps_ns[:5],
        quat_xyzw=segments[0].quat_xyzw[:5],
        position=segments[0].position[:5],
    )
    no_frames = SegmentTrack(
        name="ghost",
        pose_topic="",
        points_topic=None,
        frame_id="ghost",
        stamps_ns=np.zeros(0, dtype=np.int64),
        quat_xyzw=np.zeros((0, 4)),
        position=np.zeros((0, 3)),
        points=segments[0].points[:10],
    )
    path = write_recording(tmp_path / "d.mcap", [no_points, no_frames])
    dec = read_back(path, "mcap-ros2")
    assert dict(dec.counts) == {"/sfm/lonely/camera_pose": 5, "/sfm/ghost/points": 1}
    (cloud,) = dec.clouds
    assert cloud.stamp == int(segments[0].stamps_ns[0])  # no poses: the recording's first stamp


def test_bad_values_are_written_as_given(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    seg = segments[1]
    quat = seg.quat_xyzw.copy()
    quat[3] = 0.0
    quat[4] *= 1.001
    pos = seg.position.copy()
    pos[5, 1] = np.nan
    bad = SegmentTrack(
        name=seg.name,
        pose_topic="",
        points_topic=None,
        frame_id=seg.name,
        stamps_ns=seg.stamps_ns,
        quat_xyzw=quat,
        position=pos,
    )
    for layout in ("mcap-ros2", "mcap-json"):
        path = write_recording(
            target(tmp_path, layout),
            [bad],
            layout=layout,
            points_type="none",
            pose_type="PoseInFrame" if layout == "mcap-json" else "PoseStamped",
        )
        got = read_back(path, layout).by_frame(seg.name)
        assert got[3].quat == (0.0, 0.0, 0.0, 0.0)
        assert got[4].quat == tuple(quat[4])
        assert np.isnan(got[5].position[1])


def test_rerun_reads_ros2_mcap(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    import rerun.chunk as rrc

    path = write_recording(tmp_path / "x.mcap", segments, pose_type="PoseStamped", distractors=True)
    rows: dict[str, int] = defaultdict(int)
    for chunk in rrc.McapReader(path).stream():
        names = chunk.to_record_batch().schema.names
        if any(n.startswith("InstancePoses3D:") for n in names):
            rows[str(chunk.entity_path)] += chunk.num_rows
    assert dict(rows) == {f"/sfm/{s.name}/camera_pose": s.frames for s in segments}
    # ros2_reflection decodes every field, float64 exact
    car = segments[1]
    reflected = rrc.McapReader(
        path, decoders=["ros2_reflection"], include_topic_regex=["car-1/camera_pose"]
    )
    messages = []
    for chunk in reflected.stream():
        batch = chunk.to_record_batch()
        if "geometry_msgs.msg.PoseStamped:message" in batch.schema.names:
            for row in batch.column("geometry_msgs.msg.PoseStamped:message").to_pylist():
                messages.extend(row)
    messages.sort(key=lambda m: (m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"]))
    assert [stamp_ns(SimpleNamespace(**m["header"]["stamp"])) for m in messages] == list(
        car.stamps_ns
    )
    assert {m["header"]["frame_id"] for m in messages} == {"car-1"}
    got_pos = [[m["pose"]["position"][a] for a in "xyz"] for m in messages]
    got_quat = [[m["pose"]["orientation"][a] for a in "xyzw"] for m in messages]
    np.testing.assert_array_equal(got_pos, car.position)
    np.testing.assert_array_equal(got_quat, car.quat_xyzw)


@pytest.mark.parametrize(
    ("layout", "pose_type", "points_type"),
    [
        ("mcap-ros2", "TFMessage", "PointCloud2"),
        ("mcap-ros2", "Path", "PointCloud2"),
        ("mcap-protobuf", "PoseInFrame", "PointCloud"),
    ],
)
def test_rerun_cli_converts(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, pose_type: str, points_type: str
) -> None:
    exe = Path(sys.executable).with_name("rerun")
    if not exe.exists():
        found = shutil.which("rerun")
        if found is None:
            pytest.skip("rerun binary not found")
        exe = Path(found)
    path = write_recording(
        tmp_path / "x.mcap", segments, layout=layout, pose_type=pose_type, points_type=points_type
    )
    rrd = tmp_path / "x.rrd"
    for args in (["mcap", "check", str(path)], ["mcap", "convert", str(path), "-o", str(rrd)]):
        done = subprocess.run(
            [str(exe), *args], capture_output=True, text=True, timeout=120, check=False
        )
        assert done.returncode == 0, done.stderr
    assert rrd.stat().st_size > 0
    verify = subprocess.run(
        [str(exe), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr


# --------------------------------------------------------------------------------------
# Options and safety


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"layout": "hdf5"}, "unknown layout"),
        ({"layout": "ros1bag", "pose_type": "PoseInFrame"}, "carries ROS messages only"),
        ({"layout": "ros2bag-sqlite3", "points_type": "PointCloud"}, "carries ROS messages only"),
        ({"layout": "mcap-json", "pose_type": "PoseStamped"}, "carries foxglove schemas only"),
        ({"layout": "mcap-protobuf", "pose_type": "PoseInFrame"}, "PointCloud2"),
        (
            {
                "layout": "mcap-json",
                "pose_type": "PoseInFrame",
                "points_type": "PointCloud",
                "big_endian": True,
            },
            "little-endian",
        ),
        (
            {
                "layout": "mcap-json",
                "pose_type": "PoseInFrame",
                "points_type": "PointCloud",
                "organised": True,
            },
            "organised",
        ),
        ({"pose_type": "Pose"}, "unknown pose type"),
        ({"cloud_layout": "xyzrgb"}, "unknown cloud layout"),
        ({"compression": "bz2"}, "not available"),
        ({"layout": "ros1bag", "compression": "zstd"}, "not available"),
        ({"pose_direction": "world-to-camera"}, "unknown pose direction"),
        ({"points_repeat": 0}, "at least 1"),
        ({"points_repeat": 40, "points_split": True}, "cannot split"),
        ({"layout": "ros2bag-mcap", "chunk_size": 1024}, "chunk_size"),
        ({"layout": "ros1bag", "mcap_summary": False}, "MCAP layout"),
        ({"tf_static_segments": ["background"]}, "TF pose type"),
        ({"pose_type": "TFMessage", "tf_static_segments": ["nobody"]}, "unknown segments"),
        ({"pose_topics": {"nobody": "/x"}}, "unknown segments"),
        ({"pose_topics": {"car-1": "/sfm/background/camera_pose"}}, "share topic"),
        ({"camera_frame": "background"}, "camera frame"),
        ({"ros2bag_version": 5}, "8 or 9"),
    ],
)
def test_invalid_options(
    tmp_path: Path, segments: list[SegmentTrack], kwargs: dict[str, Any], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        write_recording(tmp_path / "x", segments, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_invalid_segments(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    seg = segments[0]

    def variant(**changes: Any) -> SegmentTrack:
        base = {
            "name": seg.name,
            "pose_topic": "",
            "points_topic": None,
            "frame_id": seg.frame_id,
            "stamps_ns": seg.stamps_ns,
            "quat_xyzw": seg.quat_xyzw,
            "position": seg.position,
        }
        base.update(changes)
        return SegmentTrack(**base)

    with pytest.raises(ValueError, match="only letters"):
        write_recording(tmp_path / "x.mcap", [variant(name="a/b")])
    with pytest.raises(ValueError, match="appears twice"):
        write_recording(tmp_path / "x.mcap", [seg, seg])
    with pytest.raises(ValueError, match="frame id"):
        write_recording(tmp_path / "x.mcap", [seg, variant(name="other")])
    with pytest.raises(ValueError, match="integer nanoseconds"):
        write_recording(tmp_path / "x.mcap", [variant(stamps_ns=seg.stamps_ns.astype(float))])
    with pytest.raises(ValueError, match="negative stamp"):
        write_recording(tmp_path / "x.mcap", [variant(stamps_ns=seg.stamps_ns - BASE_NS - 10**9)])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("layout", ["mcap-ros2", "ros1bag", "ros2bag-sqlite3", "ros2bag-mcap"])
def test_existing_target_and_overwrite(
    tmp_path: Path, segments: list[SegmentTrack], layout: str
) -> None:
    path = target(tmp_path, layout)
    write_recording(path, segments[:1], layout=layout)
    with pytest.raises(FileExistsError):
        write_recording(path, segments, layout=layout)
    assert dict(read_back(path, layout).counts) == expected_topics(
        segments[:1], "PoseStamped", "PointCloud2"
    )
    write_recording(path, segments, layout=layout, overwrite=True)
    assert dict(read_back(path, layout).counts) == expected_topics(
        segments, "PoseStamped", "PointCloud2"
    )
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize("layout", LAYOUTS)
def test_failure_leaves_nothing_behind(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    original = writers.pack_cloud

    def failing(*args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 2:
            msg = "disk on fire"
            raise OSError(msg)
        return original(*args, **kwargs)

    monkeypatch.setattr(writers, "pack_cloud", failing)
    foxglove = layout in FOXGLOVE_LAYOUTS
    path = target(tmp_path, layout)
    with pytest.raises(OSError, match="disk on fire"):
        write_recording(
            path,
            segments,
            layout=layout,
            pose_type="PoseInFrame" if foxglove else "PoseStamped",
            points_type="PointCloud" if foxglove else "PointCloud2",
        )
    assert list(tmp_path.iterdir()) == []
    # and a failed overwrite keeps the old recording
    monkeypatch.setattr(writers, "pack_cloud", original)
    write_recording(
        path,
        segments[:1],
        layout=layout,
        points_type="none",
        pose_type="PoseInFrame" if foxglove else "PoseStamped",
    )
    calls["n"] = 0
    monkeypatch.setattr(writers, "pack_cloud", failing)
    with pytest.raises(OSError, match="disk on fire"):
        write_recording(
            path,
            segments,
            layout=layout,
            overwrite=True,
            pose_type="PoseInFrame" if foxglove else "PoseStamped",
            points_type="PointCloud" if foxglove else "PointCloud2",
        )
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
    assert dict(read_back(path, layout).counts) == {
        f"/sfm/{segments[0].name}/camera_pose": segments[0].frames
    }


def test_ros_layouts_agree(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    """Every ROS layout carries the same messages, whatever the container."""
    seen = []
    for layout in ROS_LAYOUTS:
        path = write_recording(
            target(tmp_path, layout), segments, layout=layout, pose_type="Odometry"
        )
        dec = read_back(path, layout)
        seen.append([(s.topic, s.stamp, s.position, s.quat) for s in dec.samples])
    assert all(s == seen[0] for s in seen[1:])


def test_larger_recording_is_quick(tmp_path: Path) -> None:
    segs = make_segments(3, scale=25)  # about 2,300 poses, 10k points
    path = write_recording(
        tmp_path / "big.mcap", segs, pose_type="TFMessage", cloud_layout="xyzi-padded"
    )
    dec = read_back(path, "mcap-ros2")
    check_poses(dec, segs, "TFMessage")
    check_clouds(dec, segs, "xyzi-padded")


@st.composite
def random_segments(draw: st.DrawFn) -> list[SegmentTrack]:
    """0 to 3 segments with arbitrary (colliding, irregular) stamps and few points."""
    n_segments = draw(st.integers(0, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    segs = []
    for k in range(n_segments):
        stamps = draw(st.lists(st.integers(0, 50), min_size=1, max_size=12, unique=True))
        frames = np.array(sorted(stamps))
        segs.append(make_segment(rng, f"s{k}", frames, draw(st.integers(0, 5))))
    return segs


@settings(max_examples=30, deadline=None)
@given(
    segs=random_segments(),
    pose_type=st.sampled_from(["PoseStamped", "TFMessage", "Path"]),
    group=st.booleans(),
)
def test_property_counts_and_order(segs: list[SegmentTrack], pose_type: str, group: bool) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = write_recording(
            Path(tmp) / "x.mcap", segs, pose_type=pose_type, tf_group_by_stamp=group
        )
        dec = read_back(path, "mcap-ros2")
        order = mcap_file_order(path)
    assert order == sorted(order)
    expected = expected_topics(segs, pose_type, "PointCloud2")
    if pose_type == "TFMessage" and not group:
        expected["/tf"] = sum(s.frames for s in segs)
    assert dict(dec.counts) == {k: v for k, v in expected.items() if v}
    check_poses(dec, segs, pose_type)
    check_clouds(dec, segs)
