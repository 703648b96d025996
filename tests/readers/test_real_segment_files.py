"""Real trajectory files (TUM freiburg1_xyz ground truth, KITTI 00 ground truth) and a real
TF tree (evo's tf_example bag) read as segments."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from bgrerun.cli.main import main
from readers import ReadOptions, SegmentSpec, open_recording
from readers.file_writers import write_trajectory
from readers.records import SegmentTrack


def _moved_copy(seg: SegmentTrack, scale: float, seed: int) -> SegmentTrack:
    """The same camera path in another frame and scale (what a second reconstruction of the
    same rigid body gives)."""
    rng = np.random.default_rng(seed)
    g = Rotation.random(random_state=int(rng.integers(1 << 30)))
    d = rng.normal(size=3) * 3
    return SegmentTrack(
        name="copy", pose_topic="", points_topic=None, frame_id="copy",
        stamps_ns=seg.stamps_ns, quat_xyzw=(g * Rotation.from_quat(seg.quat_xyzw)).as_quat(),
        position=scale * g.apply(seg.position) + d)


@pytest.mark.parametrize(("name", "fmt", "frames"), [
    ("freiburg1_xyz-groundtruth.txt", "tum", 3000),
    ("KITTI_00_gt.txt", "kitti", 4541),
])
def test_real_trajectory_and_a_moved_copy_are_one_body(
    real: Path, tmp_path: Path, name: str, fmt: str, frames: int
) -> None:
    path = real / "evo" / name
    rec = open_recording(path)
    (seg,) = rec.segments
    assert seg.frames == frames
    assert rec.provenance.topics[0].type == f"trajectory/{fmt}"
    if fmt == "tum":
        assert seg.stamps_ns[0] == 1_305_031_098_665_900_000  # exact from '1305031098.6659'
        np.testing.assert_allclose(seg.position[0], [1.3563, 0.6305, 1.6380])
    else:
        assert seg.stamps_ns[1] == 103_735_900  # KITTI_00_gt_times.txt beside it
        np.testing.assert_allclose(seg.position[1], [-4.690294e-02, -2.839928e-02, 8.586941e-01])
    copy = write_trajectory(tmp_path / "copy.txt", _moved_copy(seg, 0.4, 1), fmt)
    if fmt == "kitti":
        # the copy's times: the same as the original's
        copy.with_name("copy_times.txt").write_text(
            (real / "evo" / "KITTI_00_gt_times.txt").read_text())
    out = tmp_path / "a.json"
    assert main(["analyze", str(path), str(copy), "--json", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["decided"]
    assert doc["method"] == "single-body"
    (body,) = doc["co_moving"]
    assert sorted(body) == sorted([path.stem, "copy"])
    bg = doc["background"]
    other = "copy" if bg == path.stem else path.stem
    want = 0.4 if bg == "copy" else 1 / 0.4
    got = doc["hypotheses"][bg]["objects"][other]["relative_scale"]
    assert got == pytest.approx(want, rel=1e-3)


def test_tf_example_composes_odom_base_footprint_base_link(real: Path) -> None:
    bag = real / "evo" / "tf_example.bag"
    rec = open_recording(bag, ReadOptions(camera_frame="base_link"))
    seg = rec.segment("odom")
    (det,) = [d for d in rec.detections if d.taken]
    assert "odom -> base_footprint (dynamic) -> base_link (static)" in det.reason
    # the composition by hand, from rosbags' own decoding
    dyn: list[tuple[int, np.ndarray, np.ndarray]] = []
    static = None
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            for tf in msg.transforms:
                r, t = tf.transform.rotation, tf.transform.translation
                item = (tf.header.stamp.sec * 10**9 + tf.header.stamp.nanosec,
                        np.array([r.x, r.y, r.z, r.w]), np.array([t.x, t.y, t.z]))
                if (tf.header.frame_id.strip("/"), tf.child_frame_id.strip("/")) == \
                        ("odom", "base_footprint"):
                    dyn.append(item)
                elif tf.child_frame_id.strip("/") == "base_link":
                    static = item
    assert static is not None
    dyn.sort(key=lambda x: x[0])
    stamps = np.array([d[0] for d in dyn])
    np.testing.assert_array_equal(seg.stamps_ns, np.unique(stamps))
    for k in (0, len(dyn) // 2, len(dyn) - 1):
        s, q, t = dyn[k]
        i = int(np.searchsorted(seg.stamps_ns, s))
        r = Rotation.from_quat(q)
        want_pos = r.apply(static[2]) + t
        want_rot = r * Rotation.from_quat(static[1])
        np.testing.assert_allclose(seg.position[i], want_pos, atol=1e-12)
        assert abs(abs(float(np.dot(seg.quat_xyzw[i], want_rot.as_quat()))) - 1) < 1e-12
    # the ROS 2 copy of the same bag composes to the same poses; explicitly mapped too
    again = open_recording(real / "evo" / "tf_example",
                           ReadOptions(camera_frame="base_link",
                                       segments=(SegmentSpec("odom", "/tf"),)))
    np.testing.assert_allclose(again.segment("odom").position, seg.position, atol=1e-12)


def test_inspect_explains_the_chain_and_the_files(real: Path, capsys: pytest.CaptureFixture[str]
                                                  ) -> None:
    assert main(["inspect", str(real / "evo" / "tf_example.bag"), "--camera-frame",
                 "base_link"]) == 0
    text = capsys.readouterr().out
    assert "TF chain odom -> base_footprint (dynamic) -> base_link (static)" in text
    assert main(["inspect", str(real / "evo" / "KITTI_00_gt.txt")]) == 0
    text = capsys.readouterr().out
    assert "KITTI trajectory KITTI_00_gt.txt (sniffed from its content)" in text
    assert "stamps from times file KITTI_00_gt_times.txt" in text
