"""What the report draws, computed from an :class:`~bgrerun.core.analysis.Analysis` (numpy only).

Nothing here imports Rerun: the replay geometry, the drawing decimation, the colours and the
viewing frame of each hypothesis are plain arrays, so they can be checked without a viewer.

Replay under hypothesis ``h`` (``h``'s frame is the world, ``h``'s recording units):

- the camera at frame ``i`` is at ``t_h(i)`` with orientation ``R_h(i)`` (camera -> ``h``);
- a point ``P`` of segment ``k``'s reconstruction sits at
  ``t_h(i) + m R_h(i) R_k(i)^T (P - t_k(i))``: the camera sees ``P`` at
  ``R_k(i)^T (P - t_k(i))`` in ``k``'s units, ``m`` (the relative scale) times that in ``h``'s,
  placed by ``h``'s camera pose. That is one rigid motion with scale per frame,
  ``X = T(i) + m R_o(i) P`` with ``R_o = R_h R_k^T`` and ``T = t_h - m R_o t_k``
  (:meth:`~bgrerun.core.analysis.Analysis.object_poses`), so each segment's points are logged once
  in its own frame and moved by a per-frame transform.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bgrerun.core.analysis import Analysis
from bgrerun.core.family import Track

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]
RGB = tuple[int, int, int]

#: Colour-blind safe (Okabe-Ito), bright enough on the viewer's dark background.
PALETTE: tuple[RGB, ...] = (
    (230, 159, 0),    # orange
    (86, 180, 233),   # sky blue
    (0, 158, 115),    # bluish green
    (240, 228, 66),   # yellow
    (204, 121, 167),  # reddish purple
    (213, 94, 0),     # vermillion
    (0, 114, 178),    # blue
    (170, 220, 120),  # light green
)
#: The verdict's background (and the rest of its body) in neutral greys.
BACKGROUND_GREYS: tuple[RGB, ...] = ((200, 200, 200), (150, 150, 150), (120, 120, 120))
CAMERA: RGB = (255, 255, 255)
#: A visibility gap longer than this many frames of the recording hides a segment.
GAP_FRAMES = 3


@dataclass(frozen=True, eq=False)
class Frames:
    """The recording's own frame index, and which frames are drawn.

    Attributes
    ----------
    stamps_ns:
        ``(F,)`` every distinct stamp of every segment, ascending: frame ``i`` is ``stamps_ns[i]``.
    stride:
        Draw one frame in ``stride`` (1: every frame).
    """

    stamps_ns: I64
    stride: int

    @property
    def count(self) -> int:
        """Number of frames ``F``."""
        return int(self.stamps_ns.shape[0])

    def index(self, stamps_ns: I64) -> I64:
        """Frame index of each stamp (the last frame at or before it)."""
        i = np.searchsorted(self.stamps_ns, stamps_ns, side="right") - 1
        return np.asarray(np.clip(i, 0, max(self.count - 1, 0)), dtype=np.int64)

    def keep(self, frames: I64) -> Bool:
        """Which of the (ascending) ``frames`` are drawn: the first in each stride bucket,
        and the last one."""
        n = frames.shape[0]
        if n == 0 or self.stride <= 1:
            return np.ones(n, dtype=bool)
        bucket = frames // self.stride
        out = np.empty(n, dtype=bool)
        out[0] = True
        out[1:] = bucket[1:] != bucket[:-1]
        out[-1] = True
        return out


#: Frames drawn per trajectory by default (``max_draw_frames`` of the report).
DRAW_FRAMES = 5000

_FRAMES: weakref.WeakKeyDictionary[Analysis, dict[int, Frames]] = weakref.WeakKeyDictionary()


def recording_frames(analysis: Analysis, max_draw_frames: int) -> Frames:
    """The frame index over every segment's stamps and the drawing stride (computed once
    per analysis and stride)."""
    cache = _FRAMES.setdefault(analysis, {})
    key = max(max_draw_frames, 1)
    if key in cache:
        return cache[key]
    if cache:
        stamps = next(iter(cache.values())).stamps_ns
    else:
        parts = [s.stamps_ns for s in analysis.recording.segments]
        stamps = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
    n = int(stamps.shape[0])
    stride = max(1, math.ceil(n / key))
    cache[key] = Frames(stamps_ns=stamps.astype(np.int64), stride=stride)
    return cache[key]


def display_target(analysis: Analysis) -> str | None:
    """The hypothesis the report opens on: the background, or the best guess."""
    v = analysis.verdict
    target = v.background or v.pick
    if target is None and analysis.hypotheses:
        target = analysis.hypotheses[0]
    return target


def segment_colors(analysis: Analysis) -> dict[str, RGB]:
    """A stable colour per segment: greys for the verdict's background body (the best guess
    when undecided), palette colours for the others, in recording order."""
    target = display_target(analysis)
    try:
        grey_body = analysis.bodies.group_of(target) if target else ()
    except KeyError:
        grey_body = (target,) if target else ()
    out: dict[str, RGB] = {}
    j = 0
    for name in analysis.recording.names:
        if name in grey_body:
            out[name] = BACKGROUND_GREYS[min(grey_body.index(name), len(BACKGROUND_GREYS) - 1)]
        else:
            out[name] = PALETTE[j % len(PALETTE)]
            j += 1
    return out


@dataclass(frozen=True, eq=False)
class Placement:
    """Segment ``k`` placed in hypothesis ``h``'s frame, at the frames the replay draws.

    Attributes
    ----------
    frames:
        ``(M,)`` frame index of each drawn pose (the drawing decimation, and the first and
        last pose of every visible run).
    stamps_ns:
        ``(M,)`` the poses' stamps.
    rotation:
        ``(M, 3, 3)`` ``R_o``.
    translation:
        ``(M, 3)`` ``T``: a point ``P`` of ``k`` sits at ``T + m R_o P``.
    m:
        Relative scale used (recording units).
    centroid_path:
        ``(M, 3)`` where ``k``'s centroid is.
    runs:
        ``(R, 2)`` start and end (exclusive) indices into the drawn poses of each visible
        run (runs are cut where the pair is not tracked for more than :data:`GAP_FRAMES`
        frames of the recording).
    common:
        Poses the pair has in all (before the decimation).
    """

    frames: I64
    stamps_ns: I64
    rotation: F64
    translation: F64
    m: float
    centroid_path: F64
    runs: I64
    common: int = 0


def visible_runs(frames: I64, gap: int = GAP_FRAMES) -> I64:
    """``(R, 2)`` runs of ``frames`` without a gap of more than ``gap`` frames."""
    n = frames.shape[0]
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64)
    cut = np.flatnonzero(np.diff(frames) > gap + 1) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [n]])
    return np.stack([starts, ends], axis=1).astype(np.int64)


_PLACEMENTS: weakref.WeakKeyDictionary[
    Analysis, dict[tuple[str, str, int], Placement]] = weakref.WeakKeyDictionary()


def placement(analysis: Analysis, h: str, k: str, frames: Frames) -> Placement:
    """Segment ``k``'s poses in ``h``'s frame at its chosen relative scale, at the frames
    drawn (only those are computed, from the scorer's pairing: no family is rebuilt).
    Kept per analysis (the blueprint's view and the replay both ask)."""
    cache = _PLACEMENTS.setdefault(analysis, {})
    key = (h, k, frames.stride)
    hit = cache.get(key)
    if hit is not None:
        return hit
    found: dict[str, object] = {}

    def select(stamps: I64) -> I64:
        idx = frames.index(stamps)
        runs = visible_runs(idx)
        keep = frames.keep(idx)
        if runs.shape[0]:
            keep[runs[:, 0]] = True
            keep[runs[:, 1] - 1] = True
        rows = np.flatnonzero(keep).astype(np.int64)
        found["runs"] = np.stack([np.searchsorted(rows, runs[:, 0]),
                                  np.searchsorted(rows, runs[:, 1] - 1) + 1],
                                 axis=1).astype(np.int64).reshape(-1, 2)
        found["common"] = int(stamps.shape[0])
        return rows

    stamps, rot, trans, m = analysis.object_poses(h, k, select=select)
    centroid = analysis.tracks[k].centroid
    path = trans + m * (rot @ centroid)
    runs = found.get("runs")
    common = found.get("common")
    pl = Placement(frames=frames.index(stamps), stamps_ns=stamps, rotation=rot,
                   translation=trans, m=m, centroid_path=np.asarray(path, dtype=np.float64),
                   runs=runs if isinstance(runs, np.ndarray) else np.zeros((0, 2), np.int64),
                   common=common if isinstance(common, int) else int(stamps.shape[0]))
    cache[key] = pl
    return pl


def subsample(points: F64, count: int, seed: int = 0) -> F64:
    """At most ``count`` of ``points`` ``(P, 3)``, a fixed random subset in stored order."""
    pts = points[np.all(np.isfinite(points), axis=1)]
    if pts.shape[0] <= count:
        return np.asarray(pts, dtype=np.float64)
    pick = np.sort(np.random.default_rng(seed).choice(pts.shape[0], size=count, replace=False))
    return np.asarray(pts[pick], dtype=np.float64)


def point_budget(sizes: dict[str, int], max_points: int) -> dict[str, int]:
    """Points drawn per segment so that one replay draws at most ``max_points``."""
    total = sum(sizes.values())
    if total <= max_points:
        return dict(sizes)
    f = max_points / total
    return {k: min(n, max(1, math.floor(n * f))) for k, n in sizes.items()}


@dataclass(frozen=True, eq=False)
class View:
    """How hypothesis ``h``'s world is shown: levelled and centred for display.

    ``X_display = level @ (X - centre)``; the view looks from ``eye`` at the origin, ``+z``
    up (the mean of the camera's up vectors, so a hand-held or vehicle camera's horizon is
    level), the camera's mean viewing direction along ``+x``.

    Attributes
    ----------
    level:
        ``(3, 3)`` rotation from ``h``'s frame to the display frame.
    centre:
        ``(3,)`` point of ``h``'s frame put at the display origin.
    extent:
        Robust radius of the action (camera path and object centroid paths), ``h``'s units.
    eye:
        ``(3,)`` eye position in display coordinates.
    levelled:
        Whether an up direction could be estimated.
    """

    level: F64
    centre: F64
    extent: float
    eye: F64
    levelled: bool


def _unit(v: F64) -> F64 | None:
    n = float(np.linalg.norm(v))
    return None if n < 1e-9 or not math.isfinite(n) else np.asarray(v / n, dtype=np.float64)


_VIEWS: weakref.WeakKeyDictionary[Analysis, dict[str, View]] = weakref.WeakKeyDictionary()


def hypothesis_view(analysis: Analysis, h: str) -> View:
    """The display frame of hypothesis ``h`` (see :class:`View`); computed once per
    analysis and hypothesis (the replay and the blueprint both ask), and kept only as long
    as the analysis is (a batch worker writes many reports)."""
    views = _VIEWS.setdefault(analysis, {})
    if h not in views:
        views[h] = _hypothesis_view(analysis, h)
    return views[h]


def _hypothesis_view(analysis: Analysis, h: str) -> View:
    _, rot, centre_path = analysis.camera_poses(h)
    # camera axes in h's frame, RDF: x right, y down, z forward
    up = _unit(-rot[:, :, 1].mean(axis=0))
    fwd = _unit(rot[:, :, 2].mean(axis=0))
    levelled = up is not None and float(np.linalg.norm(-rot[:, :, 1].mean(axis=0))) > 0.3
    if up is None or not levelled:
        level = np.eye(3)
        levelled = False
    else:
        f = fwd if fwd is not None else np.array([1.0, 0.0, 0.0])
        x = _unit(f - (f @ up) * up)
        for axis in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]):
            if x is None:
                x = _unit(np.cross(up, axis))
        x = x if x is not None else np.array([1.0, 0.0, 0.0])
        y = np.cross(up, x)
        level = np.stack([x, y, up], axis=0)
    # frame the action: the camera path and every object's centroid path, robustly (a
    # wrong hypothesis may fling objects far away; they stay drawn, outside the frame)
    core = [centre_path]
    frames = recording_frames(analysis, DRAW_FRAMES)
    for k in analysis.recording.names:
        if (h, k) in analysis.families:
            # the drawn centroid path (the replay's own placement, decimated)
            path = placement(analysis, h, k, frames).centroid_path
            core.append(path[np.all(np.isfinite(path), axis=1)])
    cloud = np.concatenate(core)
    cam_c = np.median(centre_path, axis=0)
    centre = np.median(cloud, axis=0)
    cam_spread = float(np.percentile(np.linalg.norm(centre_path - cam_c, axis=1), 90))
    dist = np.linalg.norm(cloud - centre, axis=1)
    extent = float(np.percentile(dist, 85)) if dist.size else 1.0
    # never tighter than the camera's own motion, never a pin-hole view of one far object
    extent = max(extent, 1.2 * cam_spread)
    extent = min(extent, max(20.0 * cam_spread, float(np.percentile(dist, 50)) * 3.0))
    if not math.isfinite(extent) or extent <= 1e-9:
        seg_pts = analysis.recording.segment(h).points
        extent = float(np.ptp(seg_pts, axis=0).max()) / 4 if seg_pts.shape[0] else 1.0
        extent = extent if math.isfinite(extent) and extent > 1e-9 else 1.0
    # from behind and above the camera's mean viewing direction
    elev = math.radians(35.0)
    eye = np.array([-math.cos(elev), -0.25, math.sin(elev)]) * 1.3 * extent
    return View(level=np.asarray(level, dtype=np.float64), centre=np.asarray(centre),
                extent=extent, eye=eye, levelled=levelled)


