"""Log an :class:`~bgrerun.core.analysis.Analysis` into an explicit :class:`rerun.RecordingStream`.

Everything per frame goes through ``send_columns`` on the recording's own timelines (``frame``:
index over every segment's stamps; ``time``: the stamps); one-off items (documents, curves
over the relative scale, styles) are static. Entity paths: :mod:`bgrerun.report.paths`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import PurePath
from typing import Literal

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from bgrerun.core.analysis import Analysis, ScaleChoice
from bgrerun.core.criteria import heading, independence, planarity
from bgrerun.core.criteria.base import Curve, PairScore
from bgrerun.report.camera import CameraStats, camera_source, log_camera_view, pinhole
from bgrerun.report.geometry import (
    CAMERA,
    F64,
    I64,
    RGB,
    Frames,
    Placement,
    View,
    display_target,
    hypothesis_view,
    placement,
    point_budget,
    recording_frames,
    segment_colors,
    settle_index,
    subsample,
)
from bgrerun.report.paths import Paths
from bgrerun.report.text import (
    Drawing,
    hypothesis_note,
    independence_table,
    pair_note,
    planarity_table,
    scales_table,
    summary,
    video_lines,
)
from bgrerun.report.timeline import log_timeline, replayed

TimeKind = Literal["sequence", "duration", "timestamp"]
#: Extra time points the viewer asked for (importer ``--time_sequence`` etc.): every row
#: logged also gets these ``(timeline, kind, value)``; values in nanoseconds for time kinds.
ExtraTimes = Sequence[tuple[str, TimeKind, int]]

LOG10E = float(np.log10(np.e))
MARK_CRITERION: RGB = (255, 255, 255)
MARK_CHOSEN: RGB = (255, 60, 60)
SECOND_SERIES: RGB = (255, 255, 255)
#: Opacity of the whole paths (the recent trail is opaque).
PATH_ALPHA = 110
#: Opacity of a segment's points after it was last tracked.
LAST_SEEN_ALPHA = 110


@dataclass(frozen=True, slots=True)
class ReportStats:
    """What :func:`log_report` logged.

    Attributes
    ----------
    entities:
        Every entity path logged, sorted.
    hypotheses:
        Hypotheses replayed, the displayed one (verdict or best guess) first.
    frames:
        Frames of the recording (distinct stamps over every segment).
    stride:
        One frame in ``stride`` is drawn.
    drawn_frames:
        Frames with at least one drawn pose.
    points_total, points_drawn:
        Points of every scored segment, and those drawn per replay.
    seconds:
        Time spent logging.
    camera:
        What the camera view showed (``None``: no video with intrinsics, or turned off).
    warnings:
        Problems met while writing (images that could not be read); the summary lists them.
    """

    entities: tuple[str, ...]
    hypotheses: tuple[str, ...]
    frames: int
    stride: int
    drawn_frames: int
    points_total: int
    points_drawn: int
    seconds: float
    camera: CameraStats | None = None
    warnings: tuple[str, ...] = ()


class _Logger:
    def __init__(self, rec: rr.RecordingStream, extra: ExtraTimes) -> None:
        self.rec = rec
        self.extra = tuple(extra)
        self.entities: set[str] = set()

    def indexes(self, frames: I64, stamps_ns: I64) -> list[rr.TimeColumn]:
        n = int(frames.shape[0])
        out = [
            rr.TimeColumn("frame", sequence=frames.astype(np.int64)),
            rr.TimeColumn("time", timestamp=stamps_ns.astype(np.int64).astype("datetime64[ns]")),
        ]
        for name, kind, value in self.extra:
            if kind == "sequence":
                out.append(rr.TimeColumn(name, sequence=np.full(n, value, dtype=np.int64)))
            elif kind == "duration":
                out.append(rr.TimeColumn(name, duration=np.full(n, value, dtype=np.int64)
                                         .astype("timedelta64[ns]")))
            else:
                out.append(rr.TimeColumn(name, timestamp=np.full(n, value, dtype=np.int64)
                                         .astype("datetime64[ns]")))
        return out

    def columns(self, path: str, frames: I64, stamps_ns: I64,
                columns: rr.ComponentColumnList) -> None:
        if frames.shape[0] == 0:
            return
        self.rec.send_columns(path, indexes=self.indexes(frames, stamps_ns), columns=columns)
        self.entities.add(path)

    def row(self, path: str, frame: int, stamp_ns: int, item: rr.AsComponents) -> None:
        """One item at one frame (for what has no column form: a decoded image), sent as a
        one-row column batch on the report's timelines."""
        cols = [b.partition([len(b.as_arrow_array())]) for b in item.as_component_batches()]
        self.rec.send_columns(path, indexes=self.indexes(np.array([frame], dtype=np.int64),
                                                         np.array([stamp_ns], dtype=np.int64)),
                              columns=cols)
        self.entities.add(path)

    def static(self, path: str, *items: rr.AsComponents) -> None:
        for item in items:
            self.rec.log(path, item, static=True)
        self.entities.add(path)

    def doc(self, path: str, markdown: str) -> None:
        self.static(path, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))


