"""Segment files (COLMAP models, TUM / KITTI / EuRoC trajectories) and TF trees, as a user
runs ``bgrerun analyze`` on them: a simulated scene written in each form gives the verdict
and the relative scales the default MCAP layout gives."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bgrerun.cli.main import main
from bgrerun.synth.generators import make_scene
from readers import open_recording
from readers.file_writers import seconds_text, write_colmap_model, write_points, write_trajectory
from readers.records import CameraIntrinsics, SegmentTrack
from readers.writers import write_recording
from tests.readers.tfbag import write_tf_tree_bag

RATE_HZ = 15.0
PERIOD = 1e9 / RATE_HZ


@pytest.fixture(scope="module")
def scene() -> Any:
    return make_scene("street", rng=np.random.default_rng(11), noise="realistic",
                      rate_hz=RATE_HZ)


def _analyze(args: list[str], out: Path) -> dict[str, Any]:
    assert main(["analyze", *args, "--json", str(out), "--quiet"]) == 0
    doc: dict[str, Any] = json.loads(out.read_text())
    return doc


def _scales(doc: dict[str, Any]) -> dict[str, float]:
    bg = doc["background"]
    return {k: v["relative_scale"] for k, v in doc["hypotheses"][bg]["objects"].items()}


@pytest.fixture(scope="module")
def baseline(scene: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("base")
    path = d / "scene.mcap"
    write_recording(path, scene.recording.segments, layout="mcap-ros2", cloud_layout="xyz64")
    doc = _analyze([str(path)], d / "a.json")
    assert doc["background"] == scene.truth.background
    return doc


def _same(doc: dict[str, Any], base: dict[str, Any], tol: float = 1e-6) -> None:
    assert doc["background"] == base["background"]
    assert doc["decided"] == base["decided"]
    got, want = _scales(doc), _scales(base)
    assert set(got) == set(want)
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=tol), k
    assert doc["confidence"] == pytest.approx(base["confidence"], abs=max(tol, 1e-9))


def _names(seg: SegmentTrack, t0: int) -> list[str]:
    idx = np.round((seg.stamps_ns - t0) / PERIOD).astype(np.int64)
    return [f"frame_{int(k):06d}.png" for k in idx]


def _write_colmap(scene: Any, root: Path, *, binary: bool, sparse: bool) -> Path:
    t0 = min(int(s.stamps_ns[0]) for s in scene.recording.segments)
    stamps: dict[str, int] = {}
    cam = CameraIntrinsics(width=1280, height=720, fx=900.0, fy=905.0, cx=640.5, cy=360.25,
                           model="OPENCV", distortion=(0.01, -0.002, 0.0003, 0.0001))
    for seg in scene.recording.segments:
        names = _names(seg, t0)
        stamps.update(zip(names, (int(v) for v in seg.stamps_ns), strict=True))
        where = root / seg.name / "sparse" / "0" if sparse else root / seg.name
        write_colmap_model(where, seg, names, binary=binary, camera=cam)
    (root / "timestamps.txt").write_text(
        "# image seconds\n" + "".join(f"{n} {seconds_text(v)}\n" for n, v in sorted(
            stamps.items())))
    return root


@pytest.mark.parametrize(("binary", "sparse"), [(False, False), (True, True)])
def test_colmap_models_give_the_same_verdict(scene: Any, baseline: dict[str, Any],
                                             tmp_path: Path, binary: bool, sparse: bool) -> None:
    root = _write_colmap(scene, tmp_path / "models", binary=binary, sparse=sparse)
    doc = _analyze([str(root)], tmp_path / "c.json")
    _same(doc, baseline)
    rec = open_recording(root)
    assert rec.intrinsics is not None
    assert (rec.intrinsics.fx, rec.intrinsics.cy, rec.intrinsics.model) == (900.0, 360.25,
                                                                            "OPENCV")
    assert rec.intrinsics.distortion == (0.01, -0.002, 0.0003, 0.0001)


def test_colmap_models_read_by_pycolmap_agree(scene: Any, tmp_path: Path) -> None:
    """pycolmap (COLMAP's own bindings) reads the models we write, and we read the models
    pycolmap writes, with the same poses: the parser follows COLMAP's format."""
    pycolmap = pytest.importorskip("pycolmap")
    root = _write_colmap(scene, tmp_path / "m", binary=True, sparse=False)
    seg = scene.recording.segments[0]
    rec = pycolmap.Reconstruction(str(root / seg.name))
    assert rec.num_images() == seg.frames
    assert rec.num_points3D() == seg.points.shape[0]
    ours = open_recording(root).segment(seg.name)
    by_name = {im.name: im for im in rec.images.values()}
    t0 = min(int(s.stamps_ns[0]) for s in scene.recording.segments)
    for k, name in enumerate(_names(seg, t0)):
        im = by_name[name]
        centre = np.asarray(im.projection_center())
        np.testing.assert_allclose(centre, ours.position[k], atol=1e-9)
        cam_from_world = im.cam_from_world() if callable(im.cam_from_world) else \
            im.cam_from_world
        r_world_from_cam = np.asarray(cam_from_world.rotation.matrix()).T
        from scipy.spatial.transform import Rotation

        np.testing.assert_allclose(Rotation.from_quat(ours.quat_xyzw[k]).as_matrix(),
                                   r_world_from_cam, atol=1e-9)
    # the other way: pycolmap writes text and binary, we read both
    for kind in ("text", "binary"):
        out = tmp_path / f"pc_{kind}" / seg.name
        out.mkdir(parents=True)
        rec.write_text(str(out)) if kind == "text" else rec.write_binary(str(out))
        (out.parent / "timestamps.txt").write_text((root / "timestamps.txt").read_text())
        again = open_recording([out]).segments[0]
        np.testing.assert_allclose(again.position, ours.position, atol=1e-9)
        np.testing.assert_array_equal(again.stamps_ns, ours.stamps_ns)
        np.testing.assert_allclose(np.sort(again.points, axis=0), np.sort(seg.points, axis=0),
                                   atol=1e-12)


def test_colmap_stamps_from_fps(scene: Any, baseline: dict[str, Any], tmp_path: Path) -> None:
    root = _write_colmap(scene, tmp_path / "models", binary=False, sparse=False)
    (root / "timestamps.txt").unlink()
    assert main(["analyze", str(root), "--json", str(tmp_path / "x.json")]) == 2
    doc = _analyze([str(root), "--fps", str(RATE_HZ)], tmp_path / "f.json")
    _same(doc, baseline)


@pytest.mark.parametrize("fmt", ["tum", "kitti", "euroc"])
def test_trajectory_files_give_the_same_verdict(fmt: str, scene: Any, baseline: dict[str, Any],
                                                tmp_path: Path) -> None:
    files = []
    for k, seg in enumerate(scene.recording.segments):
        suffix = {"tum": ".txt", "kitti": ".txt", "euroc": ".csv"}[fmt]
        path = write_trajectory(tmp_path / f"{seg.name}{suffix}", seg, fmt)
        if seg.points.shape[0]:
            # alternate the points formats: .xyz, ASCII .ply, binary .ply
            which = k % 3
            ext = ".xyz" if which == 0 else ".ply"
            write_points(path.with_suffix(ext), seg.points, binary=which == 2)
        files.append(path)
    if fmt == "kitti":
        # KITTI stamps are relative to each file's first pose: give the absolute ones
        for seg, path in zip(scene.recording.segments, files, strict=True):
            path.with_name(f"{path.stem}_times.txt").write_text(
                "".join(f"{seconds_text(int(v))}\n" for v in seg.stamps_ns))
    doc = _analyze([str(p) for p in files], tmp_path / "t.json")
    _same(doc, baseline)
    # a directory of them reads the same
    doc_dir = _analyze([str(tmp_path)], tmp_path.parent / f"{fmt}_dir.json")
    _same(doc_dir, baseline)


def test_formats_are_sniffed_from_content(scene: Any, tmp_path: Path) -> None:
    seg = scene.recording.segments[0]
    for fmt in ("tum", "kitti", "euroc"):
        path = write_trajectory(tmp_path / f"{fmt}.dat", seg, fmt, header=False)
        rec = open_recording(path, _fps_opts() if fmt == "kitti" else _opts())
        assert rec.provenance.topics[0].type == f"trajectory/{fmt}"
        np.testing.assert_allclose(rec.segments[0].position, seg.position, atol=1e-12)


def _opts() -> Any:
    from readers import ReadOptions

    return ReadOptions()


def _fps_opts() -> Any:
    from readers import ReadOptions

    return ReadOptions(fps=RATE_HZ)


def test_tf_tree_gives_the_same_verdict(scene: Any, baseline: dict[str, Any],
                                        tmp_path: Path) -> None:
    bag = write_tf_tree_bag(tmp_path / "tree", list(scene.recording.segments), seed=3)
    rec = open_recording(bag)
    assert sorted(rec.names) == sorted(s.name for s in scene.recording.segments)
    for seg in scene.recording.segments:
        got = rec.segment(seg.name)
        np.testing.assert_array_equal(got.stamps_ns, seg.stamps_ns)
        np.testing.assert_allclose(got.position, seg.position, atol=1e-9)
        dots = np.abs(np.einsum("ij,ij->i", got.quat_xyzw, seg.quat_xyzw))
        np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    reasons = [d.reason for d in rec.detections if d.taken]
    assert any("_odom (static) -> " in r and "_cam_link (static) -> camera (dynamic)" in r
               for r in reasons), reasons
    doc = _analyze([str(bag)], tmp_path / "tf.json")
    _same(doc, baseline)


def test_tf_tree_interpolated_between_stamps(scene: Any, baseline: dict[str, Any],
                                             tmp_path: Path) -> None:
    """The odometry edge stamped half a frame off the camera's: interpolated (SLERP),
    close to the truth, same verdict."""
    bag = write_tf_tree_bag(tmp_path / "tree", list(scene.recording.segments), seed=4,
                            offset_ns=int(PERIOD / 2))
    rec = open_recording(bag)
    for seg in scene.recording.segments:
        got = rec.segment(seg.name)
        np.testing.assert_array_equal(got.stamps_ns, seg.stamps_ns)
        scale = float(np.ptp(seg.position, axis=0).max())
        assert float(np.abs(got.position - seg.position).max()) < 0.05 * scale
    doc = _analyze([str(bag)], tmp_path / "tf.json")
    assert doc["background"] == baseline["background"]


def test_convert_then_analyze_gives_the_same_verdict(scene: Any, baseline: dict[str, Any],
                                                     tmp_path: Path) -> None:
    root = _write_colmap(scene, tmp_path / "models", binary=True, sparse=False)
    out = tmp_path / "converted.mcap"
    assert main(["convert", str(root), str(out), "--quiet"]) == 0
    doc = _analyze([str(out)], tmp_path / "c.json")
    _same(doc, baseline)
    rec = open_recording(out)
    assert all(s.pose_topic == f"/sfm/{s.name}/camera_pose" for s in rec.segments)
    # a TF tree converted: the composed poses, in the default layout
    bag = write_tf_tree_bag(tmp_path / "tree", list(scene.recording.segments), seed=5)
    out2 = tmp_path / "tree.mcap"
    assert main(["convert", str(bag), str(out2), "--quiet"]) == 0
    _same(_analyze([str(out2)], tmp_path / "t.json"), baseline)


def test_convert_refuses_to_overwrite_an_input(scene: Any, tmp_path: Path, capsys: Any) -> None:
    seg = scene.recording.segments[0]
    a = write_trajectory(tmp_path / "a.tum", seg, "tum")
    b = write_trajectory(tmp_path / "b.tum", seg, "tum")
    write_points(tmp_path / "a.xyz", seg.points)
    before = (a.read_bytes(), (tmp_path / "a.xyz").read_bytes())
    for target in (b, tmp_path / "a.xyz"):
        assert main(["convert", str(a), str(b), str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert all(e.startswith("bgrerun: error: ") for e in err)
    assert (a.read_bytes(), (tmp_path / "a.xyz").read_bytes()) == before


def test_inspect_says_what_it_took_from_each_file(scene: Any, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    segs = scene.recording.segments
    a = write_trajectory(tmp_path / "a.csv", segs[0], "euroc")
    write_points(tmp_path / "a.ply", segs[0].points)
    b = write_trajectory(tmp_path / "b.tum", segs[1], "tum")
    assert main(["inspect", str(a), str(b), "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["container"] == "trajectory"
    assert doc["input"] == f"{a}, {b}"
    assert [t["type"] for t in doc["topics"]] == ["trajectory/euroc", "points/ply",
                                                  "trajectory/tum"]
    assert [s["name"] for s in doc["segments"]] == ["a", "b"]
    assert doc["segments"][0]["points"] == segs[0].points.shape[0]
    reasons = [d["reason"] for d in doc["detections"]]
    assert reasons[0].startswith("EuRoC/ASL CSV trajectory a.csv (sniffed from its content)")
    assert "points from a.ply" in reasons[0]
    assert "no points file (b.ply or b.xyz)" in reasons[1]
    assert doc["intrinsics"] is None
    root = _write_colmap(scene, tmp_path / "m", binary=False, sparse=True)
    assert main(["inspect", str(root)]) == 0
    text = capsys.readouterr().out
    assert "intrinsics: OPENCV 1280x720, fx 900 fy 905 cx 640.5 cy 360.25" in text
    assert "world-to-camera poses inverted; stamps from" in text
