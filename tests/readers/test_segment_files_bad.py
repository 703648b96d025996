"""Bad segment files and TF trees: one :class:`ReaderError` naming the file and the problem
(exit 2, one stderr line, nothing written from the CLI); oddities warn. Fuzzed like the
recording readers: truncations at every byte, flipped bytes, NaN rows, unsorted stamps."""

from __future__ import annotations

import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bgrerun.cli.main import main
from readers import ReaderError, ReadOptions, open_recording
from readers.file_writers import write_colmap_model, write_points, write_trajectory
from readers.records import SegmentTrack
from tests.readers.conftest import make_segment
from tests.readers.tfbag import write_edges

FUZZ = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


def _seg(name: str = "car", n: int = 30, npoints: int = 20) -> SegmentTrack:
    return make_segment(np.random.default_rng(5), name, n, npoints=npoints, jitter=False)


def _raises(path: Path | list[Path], *words: str, names: Path | None = None,
            options: ReadOptions | None = None) -> ReaderError:
    with pytest.raises(ReaderError) as info:
        open_recording(path, options or ReadOptions())
    text = str(info.value)
    first = names or (path[0] if isinstance(path, list) else path)
    assert text.startswith(f"{first}: "), text
    for w in words:
        assert w in text, text
    return info.value


def _read_or_error(path: Path, options: ReadOptions) -> str | None:
    """``None`` when the input reads, else the reader's message (any other exception
    fails the test)."""
    try:
        open_recording(path, options)
    except ReaderError as err:
        return str(err)
    return None


# ------------------------------------------------------------------ trajectories


def test_tum_cut_mid_line(tmp_path: Path) -> None:
    p = write_trajectory(tmp_path / "a.tum", _seg(), "tum")
    data = p.read_text()
    p.write_text(data[: data.rindex(" ") - 3])
    _raises(p, "line 31", "expected 8 numbers")


@pytest.mark.parametrize("fmt", ["tum", "kitti", "euroc"])
def test_nan_row_names_the_line(fmt: str, tmp_path: Path) -> None:
    p = write_trajectory(tmp_path / f"a.{fmt}", _seg(), fmt)
    lines = p.read_text().splitlines()
    k = 5
    sep = "," if fmt == "euroc" else " "
    toks = lines[k].split(sep)
    toks[2] = "nan"
    lines[k] = sep.join(toks)
    p.write_text("\n".join(lines) + "\n")
    _raises(p, f"line {k + 1}", "non-finite")


def test_word_among_numbers(tmp_path: Path) -> None:
    p = write_trajectory(tmp_path / "a.tum", _seg(), "tum")
    lines = p.read_text().splitlines()
    lines[10] = lines[10].replace(" ", " x1 ", 1).rsplit(" ", 1)[0]
    p.write_text("\n".join(lines) + "\n")
    _raises(p, "line 11", "'x1' is not a number")


def test_unsorted_stamps_are_sorted_with_a_warning(tmp_path: Path) -> None:
    seg = _seg()
    p = write_trajectory(tmp_path / "a.tum", seg, "tum", header=False)
    lines = p.read_text().splitlines()
    lines[3], lines[7] = lines[7], lines[3]
    p.write_text("\n".join(lines) + "\n")
    rec = open_recording(p)
    np.testing.assert_array_equal(rec.segments[0].stamps_ns, seg.stamps_ns)
    assert any("out of order" in w for w in rec.warnings)


def test_kitti_without_stamps(tmp_path: Path) -> None:
    p = write_trajectory(tmp_path / "a.txt", _seg(), "kitti", times_file=False)
    _raises(p, "--fps", "a_times.txt")
    rec = open_recording(p, ReadOptions(fps=10.0))
    assert rec.segments[0].stamps_ns[1] == 100_000_000


def test_kitti_times_file_of_another_length(tmp_path: Path) -> None:
    p = write_trajectory(tmp_path / "a.txt", _seg(), "kitti")
    times = p.with_name("a_times.txt")
    times.write_text("".join(times.read_text().splitlines(keepends=True)[:-2]))
    _raises(p, "28 times for the 30 poses", names=times)


