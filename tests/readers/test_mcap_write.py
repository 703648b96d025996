"""``readers.sources.mcap_write``: our own CDR encoder of PoseStamped and PointCloud2 and the
default-layout MCAP ``bgrerun convert`` writes, checked against rosbags' serializer, read back
with ``mcap-ros2-support`` and with our readers, and compared byte for byte with the test
writers' output for the same segments."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from bgrerun.synth.generators import make_scene
from bgrerun.synth.writers import write_recording
from readers import open_recording
from readers.records import SegmentTrack
from readers.sources.mcap_write import (
    POINT_CLOUD2_SCHEMA,
    POSE_STAMPED_SCHEMA,
    LayoutError,
    encode_point_cloud2,
    encode_pose_stamped,
    write_default_mcap,
)

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types


def _rosbags_pose(stamp: int, frame: str, p: np.ndarray, q: np.ndarray) -> bytes:
    msg = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id=frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped", little_endian=True))


def _rosbags_cloud(stamp: int, frame: str, pts: np.ndarray) -> bytes:
    fields = [T["sensor_msgs/msg/PointField"](name=n, offset=8 * k, datatype=8, count=1)
              for k, n in enumerate("xyz")]
    msg = T["sensor_msgs/msg/PointCloud2"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id=frame),
        height=1, width=pts.shape[0], fields=fields, is_bigendian=False, point_step=24,
        row_step=24 * pts.shape[0],
        data=np.frombuffer(np.ascontiguousarray(pts, dtype="<f8").tobytes(), dtype=np.uint8),
        is_dense=True)
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2", little_endian=True))


def test_schemas_are_the_ros2_humble_definitions() -> None:
    pose = TS.generate_msgdef("geometry_msgs/msg/PoseStamped", ros_version=2)[0]
    cloud = TS.generate_msgdef("sensor_msgs/msg/PointCloud2", ros_version=2)[0]
    assert (pose, cloud) == (POSE_STAMPED_SCHEMA, POINT_CLOUD2_SCHEMA)


frames = st.text(alphabet="abcdefghij_/0123456789", min_size=0, max_size=13)
floats = st.floats(allow_nan=False, width=64)


@settings(max_examples=60, deadline=None)
@given(frame=frames, n=st.integers(0, 5), seed=st.integers(0, 2**32 - 1),
       big=st.booleans())
def test_pose_stamped_bytes_equal_rosbags(frame: str, n: int, seed: int, big: bool) -> None:
    rng = np.random.default_rng(seed)
    stamps = rng.integers(0, (2**31 - 1) * 10**9 if big else 10**12, n).astype(np.int64)
    pos = rng.normal(size=(n, 3)) * 1e3
    quat = rng.normal(size=(n, 4))
    ours = encode_pose_stamped(stamps, frame, pos, quat)
    assert ours == [_rosbags_pose(int(stamps[i]), frame, pos[i], quat[i]) for i in range(n)]


@settings(max_examples=60, deadline=None)
@given(frame=frames, n=st.integers(0, 7), seed=st.integers(0, 2**32 - 1))
def test_point_cloud2_bytes_equal_rosbags(frame: str, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3))
    if n:
        pts[0, 1] = np.nan  # written as given
    stamp = int(rng.integers(0, (2**31 - 1) * 10**9))
    assert encode_point_cloud2(stamp, frame, pts) == _rosbags_cloud(stamp, frame, pts)


def _segments(seed: int) -> list[SegmentTrack]:
    scene = make_scene("demo", rng=np.random.default_rng(seed), noise="realistic",
                       largest_is_background=False)
    return list(scene.recording.segments)


@pytest.mark.parametrize("seed", [11, 12])
def test_default_mcap_is_what_the_test_writers_write(tmp_path: Path, seed: int) -> None:
    segs = _segments(seed)
    ref = write_recording(tmp_path / "ref.mcap", segs, layout="mcap-ros2",
                          pose_type="PoseStamped", points_type="PointCloud2",
                          cloud_layout="xyz64")
    buf = io.BytesIO()
    write_default_mcap(buf, segs)
    assert buf.getvalue() == ref.read_bytes()


def test_default_mcap_reads_back_with_mcap_ros2_and_our_readers(tmp_path: Path) -> None:
    segs = _segments(13)
    path = tmp_path / "out.mcap"
    with path.open("wb") as fh:
        write_default_mcap(fh, segs)
    # the independent decoder
    poses: dict[str, list[tuple[int, list[float]]]] = {}
    clouds: dict[str, np.ndarray] = {}
    with path.open("rb") as fh:
        for schema, channel, message, ros in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seg = channel.topic.split("/")[2]
            if schema.name == "geometry_msgs/msg/PoseStamped":
                p, q = ros.pose.position, ros.pose.orientation
                stamp = ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec
                assert stamp == message.log_time
                assert ros.header.frame_id == seg
                poses.setdefault(seg, []).append((stamp, [p.x, p.y, p.z, q.x, q.y, q.z, q.w]))
            else:
                assert schema.name == "sensor_msgs/msg/PointCloud2"
                assert [(f.name, f.offset, f.datatype) for f in ros.fields] == [
                    ("x", 0, 8), ("y", 8, 8), ("z", 16, 8)]
                clouds[seg] = np.frombuffer(bytes(ros.data), dtype="<f8").reshape(-1, 3)
    for s in segs:
        got = poses[s.name]
        np.testing.assert_array_equal([t for t, _ in got], s.stamps_ns)
        np.testing.assert_array_equal([v for _, v in got],
                                      np.concatenate([s.position, s.quat_xyzw], axis=1))
        np.testing.assert_array_equal(clouds[s.name], s.points)
    # our readers
    rec = open_recording(path)
    by_name = {s.name: s for s in rec.segments}
    for s in segs:
        r = by_name[s.name]
        np.testing.assert_array_equal(r.stamps_ns, s.stamps_ns)
        np.testing.assert_array_equal(r.position, s.position)
        np.testing.assert_array_equal(r.points, s.points)


@pytest.mark.parametrize(("name", "frame", "stamp", "says"), [
    ("a b", "", 0, "only letters"),
    ("cam", "camera", 0, "camera frame"),
    ("neg", "", -1, "negative stamp"),
    ("late", "", 2**31 * 10**9, "int32 seconds"),
])
def test_bad_segments_are_refused_before_writing(name: str, frame: str, stamp: int,
                                                 says: str) -> None:
    seg = SegmentTrack(name=name, pose_topic="/x", points_topic=None, frame_id=frame,
                       stamps_ns=np.array([stamp, stamp + 1], dtype=np.int64),
                       quat_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)),
                       position=np.zeros((2, 3)))
    buf = io.BytesIO()
    with pytest.raises(LayoutError, match=says):
        write_default_mcap(buf, [seg])
    assert buf.getvalue() == b""
