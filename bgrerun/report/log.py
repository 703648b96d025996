"""Log an :class:`~bgrerun.core.analysis.Analysis` into an explicit :class:`rerun.RecordingStream`.

Everything per frame goes through ``send_columns`` on the recording's own timelines (``frame``:
index over every segment's stamps; ``time``: the stamps); one-off items (documents, curves
over the relative scale, styles) are static. Entity paths: :mod:`bgrerun.report.paths`.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import PurePath
from typing import Literal, cast

import numpy as np
import pyarrow as pa
import rerun as rr

from bgrerun.core.analysis import Analysis, ScaleChoice
from bgrerun.core.criteria import heading, independence, planarity
from bgrerun.core.criteria.base import Curve, PairScore
from bgrerun.report.camera import CameraStats, camera_source, log_camera_view, pinhole
from bgrerun.report.geometry import (
    CAMERA,
    F64,
    I64,
    RGB,
    FollowedSpan,
    Frames,
    Placement,
    View,
    display_target,
    followed_camera,
    followed_placement,
    followed_spans,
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
        self.bars = _Bars()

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


_STRIPS: list[tuple[rr.ComponentDescriptor, pa.DataType]] = []


def _segments_column(pts: F64) -> rr.ComponentColumnList:
    """``LineStrips3D:strips``, one two-point strip per row, from ``pts`` ``(K, 2, 3)``,
    built straight from the buffer (the SDK's converter walks the strips one by one)."""
    if not _STRIPS:
        ref = rr.LineStrips3D([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]]).as_component_batches()[0]
        _STRIPS.append((ref.component_descriptor(), ref.as_arrow_array().type))
    desc, strip_type = _STRIPS[0]
    k = int(pts.shape[0])
    flat = pa.array(np.ascontiguousarray(pts, dtype=np.float32).reshape(-1), type=pa.float32())
    vec_type = strip_type.value_type
    vecs = pa.FixedSizeListArray.from_arrays(flat, type=vec_type)
    strips = pa.ListArray.from_arrays(np.arange(0, 2 * k + 1, 2, dtype=np.int32), vecs,
                                      type=strip_type)
    column = pa.ListArray.from_arrays(np.arange(k + 1, dtype=np.int32), strips)
    return rr.ComponentColumnList([cast(rr.ComponentColumn, _Column(desc, column))])


def quaternions(rot: F64) -> F64:
    """``(N, 4)`` unit quaternions ``x, y, z, w`` of rotation matrices ``(N, 3, 3)``
    (Shepperd's method, vectorised; the sign is free)."""
    m = np.asarray(rot, dtype=np.float64)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    pick = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    # w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    w = pick == 0
    q[w] = np.stack([(m[w, 2, 1] - m[w, 1, 2]) / s[w], (m[w, 0, 2] - m[w, 2, 0]) / s[w],
                     (m[w, 1, 0] - m[w, 0, 1]) / s[w], 0.25 * s[w]], axis=1)
    for axis in range(3):
        sel = pick == axis + 1
        if not np.any(sel):
            continue
        a, b, c = axis, (axis + 1) % 3, (axis + 2) % 3
        ms = m[sel]
        t = np.sqrt(np.maximum(1.0 + ms[:, a, a] - ms[:, b, b] - ms[:, c, c], 1e-300)) * 2.0
        out = np.empty((ms.shape[0], 4))
        out[:, a] = 0.25 * t
        out[:, b] = (ms[:, b, a] + ms[:, a, b]) / t
        out[:, c] = (ms[:, c, a] + ms[:, a, c]) / t
        out[:, 3] = (ms[:, c, b] - ms[:, b, c]) / t
        q[sel] = out
    return np.asarray(q / np.linalg.norm(q, axis=1, keepdims=True), dtype=np.float64)