def test_kitti_not_a_rotation(tmp_path: Path) -> None:
    p = write_trajectory(tmp_path / "a.txt", _seg(), "kitti")
    lines = p.read_text().splitlines()
    lines[2] = " ".join(["2"] * 12)
    p.write_text("\n".join(lines) + "\n")
    _raises(p, "line 3", "not a rotation")


def test_euroc_header_without_quaternion(tmp_path: Path) -> None:
    p = tmp_path / "data.csv"
    p.write_text("#timestamp [ns],p_x,p_y,p_z,a,b,c,d\n1,0,0,0,1,0,0,0\n2,0,0,0,1,0,0,0\n")
    _raises(p, "no column q..._w")


def test_zero_quaternion(tmp_path: Path) -> None:
    p = tmp_path / "a.tum"
    p.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 0\n")
    _raises(p, "zero quaternion", "line 2")


@pytest.mark.parametrize(("scale", "words"), [(1e154, "out of range"),
                                               (1e-200, "within")])
def test_extreme_magnitudes_are_refused_at_the_edge(scale: float, words: str,
                                                    tmp_path: Path) -> None:
    # the same rule as the recording readers: found here, not as a failed SVD in the scorer
    seg = _seg()
    moved = SegmentTrack(name=seg.name, pose_topic=seg.pose_topic, points_topic=None,
                         frame_id=seg.frame_id, stamps_ns=seg.stamps_ns,
                         quat_xyzw=seg.quat_xyzw, position=seg.position * scale)
    p = write_trajectory(tmp_path / "car.tum", moved, "tum")
    _raises(p, words, "segment 'car'")


