"""The background over time in the report (recordings judged as a timeline).

What a person sees (``bgrerun.core.timeline``): on the ``frame`` / ``time`` timelines,

- ``{prefix}/timeline/current`` a markdown document that changes at every span: which
  segment is the background from when to when, with its confidence (scrub the time
  cursor: the view shows the span under it);
- ``{prefix}/timeline/changes`` a text log with one line per change of background (and
  per undecided span, at warning level);
- ``{prefix}/timeline/confidence`` the chained probability of the current background per
  window, and ``{prefix}/timeline/posterior/{h}`` that of every span's segment;
- in the blueprint, a **Background over time** tab: those views beside one replay per
  span, in time order, each in its background segment's own frame (a segment's replay
  holds data only while it is tracked).

In a recording judged as a timeline, the report replays the spans' segments and the few
most probable other hypotheses (:data:`OTHER_REPLAYS`), not every short-lived one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

if TYPE_CHECKING:
    from bgrerun.core.analysis import Analysis
    from bgrerun.report.geometry import Frames
    from bgrerun.report.paths import Paths

#: Hypotheses replayed beside the spans' segments in a timeline report.
OTHER_REPLAYS = 3

Send = Callable[[str, np.ndarray, np.ndarray, rr.ComponentColumnList], None]
Static = Callable[..., None]


def span_segments(a: Analysis) -> list[str]:
    """The segments the spans name (best guesses for undecided spans), in time order."""
    out: list[str] = []
    for sp in sorted(a.spans, key=lambda s: s.start_ns):
        if sp.pick and sp.pick not in out:
            out.append(sp.pick)
    return out


def replayed(a: Analysis, ordered: list[str]) -> list[str]:
    """Of the hypotheses ``ordered`` for display, those a report replays: all of them for
    a recording judged as a whole; the spans' segments and :data:`OTHER_REPLAYS` others
    for a timeline."""
    if a.timeline is None:
        return ordered
    spans = span_segments(a)
    keep = set(spans)
    others = [h for h in ordered if h not in keep][:OTHER_REPLAYS]
    keep.update(others)
    return [h for h in ordered if h in keep]


def _seconds(ns: int, origin: int) -> str:
    s = (ns - origin) / 1e9
    return f"{int(s // 60)}:{s % 60:04.1f}" if s >= 60 else f"{s:.1f} s"


def log_timeline(a: Analysis, paths: Paths, frames: Frames, *, send: Send,
                 static: Static) -> None:
    """Log the spans and the chained probabilities on the recording's timelines."""
    tl = a.timeline
    if tl is None or not a.spans:
        return
    root = f"{paths.root}/timeline"
    origin = int(frames.stamps_ns[0]) if frames.count else 0
    spans = sorted(a.spans, key=lambda s: s.start_ns)
    starts = np.array([s.start_ns for s in spans], dtype=np.int64)
    fidx = frames.index(starts)
    docs = []
    texts = []
    levels = []
    for i, sp in enumerate(spans):
        who = sp.segment or f"undecided (best guess {sp.pick})"
        docs.append(
            f"## Background now: {who}\n\n"
            f"Span {i + 1} of {len(spans)}: {_seconds(sp.start_ns, origin)} to "
            f"{_seconds(sp.end_ns, origin)}, confidence {sp.confidence:.2f} "
            f"({sp.windows} window{'s' if sp.windows != 1 else ''} of the timeline).\n\n"
            "The replay of this span is under *Background over time*, in "
            f"{sp.pick}'s own frame.")
        texts.append(f"{_seconds(sp.start_ns, origin)}: background {who} until "
                     f"{_seconds(sp.end_ns, origin)} (confidence {sp.confidence:.2f})")
        levels.append(rr.TextLogLevel.INFO if sp.segment else rr.TextLogLevel.WARN)
    send(f"{root}/current", fidx, starts, rr.TextDocument.columns(
        text=docs, media_type=[rr.MediaType.MARKDOWN] * len(docs)))
    send(f"{root}/changes", fidx, starts, rr.TextLog.columns(text=texts, level=levels))
    # the chained probability of the current background, per window
    ends = tl.ends_ns.astype(np.int64)
    widx = frames.index(ends)
    cur = np.array([tl.posterior[h][w] if h is not None else np.nan
                    for w, h in enumerate(tl.path)], dtype=np.float64)
    ok = np.isfinite(cur)
    send(f"{root}/confidence", widx[ok], ends[ok], rr.Scalars.columns(scalars=cur[ok]))
    static(f"{root}/confidence", rr.SeriesLines(colors=[255, 255, 255], names="current",
                                                widths=3.0))
    for h in span_segments(a):
        y = np.where(tl.alive[h], tl.posterior[h], np.nan)
        ok = np.isfinite(y)
        path = f"{root}/posterior/{rr.escape_entity_path_part(h)}"
        send(path, widx[ok], ends[ok], rr.Scalars.columns(scalars=y[ok]))
        static(path, rr.SeriesLines(names=h, widths=1.5))


def timeline_tab(a: Analysis, paths: Paths,
                 replay_view: Callable[[str, str], rrb.View]) -> rrb.Container | None:
    """The *Background over time* tab (``None`` for a recording judged as a whole)."""
    if a.timeline is None or not a.spans:
        return None
    root = f"{paths.root}/timeline"
    spans = sorted(a.spans, key=lambda s: s.start_ns)
    origin = spans[0].start_ns
    replays = []
    seen: set[str] = set()
    for sp in spans:
        if sp.pick in seen:
            continue
        seen.add(sp.pick)
        state = sp.segment or f"undecided, best guess {sp.pick}"
        replays.append(replay_view(
            sp.pick, f"{_seconds(sp.start_ns, origin)}-{_seconds(sp.end_ns, origin)}: "
            f"{state} ({sp.confidence:.2f})"))
    axis = rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                end=rrb.TimeRangeBoundary.infinite()))
    return rrb.Horizontal(
        rrb.Tabs(*replays, name="replay per span"),
        rrb.Vertical(
            rrb.TextDocumentView(origin=f"{root}/current", name="Background now"),
            rrb.TimeSeriesView(origin=root, contents=[f"{root}/confidence",
                                                      f"{root}/posterior/**"],
                               name="Probability of the background, per window (chained)",
                               axis_x=axis,
                               axis_y=rrb.ScalarAxis(range=(0.0, 1.0), zoom_lock=True)),
            rrb.TextLogView(origin=f"{root}/changes", name="Changes of background"),
            row_shares=[1.0, 1.2, 1.0],
        ),
        column_shares=[1.4, 1.0],
        name=f"Background over time ({len(spans)} span{'s' if len(spans) != 1 else ''})",
    )