def _trail(lg: _Logger, entity: str, path: F64, *, frames: I64, stamps_ns: I64, runs: I64,
           keep: np.ndarray, color: list[int], radius: float) -> None:
    """The path as one short segment per drawn frame, so that a visible time range on the
    entity (the blueprint's) draws the recent trail behind a moving segment."""
    sels = [np.flatnonzero(keep[s:e]) + s for s, e in runs]
    sels = [sel for sel in sels if sel.shape[0] >= 2]
    if not sels:
        return
    i = np.concatenate([sel[:-1] for sel in sels])
    j = np.concatenate([sel[1:] for sel in sels])
    pts = np.stack([path[i], path[j]], axis=1)
    lg.columns(entity, frames[j], stamps_ns[j], _segments_column(pts))
    lg.static(entity, rr.LineStrips3D.from_fields(colors=color,
                                                  radii=rr.Radius.ui_points(radius)))


def _draw_object(lg: _Logger, pl: Placement, scales: F64, *, body: str, path: str,
                 trail: str, pts: F64, color: RGB, label: str, frames: Frames,
                 cuts: list[int] | None = None) -> None:
    """One object of a replay: its points moved by a transform per drawn pose (``scales``:
    the scale of each), its centroid path and recent trail.

    ``cuts`` (the followed replay): frames where the display frame starts afresh; there the
    object's faded points go and its path is replaced by the new frame's (so nothing drawn
    in one frame is left standing in another)."""
    keep = np.ones(pl.frames.shape[0], dtype=bool)  # the placement holds drawn rows only
    quat = quaternions(pl.rotation)
    lg.columns(body, pl.frames, pl.stamps_ns, rr.Transform3D.columns(
        translation=pl.translation, quaternion=quat,
        scale=np.repeat(np.asarray(scales, dtype=np.float64)[:, None], 3, axis=1)))
    cuts = sorted(cuts or [])
    # the points appear at the start of each visible run; after it they stay faded at
    # the last pose ("last seen"), until the next run (or a cut)
    if pts.shape[0]:
        rows: list[tuple[int, int]] = []  # (frame, alpha); alpha 0: no points
        starts = [int(pl.frames[s]) for s, _ in pl.runs]
        for j, (_s, e) in enumerate(pl.runs):
            rows.append((starts[j], 255))
            last = int(pl.frames[e - 1])
            nxt = starts[j + 1] if j + 1 < len(starts) else frames.count
            if last + 1 < min(nxt, frames.count):
                rows.append((last + 1, LAST_SEEN_ALPHA))
            rows.extend((c, 0) for c in cuts if last + 1 < c < nxt)
        rows.sort()
        n_pts = int(pts.shape[0])
        shown = [r for r in rows if r[1]]
        lengths = [n_pts if al else 0 for _, al in rows]
        rgba = np.repeat(np.array([_rgba(color, al) for _, al in shown], dtype=np.uint8),
                         n_pts, axis=0)
        rf = np.asarray([f for f, _ in rows], np.int64)
        rt = frames.stamps_ns[rf]
        # the points and their labels in one chunk (each column partitioned its own way)
        lg.columns(body, rf, rt, rr.ComponentColumnList([
            *rr.Points3D.columns(
                positions=np.tile(np.asarray(pts, np.float32), (len(shown), 1)),
                colors=rgba).partition(lengths),
            *rr.Points3D.columns(
                labels=[label if al == 255 else f"{label} (last seen)" for _, al in shown],
            ).partition([1 if al else 0 for _, al in rows])]))
        lg.static(body, rr.Points3D.from_fields(radii=rr.Radius.ui_points(2.0),
                                                show_labels=True))
    _paths(lg, path, pl.centroid_path, pl.frames, pl.runs, color=_rgba(color, PATH_ALPHA),
           radius=1.0, frames=frames, cuts=cuts)
    if pl.frames.shape[0] >= 2:
        _trail(lg, trail, pl.centroid_path, frames=pl.frames, stamps_ns=pl.stamps_ns,
               runs=pl.runs, keep=keep, color=_rgba(color), radius=2.0)


