"""The report's default blueprint.

Tabs, the first one open:

1. **Verdict**: the camera view (the recording's video with every segment's points, when it
   has images and intrinsics) above the 3D replay under the background (or the best guess,
   said so) | the combiner's probability over time, each criterion's score over time
   (tabs), the summary.
2. **Under <h>** for every hypothesis: its replay | its note and, per object, the curves over
   the relative scale (correlation, non-planarity, heading residual, heading histogram).
3. **Evidence**: every time series at once.
4. **Tables**: the paper's planarity table, the independence table, the relative scales.

The time panel shows the ``frame`` timeline, following the data, so the cursor starts at
the end where the verdict is settled; the blueprint and selection panels start collapsed.
"""

from __future__ import annotations

import math

import rerun as rr
import rerun.blueprint as rrb

from bgrerun.core.analysis import Analysis
from bgrerun.report.camera import camera_source
from bgrerun.report.geometry import (
    display_target,
    hypothesis_view,
    recording_frames,
    trail_window,
)
from bgrerun.report.log import hypotheses_in_order
from bgrerun.report.paths import Paths
from bgrerun.report.timeline import timeline_tab

EVIDENCE_TITLES = {
    "independence": "Independence (velocity RV) so far, lower is better",
    "heading": "Heading residual so far, lower is better",
    "planarity": "Non-planarity (max over objects) so far, lower is better",
    "rotation_independence": "Rotation independence so far, lower is better",
    "rank": "Rank so far, lower is better",
}


def _trail_range(a: Analysis) -> rrb.VisibleTimeRanges:
    n, seconds = trail_window(recording_frames(a, 1))
    return rrb.VisibleTimeRanges([
        rrb.VisibleTimeRange("frame", start=rrb.TimeRangeBoundary.cursor_relative(seq=-n),
                             end=rrb.TimeRangeBoundary.cursor_relative()),
        rrb.VisibleTimeRange("time", start=rrb.TimeRangeBoundary.cursor_relative(
            seconds=-seconds), end=rrb.TimeRangeBoundary.cursor_relative()),
    ])


def replay_view(a: Analysis, h: str, paths: Paths, name: str) -> rrb.Spatial3DView:
    v = hypothesis_view(a, h)
    trail = _trail_range(a)
    trails = [paths.trail(h, "camera")] + [paths.trail(h, k) for k in a.recording.names
                                           if k != h and k in a.tracks]
    return rrb.Spatial3DView(
        origin=paths.hypothesis(h),
        contents=[f"{paths.world(h)}/**"],
        name=name,
        eye_controls=rrb.EyeControls3D(position=v.eye.tolist(), look_target=[0.0, 0.0, 0.0],
                                       eye_up=[0.0, 0.0, 1.0]),
        line_grid=rrb.LineGrid3D(visible=True, spacing=_grid_spacing(v.extent)),
        overrides=dict.fromkeys(trails, trail),
    )


def camera_view(a: Analysis, h: str, paths: Paths) -> rrb.Spatial2DView:
    """The camera view: the video, the masks and every segment's points projected through
    its own camera pose (:mod:`bgrerun.report.camera`)."""
    v = a.verdict
    if v.decided:
        name = f"Camera view: {h} is the background (grey), each object in its colour"
    else:
        name = f"Camera view: undecided, best guess {h} in grey"
    return rrb.Spatial2DView(origin=paths.camera(h), contents=["$origin/**"], name=name)


def _grid_spacing(extent: float) -> float:
    """A round grid spacing, about a fifth of the scene's radius."""
    raw = max(extent / 5.0, 1e-9)
    p = 10.0 ** math.floor(math.log10(raw))
    for f in (1.0, 2.0, 5.0, 10.0):
        if raw <= f * p:
            return float(f * p)
    return float(10.0 * p)


def _whole_x() -> rrb.TimeAxis:
    """The whole recording on the x axis (when following, the viewer's default is a window
    around the cursor, which hides a long recording's evidence)."""
    return rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                end=rrb.TimeRangeBoundary.infinite()))


def _probability_view(a: Analysis, paths: Paths) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin=f"{paths.evidence}/probability",
        name="Probability of each background hypothesis (frames seen so far)",
        axis_x=_whole_x(),
        axis_y=rrb.ScalarAxis(range=(0.0, 1.0), zoom_lock=True),
        plot_legend=rrb.PlotLegend(corner="LeftTop"),
    )


