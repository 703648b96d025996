"""Every layout written by ``bgrerun.synth.writers`` reads back to what was written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bgrerun.synth.writers import CLOUD_LAYOUTS, COMPRESSIONS, combinations, write_recording
from readers import ReadOptions, SegmentSpec, load_mapping, open_recording
from readers.records import Recording, SegmentTrack
from tests.readers.conftest import target


def assert_same(
    rec: Recording,
    written: list[SegmentTrack],
    *,
    stamps: bool = True,
    points: bool = True,
) -> None:
    """Segments, stamps (exactly), poses (1e-9, ``q ~ -q``) and points as written."""
    assert sorted(rec.names) == sorted(s.name for s in written)
    for w in written:
        got = rec.segment(w.name)
        if stamps:
            np.testing.assert_array_equal(got.stamps_ns, w.stamps_ns)
        assert got.stamps_ns.dtype == np.int64
        assert bool(np.all(np.diff(got.stamps_ns) > 0))
        dots = np.abs(np.einsum("ij,ij->i", got.quat_xyzw, w.quat_xyzw))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)
        np.testing.assert_allclose(got.position, w.position, atol=1e-9, rtol=0)
        np.testing.assert_allclose(np.linalg.norm(got.quat_xyzw, axis=1), 1.0, atol=1e-12)
        if points:
            assert got.points.shape == w.points.shape
            np.testing.assert_allclose(got.points, w.points, atol=1e-9, rtol=0)
            assert (got.points_topic is None) == (w.points.shape[0] == 0)


@pytest.mark.parametrize(("layout", "pose_type", "points_type"), list(combinations()))
def test_every_layout_pose_and_points_type(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, pose_type: str, points_type: str
) -> None:
    path = write_recording(
        target(tmp_path, layout), segments, layout=layout, pose_type=pose_type,
        points_type=points_type,
    )
    rec = open_recording(path)
    if points_type == "none":
        segments = [
            SegmentTrack(s.name, "", None, s.frame_id, s.stamps_ns, s.quat_xyzw, s.position)
            for s in segments
        ]
    # PosesInFrame carries no per-pose stamps: the reader numbers the poses instead
    stamps = pose_type != "PosesInFrame"
    assert_same(rec, segments, stamps=stamps)
    if not stamps:
        for s in rec.segments:
            np.testing.assert_array_equal(s.stamps_ns, np.arange(s.frames))
    assert rec.provenance.path == str(path)
    assert all(d.taken for d in rec.detections if d.points_topic is None and d.pose_topic
               and d.name in rec.names and d.reason.startswith(("default", pose_type)))


@pytest.mark.parametrize(
    ("layout", "compression"),
    [(layout, c) for layout, comps in COMPRESSIONS.items() for c in comps],
)
def test_every_compression(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, compression: str
) -> None:
    fox = layout in ("mcap-json", "mcap-protobuf")
    path = write_recording(
        target(tmp_path, layout), segments, layout=layout, compression=compression,
        pose_type="PoseInFrame" if fox else "PoseStamped",
        points_type="PointCloud" if fox else "PointCloud2",
    )
    assert_same(open_recording(path), segments)


@pytest.mark.parametrize("layout", ["mcap-ros2", "mcap-ros1", "ros1bag", "ros2bag-sqlite3"])
@pytest.mark.parametrize("cloud_layout", CLOUD_LAYOUTS)
@pytest.mark.parametrize(("big_endian", "organised"), [(False, False), (True, False),
                                                        (False, True), (True, True)])
def test_cloud_layouts(
    tmp_path: Path,
    segments: list[SegmentTrack],
    *,
    layout: str,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
) -> None:
    path = write_recording(
        target(tmp_path, layout), segments, layout=layout, cloud_layout=cloud_layout,
        big_endian=big_endian, organised=organised,
    )
    assert_same(open_recording(path), segments)


@pytest.mark.parametrize("layout", ["mcap-json", "mcap-protobuf"])
@pytest.mark.parametrize("cloud_layout", CLOUD_LAYOUTS)
def test_foxglove_cloud_layouts(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, cloud_layout: str
) -> None:
    path = write_recording(
        target(tmp_path, layout), segments, layout=layout, pose_type="PoseInFrame",
        points_type="PointCloud", cloud_layout=cloud_layout,
    )
    assert_same(open_recording(path), segments)


@pytest.mark.parametrize(
    ("layout", "pose_type"),
    [("mcap-ros2", "PoseStamped"), ("mcap-ros2", "TFMessage"), ("ros1bag", "Odometry"),
     ("ros2bag-sqlite3", "TransformStamped"), ("mcap-ros1", "Path"),
     ("mcap-json", "FrameTransforms"), ("mcap-protobuf", "PoseInFrame")],
)
def test_segment_in_camera_is_inverted(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, pose_type: str
) -> None:
    fox = layout in ("mcap-json", "mcap-protobuf")
    path = write_recording(
        target(tmp_path, layout), segments, layout=layout, pose_type=pose_type,
        points_type="PointCloud" if fox else "PointCloud2", pose_direction="segment-in-camera",
    )
    assert_same(open_recording(path, ReadOptions(pose_direction="segment-in-camera")), segments)
    # read as camera-in-segment, the poses are the inverses: not what was written
    plain = open_recording(path)
    assert not np.allclose(plain.segment("world").position, segments[0].position, atol=1e-6)


@pytest.mark.parametrize(
    ("layout", "pose_type"),
    [("mcap-ros2", "TFMessage"), ("ros1bag", "TFMessage"), ("mcap-json", "FrameTransform"),
     ("mcap-protobuf", "FrameTransforms"), ("ros2bag-sqlite3", "PoseStamped")],
)
def test_tf_static_segments_and_distractors(
    tmp_path: Path, segments: list[SegmentTrack], layout: str, pose_type: str
) -> None:
    fox = layout in ("mcap-json", "mcap-protobuf")
    tf = pose_type != "PoseStamped"
    path = write_recording(
        target(tmp_path, layout), segments, layout=layout, pose_type=pose_type,
        points_type="PointCloud" if fox else "PointCloud2",
        tf_static_segments=["world"] if tf else (), distractors=True,
    )
    rec = open_recording(path)
    assert_same(rec, segments)
    if tf:
        assert rec.segment("world").pose_topic == "/tf_static"
        assert rec.segment("car_1").pose_topic == "/tf"
    distractor = [d for d in rec.detections if not d.taken and d.name == "world"
                  and "'base_link'" in d.reason]
    assert distractor, rec.detections
    assert "not the camera frame" in distractor[0].reason
    # /sfm/status is a std_msgs/String: not a candidate, not listed
    assert not any(d.pose_topic == "/sfm/status" for d in rec.detections)


@pytest.mark.parametrize("pose_type", ["TFMessage", "TransformStamped", "Odometry"])
def test_camera_frame_option(
    tmp_path: Path, segments: list[SegmentTrack], pose_type: str
) -> None:
    path = write_recording(tmp_path / "c.mcap", segments, pose_type=pose_type,
                           camera_frame="cam0", tf_group_by_stamp=False)
    assert_same(open_recording(path, ReadOptions(camera_frame="cam0")), segments)
    if pose_type == "TFMessage":
        rec = open_recording(path)
        assert rec.segments == ()
        assert any("no segment found" in w for w in rec.warnings)


def test_mcap_without_summary(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    path = write_recording(tmp_path / "ns.mcap", segments, mcap_summary=False, chunk_size=4096)
    assert_same(open_recording(path), segments)


@pytest.mark.parametrize("version", [8, 9])
def test_ros2bag_versions_and_bare_db3(
    tmp_path: Path, segments: list[SegmentTrack], version: int
) -> None:
    path = write_recording(tmp_path / "bag", segments, layout="ros2bag-sqlite3",
                           ros2bag_version=version)
    assert_same(open_recording(path), segments)
    (db3,) = path.glob("*.db3")
    rec = open_recording(db3)
    assert_same(rec, segments)
    assert rec.provenance.container == "ros2bag"


def test_bare_db3_with_message_compression(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    path = write_recording(tmp_path / "bag", segments, layout="ros2bag-sqlite3",
                           compression="zstd")
    (db3,) = path.glob("*.db3")
    assert_same(open_recording(db3), segments)


def test_poses_in_frame_warns_about_missing_stamps(tmp_path: Path,
                                                  segments: list[SegmentTrack]) -> None:
    path = write_recording(tmp_path / "p.mcap", segments, layout="mcap-json",
                           pose_type="PosesInFrame", points_type="none")
    rec = open_recording(path)
    assert any("no per-pose stamps" in w for w in rec.warnings)


@pytest.mark.parametrize("split", [False, True])
def test_points_latest_and_union(
    tmp_path: Path, segments: list[SegmentTrack], split: bool
) -> None:
    path = write_recording(tmp_path / "p.mcap", segments, points_repeat=3, points_split=split)
    latest = open_recording(path)
    union = open_recording(path, ReadOptions(points_mode="union"))
    for w in segments:
        if not w.points.shape[0]:
            continue
        parts = np.array_split(w.points, 3) if split else [w.points]
        np.testing.assert_allclose(latest.segment(w.name).points, parts[-1])
        np.testing.assert_allclose(union.segment(w.name).points, w.points)


def test_explicit_mapping_and_toml(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    pose_topics = {"world": "/cam/world_pose", "car_1": "/tracks/car", "ped-2": "/p"}
    points_topics = {"world": "/cloud/world", "car_1": "/cloud/car"}
    path = write_recording(tmp_path / "m.mcap", segments, pose_topics=pose_topics,
                           points_topics=points_topics)
    specs = tuple(
        SegmentSpec(f"s_{s.name}", pose_topics[s.name], points_topics.get(s.name))
        for s in segments
    )
    rec = open_recording(path, ReadOptions(segments=specs))
    renamed = [
        SegmentTrack(f"s_{s.name}", "", None, s.frame_id, s.stamps_ns, s.quat_xyzw, s.position,
                     s.points)
        for s in segments
    ]
    assert_same(rec, renamed)
    assert rec.segment("s_car_1").points_topic == "/cloud/car"
    toml = tmp_path / "map.toml"
    toml.write_text(
        'camera-frame = "camera"\npoints_mode = "latest"\n'
        'segment = ["s_world=/cam/world_pose,/cloud/world"]\n'
        '[segments.s_car_1]\npose = "/tracks/car"\npoints = "/cloud/car"\n'
        '[segments.s_ped-2]\npose = "/p"\n'
    )
    opts = load_mapping(toml)
    assert [s.name for s in opts.segments] == ["s_world", "s_car_1", "s_ped-2"]
    assert_same(open_recording(path, opts), renamed)


def test_partial_tracks_keep_their_own_stamps(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    rng = np.random.default_rng(3)
    keep = np.sort(rng.choice(25, size=12, replace=False))
    c = segments[1]
    sparse = SegmentTrack(c.name, "", None, c.frame_id, c.stamps_ns[keep], c.quat_xyzw[keep],
                          c.position[keep], c.points)
    segs = [segments[0], sparse, segments[2]]
    for layout in ("mcap-ros2", "ros2bag-mcap"):
        path = write_recording(target(tmp_path, layout, layout), segs, layout=layout,
                               pose_type="TFMessage")
        assert_same(open_recording(path), segs)


def test_progress_is_reported(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    calls: list[tuple[int, int]] = []
    path = write_recording(tmp_path / "g.mcap", segments)
    open_recording(path, progress=lambda done, total: calls.append((done, total)))
    assert calls
    assert calls[-1][0] == calls[-1][1]