def _rgba(c: RGB, alpha: int = 255) -> list[int]:
    return [c[0], c[1], c[2], alpha]


def _strips(path: F64, runs: I64, keep: np.ndarray) -> list[F64]:
    out = []
    for s, e in runs:
        sel = np.flatnonzero(keep[s:e]) + s
        if sel.size >= 2:
            out.append(path[sel])
    return out


def _trail(lg: _Logger, entity: str, path: F64, *, frames: I64, stamps_ns: I64, runs: I64,
           keep: np.ndarray, color: list[int], radius: float) -> None:
    """The path as one short segment per drawn frame, so that a visible time range on the
    entity (the blueprint's) draws the recent trail behind a moving segment."""
    seg_from: list[int] = []
    seg_to: list[int] = []
    for s, e in runs:
        sel = np.flatnonzero(keep[s:e]) + s
        seg_from.extend(sel[:-1].tolist())
        seg_to.extend(sel[1:].tolist())
    if not seg_to:
        return
    i, j = np.asarray(seg_from), np.asarray(seg_to)
    pts = np.stack([path[i], path[j]], axis=1).reshape(-1, 3)
    # a (K, 2, 3) array takes the SDK's numpy fast path (a list would go strip by strip)
    lg.columns(entity, frames[j], stamps_ns[j], rr.LineStrips3D.columns(
        strips=np.ascontiguousarray(pts.reshape(-1, 2, 3), dtype=np.float32)))
    lg.static(entity, rr.LineStrips3D.from_fields(colors=color,
                                                  radii=rr.Radius.ui_points(radius)))


