"""The background timeline in the report: the spans on the time track, the tab, and only
the spans' segments (and a few others) replayed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import rerun.blueprint as rrb

from bgrerun.core.analysis import Analysis
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.report import report_blueprint, write_rrd
from bgrerun.report.log import hypotheses_in_order
from bgrerun.report.timeline import OTHER_REPLAYS, span_segments
from bgrerun.synth.long import long_scene

from .conftest import rrd_summary


@pytest.fixture(scope="module")
def long_analysis() -> Analysis:
    ls = long_scene(7, duration_s=240.0, rate_hz=10.0, objects=24, camera="vehicle",
                    split=True)
    return analyze(ls.recording, ScoreOptions(evidence=True))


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
    assert [str(v.origin) for v in replays] == [
        f"/hypotheses/{h}" for h in span_segments(long_analysis)]
