"""What a person sees: the report rendered headless by the real viewer, view by view."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rerun.blueprint as rrb

from bgrerun import analyze
from bgrerun.cli.commands import demo as demo_command
from bgrerun.core.analysis import Analysis
from bgrerun.core.scorer import ScoreOptions
from bgrerun.report import write_rrd
from bgrerun.report.blueprint import camera_view, replay_view
from bgrerun.report.geometry import display_target, segment_colors
from bgrerun.report.log import hypotheses_in_order
from bgrerun.report.paths import Paths

from .conftest import RERUN, component_values, headless_render, rrd_summary


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What ``bgrerun demo`` writes, exactly as a new user gets it."""
    out = tmp_path_factory.mktemp("views") / "demo"
    assert demo_command.run(out=str(out)) == 0
    return out


@pytest.fixture(scope="module")
def demo_rrd(demo_out: Path) -> Path:
    return demo_out / "demo.rrd"


@pytest.fixture(scope="module")
def demo(demo_out: Path) -> Analysis:
    """The analysis the demo's report was written from (read back from its recording)."""
    return analyze(demo_out / "demo.mcap", score=ScoreOptions(evidence=True))


def _only(view: rrb.View, where: Path) -> Path:
    """A blueprint showing ``view`` alone, to send before a report: the viewer takes it as
    the active blueprint (the report's own is only a default), and it is in place before
    the images arrive (sent last, it came too late for a headless screenshot of a report
    with a video, which is taken while the stream still loads)."""
    path = where / "only.rbl"
    rrb.Blueprint(view, collapse_panels=True).save("bgrerun", path)
    return path


def test_camera_frustum_lines_are_ui_points(demo: Analysis, demo_rrd: Path) -> None:
    """A Pinhole's line width is a radius: positive in scene units (1.5 of them drew a
    filled disc over a scene a few units wide), negative in UI points."""
    paths = Paths()
    for h in demo.hypotheses:
        widths = component_values(demo_rrd, paths.camera(h), "Pinhole:line_width")
        assert widths, h
        assert all(w is not None and w[0] < 0 for w in widths), (h, widths)


