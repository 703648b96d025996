"""Images beside the segments: written in every layout, found, listed, checked, streamed, and
registered with the segments' own poses."""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bgrerun.synth.generators import make_scene
from bgrerun.synth.video import SceneRenderer
from readers import load_mapping, open_recording
from readers.images import stream_images
from readers.records import Recording
from readers.writers import LAYOUTS, Video, write_recording

FRAMES = 60
BGRERUN = str(Path(sys.executable).parent / "bgrerun")


@pytest.fixture(scope="module")
def scene() -> Any:
    """A clean scene: the segments' poses are the true camera's, so projection is exact."""
    return make_scene("demo", rng=np.random.default_rng(4), noise="clean", frames=FRAMES,
                      largest_is_background=False)


@pytest.fixture(scope="module")
def renderer(scene: Any) -> SceneRenderer:
    return SceneRenderer(scene)


def _path(where: Path, layout: str) -> Path:
    return where / (f"rec-{layout}" + (".mcap" if layout.startswith("mcap") else
                                       ".bag" if layout == "ros1bag" else ""))


@pytest.fixture(scope="module")
def written(scene: Any, renderer: SceneRenderer,
            tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    where = tmp_path_factory.mktemp("images")
    out = {}
    for layout in LAYOUTS:
        pose_type = "PoseInFrame" if layout in ("mcap-json", "mcap-protobuf") else "PoseStamped"
        points_type = "PointCloud" if layout in ("mcap-json", "mcap-protobuf") else "PointCloud2"
        out[layout] = write_recording(_path(where, layout), scene.recording.segments,
                                      layout=layout, pose_type=pose_type,
                                      points_type=points_type, video=renderer.video())
    return out


@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_layout_carries_the_video(layout: str, written: dict[str, Path],
                                        renderer: SceneRenderer) -> None:
    rec = open_recording(written[layout])
    assert rec.intrinsics is not None
    intr = renderer.intr
    assert (rec.intrinsics.width, rec.intrinsics.height) == (intr.width, intr.height)
    assert rec.intrinsics.fx == pytest.approx(intr.fx)
    assert rec.intrinsics.cy == pytest.approx(intr.cy)
    roles = {t.topic: (t.role, t.count, t.encoding, t.frame_id) for t in rec.images}
    assert roles == {
        "/camera/image/compressed": ("image", FRAMES, "jpeg", "camera"),
        "/camera/mask": ("mask", FRAMES, "mono8", "camera"),
        "/camera/camera_info": ("camera_info", FRAMES, "plumb_bob", "camera"),
    }
    assert rec.video_topic == "/camera/image/compressed"
    assert rec.mask_topic == "/camera/mask"
    assert {n: v for v, n in rec.mask_labels} == renderer.labels
    assert not [w for w in rec.warnings if "camera" in w]
    # the scorer's records hold no image
    assert len(rec.segments) == 3


def _labels(rec: Recording) -> dict[str, int]:
    return {n: v for v, n in rec.mask_labels}


def _projections(rec: Recording, truth_scale: dict[str, float]) -> dict[
        int, list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]]:
    """Per stamp, per segment: pixels ``(u, v)`` and depths (in the background's units, by
    the true relative scales) of its points through its own pose and the intrinsics."""
    intr = rec.intrinsics
    assert intr is not None
    out: dict[int, list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]] = {}
    for seg in rec.segments:
        rot = Rotation.from_quat(seg.quat_xyzw).as_matrix()
        m = truth_scale.get(seg.name, 1.0)
        for j, stamp in enumerate(seg.stamps_ns.tolist()):
            cam = (seg.points - seg.position[j]) @ rot[j]  # R^T (P - t)
            z = cam[:, 2]
            front = z > 1e-9
            u = intr.fx * cam[front, 0] / z[front] + intr.cx
            v = intr.fy * cam[front, 1] / z[front] + intr.cy
            out.setdefault(stamp, []).append((seg.name, u, v, m * z[front]))
    return out