def settle_index(analysis: Analysis) -> int | None:
    """Evidence step from which the combiner's favourite stays the final pick (and, when
    decided, above the threshold), or ``None`` without evidence."""
    ev = analysis.evidence
    pick = analysis.verdict.background or analysis.verdict.pick
    if ev is None or pick is None or pick not in ev.probabilities or ev.stamps_ns.size == 0:
        return None
    hyps = [h for h in ev.probabilities if h in analysis.hypotheses]
    probs = np.stack([np.nan_to_num(ev.probabilities[h], nan=-1.0) for h in hyps], axis=1)
    lead = np.array(hyps)[np.argmax(probs, axis=1)]
    ok = lead == pick
    if analysis.verdict.decided:
        ok &= np.nan_to_num(ev.probabilities[pick], nan=0.0) >= analysis.model.threshold
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return int(bad[-1] + 1) if bad.size else 0


#: Length of the recent trail drawn behind the camera and every object, seconds.
TRAIL_SECONDS = 5.0


def trail_window(frames: Frames) -> tuple[int, float]:
    """The trail's length in frames (for the ``frame`` timeline) and seconds (``time``)."""
    if frames.count < 2:
        return 1, TRAIL_SECONDS
    period = float(np.median(np.diff(frames.stamps_ns))) * 1e-9
    n = round(TRAIL_SECONDS / period) if period > 0 else 50
    return max(5, min(int(n), frames.count)), TRAIL_SECONDS