@pytest.mark.parametrize("rank", [0, 1, 2])
def test_replay_is_unobstructed(demo: Analysis, demo_rrd: Path, tmp_path: Path,
                                rank: int) -> None:
    """Every hypothesis' 3D replay at the last frame: no filled blob over the scene. The
    scene is dark with light-grey points, thin lines and labels; a disc of near-white
    covered a tenth of the view."""
    hyps = hypotheses_in_order(demo)
    h = hyps[rank]
    rgb = headless_render([_only(replay_view(demo, h, Paths(), h), tmp_path), demo_rrd],
                          tmp_path / "replay.png")
    body = rgb[rgb.shape[0] // 10 : rgb.shape[0] * 19 // 20]
    white = np.all(body >= 235, axis=2)
    assert float(white.mean()) < 0.01, f"{h}: {white.mean():.3f} of the view is near-white"
    # and the scene is there: the background's grey points and the objects' colours
    quant = {tuple(int(c) for c in px) for px in (body.reshape(-1, 3) // 32)[::7]}
    assert len(quant) >= 6


# ------------------------------------------------------------------ the camera view


def test_demo_has_a_camera_view(demo: Analysis, demo_rrd: Path) -> None:
    rec = demo.recording
    assert rec.video_topic == "/camera/image/compressed"
    assert rec.mask_topic == "/camera/mask"
    s = rrd_summary(demo_rrd)
    cam = Paths().camera(display_target(demo) or "")
    image = s[f"{cam}/image"]
    video = next(t for t in rec.images if t.topic == rec.video_topic)
    # passed on as recorded: one EncodedImage per frame, no decoding
    assert image.rows["EncodedImage:blob"] == video.count
    assert image.components >= {"EncodedImage:blob", "EncodedImage:media_type"}
    assert s[f"{cam}/mask"].rows["SegmentationImage:buffer"] == video.count
    for k in rec.names:
        assert s[f"{cam}/points/{k}"].rows["Points2D:positions"] > 0, k
    # the frustum has the recording's intrinsics (every hypothesis' camera)
    for h in demo.hypotheses:
        res = component_values(demo_rrd, Paths().camera(h), "Pinhole:resolution")
        assert res == [[[640.0, 480.0]]], (h, res)
    # the same bytes as in the recording
    from readers.images import stream_images

    first = next(iter(stream_images(rec.provenance.path, [video.topic])))
    blobs = component_values(demo_rrd, f"{cam}/image", "EncodedImage:blob")
    assert bytes(blobs[0][0]) == first.data
    media = component_values(demo_rrd, f"{cam}/image", "EncodedImage:media_type")
    assert media[0] == ["image/jpeg"]
    # the annotation context names each segment and its role, in its colour
    ctx = component_values(demo_rrd, f"{cam}/mask", "AnnotationContext:context")[0][0]
    infos = {c["class_id"]: c["class_description"]["info"]["label"] for c in ctx}
    labels = dict(rec.mask_labels)
    assert set(infos) == set(labels)
    target = display_target(demo)
    for v, name in labels.items():
        assert infos[v].startswith(f"{name}: ")
        assert ("background" in infos[v]) == (name == target), infos[v]
    # the summary says what it shows
    text = component_values(demo_rrd, Paths().summary, "TextDocument:text")[-1][0]
    assert (f"camera view: {video.count} of {video.count} frames of `{video.topic}` shown "
            "(JPEG, passed on as recorded)") in text


def test_projected_points_are_each_segments_own_projection(demo: Analysis,
                                                           demo_rrd: Path) -> None:
    """The logged 2D points of a frame are segment points seen from that segment's own
    camera pose through the recording's intrinsics (every one of them is; most in-image
    points are drawn)."""
    from rerun.chunk import RrdReader

    intr = demo.recording.intrinsics
    assert intr is not None
    cam = Paths().camera(display_target(demo) or "")
    for k in demo.recording.names:
        stamps, rot, centre = demo.camera_poses(k)
        entity = f"{cam}/points/{k}"
        rows: list[tuple[int, np.ndarray]] = []
        for chunk in RrdReader(demo_rrd).stream():
            if chunk.entity_path != entity or "Points2D:positions" not in \
                    chunk.to_record_batch().schema.names:
                continue
            rb = chunk.to_record_batch()
            times = np.asarray(rb.column("time").to_numpy(zero_copy_only=False)).astype(
                "datetime64[ns]").astype(np.int64)
            for t, pos in zip(times.tolist(), rb.column("Points2D:positions").to_pylist(),
                              strict=True):
                rows.append((int(t), np.asarray(pos).reshape(-1, 2)))
        assert rows, k
        pts = demo.recording.segment(k).points
        checked = 0
        for stamp, pos in rows[:: max(1, len(rows) // 12)]:
            j = int(np.searchsorted(stamps, stamp))
            assert stamps[j] == stamp
            cam_pts = (pts - centre[j]) @ rot[j]
            front = cam_pts[:, 2] > 0
            uv = np.stack([intr.fx * cam_pts[front, 0] / cam_pts[front, 2] + intr.cx,
                           intr.fy * cam_pts[front, 1] / cam_pts[front, 2] + intr.cy], axis=1)
            if pos.shape[0] == 0:
                inside = ((uv[:, 0] > 0) & (uv[:, 0] < intr.width - 1) & (uv[:, 1] > 0)
                          & (uv[:, 1] < intr.height - 1))
                assert not inside.any()
                continue
            d = np.linalg.norm(pos[:, None, :] - uv[None, :, :], axis=2).min(axis=1)
            assert float(d.max()) < 0.01, (k, stamp, float(d.max()))
            checked += pos.shape[0]
        assert checked > 0, k


def test_raw_masks_follow_the_drawing_decimation(demo: Analysis, tmp_path: Path) -> None:
    out = write_rrd(demo, tmp_path / "d.rrd", max_draw_frames=50)
    s = rrd_summary(out)
    cam = Paths().camera(display_target(demo) or "")
    frames = demo.recording.images[0].count
    masks = s[f"{cam}/mask"].rows["SegmentationImage:buffer"]
    assert 45 <= masks <= 60 < frames
    assert s[f"{cam}/image"].rows["EncodedImage:blob"] == frames  # encoded: every frame


def test_first_view_is_the_camera_view_when_there_are_images(demo: Analysis) -> None:
    from bgrerun.report import report_blueprint

    def first_view(node: object) -> object:
        while not isinstance(node, rrb.View):
            node = next(iter(getattr(node, "contents", [])))
        return node

    tab = next(iter(report_blueprint(demo).root_container.contents))
    view = first_view(tab)
    assert isinstance(view, rrb.Spatial2DView)
    assert view.name is not None
    assert "Camera view" in str(view.name)
    # without images: the replay
    no_video = dataclasses.replace(demo, recording=dataclasses.replace(
        demo.recording, video_topic=None))
    tab = next(iter(report_blueprint(no_video).root_container.contents))
    assert isinstance(first_view(tab), rrb.Spatial3DView)


def _chroma(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb / max(float(rgb.sum()), 1e-9)


def test_camera_view_shows_each_segment_in_its_colour(demo: Analysis, demo_rrd: Path,
                                                      tmp_path: Path) -> None:
    """The demo's camera view at its last frame, headless: the video is there, and every
    segment whose points fall inside the image shows them in its report colour (found by
    rendering again without that segment's points: what changes is its colour)."""
    h = display_target(demo) or ""
    cam = Paths().camera(h)
    bp = _only(camera_view(demo, h, Paths()), tmp_path)
    with_all = headless_render([bp, demo_rrd], tmp_path / "cam.png", size="1200x900")
    body = with_all[with_all.shape[0] // 12 : with_all.shape[0] * 19 // 20]
    # the video: the rendered frame's sand-coloured points and dark backdrop are there
    assert float(body.std()) > 8.0
    colors = segment_colors(demo)
    intr = demo.recording.intrinsics
    assert intr is not None
    shown = []
    for k in demo.recording.names:
        _stamps, rot, centre = demo.camera_poses(k)
        p = (demo.recording.segment(k).points - centre[-1]) @ rot[-1]
        p = p[p[:, 2] > 0]
        u = intr.fx * p[:, 0] / p[:, 2] + intr.cx
        v = intr.fy * p[:, 1] / p[:, 2] + intr.cy
        if int(((u > 0) & (u < intr.width) & (v > 0) & (v < intr.height)).sum()) >= 5:
            shown.append(k)
    assert display_target(demo) in shown
    assert len(shown) >= 2
    for k in shown:
        cut = tmp_path / f"without-{k}.rrd"
        subprocess.run([str(RERUN), "rrd", "filter", "--drop-entity", f"{cam}/points/{k}",
                        str(demo_rrd), "-o", str(cut)], check=True, capture_output=True,
                       timeout=120)
        without = headless_render([bp, cut], tmp_path / f"without-{k}.png", size="1200x900")
        # where the points lit the frame up (a label's box darkens it: left out)
        changed = (with_all.astype(int) - without.astype(int)).sum(axis=2) > 90
        assert int(changed.sum()) > 30, k
        delta = (with_all[changed].astype(float) - without[changed].astype(float)).mean(axis=0)
        mine = np.linalg.norm(_chroma(delta) - _chroma(np.array(colors[k])))
        for other in demo.recording.names:
            if other != k and colors[other] != colors[k]:
                theirs = np.linalg.norm(_chroma(delta) - _chroma(np.array(colors[other])))
                assert mine < theirs, (k, other, delta)


def test_projection_applies_radial_tangential_distortion() -> None:
    from bgrerun.report.camera import distortion_applied, project
    from readers.records import CameraIntrinsics

    intr = CameraIntrinsics(width=640, height=480, fx=400.0, fy=410.0, cx=320.0, cy=240.0,
                            model="plumb_bob", distortion=(0.1, -0.02, 0.001, 0.002, 0.003))
    pts = np.array([[0.5, -0.25, 1.0], [0.0, 0.0, 2.0], [1.0, 1.0, -1.0]])
    uv, z = project(pts, np.eye(3)[None], np.zeros((1, 3)), intr)
    x, y = 0.5, -0.25
    r2 = x * x + y * y
    k1, k2, p1, p2, k3 = intr.distortion
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    assert uv[0, 0] == pytest.approx([400 * xd + 320, 410 * yd + 240])
    assert uv[0, 1] == pytest.approx([320, 240])  # the principal point does not move
    assert z[0].tolist() == [1.0, 2.0, -1.0]
    fisheye = dataclasses.replace(intr, model="equidistant")
    assert not distortion_applied(fisheye)
    assert distortion_applied(dataclasses.replace(fisheye, distortion=(0.0,) * 4))


def test_raw_video_and_png_masks(tmp_path: Path) -> None:
    """A raw ``rgb8`` video with PNG masks: both shown at the drawing's decimation, the
    pixels as recorded, the masks decoded to the labels."""
    from bgrerun.synth.generators import make_scene
    from bgrerun.synth.video import SceneRenderer
    from readers.writers import write_recording

    scene = make_scene("demo", rng=np.random.default_rng(7), noise="clean", frames=90,
                       largest_is_background=False)
    r = SceneRenderer(scene)
    path = write_recording(tmp_path / "raw.mcap", scene.recording.segments,
                           video=r.video(raw=True, mask_png=True))
    a = analyze(path, score=ScoreOptions(evidence=True))
    topics = {t.topic: t for t in a.recording.images}
    assert (topics["/camera/image_raw"].encoding, topics["/camera/mask"].encoding) == (
        "rgb8", "png")
    out = write_rrd(a, tmp_path / "raw.rrd", max_draw_frames=30)
    s = rrd_summary(out)
    cam = Paths().camera(display_target(a) or "")
    shown = s[f"{cam}/image"].rows["Image:buffer"]
    masks = s[f"{cam}/mask"].rows["SegmentationImage:buffer"]
    assert 25 <= shown <= 35
    assert shown == masks
    first_img = component_values(out, f"{cam}/image", "Image:buffer")[0][0]
    assert np.array_equal(np.frombuffer(bytes(first_img), np.uint8).reshape(480, 640, 3),
                          r.rgb(0))
    first_mask = component_values(out, f"{cam}/mask", "SegmentationImage:buffer")[0][0]
    assert np.array_equal(np.frombuffer(bytes(first_mask), np.uint8).reshape(480, 640),
                          r.mask(0))
    text = component_values(out, Paths().summary, "TextDocument:text")[-1][0]
    assert f"{shown} of 90 frames of `/camera/image_raw` shown (raw rgb8, one frame in 3)" \
        in text