@pytest.mark.parametrize("layout", LAYOUTS)
def test_points_land_on_their_segment_in_the_rendered_frames(
        layout: str, written: dict[str, Path], scene: Any) -> None:
    """Every segment's points, projected through that segment's own pose (as read back) and
    the recording's intrinsics, fall on pixels the renderer drew for that segment: its label
    in the mask within 2 px, and a drawn point (not the backdrop) in the JPEG. Points hidden
    by a nearer segment's points (depths compared in true units) are left out, and so are
    frames where a segment is not tracked (what it hides is unknown to the recording)."""
    from PIL import Image

    rec = open_recording(written[layout])
    intr = rec.intrinsics
    assert intr is not None
    labels = _labels(rec)
    images: dict[int, np.ndarray] = {}
    masks: dict[int, np.ndarray] = {}
    for f in stream_images(written[layout], [rec.video_topic or "", rec.mask_topic or ""]):
        assert f.problem is None
        if f.topic == rec.video_topic:
            with Image.open(io.BytesIO(f.data)) as im:
                images[f.stamp_ns] = np.asarray(im.convert("RGB"))
        else:
            masks[f.stamp_ns] = np.frombuffer(f.data, np.uint8).reshape(f.height, f.step)[
                :, : f.width]
    assert len(images) == len(masks) == FRAMES
    r = 2
    h, w = intr.height, intr.width
    found: dict[str, int] = {}
    total: dict[str, int] = {}
    hidden = 0
    offsets = [(du, dv) for du in range(-r, r + 1) for dv in range(-r, r + 1)]
    everyone = len(rec.segments)
    for stamp, per_seg in _projections(rec, scene.truth.relative_scale).items():
        if len(per_seg) < everyone:
            # an untracked body is still in the picture, but the recording has no pose to
            # say what it hides
            continue
        mask, img = masks[stamp], images[stamp]
        # nearest depth of every segment's drawn squares (3x3) at each pixel
        zbuf = {}
        for name, u, v, z in per_seg:
            buf = np.full((h, w), np.inf)
            ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
            for du in (-1, 0, 1):
                for dv in (-1, 0, 1):
                    ok = (ui + du >= 0) & (ui + du < w) & (vi + dv >= 0) & (vi + dv < h)
                    np.minimum.at(buf, (vi[ok] + dv, ui[ok] + du), z[ok])
            zbuf[name] = buf
        for name, u, v, z in per_seg:
            inside = (u >= r) & (u < w - r - 1) & (v >= r) & (v < h - r - 1)
            ui, vi, zi = np.rint(u[inside]).astype(int), np.rint(v[inside]).astype(int), z[inside]
            others = np.min([b for k, b in zbuf.items() if k != name] or [np.full((h, w),
                                                                                np.inf)], axis=0)
            # hidden: nearer points of other segments drew over the whole of its square
            covered = np.all(np.stack([others[vi + dv, ui + du] < zi for du in (-1, 0, 1)
                                       for dv in (-1, 0, 1)], axis=1), axis=1)
            hit = np.any(np.stack([mask[vi + dv, ui + du] == labels[name]
                                   for du, dv in offsets], axis=1), axis=1)
            lit = np.max(np.stack([img[vi + dv, ui + du].max(axis=1) for du, dv in offsets],
                                  axis=1), axis=1) > 60
            hidden += int(covered.sum())
            found[name] = found.get(name, 0) + int((hit & lit & ~covered).sum())
            total[name] = total.get(name, 0) + int((~covered).sum())
    assert set(total) == set(labels)
    for name in labels:
        assert total[name] > 100, name
        assert found[name] == total[name], (name, found[name], total[name])
    assert hidden < 0.05 * sum(total.values())


def test_a_shifted_projection_misses(written: dict[str, Path]) -> None:
    """The registration test above can fail: 8 px off, background points miss their squares."""
    from PIL import Image

    path = written["mcap-ros2"]
    rec = open_recording(path)
    intr = rec.intrinsics
    assert intr is not None
    seg = rec.segment("background")
    frames = {f.stamp_ns: f for f in stream_images(path, [rec.video_topic or ""])}
    j = seg.frames // 2
    f = frames[int(seg.stamps_ns[j])]
    with Image.open(io.BytesIO(f.data)) as im:
        img = np.asarray(im.convert("RGB"))
    rot = Rotation.from_quat(seg.quat_xyzw[j]).as_matrix()
    cam = (seg.points - seg.position[j]) @ rot
    cam = cam[cam[:, 2] > 0]
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx + 8.0
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    ok = (u >= 0) & (u < intr.width - 1) & (v >= 0) & (v < intr.height - 1)
    lit = img[np.rint(v[ok]).astype(int), np.rint(u[ok]).astype(int)].max(axis=1) > 60
    assert ok.sum() > 50
    assert lit.mean() < 0.5