# ---------------------------------------------------------------------- the followed replay

#: Common frames two background segments need over their overlap for their frames to be
#: chained at a handover (fewer: the replay cuts to the new segment's own frame).
CHAIN_FRAMES = 2
#: The camera must move over the overlap by this many times its frame-to-frame noise for
#: the similarity's scale to be fitted (else: the ratio of the viewing depths).
MOVED_JITTERS = 5.0


@dataclass(frozen=True, eq=False)
class Display:
    """``X_display = scale * rotation @ X + offset``: one background segment's frame (its
    recording units) in the followed replay's display frame."""

    scale: float
    rotation: F64
    offset: F64

    def points(self, x: F64) -> F64:
        """Points ``(..., 3)`` into the display frame."""
        return np.asarray(self.scale * (x @ self.rotation.T) + self.offset, dtype=np.float64)

    def then(self, scale: float, rotation: F64, offset: F64) -> Display:
        """``self`` after ``X -> scale * rotation @ X + offset`` (a frame chained into this
        one)."""
        return Display(scale=self.scale * scale, rotation=self.rotation @ rotation,
                       offset=self.scale * (self.rotation @ offset) + self.offset)


@dataclass(frozen=True, eq=False)
class FollowedSpan:
    """One span of the followed replay.

    Attributes
    ----------
    segment:
        The span's background segment (its best guess when undecided).
    decided:
        Whether the span is decided.
    start_ns, end_ns:
        The span (both ends included).
    display:
        The segment's frame in the display frame.
    chained:
        How the span joins the previous one: ``None`` for the first span, ``True`` when
        the two segments' frames are chained by their similarity over the overlap,
        ``False`` for a cut (no overlap to chain them by).
    overlap_frames:
        Common frames of the previous span's segment and this one.
    scale:
        The similarity's scale (this segment's units into the previous one's), NaN at a
        cut.
    """

    segment: str
    decided: bool
    start_ns: int
    end_ns: int
    display: Display
    chained: bool | None
    overlap_frames: int
    scale: float


