"""Segments that are one body, and segments whose camera does not move.

- Over-segmentation: two segments whose camera paths agree up to one similarity
  (``R_a = Q R_b``, ``t_a = s Q t_b + d`` for constant ``s, Q, d``) move rigidly together:
  a background split in two, or several estimates of one camera path. They are one body.
- Static camera: a segment in which the camera pose does not change. With a static camera
  the relative scale is unobservable, but the background is the segment whose camera pose
  is constant.

numpy only, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bgrerun.core.family import F64, Track, jitter_var, rotation_log
from bgrerun.core.numerics import row_norms, row_squares
from bgrerun.core.timeline import common_frames_bound
from readers.pairing import match_stamps, tolerance_from_periods

#: Largest deviation (degrees, 90th percentile) of ``R_a R_b^T`` from its mean for one body.
CO_MOVING_ROTATION_DEG = 4.0
#: Largest RMS residual of the similarity fit, in units of the camera's median distance to
#: the segment's centroid (simulated: at most 0.05 for one body with 1.2 % pose noise and
#: 3 % scale drift; at least 0.086 for two bodies that do not rotate relative to each other).
CO_MOVING_RESIDUAL = 0.06
#: ... and below this many times the two paths' measured jitter (:func:`jitter`) combined,
#: but never below CO_MOVING_FLOOR: drift grows with the noise of a reconstruction, the
#: motion of another body does not (simulated: one body's residual is at most 3.0 times its
#: jitter; on Argoverse 2, objects 20-50 m away that move without turning reach 0.04-0.06
#: of their distance in residual, 4-6 times the jitter, and were taken for the background).
CO_MOVING_JITTER = 3.5
CO_MOVING_FLOOR = 0.005
#: Looser limits for "nearly one body" (drifting estimates of one path, e.g. SLAM against
#: ground truth): reported, and the verdict is undecided when every pair is that close.
#: Only pairs whose rotations also part (by CO_MOVING_ROTATION_DEG or more) are near.
NEAR_ROTATION_DEG = 25.0
NEAR_RESIDUAL = 0.2
#: A camera is static when its normalised RMS motion and rotation stay below these, and its
#: motion is below STATIC_RELATIVE times the median motion seen in the other segments.
STATIC_MOTION = 0.03
STATIC_ROTATION_DEG = 2.0
STATIC_RELATIVE = 0.2
#: Two co-moving segments whose common stamps cover less than this fraction of the
#: shorter one's stamps follow each other in time: chained, not merged.
CHAIN_OVERLAP = 0.5
#: A body's members tracked for at least this share of its longest member's frames count
#: as tracked throughout (frame counts that differ by the few outlier poses each segment
#: drops say nothing), ...
TRACKED_THROUGHOUT = 0.9
#: ... and of those, one whose view (``find_bodies``' ``view``) is narrower than this share
#: of the widest one's is a compact body beside the static scene, not a piece of it: it
#: does not name the body. A piece of a background split in two still sees the scene
#: around the camera (simulated pieces: 0.39-1.0 of the wider one's view); a person
#: walking along with the camera is a few per cent of it (0.009-0.027).
COMPACT_VIEW = 0.1


@dataclass(frozen=True, slots=True)
class Similarity:
    """``t_a = scale * Q t_b + offset`` between two co-moving segments (normalised units).

    ``scale_raw`` is the same scale in the recording's units: the factor that brings
    ``b``'s reconstruction into ``a``'s units. ``residual`` is the fit's RMS residual over
    the RMS spread of ``a``'s path; ``residual_abs`` is the larger of the two RMS residuals
    (``b`` fitted onto ``a`` in ``a``'s normalised units, and ``a`` onto ``b`` in ``b``'s), so
    the co-moving tests do not depend on which segment comes first. ``rotation_dev_deg`` is
    symmetric already.

    ``scale_log_bound`` bounds how far (in ``log``) ``scale`` may be from the scale of one
    rigid body, were ``b`` in truth a second body translating along with the camera's path
    (:func:`straight_path_bound`); ``inf`` when ``a``'s path over the common frames is a line.
    """

    a: str
    b: str
    scale: float
    scale_raw: float
    rotation_dev_deg: float
    residual: float
    frames: int
    residual_abs: float = float("nan")
    scale_log_bound: float = float("inf")


def mean_rotation(r: F64) -> F64:
    """Chordal mean of rotation matrices ``(N, 3, 3)``."""
    u, _, vt = np.linalg.svd(r.sum(axis=0))
    d = np.sign(np.linalg.det(u @ vt))
    return np.asarray(u @ np.diag([1.0, 1.0, d]) @ vt, dtype=np.float64)


def jitter(track: Track) -> float:
    """Frame-to-frame noise of a camera path, in its normalised units: the per-axis noise
    of :func:`bgrerun.core.family.jitter_var` combined over the axes."""
    return float(np.sqrt(np.sum(jitter_var(track.pos))))


def co_moving_limit(jitter_a: float, jitter_b: float) -> float:
    """Largest similarity residual (normalised units) for two camera paths of these
    jitters (:func:`jitter`) to be one body."""
    noise = float(np.hypot(jitter_a, jitter_b))
    return min(CO_MOVING_RESIDUAL, max(CO_MOVING_FLOOR, CO_MOVING_JITTER * noise))


def straight_path_bound(centred: F64, residual: float) -> float:
    """How far in ``log`` a similarity's scale may be off when the second segment is another
    body that translates along with the camera, given the first segment's camera path
    ``centred`` ``(n, 3)`` (centred, over the common frames) and the fit's relative RMS
    ``residual`` (over the path's RMS spread).

    A body that does not rotate and moves by ``beta`` times the camera's progress along a
    direction ``n`` sees the camera's path stretched by ``1 - beta`` along ``n``. Where the
    path is a line along ``n`` (a straight drive) that is an exact similarity of scale
    ``1 - beta``: a car in the next lane, a person walking beside it, fit as one body with
    the background, at a scale off by ``log(1 - beta)``. Where the path also spreads across
    ``n``, the stretch leaves a residual: with the path's scatter eigenvalues ``l1 >= l2 >=
    l3`` (``T`` their sum) and the stretch along ``n`` (``p = n^T S n / T``), the scale is off
    by ``beta p`` and the relative residual is ``beta sqrt(p (1 - p))``; their ratio is
    largest along the main axis. The fit's own residual bounds that residual (noise adds to
    it), so the scale is off by at most ``residual sqrt(l1 / (l2 + l3))``.
    """
    if not np.isfinite(residual) or centred.shape[0] < 3:
        return float("inf")
    ev = np.linalg.eigvalsh(centred.T @ centred / centred.shape[0])
    across = float(ev[0] + ev[1])
    if not across > 1e-12 * max(float(ev[2]), 1e-300):
        return float("inf")
    return float(residual * np.sqrt(max(float(ev[2]), 0.0) / across))


def fit_similarity(a: Track, b: Track, *, min_frames: int,
                   tolerance_ns: int | None = None) -> Similarity | None:
    """The similarity taking ``b``'s camera path onto ``a``'s, or ``None`` without enough
    common frames."""
    # the pairing's matching (its default tolerance from the periods each track keeps),
    # indices only: no poses are gathered that the fit does not use
    tol = (tolerance_from_periods(a.period_ns, b.period_ns) if tolerance_ns is None
           else int(tolerance_ns))
    ia_all, ib_all = match_stamps(a.stamps_ns, b.stamps_ns, tol)
    frames = int(ia_all.shape[0])
    if frames < min_frames:
        return None
    # a uniform subsample is plenty for one similarity
    step = max(1, frames // 3000)
    ia, ib = ia_all[::step], ib_all[::step]
    ra, rb = a.rot_at(ia), b.rot_at(ib)
    ta, tb = np.take(a.pos, ia, axis=0), np.take(b.pos, ib, axis=0)
    rel = ra @ rb.transpose(0, 2, 1)
    q = mean_rotation(rel)
    dev = np.rad2deg(row_norms(rotation_log(q.T @ rel)))
    qtb = tb @ q.T
    ac = ta - ta.mean(axis=0)
    bc = qtb - qtb.mean(axis=0)
    den = float(np.sum(bc * bc))
    spread = float(np.sqrt(np.mean(row_squares(ac))))
    if den < 1e-18 or spread < 1e-12:
        return Similarity(a.name, b.name, float("nan"), float("nan"),
                          float(np.percentile(dev, 90)), float("inf"), frames)
    s = float(np.sum(ac * bc)) / den
    rms = float(np.sqrt(np.mean(row_squares(ac - s * bc))))
    # the same fit the other way round (``a`` onto ``b``, in ``b``'s units): a body that
    # moves little is explained by any other only one way, and the test must not depend
    # on which of the two a recording lists first
    s_back = float(np.sum(ac * bc)) / float(np.sum(ac * ac))
    rms_back = float(np.sqrt(np.mean(row_squares(bc - s_back * ac))))
    return Similarity(
        a=a.name, b=b.name, scale=s, scale_raw=s * a.scale / b.scale,
        rotation_dev_deg=float(np.percentile(dev, 90)), residual=rms / spread,
        frames=frames, residual_abs=max(rms, rms_back),
        scale_log_bound=straight_path_bound(ac, rms / spread),
    )


def is_static(track: Track, others: list[Track] | None = None) -> bool:
    """Whether the camera does not move in this segment (compared with ``others``)."""
    if not (track.motion < STATIC_MOTION and track.rotation_deg < STATIC_ROTATION_DEG):
        return False
    if not others:
        return True
    return track.motion < STATIC_RELATIVE * float(np.median([o.motion for o in others]))


@dataclass(frozen=True, eq=False)
class Bodies:
    """The segments grouped into rigid bodies.

    Attributes
    ----------
    groups:
        Every body as a tuple of segment names, the representative first.
    similarities:
        For every non-representative member, its similarity to the representative.
    static:
        Segments whose camera pose is constant.
    near:
        Pairs of different bodies whose camera paths agree up to a similarity within the
        looser limits :data:`NEAR_ROTATION_DEG` and :data:`NEAR_RESIDUAL`.
    chained:
        Pairs that move rigidly together over a short overlap of lives that mostly follow
        each other in time (less than :data:`CHAIN_OVERLAP` of the shorter life): one
        static scene whose map restarted, or one object tracked again. They stay two
        bodies (each is a candidate while it lives) and are not scored against each other.
    """

    groups: tuple[tuple[str, ...], ...]
    similarities: dict[str, Similarity]
    static: tuple[str, ...]
    near: tuple[Similarity, ...] = ()
    chained: tuple[Similarity, ...] = ()

    @property
    def representatives(self) -> tuple[str, ...]:
        """One segment per body."""
        return tuple(g[0] for g in self.groups)

    @property
    def co_moving(self) -> tuple[tuple[str, ...], ...]:
        """The bodies made of more than one segment."""
        return tuple(g for g in self.groups if len(g) > 1)

    def group_of(self, name: str) -> tuple[str, ...]:
        """The body holding segment ``name``."""
        for g in self.groups:
            if name in g:
                return g
        raise KeyError(name)


def _member_order(group: list[str], tracks: dict[str, Track],
                  rank: Callable[[str], tuple[float, ...]] | None,
                  view: Callable[[str], float] | None) -> list[str]:
    """The members of one body, the one that names it first (:func:`find_bodies`); ``rank``
    and ``view`` are only asked about bodies of more than one segment."""
    if len(group) == 1:
        return list(group)
    lead: dict[str, tuple[float, ...]]
    if rank is not None:
        lead = {n: rank(n) for n in group}
    elif view is not None:
        # those that may name the body: tracked throughout and not compact
        longest = max(tracks[n].frames for n in group)
        spread = {n: view(n) for n in group}
        widest = max(spread.values())
        lead = {n: (float(not (tracks[n].frames >= TRACKED_THROUGHOUT * longest
                               and spread[n] >= COMPACT_VIEW * widest)),) for n in group}
    else:
        lead = dict.fromkeys(group, ())
    return sorted(group, key=lambda n: (*lead[n], -tracks[n].frames,
                                        not tracks[n].has_points, n))


def find_bodies(tracks: dict[str, Track], *, min_frames: int,
                tolerance_ns: int | None = None,
                rank: Callable[[str], tuple[float, ...]] | None = None,
                together: bool = False,
                view: Callable[[str], float] | None = None) -> Bodies:
    """Group segments into bodies (union-find over co-moving pairs).

    The representative of a group is the first by ``rank`` (lowest key first) when given;
    else the member with the most frames (then most points, then name), but with ``view``
    (how wide a member's view is; the scorer's: the spread of its points over their
    distance) not one that is compact
    (narrower than :data:`COMPACT_VIEW` of the widest) beside a member tracked throughout
    (at least :data:`TRACKED_THROUGHOUT` of the longest member's frames) that is not: a
    person walking beside a camera that drives straight joins the static scene, and must
    not name it. With ``together``,
    only segments tracked together over most of the longer one's life are merged (in a
    timeline, a person standing through a map restart would otherwise join the maps before
    and after it into one body that lives only as long as its representative); the other
    co-moving pairs are chained. Static segments only group with each other. Segments with
    fewer than ``min_frames`` common stamps (an interval test on the stamps) are never
    compared.
    """
    names = list(tracks)
    parent = {n: n for n in names}

    def find(x: str) -> str:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    static = tuple(
        n for n in names if is_static(tracks[n], [tracks[o] for o in names if o != n])
    )
    near: list[Similarity] = []
    chained: list[Similarity] = []
    jitters = {n: jitter(tracks[n]) for n in names}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if (a in static) != (b in static):
                continue
            # an interval test first: segments never tracked together are not compared
            common = common_frames_bound(tracks[a].stamps_ns, tracks[b].stamps_ns)
            if common < min_frames:
                continue
            if a in static and b in static:
                parent[find(b)] = find(a)
                continue
            sim = fit_similarity(tracks[a], tracks[b], min_frames=min_frames,
                                 tolerance_ns=tolerance_ns)
            if sim is None or not sim.scale > 0:
                continue
            if (sim.rotation_dev_deg < CO_MOVING_ROTATION_DEG
                    and sim.residual_abs < co_moving_limit(jitters[a], jitters[b])):
                span = (max if together else min)(tracks[a].frames, tracks[b].frames)
                if common < CHAIN_OVERLAP * span:
                    chained.append(sim)
                else:
                    parent[find(b)] = find(a)
            elif (CO_MOVING_ROTATION_DEG <= sim.rotation_dev_deg < NEAR_ROTATION_DEG
                    and sim.residual_abs < NEAR_RESIDUAL):
                # Paths that turn together but part in translation are two bodies (a car
                # driving straight past the background); a drifting estimate of one path
                # drifts in rotation too.
                near.append(sim)
    members: dict[str, list[str]] = {}
    for n in names:
        members.setdefault(find(n), []).append(n)
    groups: list[tuple[str, ...]] = []
    sims: dict[str, Similarity] = {}
    for group in members.values():
        order = _member_order(group, tracks, rank, view)
        rep = order[0]
        groups.append(tuple(order))
        for other in order[1:]:
            if other in static:
                continue
            sim = fit_similarity(tracks[rep], tracks[other], min_frames=2,
                                 tolerance_ns=tolerance_ns)
            if sim is not None:
                sims[other] = sim
    groups.sort(key=lambda g: names.index(g[0]))
    same = {frozenset(g) for g in groups}
    near_pairs = tuple(n for n in near
                       if not any({n.a, n.b} <= g for g in same))
    return Bodies(groups=tuple(groups), similarities=sims, static=static, near=near_pairs,
                  chained=tuple(chained))