def test_stream_stops_early_and_bounds_memory(written: dict[str, Path]) -> None:
    path = written["mcap-ros2"]
    before = threading.active_count()
    it = stream_images(path, ["/camera/image/compressed"], buffered=1)
    first = next(it)
    assert first.index == 0
    assert first.data[:2] == b"\xff\xd8"
    it.close()  # stops the scan thread
    assert threading.active_count() == before
    kept = [f.index for f in stream_images(path, ["/camera/image/compressed"],
                                           keep=lambda t, i, s: i % 10 == 0)]
    assert kept == list(range(0, FRAMES, 10))


def test_stream_of_a_damaged_file_is_a_reader_error(written: dict[str, Path],
                                                    tmp_path: Path) -> None:
    from readers.errors import ReaderError

    data = written["mcap-ros2"].read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ReaderError):
        list(stream_images(bad, ["/camera/image/compressed"]))


# ------------------------------------------------------------------ bad images


def _bad_video(renderer: SceneRenderer) -> Video:
    def image(i: int) -> bytes:
        jpeg = renderer.jpeg(i)
        return jpeg[: len(jpeg) // 2] if i == 3 else jpeg  # frame 3 cut short

    return dataclasses.replace(renderer.video(), image=image)


def _raw_image_mcap(path: Path, *, step: int, width: int = 8, height: int = 4) -> None:
    """An MCAP with one ``sensor_msgs/Image`` whose row step does not fit its width."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    name = "sensor_msgs/msg/Image"
    msg = t[name](header=t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="camera"),
        height=height, width=width, encoding="rgb8", is_bigendian=0, step=step,
        data=np.zeros(step * height, np.uint8))
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start("ros2", "test")
        sid = w.register_schema(name, "ros2msg", ts.generate_msgdef(name, ros_version=2)[0]
                                .encode())
        cid = w.register_channel("/camera/image_raw", "cdr", sid)
        w.add_message(cid, log_time=1_000_000_000, data=bytes(ts.serialize_cdr(msg, name)),
                      publish_time=1_000_000_000)
        w.finish()


def test_truncated_jpeg_is_a_warning_naming_topic_and_frame(
        scene: Any, renderer: SceneRenderer, tmp_path: Path) -> None:
    path = write_recording(tmp_path / "bad.mcap", scene.recording.segments,
                           video=_bad_video(renderer))
    rec = open_recording(path)
    bad = [w for w in rec.warnings if "truncated JPEG" in w]
    assert bad == ["/camera/image/compressed: frame 3: truncated JPEG (no end-of-image "
                   "marker); the frame is not shown"]
    video = next(t for t in rec.images if t.role == "image")
    assert video.bad == 1
    frames = list(stream_images(path, ["/camera/image/compressed"]))
    assert [f.index for f in frames if f.problem] == [3]


def test_width_step_mismatch_is_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    _raw_image_mcap(path, step=20)  # rgb8 x 8 pixels needs 24 bytes a row
    rec = open_recording(path)
    assert any(w.startswith("/camera/image_raw: frame 0: row step 20 is shorter than width 8")
               for w in rec.warnings), rec.warnings
    assert rec.images[0].bad == 1


def test_analyze_writes_the_report_despite_bad_frames(scene: Any, renderer: SceneRenderer,
                                                      tmp_path: Path) -> None:
    path = write_recording(tmp_path / "bad.mcap", scene.recording.segments,
                           video=_bad_video(renderer))
    rrd, out = tmp_path / "r.rrd", tmp_path / "r.json"
    res = subprocess.run([BGRERUN, "analyze", str(path), "--rrd",
                          str(rrd), "--json", str(out)], capture_output=True, text=True,
                         timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert rrd.stat().st_size > 0
    doc = json.loads(out.read_text())
    assert any("frame 3: truncated JPEG" in w for w in doc["warnings"])


# ------------------------------------------------------------------ mapping and inspect


def test_mapping_names_the_video_masks_and_labels(written: dict[str, Path],
                                                  tmp_path: Path) -> None:
    toml = tmp_path / "m.toml"
    toml.write_text('images = "/camera/image/compressed"\nmasks = "/camera/mask"\n'
                    "[mask-labels]\ncar = 1\nbackground = 3\n")
    opts = load_mapping(toml)
    assert opts.mask_labels == (("car", 1), ("background", 3))
    rec = open_recording(written["mcap-ros2"], opts)
    assert rec.mask_topic == "/camera/mask"
    assert rec.mask_labels == ((1, "car"), (3, "background"))  # exactly those listed
    toml.write_text('images = "/nope"\n')
    from readers.errors import ReaderError

    with pytest.raises(ReaderError, match="images topic /nope is not an image topic"):
        open_recording(written["mcap-ros2"], load_mapping(toml))
    toml.write_text("[mask-labels]\ncar = 0\n")
    with pytest.raises(ReaderError, match=r"mask-labels\.car"):
        load_mapping(toml)


def test_inspect_lists_image_camera_info_and_mask_topics(tmp_path: Path) -> None:
    """``bgrerun inspect`` on the demo's recording."""
    from bgrerun.cli.commands import demo

    assert demo.run(out=str(tmp_path / "demo")) == 0
    mcap = tmp_path / "demo" / "demo.mcap"
    res = subprocess.run([BGRERUN, "inspect", str(mcap)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("images:"))
    assert "camera view: /camera/image/compressed; masks: /camera/mask" in lines[start]
    table = [ln.split() for ln in lines[start + 2 : start + 5]]
    assert [row[:5] for row in table] == [
        ["/camera/image/compressed", "image", "camera", "368", "jpeg"],
        ["/camera/mask", "mask", "camera", "368", "mono8"],
        ["/camera/camera_info", "camera", "info", "camera", "368"],
    ]
    assert any("mask labels: 1 = background" in ln for ln in lines)
    res = subprocess.run([BGRERUN, "inspect", str(mcap), "--json", "-"],
                         capture_output=True, text=True, timeout=120, check=False)
    doc = json.loads(res.stdout)
    roles = {i["topic"]: (i["role"], i["camera"], i["count"], i["encoding"])
             for i in doc["images"]}
    assert roles["/camera/camera_info"] == ("camera_info", "camera", 368, "plumb_bob")
    assert doc["intrinsics"]["width"] == 640


# ------------------------------------------------------------------ real recordings


def test_real_ouster_images_are_listed_and_stream(real: Path) -> None:
    """``pointcloudset/test.mcap`` (ROS 1 profile MCAP, recorded by others): three real
    ``sensor_msgs/Image`` topics of an Ouster lidar, no intrinsics."""
    path = real / "pointcloudset" / "test.mcap"
    rec = open_recording(path)
    images = {t.topic: t for t in rec.images}
    assert set(images) == {"/img_node/intensity_image", "/img_node/noise_image",
                           "/img_node/range_image"}
    for t in images.values():
        assert (t.role, t.count, t.bad) == ("image", 2, 0)
        assert t.encoding in ("mono8", "mono16")
        assert (t.width, t.height) == (2048, 64)
    # no CameraInfo: no camera view, and the warning says why
    assert rec.intrinsics is None
    assert rec.video_topic is None
    assert any("images without camera intrinsics" in w for w in rec.warnings)
    frames = list(stream_images(path, sorted(images)))
    assert len(frames) == 6
    for f in frames:
        assert f.problem is None
        assert f.kind == "raw"
        assert len(f.data) >= f.step * f.height
        arr = np.frombuffer(f.data, np.uint8).reshape(f.height, f.step)
        assert arr.shape[0] == 64
    assert len({f.stamp_ns for f in frames}) == 2  # two frames per topic, shared stamps


# ------------------------------------------------------------------ mangled payloads


def _payloads() -> dict[str, tuple[str, str, bytes]]:
    """One real payload per image-side type and ROS encoding, as the writers make them."""
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, tuple[str, str, bytes]] = {}
    for store, enc in ((Stores.ROS2_HUMBLE, "cdr"), (Stores.ROS1_NOETIC, "ros1")):
        ts = get_typestore(store)
        t = ts.types

        def header(t: Any = t, ros1: bool = enc == "ros1") -> Any:
            stamp = t["builtin_interfaces/msg/Time"](sec=3, nanosec=5)
            if ros1:
                return t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="cam")
            return t["std_msgs/msg/Header"](stamp=stamp, frame_id="cam")

        def ser(msg: Any, name: str, ts: Any = ts, enc: str = enc) -> bytes:
            return bytes(ts.serialize_cdr(msg, name) if enc == "cdr" else
                         ts.serialize_ros1(msg, name))

        name = "sensor_msgs/msg/CompressedImage"
        out[f"compressed-{enc}"] = (name, enc, ser(t[name](
            header=header(), format="jpeg",
            data=np.frombuffer(b"\xff\xd8" + b"x" * 40 + b"\xff\xd9", np.uint8)), name))
        name = "sensor_msgs/msg/Image"
        out[f"raw-{enc}"] = (name, enc, ser(t[name](
            header=header(), height=2, width=3, encoding="rgb8", is_bigendian=0, step=9,
            data=np.arange(18, dtype=np.uint8)), name))
    return out