def segment_similarity(analysis: Analysis, a: str, b: str) -> tuple[int, float, F64, F64]:
    """The similarity taking segment ``b``'s frame onto segment ``a``'s (recording units),
    ``X_a = s Q X_b + t``, from the two camera trajectories over their common frames:
    ``Q`` the chordal mean of ``R_a R_b^T``, ``s`` and ``t`` a least-squares fit of the
    camera centres given ``Q`` (the ratio of the two reconstructions' viewing depths when
    the camera hardly moves over the overlap). Returns ``(common frames, s, Q, t)``;
    fewer than :data:`CHAIN_FRAMES` common frames: ``(n, nan, I, 0)``."""
    from readers.pairing import pair_tracks

    ta, tb = analysis.tracks[a], analysis.tracks[b]
    paired = pair_tracks(ta.as_segment(), tb.as_segment())
    n = paired.frames
    if n < CHAIN_FRAMES:
        return n, float("nan"), np.eye(3), np.zeros(3)
    ra, rb = ta.rot_at(paired.index_a), tb.rot_at(paired.index_b)
    u, _, vt = np.linalg.svd((ra @ rb.transpose(0, 2, 1)).sum(axis=0))
    d = float(np.sign(np.linalg.det(u @ vt)))
    q = np.asarray(u @ np.diag([1.0, 1.0, d]) @ vt, dtype=np.float64)
    ca = ta.pos[paired.index_a] * ta.scale + ta.centroid
    cb = (tb.pos[paired.index_b] * tb.scale + tb.centroid) @ q.T
    ma, mb = ca.mean(axis=0), cb.mean(axis=0)
    ac, bc = ca - ma, cb - mb
    den = float(np.sum(bc * bc))
    # the camera's motion over the overlap must stand out of the poses' noise for the fit
    from bgrerun.core.bodies import jitter

    spread = float(np.sqrt(np.mean(np.sum(ac * ac, axis=1)))) / ta.scale
    moved = spread > MOVED_JITTERS * max(jitter(ta), 1e-12)
    s = float(np.sum(ac * bc)) / den if den > 1e-18 and moved else float("nan")
    if not (np.isfinite(s) and s > 0):
        s = _speed_ratio(ta, tb, int(paired.stamps_ns[0]), int(paired.stamps_ns[-1]))
    if not (np.isfinite(s) and s > 0):
        s = ta.scale / tb.scale
    return n, s, q, np.asarray(ma - s * mb, dtype=np.float64)


