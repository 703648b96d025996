"""Bad input ends in :class:`ReaderError` naming the file and the problem; oddities warn."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bgrerun.synth.writers import write_recording
from readers import ReaderError, ReadOptions, SegmentSpec, open_recording
from readers.records import SegmentTrack
from tests.readers.conftest import make_segment, real_data_dir, target
from tests.readers.rawmcap import pose_stamped_cdr, write_pose_mcap


def _raises(path: Path, *words: str, options: ReadOptions | None = None) -> ReaderError:
    with pytest.raises(ReaderError) as info:
        open_recording(path, options or ReadOptions())
    err = info.value
    assert str(err).startswith(f"{path}: ")
    for w in words:
        assert w in str(err), str(err)
    return err


def test_missing_path(tmp_path: Path) -> None:
    _raises(tmp_path / "nope.mcap", "no such file")


def test_empty_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    _raises(p, "empty")


def test_wrong_format(tmp_path: Path) -> None:
    p = tmp_path / "notes.bag"
    p.write_text("hello, this is not a bag\n")
    _raises(p, "not a recording")


def test_directory_without_metadata(tmp_path: Path) -> None:
    d = tmp_path / "bagdir"
    d.mkdir()
    (d / "x.db3").write_bytes(b"")
    _raises(d, "metadata.yaml")


def test_bag_directory_with_missing_storage_file(tmp_path: Path,
                                                 segments: list[SegmentTrack]) -> None:
    d = write_recording(tmp_path / "bag", segments, layout="ros2bag-sqlite3")
    for f in d.glob("*.db3"):
        f.unlink()
    _raises(d, "missing")


def test_bad_metadata_yaml(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    d = write_recording(tmp_path / "bag", segments, layout="ros2bag-sqlite3")
    (d / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    _raises(d, "metadata.yaml")


def test_garbage_sqlite(tmp_path: Path) -> None:
    p = tmp_path / "x.db3"
    p.write_bytes(b"SQLite format 3\x00" + b"\xff" * 5000)
    _raises(p, "sqlite3")


def test_sqlite_without_rosbag_tables(tmp_path: Path) -> None:
    p = tmp_path / "other.db3"
    con = sqlite3.connect(p)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    _raises(p, "topics/messages")


@pytest.mark.parametrize("layout", ["mcap-ros2", "ros1bag", "mcap-json"])
@pytest.mark.parametrize("fraction", [0.0005, 0.3, 0.7, 0.999])
def test_truncated(tmp_path: Path, segments: list[SegmentTrack], layout: str,
                   fraction: float) -> None:
    fox = layout == "mcap-json"
    src = write_recording(target(tmp_path, layout, "src"), segments, layout=layout,
                          pose_type="PoseInFrame" if fox else "PoseStamped",
                          points_type="PointCloud" if fox else "PointCloud2")
    data = src.read_bytes()
    cut = tmp_path / f"cut{src.suffix}"
    cut.write_bytes(data[: max(1, int(len(data) * fraction))])
    _raises(cut, "trunc")


def test_mcap_chunk_bit_flip_fails_the_crc(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    src = write_recording(tmp_path / "a.mcap", segments, compression="none")
    data = bytearray(src.read_bytes())
    # a byte inside the first chunk's records (after magic, header and chunk header)
    data[400] ^= 0x10
    bad = tmp_path / "b.mcap"
    bad.write_bytes(bytes(data))
    _raises(bad, "CRC")


def test_inputs_are_never_modified(real: Path, tmp_path: Path) -> None:
    for name in ("evo/tf_example", "evo/nav2_turtlebot.mcap", "embag/test.bag"):
        src = real / name
        before = {p: p.stat().st_mtime_ns for p in [src, *src.rglob("*")]}
        open_recording(src)
        after = {p: p.stat().st_mtime_ns for p in [src, *src.rglob("*")]}
        assert before == after


def _one(**change: object) -> list[SegmentTrack]:
    rng = np.random.default_rng(11)
    s = make_segment(rng, "a", 10)
    fields = {
        "stamps_ns": s.stamps_ns, "quat_xyzw": s.quat_xyzw.copy(), "position": s.position.copy()
    }
    for k, v in change.items():
        fields[k] = v
    return [SegmentTrack("a", "", None, "a", fields["stamps_ns"], fields["quat_xyzw"],  # type: ignore[arg-type]
                         fields["position"])]  # type: ignore[arg-type]


@pytest.mark.parametrize("layout", ["mcap-ros2", "ros1bag", "ros2bag-sqlite3", "mcap-protobuf"])
def test_non_finite_position(tmp_path: Path, layout: str) -> None:
    segs = _one()
    segs[0].position[4, 1] = np.nan
    fox = layout == "mcap-protobuf"
    p = write_recording(target(tmp_path, layout), segs, layout=layout, points_type="none",
                        pose_type="PoseInFrame" if fox else "PoseStamped")
    err = _raises(p, "non-finite", "sample 4", "/sfm/a/camera_pose")
    assert err.topic == "/sfm/a/camera_pose"


def test_non_finite_quaternion_in_tf(tmp_path: Path) -> None:
    segs = _one()
    segs[0].quat_xyzw[2] = [np.inf, 0, 0, 1]
    p = write_recording(tmp_path / "t.mcap", segs, pose_type="TFMessage", points_type="none")
    _raises(p, "non-finite", "/tf")


def test_zero_quaternion(tmp_path: Path) -> None:
    segs = _one()
    segs[0].quat_xyzw[7] = 0.0
    p = write_recording(tmp_path / "z.bag", segs, layout="ros1bag", points_type="none")
    _raises(p, "zero quaternion", "sample 7")


def test_near_unit_quaternions_normalised_far_ones_warned(tmp_path: Path) -> None:
    segs = _one()
    q = segs[0].quat_xyzw
    q[1] *= 1.0 + 1e-7
    p = write_recording(tmp_path / "n.mcap", segs, points_type="none")
    rec = open_recording(p)
    assert rec.warnings == ()
    q[3] *= 2.0
    p2 = write_recording(tmp_path / "f.mcap", segs, points_type="none")
    rec2 = open_recording(p2)
    np.testing.assert_allclose(np.linalg.norm(rec2.segment("a").quat_xyzw, axis=1), 1.0)
    assert any("far from unit" in w and "1 of 10" in w for w in rec2.warnings)


def test_duplicate_stamps_dropped_with_a_warning(tmp_path: Path) -> None:
    segs = _one()
    stamps = segs[0].stamps_ns.copy()
    stamps[5] = stamps[4]
    segs = _one(stamps_ns=stamps)
    p = write_recording(tmp_path / "d.mcap", segs, points_type="none")
    rec = open_recording(p)
    s = rec.segment("a")
    assert s.frames == 9
    assert bool(np.all(np.diff(s.stamps_ns) > 0))
    assert any("1 samples with duplicate stamps dropped" in w for w in rec.warnings)


def test_unsorted_stamps_sorted_with_a_warning(tmp_path: Path) -> None:
    stamps = [5, 1, 3, 2, 4, 4]
    msgs = [pose_stamped_cdr(s * 10**9, "a", (s, 0, 0), (0, 0, 0, 1)) for s in stamps]
    p = write_pose_mcap(tmp_path / "u.mcap", {"/sfm/a/camera_pose": msgs})
    rec = open_recording(p)
    s = rec.segment("a")
    np.testing.assert_array_equal(s.stamps_ns, np.arange(1, 6) * 10**9)
    np.testing.assert_array_equal(s.position[:, 0], np.arange(1, 6))
    assert any("out of order" in w for w in rec.warnings)
    assert any("1 samples with duplicate" in w for w in rec.warnings)


def test_big_endian_cdr_and_varying_frame_ids(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    frames = ["a", "ab", "abcdefgh", "abc", "a" * 17, "a"]
    rows = []
    msgs = []
    for i in range(60):
        pos = rng.normal(size=3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        rows.append((pos, quat))
        msgs.append(pose_stamped_cdr((i + 1) * 10**8 + i, frames[i % len(frames)], pos, quat,
                                     big_endian=i % 7 == 3))
    p = write_pose_mcap(tmp_path / "be.mcap", {"/sfm/seg/camera_pose": msgs})
    s = open_recording(p).segment("seg")
    np.testing.assert_array_equal(s.position, np.array([r[0] for r in rows]))
    np.testing.assert_allclose(s.quat_xyzw, np.array([r[1] for r in rows]), atol=1e-15)
    np.testing.assert_array_equal(s.stamps_ns, (np.arange(60) + 1) * 10**8 + np.arange(60))
    assert s.frame_id == "a"


def test_short_cdr_message(tmp_path: Path) -> None:
    good = pose_stamped_cdr(10**9, "a", (0, 0, 0), (0, 0, 0, 1))
    p = write_pose_mcap(tmp_path / "s.mcap", {"/sfm/a/camera_pose": [good, good[:30]]})
    _raises(p, "too short", "message 1")


def test_unknown_cdr_encapsulation(tmp_path: Path) -> None:
    msg = bytearray(pose_stamped_cdr(10**9, "a", (0, 0, 0), (0, 0, 0, 1)))
    msg[1] = 0x07
    p = write_pose_mcap(tmp_path / "e.mcap", {"/sfm/a/camera_pose": [bytes(msg)]})
    _raises(p, "encapsulation")


def test_explicit_mapping_errors(tmp_path: Path, segments: list[SegmentTrack]) -> None:
    p = write_recording(tmp_path / "m.mcap", segments, distractors=True)
    _raises(p, "/nope", "not in the recording",
            options=ReadOptions(segments=(SegmentSpec("x", "/nope"),)))
    _raises(p, "not a pose type",
            options=ReadOptions(segments=(SegmentSpec("x", "/sfm/world/points"),)))
    _raises(p, "not a pose type",
            options=ReadOptions(segments=(SegmentSpec("x", "/sfm/status"),)))
    _raises(p, "not a points type",
            options=ReadOptions(segments=(SegmentSpec("x", "/sfm/world/camera_pose",
                                                      "/sfm/car_1/camera_pose"),)))
    _raises(p, "mapped twice", options=ReadOptions(segments=(
        SegmentSpec("x", "/sfm/world/camera_pose"), SegmentSpec("x", "/sfm/car_1/camera_pose"))))
    _raises(p, "no transform", "world->base_link",
            options=ReadOptions(segments=(SegmentSpec("x", "/tf"),)))


# ------------------------------------------------------------------ property-based mangling


def _corpus(base: Path) -> list[Path]:
    rng = np.random.default_rng(21)
    segs = [make_segment(rng, "a", 12, npoints=8), make_segment(rng, "b", 9)]
    out = []
    for i, (layout, kw) in enumerate([
        ("mcap-ros2", {}),
        ("mcap-ros2", {"compression": "lz4", "pose_type": "TFMessage"}),
        ("mcap-ros1", {"compression": "none", "pose_type": "Path"}),
        ("mcap-json", {"pose_type": "FrameTransforms", "points_type": "PointCloud"}),
        ("mcap-protobuf", {"pose_type": "PoseInFrame", "points_type": "PointCloud"}),
        ("ros1bag", {"compression": "bz2", "pose_type": "Odometry"}),
        ("ros1bag", {"compression": "lz4"}),
        ("ros2bag-sqlite3", {"pose_type": "TransformStamped"}),
        ("ros2bag-mcap", {}),
    ]):
        p = write_recording(target(base, layout, f"c{i}"), segs, layout=layout,
                            organised=layout == "mcap-ros2", **kw)
        out.append(next(x for x in p.iterdir() if x.suffix in (".db3", ".mcap"))
                   if p.is_dir() else p)
    real = real_data_dir()
    if real is not None:
        out += [real / "evo" / "tf_example.bag", real / "evo" / "nav2_turtlebot.mcap",
                real / "evo" / "tf_example" / "tf_example.db3"]
    return out


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[Path, bytes]]:
    base = tmp_path_factory.mktemp("corpus")
    return [(p, p.read_bytes()) for p in _corpus(base)]


@settings(max_examples=600, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    which=st.integers(min_value=0, max_value=1000),
    how=st.sampled_from(["truncate", "flip", "length"]),
    where=st.floats(min_value=0.0, max_value=1.0),
    value=st.integers(min_value=1, max_value=2**32 - 1),
)
def test_mangled_files_only_raise_reader_error(
    corpus: list[tuple[Path, bytes]], tmp_path: Path, *, which: int, how: str, where: float,
    value: int,
) -> None:
    src, data = corpus[which % len(corpus)]
    buf = bytearray(data)
    at = min(int(where * len(buf)), len(buf) - 1)
    if how == "truncate":
        buf = buf[:at]
    elif how == "flip":
        buf[at] ^= 1 << (value % 8)
    else:
        buf[at : at + 4] = value.to_bytes(4, "little")
    work = tmp_path / "m"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    if src.suffix == ".db3" and (src.parent / "metadata.yaml").is_file():
        shutil.copy(src.parent / "metadata.yaml", work / "metadata.yaml")
        (work / src.name).write_bytes(bytes(buf))
        path = work
    else:
        path = work / src.name
        path.write_bytes(bytes(buf))
    try:
        open_recording(path)
    except ReaderError as err:
        message = str(err)
    else:
        return
    assert message.startswith(str(path))


def test_our_own_bugs_are_not_reader_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    """Only a damaged recording becomes a ReaderError: a ValueError (KeyError, TypeError,
    ...) raised by our own code propagates, so the property above can fail; the same type
    raised inside a third-party library, or our decoders' CorruptRecord, is wrapped."""
    import fractions

    from readers import api
    from readers.errors import CorruptRecord

    path = tmp_path / "x.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(64))

    def ours(*args: object) -> None:  # a record built wrongly inside the readers
        from readers.records import SegmentTrack

        SegmentTrack(name="a bug of ours", pose_topic="/a", points_topic=None, frame_id="a",
                     stamps_ns=np.zeros(3, np.int64), quat_xyzw=np.zeros((2, 4)),
                     position=np.zeros((3, 3)))

    def theirs(*args: object) -> None:
        fractions.Fraction("not a number")  # ValueError raised in the standard library

    def corrupt(*args: object) -> None:
        raise CorruptRecord("length past the end")

    monkeypatch.setattr(api, "_read_inputs", ours)
    with pytest.raises(ValueError, match="a bug of ours") as bug:
        open_recording(path)
    assert not isinstance(bug.value, ReaderError)
    for fake, words in ((theirs, "ValueError"), (corrupt, "length past the end")):
        monkeypatch.setattr(api, "_read_inputs", fake)
        with pytest.raises(ReaderError, match=words):
            open_recording(path)
