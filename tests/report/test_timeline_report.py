"""The background timeline in the report: the spans on the time track, the tab, and only
the spans' segments (and a few others) replayed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun.blueprint as rrb

from bgrerun.core.analysis import Analysis
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.report import report_blueprint, write_rrd
from bgrerun.report.geometry import followed_spans
from bgrerun.report.log import hypotheses_in_order
from bgrerun.report.paths import Paths
from bgrerun.report.timeline import OTHER_REPLAYS, span_segments
from bgrerun.synth.long import LongScene, long_scene

from .conftest import component_values, rrd_summary


@pytest.fixture(scope="module")
def long_split() -> LongScene:
    """Four background segments: two handovers with an overlap (0.1 s and 2.9 s), one
    without."""
    return long_scene(7, duration_s=240.0, rate_hz=10.0, objects=24, camera="vehicle",
                      split=True)


@pytest.fixture(scope="module")
def long_analysis(long_split: LongScene) -> Analysis:
    return analyze(long_split.recording, ScoreOptions(evidence=True))


@pytest.fixture(scope="module")
def long_rrd(long_analysis: Analysis, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_rrd(long_analysis, tmp_path_factory.mktemp("rrd") / "long.rrd")


def test_the_spans_are_a_track_on_the_timeline(long_analysis: Analysis, long_rrd: Path) -> None:
    ents = rrd_summary(long_rrd)
    spans = long_analysis.spans
    assert len(spans) >= 2
    cur = ents["/timeline/current"]
    assert {"frame", "time"} <= cur.timelines
    assert cur.rows["TextDocument:text"] == len(spans)
    assert ents["/timeline/changes"].rows["TextLog:text"] == len(spans)
    windows = len(long_analysis.timeline.path)  # type: ignore[union-attr]
    assert ents["/timeline/confidence"].rows["Scalars:scalars"] == windows
    for seg in span_segments(long_analysis):
        assert f"/timeline/posterior/{seg}" in ents


def test_only_the_spans_and_a_few_others_are_replayed(long_analysis: Analysis,
                                                      long_rrd: Path) -> None:
    hyps = hypotheses_in_order(long_analysis)
    spans = span_segments(long_analysis)
    assert set(spans) <= set(hyps)
    assert len(hyps) <= len(spans) + OTHER_REPLAYS < len(long_analysis.hypotheses)
    ents = rrd_summary(long_rrd)
    replayed = {p.split("/")[2] for p in ents if p.startswith("/hypotheses/")}
    assert replayed == set(hyps)


def _views(node: Any) -> list[Any]:
    if isinstance(node, rrb.View):
        return [node]
    out: list[Any] = []
    for child in getattr(node, "contents", []) or []:
        out.extend(_views(child))
    return out


def test_blueprint_has_the_timeline_tab(long_analysis: Analysis) -> None:
    bp = report_blueprint(long_analysis)
    tabs = list(bp.root_container.contents)  # type: ignore[union-attr]
    names = [str(t.name) for t in tabs]
    assert names[0].startswith("Verdict: ")
    assert names[1] == f"Background over time ({len(long_analysis.spans)} spans)"
    views = _views(tabs[1])
    origins = [str(v.origin) for v in views]
    assert "/timeline/current" in origins
    assert "/timeline/changes" in origins
    replays = [v for v in views if isinstance(v, rrb.Spatial3DView)]
    assert [str(v.origin) for v in replays] == ["/timeline/replay"] + [
        f"/hypotheses/{h}" for h in span_segments(long_analysis)]


def _followed_camera(rrd: Path) -> tuple[np.ndarray, np.ndarray]:
    """The followed replay's camera: ``(time_ns (N,), centre (N, 3))`` in time order."""
    from rerun.chunk import RrdReader

    ts: list[int] = []
    xs: list[list[float]] = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path != f"{Paths().followed_world}/camera":
            continue
        rb = chunk.to_record_batch()
        if "Transform3D:translation" not in rb.schema.names:
            continue
        t = rb.column("time").cast("int64").to_pylist()
        for ti, v in zip(t, rb.column("Transform3D:translation").to_pylist(), strict=True):
            if v:
                ts.append(ti)
                xs.append(v[0])
    order = np.argsort(ts)
    return np.asarray(ts)[order], np.asarray(xs, dtype=np.float64)[order]