def test_same_stem_twice(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    a = write_trajectory(tmp_path / "car.tum", _seg(), "tum")
    b = write_trajectory(tmp_path / "x" / "car.csv", _seg(), "euroc")
    _raises([a, b], "segment name 'car'", names=b)


def test_a_recording_with_segment_files(tmp_path: Path) -> None:
    a = write_trajectory(tmp_path / "car.tum", _seg(), "tum")
    m = tmp_path / "rec.mcap"
    m.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    _raises([a, m], "is read alone", names=m)


def test_points_files(tmp_path: Path) -> None:
    seg = _seg()
    p = write_trajectory(tmp_path / "a.tum", seg, "tum")
    ply = write_points(tmp_path / "a.ply", seg.points, binary=True)
    np.testing.assert_array_equal(open_recording(p).segments[0].points, seg.points)
    ply.write_bytes(ply.read_bytes()[:-5])
    _raises(p, "truncated", names=ply)
    ply.unlink()
    xyz = write_points(tmp_path / "a.xyz", seg.points)
    xyz.write_text(xyz.read_text().replace("\n", " inf\n", 1).replace(" inf", "", 0))
    lines = xyz.read_text().splitlines()
    lines[4] = "1 2 inf"
    xyz.write_text("\n".join(lines) + "\n")
    _raises(p, "line 5", "non-finite", names=xyz)


@FUZZ
@given(data=st.data())
def test_trajectory_fuzz(tmp_path: Path, data: st.DataObject) -> None:
    fmt = data.draw(st.sampled_from(["tum", "kitti", "euroc"]))
    p = write_trajectory(tmp_path / "f.txt", _seg(n=12), fmt)
    raw = bytearray(p.read_bytes())
    cut = data.draw(st.integers(1, len(raw)))
    raw = raw[:cut]
    for _ in range(data.draw(st.integers(0, 3))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.sampled_from(list(b"0-.e,n \n#\xff\x00")))
    p.write_bytes(bytes(raw))
    message = _read_or_error(p, ReadOptions(fps=10.0))
    assert message is None or message.startswith(str(p.parent)), message


# ------------------------------------------------------------------ COLMAP


def _model(tmp_path: Path, *, binary: bool) -> Path:
    seg = _seg()
    write_colmap_model(tmp_path / "m" / "car", seg, [f"{k:05d}.jpg" for k in range(seg.frames)],
                       binary=binary)
    write_colmap_model(tmp_path / "m" / "world", _seg("world"),
                       [f"{k:05d}.jpg" for k in range(seg.frames)], binary=binary)
    return tmp_path / "m"


def test_image_with_a_missing_camera(tmp_path: Path) -> None:
    root = _model(tmp_path, binary=False)
    images = root / "car" / "images.txt"
    images.write_text(images.read_text().replace(" 1 00003.jpg", " 7 00003.jpg"))
    _raises(root, "image 4 ('00003.jpg') references camera 7", "cameras: 1",
            options=ReadOptions(fps=30.0), names=images)


def test_unknown_camera_model_and_parameter_count(tmp_path: Path) -> None:
    root = _model(tmp_path, binary=False)
    cams = root / "car" / "cameras.txt"
    text = cams.read_text()
    cams.write_text(text.replace("PINHOLE", "PINHOLY"))
    _raises(root, "line 3", "unknown camera model", options=ReadOptions(fps=30.0), names=cams)
    cams.write_text(text.replace("PINHOLE", "OPENCV"))
    _raises(root, "OPENCV takes 8 parameters, got 4", options=ReadOptions(fps=30.0),
            names=cams)


def test_colmap_without_stamps(tmp_path: Path) -> None:
    root = _model(tmp_path, binary=True)
    _raises(root, "no stamp for image '00000.jpg'", "--fps", "timestamps.txt",
            names=root / "car" / "images.bin")


def test_colmap_names_that_are_times(tmp_path: Path) -> None:
    seg = _seg()
    names = [f"{int(s)}.png" for s in seg.stamps_ns]
    write_colmap_model(tmp_path / "car", seg, names)
    write_colmap_model(tmp_path / "world", _seg("world"), names)
    rec = open_recording(tmp_path)
    np.testing.assert_array_equal(rec.segment("car").stamps_ns, seg.stamps_ns)
    np.testing.assert_allclose(rec.segment("car").position, seg.position, atol=1e-9)


@pytest.mark.parametrize("kind", ["cameras", "images", "points3D"])
def test_binary_cut_at_every_record(kind: str, tmp_path: Path) -> None:
    root = _model(tmp_path, binary=True)
    f = root / "car" / f"{kind}.bin"
    raw = f.read_bytes()
    step = max(1, len(raw) // 150)
    for cut in [*range(0, len(raw), step), len(raw) - 1]:
        f.write_bytes(raw[:cut])
        _raises(root, options=ReadOptions(fps=30.0), names=f)
    f.write_bytes(raw + b"\x01")
    _raises(root, "unexpected bytes", options=ReadOptions(fps=30.0), names=f)


def test_binary_count_that_would_need_too_much(tmp_path: Path) -> None:
    root = _model(tmp_path, binary=True)
    f = root / "car" / "points3D.bin"
    f.write_bytes(struct.pack("<Q", 2**62) + f.read_bytes()[8:])
    _raises(root, "says 4611686018427387904", options=ReadOptions(fps=30.0), names=f)


@FUZZ
@given(data=st.data())
def test_colmap_fuzz(tmp_path: Path, data: st.DataObject) -> None:
    binary = data.draw(st.booleans())
    root = _model(tmp_path / f"f{data.draw(st.integers(0, 10**9))}", binary=binary)
    kind = data.draw(st.sampled_from(["cameras", "images", "points3D"]))
    f = root / "car" / f"{kind}.{'bin' if binary else 'txt'}"
    raw = bytearray(f.read_bytes())
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    f.write_bytes(bytes(raw[: data.draw(st.integers(1, len(raw)))]))
    message = _read_or_error(root, ReadOptions(fps=30.0))
    assert message is None or message.startswith(str(root)), message


def test_cli_bad_segment_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                          ) -> None:
    root = _model(tmp_path, binary=True)
    f = root / "car" / "images.bin"
    f.write_bytes(f.read_bytes()[:100])
    out = tmp_path / "a.json"
    assert main(["analyze", str(root), "--fps", "30", "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"bgrerun: error: {f}: ")
    assert "truncated" in err[0]
    assert not out.exists()
    assert main(["convert", str(root), str(tmp_path / "x.mcap"), "--fps", "30"]) == 2
    assert not (tmp_path / "x.mcap").exists()


# ------------------------------------------------------------------ TF trees


def _edge(parent: str, child: str, n: int = 30, *, static: bool = False, start: int = 10**9,
          period: int = 10**8) -> tuple[str, str, np.ndarray, np.ndarray, np.ndarray, bool]:
    rng = np.random.default_rng(abs(hash((parent, child))) % 2**32)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return (parent, child, start + np.arange(n, dtype=np.int64) * period, q,
            rng.normal(size=(n, 3)), static)


def test_tf_cycle_is_one_line(tmp_path: Path) -> None:
    bag = write_edges(tmp_path / "b", [_edge("a", "b"), _edge("b", "a"),
                                       _edge("b", "camera"), _edge("world", "camera")])
    rec = open_recording(bag)
    assert rec.names == ("world",)
    cyc = [d.reason for d in rec.detections if "cycle" in d.reason]
    assert len(cyc) == 1, cyc
    assert "TF cycle" in cyc[0]
    _raises(bag, "TF cycle", options=ReadOptions(segments=(_spec("a"),)))


def _spec(name: str) -> object:
    from readers import SegmentSpec

    return SegmentSpec(name=name, pose_topic="/tf")


def test_tf_disconnected_frame(tmp_path: Path) -> None:
    bag = write_edges(tmp_path / "b", [_edge("map", "odom"), _edge("odom", "base"),
                                       _edge("island", "rock"), _edge("world", "camera")])
    rec = open_recording(bag)
    assert rec.names == ("world",)
    (det,) = [d for d in rec.detections if d.name == "island"]
    assert "not on a TF chain down to 'camera'" in det.reason
    _raises(bag, "'island' is not connected to the camera frame 'camera'",
            options=ReadOptions(segments=(_spec("island"),)))
    _raises(bag, "frame 'nowhere' is in no transform",
            options=ReadOptions(segments=(_spec("nowhere"),)))


def test_tf_extrapolation_drops_frames_with_one_warning(tmp_path: Path) -> None:
    # the odometry stops half-way through the camera's stamps
    bag = write_edges(tmp_path / "b", [_edge("map", "base", n=15),
                                       _edge("base", "camera", n=30),
                                       _edge("world", "camera", n=30)])
    rec = open_recording(bag)
    seg = rec.segment("map")
    assert seg.frames == 15
    warns = [w for w in rec.warnings if "beyond its data" in w]
    assert len(warns) == 1, rec.warnings
    assert "'map' -> 'base': 15 of 30 camera stamps" in warns[0]


def test_tf_chain_with_no_common_time(tmp_path: Path) -> None:
    bag = write_edges(tmp_path / "b", [_edge("map", "base", n=10, start=10**12),
                                       _edge("base", "camera", n=10),
                                       _edge("world", "camera")])
    rec = open_recording(bag)
    (det,) = [d for d in rec.detections if d.name == "map"]
    assert not det.taken
    assert "no camera stamp lies within the data of every transform" in det.reason
    _raises(bag, "no extrapolation", options=ReadOptions(segments=(_spec("map"),)))


def test_tf_composition_is_the_product(tmp_path: Path) -> None:
    from scipy.spatial.transform import Rotation

    e1 = _edge("map", "odom", static=True)
    e2 = _edge("odom", "base")
    e3 = _edge("base", "camera", static=True)
    bag = write_edges(tmp_path / "b", [e1, e2, e3])
    seg = open_recording(bag).segment("map")
    k = 7
    r = (Rotation.from_quat(e1[3][0]) * Rotation.from_quat(e2[3][k]) *
         Rotation.from_quat(e3[3][0]))
    t = (Rotation.from_quat(e1[3][0]).apply(
        Rotation.from_quat(e2[3][k]).apply(e3[4][0]) + e2[4][k]) + e1[4][0])
    assert seg.stamps_ns[k] == e2[2][k]
    np.testing.assert_allclose(seg.position[k], t, atol=1e-12)
    assert abs(abs(float(np.dot(seg.quat_xyzw[k], r.as_quat()))) - 1.0) < 1e-12


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_tf_random_graphs(tmp_path: Path, data: st.DataObject) -> None:
    """Any graph of transforms (cycles, diamonds, islands, static and dynamic, disjoint
    times): a recording or one ReaderError; every TF segment taken is a root frame with a
    finite composed pose."""
    frames = ["a", "b", "c", "d", "camera"]
    pairs = data.draw(st.lists(st.tuples(st.sampled_from(frames), st.sampled_from(frames))
                               .filter(lambda pc: pc[0] != pc[1]), min_size=1, max_size=7,
                               unique=True))
    edges = [_edge(p, c, n=data.draw(st.integers(1, 12)), static=data.draw(st.booleans()),
                   start=10**9 + data.draw(st.integers(0, 10)) * 10**8) for p, c in pairs]
    bag = write_edges(Path(tempfile.mkdtemp(dir=tmp_path)) / "bag", edges)
    message = _read_or_error(bag, ReadOptions())
    if message is not None:
        assert message.startswith(str(bag)), message
        return
    rec = open_recording(bag)
    children = {c for _p, c in pairs}
    for seg in rec.segments:
        assert seg.name not in children, (seg.name, pairs)
        assert np.isfinite(seg.position).all()
        assert np.isfinite(seg.quat_xyzw).all()


def test_points_in_a_frame_fixed_to_the_root_are_moved_into_it(tmp_path: Path) -> None:
    """A static ``map -> world`` above the default layout's ``world -> camera``: the segment
    is ``map``, and ``world``'s points are moved into ``map``'s frame."""
    from rosbags.rosbag2 import Writer
    from scipy.spatial.transform import Rotation

    from tests.readers.tfbag import _T, _TS, _cloud, _tf

    rng = np.random.default_rng(2)
    static_q = Rotation.random(random_state=3).as_quat()
    static_t = np.array([1.0, -2.0, 0.5])
    cam = _edge("world", "camera")
    pts = rng.normal(size=(40, 3))
    bag = tmp_path / "b"
    with Writer(bag, version=9) as w:
        c_static = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=_TS)
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=_TS)
        c_pts = w.add_connection("/sfm/world/points", "sensor_msgs/msg/PointCloud2",
                                 typestore=_TS)
        w.write(c_static, 1, _TS.serialize_cdr(_T["tf2_msgs/msg/TFMessage"](
            transforms=[_tf(1, "map", "world", static_q, static_t)]), "tf2_msgs/msg/TFMessage"))
        for k, s in enumerate(cam[2]):
            w.write(c_tf, int(s), _TS.serialize_cdr(_T["tf2_msgs/msg/TFMessage"](
                transforms=[_tf(int(s), "world", "camera", cam[3][k], cam[4][k])]),
                "tf2_msgs/msg/TFMessage"))
        w.write(c_pts, int(cam[2][-1]), _TS.serialize_cdr(_cloud(int(cam[2][-1]), "world", pts),
                                                          "sensor_msgs/msg/PointCloud2"))
    rec = open_recording(bag)
    seg = rec.segment("map")
    r = Rotation.from_quat(static_q)
    np.testing.assert_allclose(seg.points, r.apply(pts) + static_t, atol=1e-12)
    np.testing.assert_allclose(seg.position, r.apply(cam[4]) + static_t, atol=1e-12)
    (det,) = [d for d in rec.detections if d.taken]
    assert "fixed to 'map' by static transforms, moved into it" in det.reason


def test_kitti_4x4_rows(tmp_path: Path) -> None:
    seg = _seg()
    p = write_trajectory(tmp_path / "a.txt", seg, "kitti")
    rows = [ln + " 0 0 0 1" for ln in p.read_text().splitlines()]
    p.write_text("\n".join(rows) + "\n")
    got = open_recording(p).segments[0]
    np.testing.assert_allclose(got.position, seg.position, atol=1e-12)
    rows[4] = rows[4][: rows[4].rindex(" 0 0 0 1")] + " 0 0 1 1"
    p.write_text("\n".join(rows) + "\n")
    _raises(p, "line 5", "not 0 0 0 1")
