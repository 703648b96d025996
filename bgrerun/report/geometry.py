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

import math
import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bgrerun.core.analysis import Analysis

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


def recording_frames(analysis: Analysis, max_draw_frames: int) -> Frames:
    """The frame index over every segment's stamps and the drawing stride."""
    parts = [s.stamps_ns for s in analysis.recording.segments]
    stamps = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
    n = int(stamps.shape[0])
    stride = max(1, math.ceil(n / max(max_draw_frames, 1)))
    return Frames(stamps_ns=stamps.astype(np.int64), stride=stride)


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
    """Segment ``k`` placed in hypothesis ``h``'s frame.

    Attributes
    ----------
    frames:
        ``(M,)`` frame index of each pose.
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
        ``(R, 2)`` start and end (exclusive) indices into the poses of each visible run.
    """

    frames: I64
    stamps_ns: I64
    rotation: F64
    translation: F64
    m: float
    centroid_path: F64
    runs: I64


def visible_runs(frames: I64, gap: int = GAP_FRAMES) -> I64:
    """``(R, 2)`` runs of ``frames`` without a gap of more than ``gap`` frames."""
    n = frames.shape[0]
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64)
    cut = np.flatnonzero(np.diff(frames) > gap + 1) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [n]])
    return np.stack([starts, ends], axis=1).astype(np.int64)


def placement(analysis: Analysis, h: str, k: str, frames: Frames) -> Placement:
    """Segment ``k``'s poses in ``h``'s frame at its chosen relative scale."""
    stamps, rot, trans, m = analysis.object_poses(h, k)
    centroid = analysis.tracks[k].centroid
    path = trans + m * np.einsum("nij,j->ni", rot, centroid)
    idx = frames.index(stamps)
    return Placement(frames=idx, stamps_ns=stamps, rotation=rot, translation=trans, m=m,
                     centroid_path=np.asarray(path, dtype=np.float64), runs=visible_runs(idx))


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
    for k in analysis.recording.names:
        if (h, k) in analysis.families:
            _, path = analysis.object_path(h, k)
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