def _paths(lg: _Logger, entity: str, path: F64, at: I64, runs: I64, *, color: list[int],
           radius: float, frames: Frames, cuts: list[int]) -> None:
    """The whole path (one strip per run): static, or, with ``cuts``, the strips of each
    stretch between cuts from the stretch's start (a path drawn in one display frame is
    not left standing in another)."""
    keep = np.ones(path.shape[0], dtype=bool)
    if not cuts:
        strips = _strips(path, runs, keep)
        if strips:
            lg.static(entity, rr.LineStrips3D(strips, colors=color,
                                              radii=rr.Radius.ui_points(radius)))
        return
    bounds = [0, *cuts, frames.count]
    rows: list[int] = []
    groups: list[list[F64]] = []
    for lo, hi in itertools.pairwise(bounds):
        inside = runs[(at[runs[:, 0]] >= lo) & (at[runs[:, 0]] < hi)]
        strips = _strips(path, inside, keep)
        if strips or groups:
            rows.append(lo)
            groups.append(strips)
    if not any(groups):
        return
    rf = np.asarray(rows, dtype=np.int64)
    lg.columns(entity, rf, frames.stamps_ns[rf], rr.LineStrips3D.columns(
        strips=[s for g in groups for s in g]).partition([len(g) for g in groups]))
    lg.static(entity, rr.LineStrips3D.from_fields(colors=color,
                                                  radii=rr.Radius.ui_points(radius)))