#: Seconds around a short overlap over which the camera's speed in each of two frames
#: gives their scale ratio.
SPEED_WINDOW_S = 2.0


def _speed_ratio(ta: Track, tb: Track, lo_ns: int, hi_ns: int) -> float:
    """The ratio of the camera's median speed in ``ta``'s frame to that in ``tb``'s (recording
    units), each over :data:`SPEED_WINDOW_S` around the overlap ``[lo_ns, hi_ns]``; NaN when
    the camera hardly moves there (within a few times its frame-to-frame noise)."""
    from bgrerun.core.bodies import jitter

    w = int(SPEED_WINDOW_S * 1e9)
    speeds = []
    for tr, a, b in ((ta, lo_ns - w, hi_ns), (tb, lo_ns, hi_ns + w)):
        sel = (tr.stamps_ns >= a) & (tr.stamps_ns <= b)
        if int(sel.sum()) < 3:
            return float("nan")
        step = np.linalg.norm(np.diff(tr.pos[sel], axis=0), axis=1)
        dt = np.diff(tr.stamps_ns[sel]) * 1e-9
        if float(np.median(step)) < MOVED_JITTERS * max(jitter(tr), 1e-12):
            return float("nan")
        speeds.append(float(np.median(step / np.maximum(dt, 1e-9))) * tr.scale)
    return speeds[0] / speeds[1]


