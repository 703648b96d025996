"""Real recordings from ../shared/data/real (see its README): topic counts, segments, clouds.

Point counts are computed independently (rosbags / mcap_ros1 deserialisation + numpy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from readers import ReadOptions, SegmentSpec, open_recording

README_COUNTS: dict[str, dict[str, int]] = {
    "evo/ROS_example.bag": {"ORB-SLAM": 8362, "S-PTAM": 5439, "groundtruth": 12765},
    "evo/tf_example.bag": {"/tf": 517, "/tf_static": 1},
    "evo/tf_example": {"/tf": 517, "/tf_static": 1},
    "robot_localization/test1.bag": {
        "/fix": 989, "/husky_velocity_controller/odom": 3952, "/imu/data": 11865,
    },
    "robot_localization/test2.bag": {"/imu/data": 3061, "/jackal_velocity_controller/odom": 3060},
    "embag/test.bag": {
        "/base_pose_ground_truth": 5, "/base_scan": 5, "/luminar_pointcloud": 5,
    },
    "embag/test_2.bag": {"chatter": 2},
    "evo/nav2_turtlebot.mcap": {"/amcl_pose": 135, "/odom": 2639, "/tf": 5422, "/tf_static": 1},
    "pointcloudset/test.mcap": {
        "/img_node/intensity_image": 2, "/img_node/noise_image": 2, "/img_node/range_image": 2,
        "/os1_cloud_node/imu": 17, "/os1_cloud_node/points": 2, "/os1_node/imu_packets": 17,
        "/os1_node/lidar_packets": 206, "/rosout": 12, "/rosout_agg": 12, "/tf_static": 1,
    },
}

SEGMENTS: dict[str, dict[str, int]] = {
    "evo/ROS_example.bag": {"groundtruth": 12765, "ORB-SLAM": 8362, "S-PTAM": 5439},
    "robot_localization/test1.bag": {"husky_velocity_controller": 3952},
    "robot_localization/test2.bag": {"jackal_velocity_controller": 3060},
    "evo/nav2_turtlebot.mcap": {"map": 135, "odom": 2639},
    "embag/test.bag": {"odom": 5},
    "evo/tf_example.bag": {},
    "embag/test_2.bag": {},
    "pointcloudset/test.mcap": {},
}


@pytest.mark.parametrize("name", sorted(README_COUNTS))
def test_topic_counts_match_the_readme(real: Path, name: str) -> None:
    rec = open_recording(real / name)
    counts: dict[str, int] = {}
    for t in rec.provenance.topics:
        counts[t.topic] = counts.get(t.topic, 0) + t.count
    assert counts == README_COUNTS[name]
    assert rec.provenance.start_ns is not None
    assert rec.provenance.end_ns is not None
    assert rec.provenance.start_ns <= rec.provenance.end_ns


@pytest.mark.parametrize("name", sorted(SEGMENTS))
def test_auto_detected_segments(real: Path, name: str) -> None:
    rec = open_recording(real / name)
    assert {s.name: s.frames for s in rec.segments} == SEGMENTS[name]
    for s in rec.segments:
        assert bool(np.all(np.diff(s.stamps_ns) > 0))
        np.testing.assert_allclose(np.linalg.norm(s.quat_xyzw, axis=1), 1.0, atol=1e-12)
        assert s.points.shape == (0, 3)
    if not SEGMENTS[name]:
        assert any(w.startswith("no segment found") for w in rec.warnings)


def test_ros_example_matches_rosbags(real: Path) -> None:
    from rosbags.highlevel import AnyReader

    path = real / "evo" / "ROS_example.bag"
    rec = open_recording(path)
    assert rec.provenance.container == "ros1bag"
    with AnyReader([path]) as reader:
        for conn in reader.connections:
            rows = []
            for _c, _t, raw in reader.messages(connections=[conn]):
                m = reader.deserialize(raw, conn.msgtype)
                p, q = m.pose.position, m.pose.orientation
                rows.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                             (p.x, p.y, p.z, q.x, q.y, q.z, q.w)))
            rows.sort(key=lambda r: r[0])
            seg = rec.segment(conn.topic)
            np.testing.assert_array_equal(seg.stamps_ns, np.array([r[0] for r in rows]))
            vals = np.array([r[1] for r in rows])
            np.testing.assert_array_equal(seg.position, vals[:, :3])
            quat = vals[:, 3:] / np.linalg.norm(vals[:, 3:], axis=1, keepdims=True)
            np.testing.assert_allclose(seg.quat_xyzw, quat, atol=1e-15)
            assert seg.frame_id == conn.topic


def test_tf_example_bag_and_ros2_dir_are_identical(real: Path) -> None:
    opts = ReadOptions(camera_frame="base_footprint")
    bag = open_recording(real / "evo" / "tf_example.bag", opts)
    bag2 = open_recording(real / "evo" / "tf_example", opts)
    db3 = open_recording(real / "evo" / "tf_example" / "tf_example.db3", opts)
    assert bag.names == bag2.names == db3.names == ("odom",)
    for other in (bag2, db3):
        a, b = bag.segment("odom"), other.segment("odom")
        assert a.frames == b.frames == 517
        np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
        np.testing.assert_array_equal(a.quat_xyzw, b.quat_xyzw)
        np.testing.assert_array_equal(a.position, b.position)
        assert a.pose_topic == b.pose_topic == "/tf"
    assert bag.provenance.container == "ros1bag"
    assert bag2.provenance.container == "ros2bag"
    assert bag2.provenance.profile == "sqlite3"


def _finite(xyz: np.ndarray) -> int:
    return int(np.isfinite(xyz).all(axis=1).sum())


def test_embag_padded_cloud(real: Path) -> None:
    from rosbags.highlevel import AnyReader

    path = real / "embag" / "test.bag"
    latest: tuple[int, int] | None = None
    every: list[np.ndarray] = []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == "/luminar_pointcloud"]
        for _c, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conns[0].msgtype)
            assert m.point_step == 32
            rows = m.data.reshape(m.height * m.width, m.point_step)
            xyz = rows[:, :12].copy().view("<f4").astype(np.float64)
            every.append(xyz[np.isfinite(xyz).all(axis=1)])
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            if latest is None or stamp >= latest[0]:
                latest = (stamp, _finite(xyz))
    assert latest is not None
    spec = SegmentSpec("gt", "/base_pose_ground_truth", "/luminar_pointcloud")
    rec = open_recording(path, ReadOptions(segments=(spec,)))
    seg = rec.segment("gt")
    assert seg.points.shape == (latest[1], 3)
    assert seg.frames == 5
    union = open_recording(path, ReadOptions(segments=(spec,), points_mode="union"))
    expected = np.unique(np.concatenate(every), axis=0).shape[0]
    assert union.segment("gt").points.shape == (expected, 3)
    # auto-detection lists the unmatched cloud with its point count and the reason
    auto = open_recording(path)
    (det,) = [d for d in auto.detections if d.points_topic == "/luminar_pointcloud"]
    assert not det.taken
    assert det.points == latest[1]
    assert "luminar_lidar" in det.reason


def test_pointcloudset_organised_ros1_mcap_cloud(real: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory

    path = real / "pointcloudset" / "test.mcap"
    counts: list[tuple[int, int]] = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, msg in reader.iter_decoded_messages(topics=["/os1_cloud_node/points"]):
            assert (msg.height, msg.width, msg.point_step) == (64, 2048, 48)
            rows = np.frombuffer(msg.data, np.uint8).reshape(-1, msg.point_step)
            xyz = rows[:, :12].copy().view("<f4")
            stamp = msg.header.stamp.secs * 1_000_000_000 + msg.header.stamp.nsecs
            counts.append((stamp, _finite(xyz)))
    expected = max(counts)[1]
    opts = ReadOptions(
        camera_frame="os1_lidar",
        segments=(SegmentSpec("os1_sensor", "/tf_static", "/os1_cloud_node/points"),),
    )
    rec = open_recording(path, opts)
    assert rec.provenance.container == "mcap"
    assert rec.provenance.profile == "ros1"
    seg = rec.segment("os1_sensor")
    assert seg.points.shape == (expected, 3)
    assert seg.frames == 1
    assert seg.frame_id == "os1_sensor"


def test_nav2_odometry_matches_rosbags(real: Path) -> None:
    from rosbags.highlevel import AnyReader

    path = real / "evo" / "nav2_turtlebot.mcap"
    rec = open_recording(path, ReadOptions(camera_frame="base_link"))
    # TF map -> odom -> base_link is a chain from the root 'map' ('odom' has a parent, so it
    # is a link, not a segment); the /amcl_pose topic is preferred for 'map'
    odom = rec.segment("odom")
    assert odom.pose_topic == "/odom"
    assert rec.segment("map").pose_topic == "/amcl_pose"
    (tf_det,) = [d for d in rec.detections if d.name == "map" and d.pose_topic == "/tf"]
    assert not tf_det.taken
    assert "already taken from /amcl_pose" in tf_det.reason
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == "/odom"]
        pos = []
        for _c, _t, raw in reader.messages(connections=conns):
            p = reader.deserialize(raw, conns[0].msgtype).pose.pose.position
            pos.append((p.x, p.y, p.z))
    np.testing.assert_array_equal(odom.position, np.array(pos))


def test_robot_localization_odometry(real: Path) -> None:
    for name, seg_name in (("test1.bag", "husky_velocity_controller"),
                           ("test2.bag", "jackal_velocity_controller")):
        rec = open_recording(real / "robot_localization" / name)
        seg = rec.segment(seg_name)
        assert seg.frame_id == "odom"
        (det,) = [d for d in rec.detections if d.taken]
        assert "Odometry" in det.reason
        assert "base_link" in det.reason
    rec2 = open_recording(real / "robot_localization" / "test2.bag")
    assert rec2.segment("jackal_velocity_controller").stamps_ns[0] < 60 * 10**9  # sim time