def test_the_replay_follows_the_current_background(long_analysis: Analysis,
                                                   long_split: LongScene,
                                                   long_rrd: Path) -> None:
    """Within each span the camera is drawn from that span's segment's poses; at a handover
    with overlap the frames are chained, so the camera goes on where it was, at the speed it
    had (a replay in one frame has no camera where that segment is not tracked, and one
    that switched frames without chaining them jumps: the four maps' scales differ by up to
    70x); at the handover without overlap, a cut, said in the summary."""
    spans = followed_spans(long_analysis)
    assert [sp.segment for sp in spans] == [sp.segment for sp in long_split.spans]
    assert [sp.chained for sp in spans] == [None, True, True, False]
    t, x = _followed_camera(long_rrd)
    # the camera is drawn in every span, up to the end of the recording
    for sp in spans:
        assert np.any((t >= sp.start_ns) & (t <= sp.end_ns)), sp.segment
    truth = long_split.scene.camera
    true_speed = np.linalg.norm(np.diff(truth.position, axis=0), axis=1) / np.diff(
        truth.stamps_ns * 1e-9)
    step = np.linalg.norm(np.diff(x, axis=0), axis=1)
    dt = np.diff(t) * 1e-9
    for sp in spans[1:]:
        i = int(np.searchsorted(t, sp.start_ns))
        before = slice(max(i - 6, 0), i - 1)
        after = slice(i, i + 5)
        jump = step[i - 1]
        if sp.chained:
            # no jump at the handover, and the same speed on both sides, as the truth has
            speed_before = float(np.median(step[before] / dt[before]))
            speed_after = float(np.median(step[after] / dt[after]))
            j = int(np.searchsorted(truth.stamps_ns, sp.start_ns))
            true_ratio = float(np.median(true_speed[j:j + 5]) / np.median(true_speed[j - 6:j - 1]))
            assert speed_after / speed_before == pytest.approx(true_ratio, rel=0.15), sp.segment
            assert jump < 3.0 * speed_before * float(dt[i - 1]) + 1e-9, sp.segment
    s = component_values(long_rrd, Paths().summary, "TextDocument:text")[-1][0]
    assert "## Replay over time" in s
    assert s.count("the scene continues") == 2
    assert f"{spans[2].segment} -> {spans[3].segment}: **a cut**" in s


def test_the_followed_replay_shows_objects_as_they_come_and_go(long_analysis: Analysis,
                                                                long_rrd: Path) -> None:
    spans = followed_spans(long_analysis)
    ents = rrd_summary(long_rrd)
    paths = Paths()
    late = spans[-1]
    # an object tracked only during the last span (after the cut) is in the followed replay
    objects = [k for k in long_analysis.recording.names if k in long_analysis.tracks
               and k not in {sp.segment for sp in spans}
               and long_analysis.tracks[k].stamps_ns[0] > late.start_ns
               and (late.segment, k) in long_analysis.families]
    assert objects
    for k in objects:
        body = ents[f"{paths.followed_segment(k)}/body"]
        assert body.rows["Transform3D:translation"] > 0
        labels = component_values(long_rrd, f"{paths.followed_segment(k)}/body",
                                  "Points3D:labels")
        assert labels[0] == [k]
    # every span's background appears when its span starts; after a chained handover the
    # earlier one stays, faded; at the cut every earlier one goes (another frame)
    for sp in spans:
        assert f"{paths.followed_background(sp.segment)}" in ents
    for sp in spans[:3]:
        rows = component_values(long_rrd, paths.followed_background(sp.segment),
                                "Points3D:positions")
        assert len(rows[0]) > 0, sp.segment
        assert rows[-1] == [], sp.segment
    last = component_values(long_rrd, paths.followed_background(spans[3].segment),
                            "Points3D:positions")
    assert len(last) == 1
    assert len(last[0]) > 0
    # the Verdict tab replays the followed scene, and so does the timeline tab first
    bp = report_blueprint(long_analysis)
    tabs = list(bp.root_container.contents)  # type: ignore[union-attr]
    first = [v for v in _views(tabs[0]) if isinstance(v, rrb.Spatial3DView)]
    assert [str(v.origin) for v in first] == [paths.followed]
    second = [v for v in _views(tabs[1]) if isinstance(v, rrb.Spatial3DView)]
    assert str(second[0].origin) == paths.followed