def _criterion_views(a: Analysis, paths: Paths) -> list[rrb.TimeSeriesView]:
    names = list(a.evidence.scores) if a.evidence is not None else list(a.criteria)
    return [
        rrb.TimeSeriesView(origin=f"{paths.evidence}/{c}", name=EVIDENCE_TITLES.get(c, c),
                           axis_x=_whole_x(), plot_legend=rrb.PlotLegend(corner="RightTop"))
        for c in names
    ]


PAIR_VIEWS = (
    ("independence_rv", "{k}: velocity RV with camera vs log10 m"),
    ("independence_paper", "{k}: paper's Σ|Pearson| vs log10 m"),
    ("planarity", "{k}: non-planarity vs log10 m"),
    ("heading", "{k}: heading residual vs log10 m"),
    ("heading_histogram", "{k}: heading candidates, log10 m"),
)


def _pair_views(a: Analysis, h: str, k: str, paths: Paths) -> rrb.Grid:
    views: list[rrb.View] = [
        rrb.BarChartView(origin=paths.curve_group(h, k, group), name=title.format(k=k),
                         plot_legend=rrb.PlotLegend(visible=False))
        for group, title in PAIR_VIEWS
    ]
    views.append(rrb.TextDocumentView(origin=paths.pair_note(h, k), name=f"{k} seen from {h}"))
    return rrb.Grid(*views, grid_columns=2, name=k)


def report_blueprint(analysis: Analysis, *, prefix: str = "",
                     active_tab: int | str = 0) -> rrb.Blueprint:
    """The default blueprint of :func:`~bgrerun.report.log_report`'s output (same ``prefix``).

    ``active_tab`` opens another tab (index or name) than the verdict.
    """
    a = analysis
    paths = Paths(prefix)
    hyps = hypotheses_in_order(a)
    target = display_target(a)
    v = a.verdict
    tabs: list[rrb.Container] = []
    if target is not None:
        if v.decided:
            title = f"Replay in the background's frame: {target} (confidence {v.confidence:.2f})"
            tab = f"Verdict: {target}"
        else:
            title = (f"UNDECIDED: replay under the best guess {target} "
                     f"(confidence {v.confidence:.2f})")
            tab = f"Undecided (best guess {target})"
        left: rrb.View | rrb.Container = replay_view(a, target, paths, title)
        if camera_source(a) is not None:
            # the first view: the video with every segment's points, then the replay
            left = rrb.Vertical(camera_view(a, target, paths), left, row_shares=[1.0, 1.0])
        tabs.append(rrb.Horizontal(
            left,
            rrb.Vertical(
                _probability_view(a, paths),
                rrb.Tabs(*_criterion_views(a, paths), name="criteria over time"),
                rrb.TextDocumentView(origin=paths.summary, name="Summary"),
                row_shares=[1.0, 1.0, 1.6],
            ),
            column_shares=[1.5, 1.0],
            name=tab,
        ))
    spans_tab = timeline_tab(a, paths, lambda h, name: replay_view(a, h, paths, name))
    if spans_tab is not None:
        tabs.append(spans_tab)
    for h in hyps:
        objects = [k for k in a.recording.names if (h, k) in a.families]
        left = rrb.Vertical(
            replay_view(a, h, paths, f"Replay if {h} were the background"),
            rrb.TextDocumentView(origin=paths.note(h), name=f"If {h} were the background"),
            row_shares=[1.5, 1.0],
        )
        p = v.probabilities.get(h)
        label = f"{h} ({p:.2f})" if p is not None else h
        if objects:
            curves = rrb.Tabs(*[_pair_views(a, h, k, paths) for k in objects],
                              name="curves over the relative scale")
            tabs.append(rrb.Horizontal(left, curves, column_shares=[1.0, 1.1],
                                       name=f"Under {label}"))
        else:
            tabs.append(rrb.Horizontal(left, name=f"Under {label}"))
    tabs.append(rrb.Grid(_probability_view(a, paths), *_criterion_views(a, paths),
                         grid_columns=2, name="Evidence"))
    tabs.append(rrb.Horizontal(
        rrb.TextDocumentView(origin=paths.table("planarity"), name="Planarity (Table 2)"),
        rrb.Vertical(
            rrb.TextDocumentView(origin=paths.table("independence"), name="Independence"),
            rrb.TextDocumentView(origin=paths.table("scales"), name="Relative scales"),
        ),
        name="Tables",
    ))
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=active_tab),
        rrb.TimePanel(timeline="frame", play_state="following", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