@pytest.fixture(scope="module")
def payloads() -> dict[str, tuple[str, str, bytes]]:
    return _cached_payloads()


def test_payloads_decode(payloads: dict[str, tuple[str, str, bytes]]) -> None:
    from readers.decode.images import image_decoder

    for key, (name, enc, raw) in payloads.items():
        msg = image_decoder(name, enc)(raw)
        assert msg.frame_id == "cam", key
        assert msg.stamp_ns == 3_000_000_005, key
        if key.startswith("raw"):
            assert (msg.width, msg.height, msg.step, msg.format) == (3, 2, 9, "rgb8")
        else:
            assert msg.format == "jpeg"


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_mangled_image_payloads_raise_only_decode_errors(data: Any) -> None:
    """Flipped, cut or extended bytes: the decoder and the frame check raise nothing but
    :class:`DecodeError`."""
    from readers.decode.images import image_decoder, image_problem
    from readers.decode.vector import DecodeError

    cases = _cached_payloads()
    key = data.draw(st.sampled_from(sorted(cases)))
    name, enc, raw = cases[key]
    buf = bytearray(raw)
    for _ in range(data.draw(st.integers(0, 6))):
        if buf:
            buf[data.draw(st.integers(0, len(buf) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(buf)))
    mangled = bytes(buf[:cut]) + data.draw(st.binary(max_size=16))
    try:
        msg = image_decoder(name, enc)(mangled)
    except DecodeError:
        return
    assert image_problem(msg) is None or isinstance(image_problem(msg), str)



@functools.cache
def _cached_payloads() -> dict[str, tuple[str, str, bytes]]:
    return _payloads()


def test_intrinsics_for_another_image_size_are_a_warning(scene: Any, renderer: SceneRenderer,
                                                         tmp_path: Path) -> None:
    """JPEG frames are 640x480 (read from their frame header, not decoded); intrinsics for
    320x240 would put every projected point off the image: said."""
    small = dataclasses.replace(renderer.intr, width=320, height=240, cx=159.5, cy=119.5)
    video = dataclasses.replace(renderer.video(), intrinsics=small)
    path = write_recording(tmp_path / "mismatch.mcap", scene.recording.segments, video=video)
    rec = open_recording(path)
    jpeg = next(t for t in rec.images if t.role == "image")
    assert (jpeg.width, jpeg.height) == (640, 480)
    assert ("/camera/image/compressed: the images are 640x480 but the intrinsics "
            "(/camera/camera_info) are for 320x240: the projected points will not sit on the "
            "image") in rec.warnings