def _replay(lg: _Logger, a: Analysis, h: str, *, paths: Paths, frames: Frames,
            colors: dict[str, RGB], view: View, budget: dict[str, int],
            segments: list[str]) -> np.ndarray:
    """One hypothesis' 3D replay; returns which frames it drew (a mask over the frames)."""
    drawn = np.zeros(frames.count, dtype=bool)
    lg.static(paths.hypothesis(h), rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    lg.static(paths.world(h), rr.Transform3D(translation=-(view.level @ view.centre),
                                             mat3x3=view.level))
    # the camera
    stamps, rot, centre = a.camera_poses(h)
    fidx = frames.index(stamps)
    keep = frames.keep(fidx)
    drawn[fidx[keep]] = True
    quat = quaternions(rot[keep])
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
        drawn[pl.frames] = True
        _draw_object(lg, pl, np.full(pl.frames.shape[0], pl.m), body=paths.body(h, k),
                     path=paths.path(h, k), trail=paths.trail(h, k), pts=pts, color=color,
                     label=label, frames=frames)
    return drawn


def _followed_replay(lg: _Logger, a: Analysis, spans: list[FollowedSpan], *, paths: Paths,
                     frames: Frames, colors: dict[str, RGB], budget: dict[str, int],
                     segments: list[str]) -> np.ndarray:
    """The replay of a timeline in the frame of whichever background segment is current
    (:func:`~bgrerun.report.geometry.followed_spans`): the camera and every object tracked
    during a span drawn in that span's segment's frame, carried into one display frame
    (chained at a handover with overlap, a cut without); each span's background points
    appear when it starts and stay faded ("last seen") after a chained handover, or go at a
    cut. Returns which frames it drew (a mask over the frames)."""
    drawn = np.zeros(frames.count, dtype=bool)
    if not spans:
        return drawn
    lg.static(paths.followed, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    first = hypothesis_view(a, spans[0].segment)
    starts = frames.index(np.array([sp.start_ns for sp in spans], dtype=np.int64))
    starts[0] = 0
    cuts = [int(starts[i]) for i, sp in enumerate(spans) if sp.chained is False]
    stamps, rot, centre, runs = followed_camera(a, spans, frames)
    if stamps.shape[0]:
        fidx = frames.index(stamps)
        drawn[fidx] = True
        cam = f"{paths.followed_world}/camera"
        lg.columns(cam, fidx, stamps, rr.Transform3D.columns(
            translation=centre, quaternion=quaternions(rot)))
        lg.static(cam, pinhole(a.recording.intrinsics, size=0.08 * first.extent,
                               color=_rgba(CAMERA)))
        keep = np.ones(stamps.shape[0], dtype=bool)
        _paths(lg, f"{paths.followed_world}/camera_path", centre, fidx, runs,
               color=_rgba(CAMERA, PATH_ALPHA), radius=0.8, frames=frames, cuts=cuts)
        if stamps.shape[0] >= 2:
            _trail(lg, paths.followed_trail("camera"), centre, frames=fidx, stamps_ns=stamps,
                   runs=runs, keep=keep, color=_rgba(CAMERA), radius=1.5)
    # each span's background: its points in the display frame from the span's start
    rows: dict[str, list[tuple[int, F64, int, str]]] = {}
    for i, sp in enumerate(spans):
        pts = subsample(a.recording.segment(sp.segment).points, budget.get(sp.segment, 0))
        who = sp.segment if sp.decided else f"{sp.segment}? (undecided, best guess)"
        rows.setdefault(sp.segment, []).append(
            (int(starts[i]), sp.display.points(pts), 255, f"{who}: the background now"))
        if i + 1 < len(spans) and spans[i + 1].segment != sp.segment:
            # after the span: faded where the next frame continues this one, gone at a cut
            nxt = int(starts[i + 1])
            if spans[i + 1].chained:
                rows[sp.segment].append((nxt, sp.display.points(pts), LAST_SEEN_ALPHA,
                                         f"{sp.segment} (earlier background)"))
        if i + 1 < len(spans) and spans[i + 1].chained is False:
            # a cut: every background drawn so far goes (another frame from here)
            nxt = int(starts[i + 1])
            for items in rows.values():
                if items[-1][0] < nxt:
                    items.append((nxt, np.zeros((0, 3)), 0, ""))
    for g, items in rows.items():
        items.sort(key=lambda r: r[0])
        color = colors.get(g, (200, 200, 200))
        ent = paths.followed_background(g)
        fr = np.array([r[0] for r in items], dtype=np.int64)
        lengths = [int(r[1].shape[0]) for r in items]
        # the points, and one label per row (the first point of the row carries it), in
        # one chunk
        lg.columns(ent, fr, frames.stamps_ns[fr], rr.ComponentColumnList([
            *rr.Points3D.columns(
                positions=np.concatenate([r[1] for r in items]).astype(np.float32),
                colors=np.concatenate([np.tile(np.array(_rgba(color, r[2]), np.uint8),
                                               (r[1].shape[0], 1)) for r in items]),
            ).partition(lengths),
            *rr.Points3D.columns(labels=[r[3] for r in items if r[3]]).partition(
                [1 if r[3] else 0 for r in items])]))
        lg.static(ent, rr.Points3D.from_fields(radii=rr.Radius.ui_points(1.5),
                                               show_labels=True))
    # every object, under whichever segment is the background while it is tracked
    backgrounds = {sp.segment for sp in spans}
    for k in segments:
        if k in backgrounds:
            continue
        pl = followed_placement(a, spans, k, frames)
        if pl is None or pl.frames.shape[0] == 0:
            continue
        drawn[pl.frames] = True
        pts = subsample(a.recording.segment(k).points, budget.get(k, 0))
        _draw_object(lg, pl, pl.scales, body=f"{paths.followed_segment(k)}/body",
                     path=f"{paths.followed_segment(k)}/path", trail=paths.followed_trail(k),
                     pts=pts, color=colors.get(k, (255, 255, 255)), label=k, frames=frames,
                     cuts=cuts)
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
        # one entity per group, one series per hypothesis (a row holds every hypothesis'
        # value, NaN where it has none: the viewer leaves a gap there), styled per series
        hyps = list(per_h)
        if not hyps:
            continue
        y = np.stack([np.asarray(per_h[h], dtype=np.float64) for h in hyps], axis=1)
        ok = np.isfinite(y).any(axis=1)
        if not ok.any():
            continue
        path = paths.hypotheses_series(group)
        lg.columns(path, fidx[ok], ev.stamps_ns[ok], rr.Scalars.columns(scalars=y[ok]))
        lg.static(path, rr.SeriesLines(
            colors=[_rgba(colors.get(h, (255, 255, 255))) for h in hyps], names=hyps,
            widths=[3.0 if h == target else 1.5 for h in hyps]))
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


class _Column:
    """An Arrow column as :func:`rerun.send_columns` takes it (its descriptor and array)."""

    def __init__(self, descriptor: rr.ComponentDescriptor, array: pa.Array) -> None:
        self.descriptor = descriptor
        self.array = array

    def component_descriptor(self) -> rr.ComponentDescriptor:
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


class _Bars:
    """Every bar chart of the report (the curves over the relative scale, their marks and
    bands: hundreds of small static ``BarChart`` entities), converted to Arrow in one batch
    and sent as one static chunk per entity (``send_columns`` without an index), instead
    of one ``BarChart`` archetype built and logged per entity."""

    def __init__(self) -> None:
        self.paths: list[str] = []
        self.x: list[F64] = []
        self.y: list[F64] = []
        self.widths: list[np.ndarray] = []
        self.colors: list[int] = []

    def add(self, path: str, x: F64, y: F64, *, width: float | F64,
            color: list[int]) -> bool:
        """One bar chart: bars at ``x`` of heights ``y``, ``width`` wide (one for all, or
        one each); non-finite bars left out."""
        ok = np.isfinite(x) & np.isfinite(y)
        if not np.any(ok):
            return False
        n = int(ok.sum())
        self.paths.append(path)
        self.x.append(np.asarray(x[ok], dtype=np.float64))
        self.y.append(np.asarray(y[ok], dtype=np.float64))
        w = np.asarray(width, dtype=np.float32)
        self.widths.append(np.full(n, w, dtype=np.float32) if w.ndim == 0 else w[ok])
        r, g, b = color[0], color[1], color[2]
        a = color[3] if len(color) > 3 else 255
        self.colors.append((r << 24) | (g << 16) | (b << 8) | a)
        return True

    def send(self, lg: _Logger) -> None:
        if not self.paths:
            return
        # the descriptors and the tensor type from the SDK's own definitions (an example
        # ``BarChart`` would convert a tensor, which imports ``pyarrow.compute``: 0.1 s)
        bc = rr.BarChart
        desc = {"BarChart:values": bc.descriptor_values(),
                "BarChart:abscissa": bc.descriptor_abscissa(),
                "BarChart:widths": bc.descriptor_widths(),
                "BarChart:color": bc.descriptor_color()}
        tensor = _TensorBuilder(rr.components.TensorDataBatch._ARROW_DATATYPE)
        unit = np.array([0, 1], dtype=np.int32)
        colors = np.asarray(self.colors, dtype=np.uint32)
        for i, path in enumerate(self.paths):
            # one unsliced array per entity: the SDK's Arrow import takes a slice of a
            # union as the union's start
            n = np.array([0, self.y[i].shape[0]], dtype=np.int32)
            cols = [
                _Column(desc["BarChart:values"], pa.ListArray.from_arrays(
                    unit, tensor.one(self.y[i]))),
                _Column(desc["BarChart:abscissa"], pa.ListArray.from_arrays(
                    unit, tensor.one(self.x[i]))),
                _Column(desc["BarChart:widths"], pa.ListArray.from_arrays(
                    n, pa.array(self.widths[i], type=pa.float32()))),
                # (not ``pa.Array.take``: it imports ``pyarrow.compute``, 0.1 s)
                _Column(desc["BarChart:color"], pa.ListArray.from_arrays(
                    unit, pa.array(colors[i : i + 1], type=pa.uint32()))),
            ]
            lg.rec.send_columns(path, indexes=[], columns=cast(list[rr.ComponentColumn], cols))
            lg.entities.add(path)


class _TensorBuilder:
    """One-element ``TensorData`` Arrow arrays of 1-D float64 tensors (a ``BarChart``'s
    values or abscissa), built straight from the buffers (the SDK's converter costs a
    few milliseconds per tensor)."""

    def __init__(self, tensor_type: pa.StructType) -> None:
        self.type = tensor_type
        self.fields = [tensor_type.field(i) for i in range(tensor_type.num_fields)]
        self.union: pa.UnionType = self.fields[2].type
        self.f64 = list(self.union.type_codes).index(11)
        self.empty = [pa.array([], type=self.union.field(j).type)
                      for j in range(self.union.num_fields)]
        self.type_ids = pa.py_buffer(np.array([self.union.type_codes[self.f64]], np.int8))
        self.offsets = pa.py_buffer(np.zeros(1, dtype=np.int32))
        self.names = pa.nulls(1, type=self.fields[1].type)
        self.unit = np.array([0, 1], dtype=np.int32)

    def one(self, values: F64) -> pa.StructArray:
        n = int(values.shape[0])
        shape = pa.ListArray.from_arrays(self.unit, pa.array(np.array([n], np.uint64)),
                                         type=self.fields[0].type)
        children = list(self.empty)
        children[self.f64] = pa.ListArray.from_arrays(
            np.array([0, n], dtype=np.int32), pa.array(values, type=pa.float64()),
            type=self.union.field(self.f64).type)
        buffer = pa.Array.from_buffers(self.union, 1, [None, self.type_ids, self.offsets],
                                       children=children)
        return pa.StructArray.from_arrays([shape, self.names, buffer], fields=self.fields)


#: The criterion's own optimum, drawn in its curve's bar chart: a thin bar this much taller
#: than the curve (or its floor), so it stands out of the curve at the optimum.
OWN_MARK_HEIGHT = 1.15


def _curve(lg: _Logger, path: str, curve: Curve, color: list[int], *,
           own_m: float | None = None, floor: float = 0.0) -> float | None:
    """A curve over the relative scale as one bar chart, with the criterion's own optimum
    ``own_m`` as one more thin bar standing out of it (one entity for both: the bar charts
    are most of the report's entities). Returns the curve's top (``None``: nothing
    finite, nothing drawn)."""
    x = np.log10(curve.m_raw)
    y = np.asarray(curve.value, dtype=np.float64)
    finite = y[np.isfinite(x) & np.isfinite(y)]
    if not finite.size:
        return None
    width = float(np.median(np.diff(x))) if x.size > 1 else 0.1
    top = float(finite.max())
    return _bars_with_mark(lg, path, x, y, width=width, color=color, own_m=own_m,
                           top=max(top, floor))


def _bars_with_mark(lg: _Logger, path: str, x: F64, y: F64, *, width: float,
                    color: list[int], own_m: float | None, top: float) -> float:
    """Bars ``(x, y)`` of one width, and, for a valid ``own_m``, a bar of
    :data:`MARK_WIDTH` at ``log10 own_m`` :data:`OWN_MARK_HEIGHT` times ``top`` high."""
    widths: float | F64 = width
    if own_m is not None and np.isfinite(own_m) and own_m > 0:
        x = np.append(x, np.log10(own_m))
        y = np.append(y, OWN_MARK_HEIGHT * top)
        widths = np.append(np.full(x.shape[0] - 1, width), MARK_WIDTH)
    lg.bars.add(path, x, y, width=widths, color=color)
    return top


#: Opacity of a mark shared with a shaded 90 % interval (one bar chart, one colour: the mark
#: inside the interval is drawn over it, so it shows brighter than the shading).
BAND_ALPHA = 110
MARK_WIDTH = 0.03


def _interval_bar(interval: object, limits: tuple[float, float]) -> tuple[float, float] | None:
    """``(abscissa, width)`` of a bar spanning a 90 % interval ``[lo, hi]`` of ``m`` (log10
    axis; the viewer draws a bar from its abscissa rightwards); an unbounded side (0,
    ``None``, infinite) reaches the edge of the curve, ``limits``."""
    if not (isinstance(interval, list | tuple) and len(interval) == 2):
        return None
    lo, hi = (float(x) if isinstance(x, int | float) else float("nan") for x in interval)
    lo = lo if np.isfinite(lo) and lo > 0 else limits[0]
    hi = hi if np.isfinite(hi) and hi > 0 else limits[1]
    lo, hi = max(lo, limits[0]), min(hi, limits[1])
    if not hi >= lo > 0:
        return None
    x0, x1 = float(np.log10(lo)), float(np.log10(hi))
    return x0, max(x1 - x0, 0.01)


def _marks(lg: _Logger, base: str, *, own_interval: object,
           chosen: tuple[float | None, object], height: float,
           limits: tuple[float, float] | None) -> None:
    """A criterion's marks behind its curve (whose own bar chart marks its optimum), one
    bar chart per colour: ``own`` (white: the criterion's 90 % interval of ``m``, the
    curve's flat region at the pair's noise) and ``chosen`` (red: the relative scale
    chosen for the replay and its interval, ``(m, interval)``, either ``None``; opaque
    when there is no interval)."""
    for name, (m, interval), color in (("own", (None, own_interval), MARK_CRITERION),
                                       ("chosen", chosen, MARK_CHOSEN)):
        xs: list[float] = []
        ws: list[float] = []
        band = _interval_bar(interval, limits) if limits is not None else None
        if band is not None:
            xs.append(band[0])
            ws.append(band[1])
        if m is not None and np.isfinite(m) and m > 0:
            xs.append(float(np.log10(m)))
            ws.append(MARK_WIDTH)
        if xs:
            lg.bars.add(f"{base}/{name}", np.asarray(xs), np.full(len(xs), height),
                        width=np.asarray(ws),
                        color=_rgba(color, BAND_ALPHA if band is not None else 255))


def _scale_marks(lg: _Logger, base: str, p: PairScore, chosen: ScaleChoice | None, *,
                 height: float) -> None:
    """:func:`_marks` of a criterion with a curve over the grid (its intervals limited to
    the curve's range)."""
    limits = ((float(p.curve.m_raw.min()), float(p.curve.m_raw.max()))
              if p.curve is not None else None)
    _marks(lg, base, own_interval=p.scale.m_interval if p.scale is not None else None,
           chosen=(chosen.m, chosen.interval) if chosen is not None else (None, None),
           height=height, limits=limits)


def _curves(lg: _Logger, a: Analysis, paths: Paths, colors: dict[str, RGB],
            shown: set[str]) -> None:
    for (h, k) in sorted(a.families):
        if h not in shown:
            continue  # a hypothesis without a tab (a timeline replays only a few)
        ch = a.scales.get(h, {}).get(k)
        chosen_m = (ch.m if ch is not None else None, None)
        color = _rgba(colors.get(k, (255, 255, 255)), 220)
        ind = a.criteria.get("independence")
        p = ind.pairs.get((h, k)) if ind else None
        if p is not None and p.curve is not None:
            base = paths.curve_group(h, k, "independence_rv")
            top = _curve(lg, f"{base}/curve", p.curve, color, own_m=p.m, floor=1.0)
            _scale_marks(lg, base, p, ch, height=1.0 if top is None else top)
            di = independence.detail_of(p)
            if di is not None:
                base = paths.curve_group(h, k, "independence_paper")
                top = _curve(lg, f"{base}/curve", di.paper_curve, color, own_m=di.m_paper,
                             floor=1.0)
                _marks(lg, base, own_interval=None, chosen=chosen_m,
                       height=3.0 if top is None else top, limits=None)
        pl = a.criteria.get("planarity")
        p = pl.pairs.get((h, k)) if pl else None
        if p is not None and p.curve is not None:
            base = paths.curve_group(h, k, "planarity")
            top = _curve(lg, f"{base}/curve", p.curve, color, own_m=p.m, floor=1.0)
            dp = planarity.detail_of(p)
            if dp is not None:
                _curve(lg, f"{base}/linearity", dp.linearity_curve, _rgba(SECOND_SERIES, 50))
            _scale_marks(lg, base, p, ch, height=1.0 if top is None else top)
        hd = a.criteria.get("heading")
        p = hd.pairs.get((h, k)) if hd else None
        if p is not None and p.curve is not None:
            base = paths.curve_group(h, k, "heading")
            top = _curve(lg, f"{base}/curve", p.curve, color, own_m=p.m)
            _scale_marks(lg, base, p, ch, height=1.0 if top is None else top)
        if p is not None and p.histogram is not None and p.histogram.counts.size:
            base = paths.curve_group(h, k, "heading_histogram")
            hist = p.histogram
            centres = 0.5 * (hist.edges_log_m[1:] + hist.edges_log_m[:-1]) * LOG10E
            width = float(np.median(np.diff(hist.edges_log_m))) * LOG10E
            counts = np.asarray(hist.counts, dtype=np.float64)
            dh = p.detail
            peak = dh.peak_m if isinstance(dh, heading.HeadingDetail) else None
            if np.isfinite(counts).any():
                top = _bars_with_mark(lg, f"{base}/curve", centres, counts, width=width,
                                      color=color, own_m=peak,
                                      top=max(float(np.nanmax(counts)), 1.0))
                _marks(lg, base, own_interval=None, chosen=chosen_m, height=top, limits=None)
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


def handover_lines(spans: list[FollowedSpan], frames: Frames) -> tuple[str, ...]:
    """One summary line per change of background in the followed replay: chained (and by
    what) or a cut."""
    origin = int(frames.stamps_ns[0]) if frames.count else 0
    out = []
    for prev, sp in itertools.pairwise(spans):
        when = _clock(sp.start_ns - origin)
        if sp.chained:
            how = (f"its frame chained onto {prev.segment}'s by their similarity over "
                   f"{sp.overlap_frames} common frames (scale {sp.scale:.3g})"
                   if sp.overlap_frames else "the same segment, the same frame")
            out.append(f"{when}: {prev.segment} -> {sp.segment}, {how}: the scene continues")
        else:
            out.append(f"{when}: {prev.segment} -> {sp.segment}: **a cut** (no overlap to chain "
                       f"the two frames by); from here the replay is in {sp.segment}'s own "
                       "frame, and the earlier background is not drawn")
    return tuple(out)


def _clock(ns: int) -> str:
    s = ns / 1e9
    return f"{int(s // 60)}:{s % 60:04.1f}" if s >= 60 else f"{s:.1f} s"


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
    spans = followed_spans(a) if a.timeline is not None else []
    drawing = Drawing(frames=frames.count, stride=frames.stride, drawn_frames=drawn_frames,
                      points_total=sum(sizes.values()), points_drawn=sum(budget.values()),
                      max_points=max_points, scale_fallbacks=fallbacks,
                      handovers=handover_lines(spans, frames))
    # what a person reads first goes first: a viewer shows the report while it streams in
    _properties(rec, a, name=recording_name)
    lg.doc(paths.summary, summary(a, frames, colors, drawing))
    lg.doc(paths.table("planarity"), planarity_table(a))
    lg.doc(paths.table("independence"), independence_table(a))
    lg.doc(paths.table("scales"), scales_table(a))
    _evidence(lg, a, paths, frames, colors)
    log_timeline(a, paths, frames, send=lg.columns, static=lg.static)
    drawn = np.zeros(frames.count, dtype=bool)
    for h in hyps:
        lg.doc(paths.note(h), hypothesis_note(a, h))
        drawn |= _replay(lg, a, h, paths=paths, frames=frames, colors=colors,
                         view=hypothesis_view(a, h), budget=budget, segments=scored)
    if spans:
        drawn |= _followed_replay(lg, a, spans, paths=paths, frames=frames, colors=colors,
                                  budget=budget, segments=scored)
    _curves(lg, a, paths, colors, set(hyps))
    lg.bars.send(lg)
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
        stride=frames.stride, drawn_frames=int(drawn.sum()), points_total=drawing.points_total,
        points_drawn=drawing.points_drawn, seconds=time.perf_counter() - started,
        camera=cam, warnings=tuple(problems),
    )
