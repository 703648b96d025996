"""``bgrerun inspect``: exit codes, one error line, the JSON contract, human output."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bgrerun.cli.main import main
from readers.records import SegmentTrack
from readers.writers import write_recording
from tests.readers.conftest import PROJECT_ROOT

KEYS = {"schema", "input", "container", "start_ns", "end_ns", "topics", "segments", "warnings"}


def test_json_contract(tmp_path: Path, segments: list[SegmentTrack],
                       capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_recording(tmp_path / "r.mcap", segments)
    out = tmp_path / "inspect.json"
    assert main(["inspect", str(rec), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) >= KEYS
    assert doc["schema"] == "bgrerun.inspect/1"
    assert doc["input"] == str(rec)
    assert doc["container"] == "mcap"
    assert isinstance(doc["start_ns"], int)
    assert doc["start_ns"] <= doc["end_ns"]
    for t in doc["topics"]:
        assert set(t) == {"topic", "type", "encoding", "count"}
    segs = {s["name"]: s for s in doc["segments"]}
    assert set(segs) == {"world", "car_1", "ped-2"}
    for s in doc["segments"]:
        assert set(s) == {"name", "pose_topic", "points_topic", "frames", "points"}
    assert segs["world"] == {"name": "world", "pose_topic": "/sfm/world/camera_pose",
                             "points_topic": "/sfm/world/points", "frames": 40, "points": 120}
    assert segs["ped-2"]["points_topic"] is None
    human = capsys.readouterr().out
    assert "segments:   3" in human
    assert "/sfm/car_1/camera_pose" in human


def test_json_to_stdout_only(tmp_path: Path, segments: list[SegmentTrack],
                             capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_recording(tmp_path / "r.bag", segments, layout="ros1bag")
    assert main(["inspect", str(rec), "--json", "-"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["container"] == "ros1bag"
    assert captured.err == ""


def test_no_segments_exit_0_and_says_why(tmp_path: Path, segments: list[SegmentTrack],
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_recording(tmp_path / "tf.mcap", segments, pose_type="TFMessage",
                          camera_frame="cam9")
    assert main(["inspect", str(rec)]) == 0
    out = capsys.readouterr().out
    assert "segments:   0" in out
    assert "no segment found" in out
    assert "not the camera frame 'camera'" in out
    assert main(["inspect", str(rec), "--camera-frame", "cam9", "--json", "-"]) == 0
    assert len(json.loads(capsys.readouterr().out)["segments"]) == 3


@pytest.mark.parametrize("kind", ["missing", "empty", "garbage", "truncated", "nometa"])
def test_unreadable_exit_2_one_line_no_output(tmp_path: Path, segments: list[SegmentTrack],
                                              capsys: pytest.CaptureFixture[str],
                                              kind: str) -> None:
    bad = tmp_path / "bad.mcap"
    if kind == "empty":
        bad.write_bytes(b"")
    elif kind == "garbage":
        bad.write_bytes(b"\x00garbage" * 100)
    elif kind == "truncated":
        src = write_recording(tmp_path / "src.mcap", segments)
        bad.write_bytes(src.read_bytes()[:-100])
    elif kind == "nometa":
        bad = tmp_path / "bagdir"
        bad.mkdir()
    out = tmp_path / "o.json"
    assert main(["inspect", str(bad), "--json", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"bgrerun: error: {bad}:")
    assert captured.out == ""
    assert not out.exists()
    assert list(tmp_path.glob(".o.json*")) == []


def test_bad_segment_argument_exit_2(tmp_path: Path, segments: list[SegmentTrack],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    rec = write_recording(tmp_path / "r.mcap", segments)
    assert main(["inspect", str(rec), "--segment", "oops"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == ["bgrerun: error: --segment: expected NAME=POSE_TOPIC[,POINTS_TOPIC], got "
                   "'oops'"]


def test_subprocess_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "x.db3"
    bad.write_bytes(b"SQLite format 3\x00" + b"\x01" * 3000)
    proc = subprocess.run(
        [sys.executable, "-m", "bgrerun.cli.main", "inspect", str(bad)],
        capture_output=True, text=True, cwd=PROJECT_ROOT, check=False,
        env={"PYTHONPATH": str(PROJECT_ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1
    assert proc.stderr.startswith(f"bgrerun: error: {bad}: ")


def test_real_inspect(real: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(real / "evo" / "ROS_example.bag"), "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {s["name"]: s["frames"] for s in doc["segments"]} == {
        "groundtruth": 12765, "ORB-SLAM": 8362, "S-PTAM": 5439}
    assert all(d["taken"] for d in doc["detections"])


def test_mcap_without_messages(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.writer import Writer

    p = tmp_path / "empty.mcap"
    with p.open("wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    assert main(["inspect", str(p), "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["topics"] == []
    assert doc["segments"] == []
    assert doc["start_ns"] is None
    assert doc["end_ns"] is None
    assert doc["warnings"] == ["no segment found: the recording holds no topics"]
