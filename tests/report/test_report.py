"""The Rerun report: what is logged (read back from the .rrd), the replay geometry, the
blueprint, and a real headless render."""

from __future__ import annotations

import dataclasses
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from bgrerun.core.analysis import Analysis
from bgrerun.core.criteria import heading
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.report import log_report, report_blueprint, write_rrd
from bgrerun.report.geometry import placement, recording_frames, segment_colors
from bgrerun.report.paths import CURVE_GROUPS, Paths
from bgrerun.report.text import fmt
from bgrerun.synth.generators import make_scene

from .conftest import RERUN, component_values, rrd_summary


@pytest.fixture(scope="module")
def demo_rrd(demo: Analysis, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_rrd(demo, tmp_path_factory.mktemp("rrd") / "demo.rrd")


# ------------------------------------------------------------------ file structure


def _tensor(value: dict[str, Any]) -> np.ndarray:
    """A 1-D ``TensorData`` as read back (its buffer: the union's chosen list)."""
    return np.asarray(value["buffer"], dtype=np.float64)


def test_rrd_verifies(demo_rrd: Path) -> None:
    res = subprocess.run([str(RERUN), "rrd", "verify", str(demo_rrd)], capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr


def test_write_rrd_is_atomic(demo: Analysis, tmp_path: Path) -> None:
    out = write_rrd(demo, tmp_path / "r.rrd", recording_id="fixed")
    assert out == tmp_path / "r.rrd"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.rrd"]
    from rerun.chunk import RrdReader

    reader = RrdReader(out)
    assert [s.recording_id for s in reader.recordings()] == ["fixed"]
    assert len(reader.blueprints()) == 1


def test_every_hypothesis_replays_every_segment(demo: Analysis, demo_rrd: Path) -> None:
    s = rrd_summary(demo_rrd)
    paths = Paths()
    scored = [n for n in demo.recording.names if n in demo.tracks]
    assert len(demo.hypotheses) >= 2
    for h in demo.hypotheses:
        cam = s[paths.camera(h)]
        assert {"Transform3D:translation", "Transform3D:quaternion", "Pinhole:image_from_camera"
                } <= cam.components
        assert cam.timelines == {"frame", "time"}
        # not decimated: one pose per kept sample of h
        assert cam.rows["Transform3D:translation"] == demo.tracks[h].frames
        assert "LineStrips3D:strips" in s[paths.camera_path(h)].components
        assert s[paths.trail(h, "camera")].rows["LineStrips3D:strips"] == demo.tracks[h].frames - 1
        assert "ViewCoordinates:xyz" in s[paths.hypothesis(h)].components
        assert "TextDocument:text" in s[paths.note(h)].components
        for k in scored:
            body = s[paths.body(h, k)]
            assert "Points3D:positions" in body.components
            if k == h:
                assert body.timelines == set()  # h's own points stand still
                continue
            stamps, *_ = demo.object_poses(h, k)
            assert body.rows["Transform3D:translation"] == stamps.shape[0]
            assert body.rows["Transform3D:scale"] == stamps.shape[0]
            assert "LineStrips3D:strips" in s[paths.path(h, k)].components
            trail = s[paths.trail(h, k)]
            assert trail.timelines == {"frame", "time"}
            assert trail.rows["LineStrips3D:strips"] == stamps.shape[0] - sum(
                1 for _ in placement(demo, h, k, recording_frames(demo, 5000)).runs)


def test_points_appear_and_fade(demo: Analysis, demo_rrd: Path) -> None:
    h = demo.verdict.background
    assert h is not None
    k = next(n for n in demo.hypotheses if n != h)
    frames = recording_frames(demo, 5000)
    pl = placement(demo, h, k, frames)
    body = Paths().body(h, k)
    labels = component_values(demo_rrd, body, "Points3D:labels")
    # one row per visible run, one more when the run ends before the recording does
    runs = pl.runs.shape[0]
    ended = sum(1 for _, e in pl.runs if pl.frames[e - 1] + 1 < frames.count)
    assert len(labels) == runs + ended
    assert labels[0] == [k]
    if ended:
        assert labels[1] == [f"{k} (last seen)"]


def test_curves_have_the_grid(demo: Analysis, demo_rrd: Path) -> None:
    s = rrd_summary(demo_rrd)
    paths = Paths()
    for (h, k), fam in demo.families.items():
        assert fam.frames > 0
        p = demo.criteria["independence"].pairs[(h, k)]
        assert p.curve is not None
        base = paths.curve_group(h, k, "independence_rv")
        values = component_values(demo_rrd, f"{base}/curve", "BarChart:values")
        assert len(values) == 1
        n_finite = int(np.isfinite(p.curve.value).sum())
        assert n_finite > 0
        # the curve's own bar chart also holds its optimum: one more, thin, bar standing out
        marked = p.m is not None and math.isfinite(p.m) and p.m > 0
        assert values[0][0]["shape"] == [n_finite + marked]
        if marked:
            abscissa = component_values(demo_rrd, f"{base}/curve", "BarChart:abscissa")
            assert _tensor(abscissa[0][0])[-1] == pytest.approx(math.log10(p.m))
            heights = _tensor(values[0][0])
            assert heights[-1] > np.nanmax(heights[:-1])
        for group in CURVE_GROUPS:
            entities = [e for e in s if e.startswith(f"{paths.curve_group(h, k, group)}/")]
            assert f"{paths.curve_group(h, k, group)}/curve" in entities, (h, k, group)
        # the chosen scale (red) and its 90 % interval, shaded, only where it is observable:
        # one bar chart (the interval, then the mark)
        chosen = demo.scales[h][k]
        base = paths.curve_group(h, k, "independence_rv")
        bars = (chosen.m is not None) + (chosen.interval is not None)
        assert (f"{base}/chosen" in s) == (bars > 0), (h, k)
        if bars:
            red = component_values(demo_rrd, f"{base}/chosen", "BarChart:values")
            assert red[0][0]["shape"] == [bars], (h, k)
            if chosen.m is not None:
                at = component_values(demo_rrd, f"{base}/chosen", "BarChart:abscissa")
                assert _tensor(at[0][0])[-1] == pytest.approx(math.log10(chosen.m))
        # every criterion's own interval (its curve's flat region) behind its curve
        for crit, group in (("heading", "heading"), ("planarity", "planarity"),
                            ("independence", "independence_rv")):
            if demo.criteria[crit].pairs[(h, k)].scale is not None:
                band = component_values(demo_rrd, f"{paths.curve_group(h, k, group)}"
                                        "/own", "BarChart:values")
                assert len(band) == 1, (h, k, crit)
        assert "TextDocument:text" in s[paths.pair_note(h, k)].components


def test_evidence_series(demo: Analysis, demo_rrd: Path) -> None:
    s = rrd_summary(demo_rrd)
    paths = Paths()
    ev = demo.evidence
    assert ev is not None
    for group, per_h in {"probability": ev.probabilities, **ev.scores}.items():
        # one entity per group: a series per hypothesis, in one row per step with a value
        path = paths.hypotheses_series(group)
        hyps = list(per_h)
        y = np.stack([per_h[h] for h in hyps], axis=1)
        steps = int(np.isfinite(y).any(axis=1).sum())
        if not steps:
            assert path not in s
            continue
        e = s[path]
        assert e.timelines == {"frame", "time"}
        assert component_values(demo_rrd, path, "SeriesLines:names") == [hyps]
        rows = component_values(demo_rrd, path, "Scalars:scalars")
        assert len(rows) == steps
        got = np.array(rows, dtype=np.float64)
        want = y[np.isfinite(y).any(axis=1)]
        assert np.array_equal(np.isnan(got), np.isnan(want)), group
        assert np.allclose(got[~np.isnan(got)], want[~np.isnan(want)]), group
        widths = component_values(demo_rrd, path, "SeriesLines:widths")[0]
        target = demo.verdict.background
        assert [w == 3.0 for w in widths] == [h == target for h in hyps]
    assert paths.series("probability", "undecided_below") in s


def test_summary_and_properties(demo: Analysis, demo_rrd: Path) -> None:
    text = component_values(demo_rrd, "/summary", "TextDocument:text")[0][0]
    v = demo.verdict
    assert v.background is not None
    assert f"Background: **{v.background}**" in text
    assert f"{v.confidence:.2f}" in text
    for crit, res in demo.criteria.items():
        assert f"| {crit} |" in text
        assert f"{res.margin:.3f}" in text
    assert "## Combiner" in text
    assert "every one of the" in text  # nothing decimated at 200 frames
    table = component_values(demo_rrd, "/tables/planarity", "TextDocument:text")[0][0]
    for h in demo.hypotheses:
        assert f"| {h} |" in table or f"| **{h}** |" in table
    props = rrd_summary(demo_rrd)["/__properties/bgrerun"]
    assert {"background", "decided", "confidence", "pick", "summary"} <= props.components
    name = component_values(demo_rrd, "/__properties", "RecordingInfo:name")
    assert name
    assert f"background {v.background}" in name[0][0]


def test_undecided_says_so(undecided: Analysis, tmp_path: Path) -> None:
    out = write_rrd(undecided, tmp_path / "u.rrd")
    text = component_values(out, "/summary", "TextDocument:text")[0][0]
    pick = undecided.verdict.pick
    assert "undecided" in text
    assert f"best guess **{pick}**" in text
    assert "not** a verdict" in text
    bp = report_blueprint(undecided)
    first = _tabs(bp)[0]
    assert "Undecided" in str(first.name)
    replay = _views(first)[0]
    assert "UNDECIDED" in str(replay.name)
    assert str(replay.origin) == Paths().hypothesis(str(pick))


def test_static_camera_notes_unobservable_scale(tripod: Analysis, tmp_path: Path) -> None:
    out = write_rrd(tripod, tmp_path / "t.rrd")
    text = component_values(out, "/summary", "TextDocument:text")[0][0]
    if tripod.verdict.method == "static-camera":
        assert "unobservable" in text
    s = rrd_summary(out)
    assert all(Paths().camera(h) in s for h in tripod.hypotheses)


def test_decimation(demo: Analysis, tmp_path: Path) -> None:
    rec = rr.RecordingStream("bgrerun-test", recording_id="dec")
    mem = rec.memory_recording()
    stats = log_report(demo, rec, max_draw_frames=40, max_points=300)
    frames = recording_frames(demo, 40)
    assert stats.stride == frames.stride == math.ceil(frames.count / 40)
    assert stats.drawn_frames <= 40 + 2 * 10 * len(demo.hypotheses)
    assert stats.points_drawn <= 300 + len(demo.tracks)
    path = Path(_dump(mem, "dec", tmp_path))
    s = rrd_summary(path)
    h = stats.hypotheses[0]
    cam_rows = s[Paths().camera(h)].rows["Transform3D:translation"]
    assert cam_rows <= 41
    strips = component_values(path, Paths().camera_path(h), "LineStrips3D:strips")[0]
    assert sum(len(st) for st in strips) == cam_rows
    text = component_values(path, "/summary", "TextDocument:text")[0][0]
    assert f"one frame in {stats.stride} drawn" in text
    assert "points:" in text


def test_prefix_puts_everything_under_it(demo: Analysis, tmp_path: Path) -> None:
    rec = rr.RecordingStream("bgrerun-test", recording_id="pre")
    mem = rec.memory_recording()
    stats = log_report(demo, rec, prefix="/outer/bgrerun/", extra_times=[("sim", "sequence", 7)])
    path = Path(_dump(mem, "pre", tmp_path))
    s = rrd_summary(path)
    assert all(e.startswith("/outer/bgrerun/") for e in stats.entities)
    assert all(e.startswith(("/outer/bgrerun/", "/__properties")) for e in s)
    cam = s[Paths("outer/bgrerun").camera(demo.hypotheses[0])]
    assert cam.timelines == {"frame", "time", "sim"}
    bp = report_blueprint(demo, prefix="outer/bgrerun")
    for view in _views(bp.root_container):
        assert str(view.origin).startswith("/outer/bgrerun/"), view.origin


def test_no_global_stream(demo: Analysis) -> None:
    assert rr.get_global_data_recording() is None
    rec = rr.RecordingStream("bgrerun-test", recording_id="glob")
    rec.memory_recording()
    log_report(demo, rec, max_draw_frames=50, max_points=100)
    assert rr.get_global_data_recording() is None


def test_blueprint_opens_on_the_verdict(demo: Analysis) -> None:
    bp = report_blueprint(demo)
    tabs = _tabs(bp)
    names = [str(t.name) for t in tabs]
    assert names[0] == f"Verdict: {demo.verdict.background}"
    assert names[-2:] == ["Evidence", "Tables"]
    assert sum(n.startswith("Under ") for n in names) == len(demo.hypotheses)
    first = _views(tabs[0])
    kinds = [type(v).__name__ for v in first]
    assert kinds[0] == "Spatial3DView"
    assert "TimeSeriesView" in kinds
    assert "TextDocumentView" in kinds
    assert str(first[0].origin) == Paths().hypothesis(str(demo.verdict.background))
    assert bp.time_panel is not None
    # the recent trails are the only entities drawn over a time range
    overrides = first[0].visualizer_overrides
    assert overrides
    assert all(p.endswith(("/trail", "/camera_trail")) for p in overrides)


def test_colours_are_stable_and_distinct(demo: Analysis) -> None:
    c1, c2 = segment_colors(demo), segment_colors(demo)
    assert c1 == c2
    assert len(set(c1.values())) == len(c1)
    bg = demo.verdict.background
    assert bg is not None
    r, g, b = c1[bg]
    assert r == g == b  # the background in grey


# ------------------------------------------------------------------ replay geometry


def test_placement_puts_object_points_where_they_were() -> None:
    """Under the true background at the true scale, k's points land on the true world
    positions (in the background's reconstruction frame): X = t_h + m R_h R_k^T (P - t_k)."""
    scene = make_scene("street", rng=np.random.default_rng(3), noise="clean", frames=120,
                       partial=False)
    a = analyze(scene.recording, ScoreOptions())
    rec = scene.recording
    bodies = {b.name: b for b in scene.bodies}
    world = bodies["background"].points_body
    recon = rec.segment("background").points
    sim = _similarity(world, recon)
    frames = recording_frames(a, 5000)
    for k, m_true in scene.truth.relative_scale.items():
        if k not in a.tracks:
            continue
        truth_scales = dataclasses.replace(
            a, scales={**a.scales, "background": {
                **a.scales["background"],
                k: dataclasses.replace(a.scales["background"][k], m=m_true)}})
        pl = placement(truth_scales, "background", k, frames)
        i = pl.frames.shape[0] // 2
        pts = rec.segment(k).points
        placed = pl.translation[i] + pl.m * pts @ pl.rotation[i].T
        j = int(np.searchsorted(scene.camera.stamps_ns, pl.stamps_ns[i]))
        b = bodies[k]
        w = Rotation.from_quat(b.quat_xyzw[j]).apply(b.points_body) + b.position[j]
        expected = sim(w)
        scale = float(np.abs(expected).max())
        assert np.abs(placed - expected).max() < 1e-9 * scale
        _stamps, path = a.object_path("background", k, m=m_true)
        assert np.allclose(pl.centroid_path, path, atol=1e-9 * scale)


def _similarity(src: np.ndarray, dst: np.ndarray) -> Any:
    """Umeyama: ``dst ~ s Q src + d`` for corresponding points."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    u, sv, vt = np.linalg.svd((dst - md).T @ (src - ms))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    q = u @ d @ vt
    s = float(np.trace(np.diag(sv) @ d) / ((src - ms) ** 2).sum())
    t = md - s * q @ ms
    return lambda x: s * x @ q.T + t


# ------------------------------------------------------------------ headless render


def test_headless_screenshot_is_not_blank(demo_rrd: Path, tmp_path: Path) -> None:
    png = tmp_path / "shot.png"
    try:
        with demo_rrd.open("rb") as f:
            res = subprocess.run(
                [str(RERUN), "-", "--headless", "--port", "auto", "--renderer", "vulkan",
                 "--screenshot-to", str(png), "--window-size", "1280x720"],
                stdin=f, capture_output=True, timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"the Rerun viewer could not run headless here: {err}")
    if res.returncode != 0 or not png.exists():
        pytest.skip("the Rerun viewer could not render headless here (needs Vulkan, e.g. "
                    f"Debian mesa-vulkan-drivers): {res.stderr.decode(errors='replace')[-300:]}")
    rgb = _read_png(png)
    assert rgb.shape[0] >= 700
    assert rgb.shape[1] >= 1200
    assert float(rgb.std()) > 10.0
    # the 3D replay (left) holds the grey background and the objects' colours
    left = rgb[rgb.shape[0] // 10 : rgb.shape[0] * 9 // 10, : rgb.shape[1] // 2]
    quant = {tuple(int(c) for c in px) for px in (left.reshape(-1, 3) // 32)[::7]}
    assert len(quant) >= 8
    assert float(left.std()) > 5.0


def _read_png(path: Path) -> np.ndarray:
    """``(H, W, 3)`` uint8 (Pillow comes with rerun-sdk)."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


# ------------------------------------------------------------------ helpers


def _dump(mem: Any, name: str, where: Path) -> str:
    path = where / f"{name}.rrd"
    data = mem.drain_as_bytes()
    path.write_bytes(data)
    return str(path)


def _tabs(bp: rrb.Blueprint) -> list[Any]:
    root = bp.root_container
    assert isinstance(root, rrb.Tabs)
    return list(root.contents)


def _views(node: Any) -> list[Any]:
    if isinstance(node, rrb.View):
        return [node]
    out: list[Any] = []
    for child in getattr(node, "contents", []) or []:
        out.extend(_views(child))
    return out


def test_unwritable_target_is_a_report_error(demo: Analysis, tmp_path: Path) -> None:
    from bgrerun.errors import ReportError

    with pytest.raises(ReportError, match="cannot write"):
        write_rrd(demo, tmp_path / "missing" / "r.rrd")
    assert list(tmp_path.iterdir()) == []


def test_each_hypothesis_note_says_how_the_camera_moves_in_its_frame(
        demo: Analysis, demo_rrd: Path) -> None:
    extra = heading.extra_of(demo.criteria["heading"])
    assert extra is not None
    cams, turns = extra.camera, extra.camera_turn
    for h in demo.hypotheses:
        text = component_values(demo_rrd, f"/hypotheses/{h}/note", "TextDocument:text")[0][0]
        assert "The camera itself, in this frame" in text
        assert f"heading residual {fmt(cams[h], 4)}" in text
        assert f"turning {turns[h]:.0f} degrees" in text
