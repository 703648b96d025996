"""Segment discovery: names, preferences, points matching, reasons, options."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bgrerun.synth.writers import write_recording
from readers import (
    ReaderError,
    ReadOptions,
    SegmentSpec,
    build_options,
    load_mapping,
    open_recording,
    parse_segment_arg,
)
from readers.errors import OptionError
from readers.records import SegmentTrack
from tests.readers.rawmcap import pose_stamped_cdr, write_pose_mcap


def test_camera_pose_preferred_over_odometry(tmp_path: Path,
                                             segments: list[SegmentTrack]) -> None:
    a = write_recording(tmp_path / "a.mcap", segments, pose_type="PoseStamped")
    b = write_recording(tmp_path / "b.mcap", segments, pose_type="Odometry", points_type="none")
    # merge: copy b's odom topics into a by writing both through raw payloads
    from mcap.reader import make_reader
    from mcap.writer import Writer

    out = tmp_path / "both.mcap"
    with out.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="tests")
        for src in (a, b):
            with src.open("rb") as g:
                reader = make_reader(g)
                ids: dict[int, int] = {}
                for schema, channel, message in reader.iter_messages():
                    if channel.id not in ids:
                        assert schema is not None
                        sid = w.register_schema(schema.name, schema.encoding, schema.data)
                        ids[channel.id] = w.register_channel(channel.topic,
                                                             channel.message_encoding, sid)
                    w.add_message(ids[channel.id], log_time=message.log_time,
                                  data=message.data, publish_time=message.publish_time)
        w.finish()
    rec = open_recording(out)
    assert sorted(rec.names) == sorted(s.name for s in segments)
    for s in rec.segments:
        assert s.pose_topic == f"/sfm/{s.name}/camera_pose"
    odom = [d for d in rec.detections if d.pose_topic and d.pose_topic.endswith("/odom")]
    assert len(odom) == 3
    for d in odom:
        assert not d.taken
        assert "already taken from" in d.reason
        assert "camera_pose topic is preferred" in d.reason


def test_names_from_frame_ids_and_points_by_frame(tmp_path: Path,
                                                 segments: list[SegmentTrack]) -> None:
    # top-level topics: the segment name comes from the frame id; the points topic is
    # matched by its frame id
    w = segments[0]
    frames = [
        SegmentTrack("world", "", None, "map", w.stamps_ns, w.quat_xyzw, w.position, w.points)
    ]
    p = write_recording(tmp_path / "f.mcap", frames, pose_topics={"world": "/slam_pose"},
                        points_topics={"world": "/cloud"})
    rec = open_recording(p)
    assert rec.names == ("map",)
    seg = rec.segment("map")
    assert seg.pose_topic == "/slam_pose"
    assert seg.points_topic == "/cloud"
    assert seg.points.shape == w.points.shape
    (det,) = [d for d in rec.detections if d.taken]
    assert "frame id 'map'" in det.reason
    assert det.frames == w.frames
    assert det.points == w.points.shape[0]


def test_unmatched_points_topic_is_reported(tmp_path: Path,
                                            segments: list[SegmentTrack]) -> None:
    p = write_recording(tmp_path / "u.mcap", segments[:1], points_topics={"world": "/lidar"})
    rec = open_recording(p)
    # /lidar has frame id 'world' -> it matches by frame id
    assert rec.segment("world").points_topic == "/lidar"
    # no segment at all (TF to another camera frame): the points topics are listed unmatched
    p2 = write_recording(tmp_path / "v.mcap", segments[:1], pose_type="TFMessage",
                         camera_frame="cam9", points_topics={"world": "/x/lidar"})
    rec2 = open_recording(p2)
    assert rec2.segments == ()
    (det,) = [d for d in rec2.detections if d.points_topic == "/x/lidar"]
    assert not det.taken
    assert "no segment named 'x' or with frame id 'world'" in det.reason
    assert det.points == segments[0].points.shape[0]


def test_no_pose_topics_is_readable_and_says_why(tmp_path: Path) -> None:
    p = write_pose_mcap(tmp_path / "s.mcap", {"/chatter": [b"\x00\x01\x00\x00hello"]},
                        type_name="std_msgs/msg/String", schema="string data\n")
    rec = open_recording(p)
    assert rec.segments == ()
    assert rec.detections == ()
    assert any("no pose topics" in w for w in rec.warnings)
    assert rec.provenance.topics[0].count == 1


def test_empty_pose_topic_is_not_taken(tmp_path: Path) -> None:
    msg = pose_stamped_cdr(10**9, "a", (0, 0, 0), (0, 0, 0, 1))
    p = write_pose_mcap(tmp_path / "e.mcap", {"/sfm/a/camera_pose": [msg], "/sfm/b/camera_pose":
                                              []})
    rec = open_recording(p)
    assert rec.names == ("a",)
    (det,) = [d for d in rec.detections if d.name == "b"]
    assert not det.taken
    assert "no messages" in det.reason


def test_default_layout_reason_and_counts(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    p = write_recording(tmp_path / "d.mcap", segments)
    rec = open_recording(p)
    for d in rec.detections:
        assert d.taken
        assert "default layout /sfm/<seg>/camera_pose" in d.reason
        assert d.frames == rec.segment(d.name or "").frames


def test_explicit_mapping_lists_the_others(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    p = write_recording(tmp_path / "x.mcap", segments)
    rec = open_recording(p, ReadOptions(segments=(SegmentSpec("only", "sfm/world/camera_pose"),)))
    assert rec.names == ("only",)
    assert rec.segment("only").points_topic is None
    others = [d for d in rec.detections if not d.taken]
    assert {d.pose_topic for d in others} == {"/sfm/car_1/camera_pose", "/sfm/ped-2/camera_pose"}
    assert all("explicit mapping" in d.reason for d in others)


def test_explicit_tf_mapping(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    p = write_recording(tmp_path / "tf.mcap", segments, pose_type="TFMessage")
    spec = SegmentSpec("car_1", "/tf", "/sfm/car_1/points")
    rec = open_recording(p, ReadOptions(segments=(spec,)))
    s = rec.segment("car_1")
    np.testing.assert_array_equal(s.stamps_ns, segments[1].stamps_ns)
    assert s.points.shape == segments[1].points.shape


def test_parse_segment_arg() -> None:
    assert parse_segment_arg("a=/x") == SegmentSpec("a", "/x", None)
    assert parse_segment_arg("car-1= /x , /y") == SegmentSpec("car-1", "/x", "/y")
    for bad in ("a", "=/x", "a=", "a=/x,/y,/z", "a b=/x", "a.b=/x"):
        with pytest.raises(ReaderError) as info:
            parse_segment_arg(bad)
        # the option, not a flag: the CLI words it (bgrerun.messages)
        assert isinstance(info.value, OptionError)
        assert info.value.option == "segments"
        assert str(info.value).startswith("segments: ")
        with pytest.raises(ReaderError) as info:
            parse_segment_arg(bad, source="map.toml")
        assert str(info.value).startswith("map.toml: ")


def test_toml_mapping_errors(tmp_path: Path) -> None:
    cases = {
        "bad.toml": "segment = [\n",
        "keys.toml": 'colour = "red"\n',
        "dir.toml": 'pose-direction = "sideways"\n',
        "mode.toml": 'points-mode = "all"\n',
        "seg.toml": 'segment = ["nope"]\n',
        "tab.toml": "[segments.a]\nposes = '/x'\n",
    }
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(ReaderError) as info:
            load_mapping(p)
        assert str(info.value).startswith(str(p)), info.value
    with pytest.raises(ReaderError, match="not found"):
        load_mapping(tmp_path / "missing.toml")


def test_cli_flags_override_the_mapping(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text('camera_frame = "cam"\npose-direction = "segment-in-camera"\n'
                 'segment = ["a=/a"]\n')
    opts = build_options(mapping=p)
    assert opts == ReadOptions((SegmentSpec("a", "/a"),), "cam", "segment-in-camera", "latest")
    opts2 = build_options(mapping=p, segments=["b=/b,/c"], camera_frame="other",
                          points_mode="union")
    assert opts2 == ReadOptions((SegmentSpec("b", "/b", "/c"),), "other", "segment-in-camera",
                                "union")


def test_log_time_where_no_stamp(tmp_path: Path) -> None:
    import json

    from mcap.writer import Writer

    p = tmp_path / "j.mcap"
    with p.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="tests")
        sid = w.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
        cid = w.register_channel("/sfm/a/camera_pose", "json", sid)
        for i in range(4):
            msg: dict[str, object] = {"frame_id": "a", "pose": {
                "position": {"x": i, "y": 0, "z": 0},
                "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
            if i == 2:
                msg["timestamp"] = {"sec": 0, "nsec": 2500}
            w.add_message(cid, log_time=1000 * (i + 1), data=json.dumps(msg).encode(),
                          publish_time=0)
        w.finish()
    rec = open_recording(p)
    s = rec.segment("a")
    np.testing.assert_array_equal(s.stamps_ns, [1000, 2000, 2500, 4000])
    np.testing.assert_array_equal(s.position[:, 0], [0, 1, 2, 3])
    assert rec.provenance.profile == "json"


def test_all_zero_stamps_use_log_times(tmp_path: Path) -> None:
    msgs = [pose_stamped_cdr(0, "a", (i, 0, 0), (0, 0, 0, 1)) for i in range(3)]
    p = write_pose_mcap(tmp_path / "z.mcap", {"/sfm/a/camera_pose": msgs},
                        log_times={"/sfm/a/camera_pose": [10, 20, 30]})
    rec = open_recording(p)
    np.testing.assert_array_equal(rec.segment("a").stamps_ns, [10, 20, 30])
    assert any("stamps are zero" in w for w in rec.warnings)