def _replay(lg: _Logger, a: Analysis, h: str, *, paths: Paths, frames: Frames,
            colors: dict[str, RGB], view: View, budget: dict[str, int],
            segments: list[str]) -> set[int]:
    """One hypothesis' 3D replay; returns the drawn frame indices."""
    drawn: set[int] = set()
    lg.static(paths.hypothesis(h), rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    lg.static(paths.world(h), rr.Transform3D(translation=-(view.level @ view.centre),
                                             mat3x3=view.level))
    # the camera
    stamps, rot, centre = a.camera_poses(h)
    fidx = frames.index(stamps)
    keep = frames.keep(fidx)
    drawn.update(int(i) for i in fidx[keep])
    quat = Rotation.from_matrix(rot[keep]).as_quat()
    lg.columns(paths.camera(h), fidx[keep], stamps[keep],
               rr.Transform3D.columns(translation=centre[keep], quaternion=quat))
    lg.static(paths.camera(h), pinhole(a.recording.intrinsics, size=0.08 * view.extent,
                                       color=_rgba(CAMERA)))
    cam_runs = np.array([[0, fidx.shape[0]]], dtype=np.int64)
    cam_strips = _strips(centre, cam_runs, keep)
    if cam_strips:
        lg.static(paths.camera_path(h), rr.LineStrips3D(
            cam_strips, colors=_rgba(CAMERA, PATH_ALPHA), radii=rr.Radius.ui_points(0.8)))
        _trail(lg, paths.trail(h, "camera"), centre, frames=fidx, stamps_ns=stamps,
               runs=cam_runs, keep=keep, color=_rgba(CAMERA), radius=1.5)
    # every segment
    for k in segments:
        seg = a.recording.segment(k)
        pts = subsample(seg.points, budget.get(k, 0))
        color = colors.get(k, (255, 255, 255))
        label = f"{k} (static)" if k == h else k
        if k == h:
            if pts.shape[0]:
                lg.static(paths.body(h, k), rr.Points3D(
                    pts, colors=_rgba(color), radii=rr.Radius.ui_points(1.5), labels=[label],
                    show_labels=True))
            continue
        try:
            pl: Placement = placement(a, h, k, frames)
        except KeyError:
            continue
        if pl.frames.shape[0] == 0:
            continue
        keep = frames.keep(pl.frames)
        keep[pl.runs[:, 0]] = True
        keep[pl.runs[:, 1] - 1] = True
        drawn.update(int(i) for i in pl.frames[keep])
        body = paths.body(h, k)
        quat = Rotation.from_matrix(pl.rotation[keep]).as_quat()
        lg.columns(body, pl.frames[keep], pl.stamps_ns[keep], rr.Transform3D.columns(
            translation=pl.translation[keep], quaternion=quat,
            scale=np.full((int(keep.sum()), 3), pl.m)))
        # the points appear at the start of each visible run; after it they stay faded at
        # the last pose ("last seen"), until the next run
        if pts.shape[0]:
            rows_f: list[int] = []
            rows_t: list[int] = []
            alphas: list[int] = []
            for s, e in pl.runs:
                rows_f.append(int(pl.frames[s]))
                rows_t.append(int(pl.stamps_ns[s]))
                alphas.append(255)
                last = int(pl.frames[e - 1])
                if last + 1 < frames.count:
                    rows_f.append(last + 1)
                    rows_t.append(int(frames.stamps_ns[last + 1]))
                    alphas.append(LAST_SEEN_ALPHA)
            n_pts = int(pts.shape[0])
            rgba = np.concatenate([np.tile(_rgba(color, al), (n_pts, 1)) for al in alphas])
            rf, rt = np.asarray(rows_f, np.int64), np.asarray(rows_t, np.int64)
            lg.columns(body, rf, rt, rr.Points3D.columns(
                positions=np.tile(pts, (len(alphas), 1)), colors=rgba.astype(np.uint8),
            ).partition([n_pts] * len(alphas)))
            lg.columns(body, rf, rt, rr.Points3D.columns(
                labels=[label if al == 255 else f"{label} (last seen)" for al in alphas]))
            lg.static(body, rr.Points3D.from_fields(radii=rr.Radius.ui_points(2.0),
                                                    show_labels=True))
        strips = _strips(pl.centroid_path, pl.runs, keep)
        if strips:
            lg.static(paths.path(h, k), rr.LineStrips3D(
                strips, colors=_rgba(color, PATH_ALPHA), radii=rr.Radius.ui_points(1.0)))
            _trail(lg, paths.trail(h, k), pl.centroid_path, frames=pl.frames,
                   stamps_ns=pl.stamps_ns, runs=pl.runs, keep=keep, color=_rgba(color),
                   radius=2.0)
    return drawn


def _evidence(lg: _Logger, a: Analysis, paths: Paths, frames: Frames,
              colors: dict[str, RGB]) -> None:
    ev = a.evidence
    if ev is None or ev.stamps_ns.size == 0:
        return
    target = display_target(a)
    fidx = frames.index(ev.stamps_ns)
    groups: dict[str, dict[str, F64]] = {"probability": ev.probabilities, **ev.scores}
    for group, per_h in groups.items():
        for h, values in per_h.items():
            y = np.asarray(values, dtype=np.float64)
            ok = np.isfinite(y)
            path = paths.series(group, h)
            lg.columns(path, fidx[ok], ev.stamps_ns[ok], rr.Scalars.columns(scalars=y[ok]))
            lg.static(path, rr.SeriesLines(
                colors=_rgba(colors.get(h, (255, 255, 255))), names=h,
                widths=3.0 if h == target else 1.5))
    both = np.array([0, frames.count - 1], dtype=np.int64)
    thr = paths.series("probability", "undecided_below")
    lg.columns(thr, both, frames.stamps_ns[both],
               rr.Scalars.columns(scalars=np.full(2, a.model.threshold)))
    lg.static(thr, rr.SeriesLines(colors=_rgba((120, 120, 120)), names="undecided below",
                                  widths=1.0))
    j = settle_index(a)
    if j is not None and target in ev.probabilities:
        mark = paths.series("probability", "settles")
        lg.columns(mark, fidx[j : j + 1], ev.stamps_ns[j : j + 1],
                   rr.Scalars.columns(scalars=ev.probabilities[target][j : j + 1]))
        lg.static(mark, rr.SeriesPoints(colors=_rgba((255, 60, 60)), names="verdict settles",
                                        markers="circle", marker_sizes=6.0))


def _bar(lg: _Logger, path: str, x: F64, y: F64, *, width: float, color: list[int]) -> bool:
    ok = np.isfinite(x) & np.isfinite(y)
    if not np.any(ok):
        return False
    lg.static(path, rr.BarChart(y[ok].astype(np.float64), abscissa=x[ok].astype(np.float64),
                                widths=np.full(int(ok.sum()), width, dtype=np.float32),
                                color=color))
    return True


def _curve(lg: _Logger, path: str, curve: Curve, color: list[int]) -> float | None:
    x = np.log10(curve.m_raw)
    y = np.asarray(curve.value, dtype=np.float64)
    width = float(np.median(np.diff(x))) if x.size > 1 else 0.1
    if not _bar(lg, path, x, y, width=width, color=color):
        return None
    finite = y[np.isfinite(y)]
    return float(finite.max()) if finite.size else None


def _marks(lg: _Logger, base: str, own_m: float | None, chosen_m: float | None, *,
           height: float, width: float = 0.03) -> None:
    for name, m, color in (("m_criterion", own_m, MARK_CRITERION),
                           ("m_chosen", chosen_m, MARK_CHOSEN)):
        if m is None or not np.isfinite(m) or m <= 0:
            continue
        _bar(lg, f"{base}/{name}", np.array([np.log10(m)]), np.array([height]), width=width,
             color=_rgba(color))


#: Opacity of the shaded 90 % intervals of the relative scale behind the curves.
BAND_ALPHA = 60


def _band(lg: _Logger, path: str, interval: object, *, height: float, color: RGB,
          limits: tuple[float, float]) -> None:
    """One translucent bar spanning a 90 % interval ``[lo, hi]`` of ``m`` (log10 axis); an
    unbounded side (0, ``None``, infinite) reaches the edge of the curve, ``limits``."""
    if not (isinstance(interval, list | tuple) and len(interval) == 2):
        return
    lo, hi = (float(x) if isinstance(x, int | float) else float("nan") for x in interval)
    lo = lo if np.isfinite(lo) and lo > 0 else limits[0]
    hi = hi if np.isfinite(hi) and hi > 0 else limits[1]
    lo, hi = max(lo, limits[0]), min(hi, limits[1])
    if not hi >= lo > 0:
        return
    x0, x1 = np.log10(lo), np.log10(hi)
    # the viewer draws a bar from its abscissa rightwards, ``width`` wide
    _bar(lg, path, np.array([x0]), np.array([height]), width=max(x1 - x0, 0.01),
         color=_rgba(color, BAND_ALPHA))


def _scale_bands(lg: _Logger, base: str, p: PairScore, chosen: ScaleChoice | None, *,
                 height: float) -> None:
    """Shade, behind a criterion's curve, its own 90 % interval of ``m`` (the curve's flat
    region at the pair's noise: ``m_interval``, white) and the chosen scale's interval
    (``m_chosen_interval``, red)."""
    if p.curve is None:
        return
    grid = p.curve.m_raw
    limits = (float(grid.min()), float(grid.max()))
    _band(lg, f"{base}/m_interval", p.scale.m_interval if p.scale is not None else None,
          height=height,
          color=MARK_CRITERION, limits=limits)
    if chosen is not None and chosen.interval is not None:
        _band(lg, f"{base}/m_chosen_interval", chosen.interval, height=height,
              color=MARK_CHOSEN, limits=limits)


def _curves(lg: _Logger, a: Analysis, paths: Paths, colors: dict[str, RGB],
            shown: set[str]) -> None:
    for (h, k) in sorted(a.families):
        if h not in shown:
            continue  # a hypothesis without a tab (a timeline replays only a few)
        ch = a.scales.get(h, {}).get(k)
        chosen = ch.m if ch is not None else None
        color = _rgba(colors.get(k, (255, 255, 255)), 220)
        ind = a.criteria.get("independence")
        p = ind.pairs.get((h, k)) if ind else None
        if p is not None and p.curve is not None:
            base = paths.curve_group(h, k, "independence_rv")
            top = _curve(lg, f"{base}/curve", p.curve, color)
            _marks(lg, base, p.m, chosen,
                   height=1.0 if top is None else max(top, 1.0))
            _scale_bands(lg, base, p, ch, height=1.0 if top is None else max(top, 1.0))
            di = independence.detail_of(p)
            if di is not None:
                base = paths.curve_group(h, k, "independence_paper")
                top = _curve(lg, f"{base}/curve", di.paper_curve, color)
                _marks(lg, base, di.m_paper, chosen,
                       height=3.0 if top is None else max(top, 1.0))
        pl = a.criteria.get("planarity")
        p = pl.pairs.get((h, k)) if pl else None
        if p is not None and p.curve is not None:
            base = paths.curve_group(h, k, "planarity")
            top = _curve(lg, f"{base}/curve", p.curve, color)
            dp = planarity.detail_of(p)
            if dp is not None:
                _curve(lg, f"{base}/linearity", dp.linearity_curve, _rgba(SECOND_SERIES, 50))
            _marks(lg, base, p.m, chosen,
                   height=1.0 if top is None else max(top, 1.0))
            _scale_bands(lg, base, p, ch, height=1.0 if top is None else max(top, 1.0))
        hd = a.criteria.get("heading")
        p = hd.pairs.get((h, k)) if hd else None
        if p is not None and p.curve is not None:
            base = paths.curve_group(h, k, "heading")
            top = _curve(lg, f"{base}/curve", p.curve, color)
            _marks(lg, base, p.m, chosen,
                   height=1.0 if top is None else top)
            _scale_bands(lg, base, p, ch, height=1.0 if top is None else top)
        if p is not None and p.histogram is not None and p.histogram.counts.size:
            base = paths.curve_group(h, k, "heading_histogram")
            hist = p.histogram
            centres = 0.5 * (hist.edges_log_m[1:] + hist.edges_log_m[:-1]) * LOG10E
            width = float(np.median(np.diff(hist.edges_log_m))) * LOG10E
            counts = np.asarray(hist.counts, dtype=np.float64)
            if _bar(lg, f"{base}/curve", centres, counts, width=width, color=color):
                dh = p.detail
                _marks(lg, base, dh.peak_m if isinstance(dh, heading.HeadingDetail) else None,
                       chosen,
                       height=max(float(counts.max()), 1.0))
        lg.doc(paths.pair_note(h, k), pair_note(a, h, k))


def _properties(rec: rr.RecordingStream, a: Analysis, *, name: bool) -> None:
    v = a.verdict
    file = PurePath(a.input).name or a.input
    if v.decided:
        title = f"bgrerun: {file}: background {v.background} ({v.confidence:.2f})"
    else:
        title = f"bgrerun: {file}: undecided (best guess {v.pick}, {v.confidence:.2f})"
    if name:
        rec.send_recording_name(title)
    rec.send_property("bgrerun", rr.AnyValues(
        background=v.background or "", decided=bool(v.decided),
        confidence=float(v.confidence), pick=v.pick or "", method=v.method,
        input=a.input, segments=list(a.recording.names), summary=title,
    ))


def hypotheses_in_order(a: Analysis) -> list[str]:
    """Hypotheses replayed: the displayed one first, then by probability."""
    target = display_target(a)
    order = list(a.hypotheses)
    probs = a.verdict.probabilities
    ordered = sorted(order, key=lambda h: (h != target, -probs.get(h, 0.0), order.index(h)))
    return replayed(a, ordered)


def log_report(
    analysis: Analysis,
    rec: rr.RecordingStream,
    *,
    prefix: str = "",
    max_draw_frames: int = 5000,
    max_points: int = 20000,
    extra_times: ExtraTimes = (),
    recording_name: bool = True,
    camera_view: bool = True,
) -> ReportStats:
    """Log the whole report of ``analysis`` into ``rec``.

    Parameters
    ----------
    analysis:
        The scorer's result (with ``evidence`` for the plots over time).
    rec:
        An explicit recording stream (its sink set up by the caller).
    prefix:
        Entity path prefix of everything logged (e.g. ``bgrerun`` for the importer).
    max_draw_frames:
        Draw at most about this many frames per trajectory (decimation for display only).
    max_points:
        Draw at most this many points per replay.
    extra_times:
        Extra ``(timeline, kind, value)`` every temporal row is also logged at.
    recording_name:
        Also name the recording after the verdict (the importer leaves the name of the
        viewer's recording alone). The verdict is always sent as the recording property
        ``bgrerun``.
    camera_view:
        Show the recording's video with every segment's points projected into it, when it
        has images and intrinsics (:mod:`bgrerun.report.camera`; the images are read from
        the recording's file again, a frame at a time).
    """
    started = time.perf_counter()
    a = analysis
    paths = Paths(prefix)
    lg = _Logger(rec, extra_times)
    frames = recording_frames(a, max_draw_frames)
    colors = segment_colors(a)
    scored = [s for s in a.recording.names if s in a.tracks]
    sizes = {s: int(a.recording.segment(s).points.shape[0]) for s in scored}
    budget = point_budget(sizes, max_points)
    hyps = hypotheses_in_order(a)
    target = hyps[0] if hyps else None
    drawn_frames = int(frames.keep(np.arange(frames.count, dtype=np.int64)).sum())
    fallbacks = tuple(
        f"under {target}, {k} is drawn at the viewing-depth ratio of the two reconstructions "
        "(its relative scale is unobservable)"
        for k, ch in (a.scales.get(target, {}) if target else {}).items() if ch.m is None
    )
    drawing = Drawing(frames=frames.count, stride=frames.stride, drawn_frames=drawn_frames,
                      points_total=sum(sizes.values()), points_drawn=sum(budget.values()),
                      max_points=max_points, scale_fallbacks=fallbacks)
    # what a person reads first goes first: a viewer shows the report while it streams in
    _properties(rec, a, name=recording_name)
    lg.doc(paths.summary, summary(a, frames, colors, drawing))
    lg.doc(paths.table("planarity"), planarity_table(a))
    lg.doc(paths.table("independence"), independence_table(a))
    lg.doc(paths.table("scales"), scales_table(a))
    _evidence(lg, a, paths, frames, colors)
    log_timeline(a, paths, frames, send=lg.columns, static=lg.static)
    drawn: set[int] = set()
    for h in hyps:
        lg.doc(paths.note(h), hypothesis_note(a, h))
        drawn |= _replay(lg, a, h, paths=paths, frames=frames, colors=colors,
                         view=hypothesis_view(a, h), budget=budget, segments=scored)
    _curves(lg, a, paths, colors, set(hyps))
    src = camera_source(a) if camera_view and target is not None else None
    cam: CameraStats | None = None
    problems: list[str] = []
    if src is not None and target is not None:
        cam = log_camera_view(rec, lg.columns, lg.row, a, paths=paths, h=target,
                              frames=frames, colors=colors, src=src, segments=scored,
                              warn=problems.append)
        lg.entities |= cam.entities
        # the summary again, now that it can say what the camera view shows
        drawing = dataclasses.replace(drawing, video=video_lines(cam, frames),
                                      report_warnings=tuple(problems))
        lg.doc(paths.summary, summary(a, frames, colors, drawing))
    return ReportStats(
        entities=tuple(sorted(lg.entities)), hypotheses=tuple(hyps), frames=frames.count,
        stride=frames.stride, drawn_frames=len(drawn), points_total=drawing.points_total,
        points_drawn=drawing.points_drawn, seconds=time.perf_counter() - started,
        camera=cam, warnings=tuple(problems),
    )