def followed_spans(analysis: Analysis) -> list[FollowedSpan]:
    """The spans of a timeline analysis in time order, each with its segment's frame in the
    followed replay's display frame: the first segment's frame levelled and centred as its
    own replay (:func:`hypothesis_view`), each next one chained onto the previous one by
    their similarity over their overlap (a map restart continues the scene), or, without
    overlap, a cut to the new segment's own levelled frame. Empty unless the spans name
    at least two segments (with one, the replay under it is the followed replay)."""
    spans = sorted(analysis.spans, key=lambda s: s.start_ns)
    if len({sp.pick for sp in spans if sp.pick in analysis.tracks}) < 2:
        return []
    out: list[FollowedSpan] = []
    for sp in spans:
        g = sp.pick
        if g not in analysis.tracks:
            continue
        if out and out[-1].segment == g:
            prev = out[-1]
            out.append(FollowedSpan(g, sp.segment is not None, sp.start_ns, sp.end_ns,
                                    prev.display, True, 0, 1.0))
            continue
        own = hypothesis_view(analysis, g)
        own_display = Display(1.0, own.level, -(own.level @ own.centre))
        if not out:
            out.append(FollowedSpan(g, sp.segment is not None, sp.start_ns, sp.end_ns,
                                    own_display, None, 0, float("nan")))
            continue
        prev = out[-1]
        n, s, q, t = segment_similarity(analysis, prev.segment, g)
        if np.isfinite(s):
            out.append(FollowedSpan(g, sp.segment is not None, sp.start_ns, sp.end_ns,
                                    prev.display.then(s, q, t), True, n, s))
        else:
            out.append(FollowedSpan(g, sp.segment is not None, sp.start_ns, sp.end_ns,
                                    own_display, False, n, float("nan")))
    return out


def _within(stamps: I64, spans: list[FollowedSpan], i: int) -> Bool:
    """Which ``stamps`` the followed replay draws in span ``i``'s frame: from its start
    (the first span: from the recording's start) to the next span's start."""
    lo = spans[i].start_ns if i > 0 else np.iinfo(np.int64).min
    hi = spans[i + 1].start_ns if i + 1 < len(spans) else np.iinfo(np.int64).max
    return np.asarray((stamps >= lo) & (stamps < hi), dtype=bool)


def followed_camera(analysis: Analysis, spans: list[FollowedSpan],
                    frames: Frames) -> tuple[I64, F64, F64, I64]:
    """The camera over the followed replay: in each span, the span's segment's camera
    poses in the display frame, at the frames drawn. Returns ``(stamps_ns, rotation,
    centre, runs)`` (``runs`` cut at every cut between spans)."""
    parts_s: list[I64] = []
    parts_r: list[F64] = []
    parts_c: list[F64] = []
    cuts: list[int] = []
    for i, sp in enumerate(spans):
        stamps, rot, centre = analysis.camera_poses(sp.segment)
        sel = _within(stamps, spans, i)
        if not np.any(sel):
            continue
        idx = frames.index(stamps[sel])
        keep = frames.keep(idx)
        if sp.chained is False and parts_s:
            cuts.append(sum(p.shape[0] for p in parts_s))
        parts_s.append(stamps[sel][keep])
        parts_r.append(sp.display.rotation @ rot[sel][keep])
        parts_c.append(sp.display.points(centre[sel][keep]))
    if not parts_s:
        return (np.zeros(0, np.int64), np.zeros((0, 3, 3)), np.zeros((0, 3)),
                np.zeros((0, 2), np.int64))
    stamps = np.concatenate(parts_s)
    runs = _split_runs(visible_runs(frames.index(stamps)), cuts)
    return stamps, np.concatenate(parts_r), np.concatenate(parts_c), runs


def _split_runs(runs: I64, cuts: list[int]) -> I64:
    out: list[list[int]] = []
    for s, e in runs.tolist():
        inner = [c for c in cuts if s < c < e]
        for a, b in zip([s, *inner], [*inner, e], strict=True):
            out.append([a, b])
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def followed_placement(analysis: Analysis, spans: list[FollowedSpan], k: str,
                       frames: Frames) -> FollowedPlacement | None:
    """Object ``k`` over the followed replay: in each span during which it is tracked, its
    placement under the span's segment (:func:`placement`, at that segment's chosen
    relative scale, at the frames drawn) carried into the display frame; the scale of each
    pose is in :attr:`FollowedPlacement.scales` (``m`` is NaN). Runs are cut at every cut
    between spans. ``None`` when it is drawn in no span."""
    parts: list[tuple[Placement, FollowedSpan, Bool]] = []
    for i, sp in enumerate(spans):
        if k == sp.segment or (sp.segment, k) not in analysis.families:
            continue
        pl = placement(analysis, sp.segment, k, frames)
        sel = _within(pl.stamps_ns, spans, i)
        if np.any(sel):
            parts.append((pl, sp, sel))
    if not parts:
        return None
    st: list[I64] = []
    fr: list[I64] = []
    rot: list[F64] = []
    trans: list[F64] = []
    path: list[F64] = []
    scale: list[F64] = []
    cuts: list[int] = []
    for j, (pl, sp, sel) in enumerate(parts):
        if j and sp.chained is False:
            cuts.append(sum(x.shape[0] for x in st))
        d = sp.display
        st.append(pl.stamps_ns[sel])
        fr.append(pl.frames[sel])
        rot.append(d.rotation @ pl.rotation[sel])
        trans.append(d.points(pl.translation[sel]))
        path.append(d.points(pl.centroid_path[sel]))
        scale.append(np.full(int(sel.sum()), d.scale * pl.m))
    frames_all = np.concatenate(fr)
    runs = _split_runs(visible_runs(frames_all), cuts)
    return FollowedPlacement(
        frames=frames_all, stamps_ns=np.concatenate(st), rotation=np.concatenate(rot),
        translation=np.concatenate(trans), m=float("nan"),
        centroid_path=np.concatenate(path), runs=runs, common=int(frames_all.shape[0]),
        scales=np.concatenate(scale))


@dataclass(frozen=True, eq=False)
class FollowedPlacement(Placement):
    """A :class:`Placement` over the followed replay; ``scales`` ``(M,)`` is the scale of
    each pose (the span's segment's relative scale times its display scale)."""

    scales: F64 = dataclasses.field(default_factory=lambda: np.zeros(0))
