"""Relative scales with a 90 % interval, or "unobservable" and why (numpy only, no I/O).

A criterion's minimiser over ``m`` is only as good as the curve is sharp where it sits,
and the curve's sharpness depends on what the motion shows (a turn, a slope, motion that
is not parallel to the camera's), not on the pose noise alone: a car driving straight
beside a vehicle's camera obeys heading at every ``m``. So every criterion that can fix
``m`` gets an interval from its own curve, resampled over time:

**Moving-block bootstrap over frames.** The frames of a pair are cut into blocks as long
as the velocity smoothing window (smoothed velocities, and the misfit of a model such as
heading's, are correlated over that span: resampling single frames would be far too
optimistic). Each replicate draws blocks with replacement, which gives every frame a
weight; the criterion's sufficient statistics are weighted sums over frames, so each
replicate's curve over a fine local grid of ``log m`` around the estimate costs one matrix
product. The spread of the replicates' minimisers is the curve's flat region at the noise
and misfit the pair actually has: a minimum that only a few frames fix (a single short
turn) moves a lot from replicate to replicate, one fixed by the whole recording does not.
Replicates whose minimum falls on the edge of the local grid say the curve is flat there.

- ``heading``: the scatter of the body-frame velocities ``A - m B``, each frame weighted by
  what its direction is worth (pose noise and the body's own misfit,
  :func:`heading_interval`); the residual is the share of that scatter across the heading.
  The point that obeys heading (a car's rear axle) lies on the body along its heading, not
  at the centroid: the curve is profiled over that offset within the body's extent
  (:func:`joint_heading_interval`), and heading's interval covers the centroid's estimate
  and the joint fit's alike.
- ``planarity``: the scatter of ``t - m u`` (weighted moments of ``t`` and ``u``).
- ``independence``: the RV coefficient of the velocity covariances.

Each side of the 90 % interval is the replicates' 5 % (95 %) quantile distance, widened
by a factor per criterion and combined with the width of the curve's minimum at its own
level (the misfit the replicates share and cannot see), :data:`SPREAD`, fitted on
development scenes by ``benchmarks/fit_scale_intervals.py``.

Two errors remain that no interval from one recording can see (README, "What the
intervals cannot see"; ``fit_scale_intervals.py --noise-off`` takes them apart):

- a reconstruction's scale drift. The criteria fix ``m`` where their information lies in
  time, and a path whose scale changes slowly obeys every model about as well;
- a misfit that varies more slowly than a block, wherever it is correlated with what fixes
  ``m``. Argoverse 2's annotated yaw is like this: it is interpolated between keyframes
  and departs from the direction of travel by several degrees for seconds at a time. At
  the estimate the fit has absorbed that part of the misfit into ``m``, so the misfit
  term's share is a fitted constant, not a measurement.

:func:`scale_evidence` attaches the interval to each criterion's :class:`PairScore`
(:attr:`PairScore.scale`, a :class:`ScaleEvidence`, in recording units);
:func:`choose_scale` combines them: the criteria of a physical model that can fix ``m``
in this pair (heading where the object obeys heading and it or the camera turns,
planarity where the path is planar at a real dip) are averaged in ``log m`` with
inverse-variance weights when their intervals agree, independence (at a real dip, and
where the object moves slower than the camera: :data:`MAX_SPEED_RATIO`) only where
neither gives an interval narrow enough; the pair is *unobservable* when nothing is left,
when the combined interval is wider than :data:`MAX_LOG_WIDTH`, or when comparably sharp
estimates disagree.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from bgrerun.core.analysis import ScaleChoice
from bgrerun.core.criteria.base import F64, PairScore, ScaleEvidence, rv_coefficient
from bgrerun.core.criteria.heading import (
    MIN_TURN_DEG,
    HeadingCamera,
    HeadingDetail,
    body_rates_at,
    lever_bounds,
    velocity_noise,
)
from bgrerun.core.family import (
    LOG_M_RANGE,
    SG_ORDER,
    PairFamily,
    derivative_of_order,
    path_jitter,
)
from bgrerun.core.numerics import UPPER3, blas_one_thread, row_norms

#: Bootstrap replicates per pair and criterion.
REPLICATES = 100
#: Frames used for the bootstrap (a uniform subsample of longer pairs).
MAX_FRAMES = 300
#: Half-width (``log m``) and step of the local grid the replicates are minimised on.
LOCAL_HALF_WIDTH = 1.5
LOCAL_STEP = 0.04
#: Every interval is at least this wide on each side of its estimate (``log m``): half the
#: local grid's step, what the parabolic refinement resolves, and the floor of the misfit
#: between a model (heading, a plane) and a real body that noise-free scenes still show.
#: (0.01 was tried: on the development scenes the 20 noise-free objects whose interval
#: came out narrower than 0.02 had errors of 0.009 at the 90th percentile, but on fresh
#: scenes, simulated 440000-440039 and Argoverse 2 seeds 23-24, four objects of 0.011-0.02
#: error fell outside, in the clean, realistic and Argoverse 2 tiers.)
MIN_HALF_WIDTH = 0.02
#: Fewest blocks of independent-ish frames for an interval to mean anything.
MIN_BLOCKS = 2
#: Quantiles of the 90 % interval.
QUANTILES = (0.05, 0.95)
#: Per criterion ``(f, k)``: each side of the 90 % interval is ``sqrt((f q)^2 + (k w)^2)``
#: (at least :data:`MIN_HALF_WIDTH`), ``q`` the distance from the estimate to the
#: replicates' 5 % (95 %) quantile, ``w`` the width of the curve's minimum at its own level
#: (:func:`_interval`). The replicates share the estimate's systematic misfit (a road that
#: is not quite a plane, motion that is not quite independent, a track's yaw errors), so
#: their spread is narrower than the error: the bare 5-95 % range covered the truth for
#: only 55-65 % of objects. Fitted by ``benchmarks/fit_scale_intervals.py`` (the narrowest
#: intervals that cover the truth for 85-96 % of the objects whose interval is narrow
#: enough to give a scale, in every tier at once) on development scenes only (simulated
#: seeds 300000-300059 of every tier, Argoverse 2 seeds 0-2, checked log by log), never on
#: the seeds ``benchmarks/bench_accuracy.py`` reports. Heading's (with the interval that
#: covers the admissible lever arms, :func:`heading_interval`) was 1.7 and 0 at the
#: centroid alone; planarity's minimum width adds nothing (``k`` 0). Independence's was
#: 2.0 and 1.2 when its estimates for objects as fast as the camera were still used
#: (:data:`MAX_SPEED_RATIO`): those are left out of the fit too, and the rest covers 90 %
#: in every tier (0.82-0.94 on each Argoverse 2 log when fitted without it).
SPREAD = {"heading": (1.2, 0.5), "planarity": (3.5, 0.0), "independence": (0.8, 1.6)}
#: Take out of each curve what pose noise alone adds to it (it depends on ``m``, so it
#: moves the minimum: the larger the noise, the more).
DEBIAS = True
#: Fit where along the heading the point that obeys it lies (:func:`heading_interval`):
#: a lever arm bounded by the body's extent, profiled out of heading's curve.
LEVER = True
#: Lever arms on the grid across the body's extent.
LEVER_STEPS = 13
#: Take heading's estimate from the joint fit (the profile's minimum). Off, the estimate is
#: the centroid's (``alpha = 0``) and the profile only widens its interval to every ``m``
#: an admissible lever arm allows (:func:`_cover_lever`). Off: on the development scenes
#: (``fit_scale_intervals.py --lever-estimate --sg-order 4 --use-fit``) the joint fit took
#: the simulated tiers' median errors from 0.014 / 0.022 / 0.046 to 0.005 / 0.019 / 0.042
#: (clean / realistic / hard) but Argoverse 2's from 0.038 / 0.055 to 0.051 / 0.064: the
#: annotated tracks' motion across their heading is not a lever arm (fitted per track from
#: the annotations alone, the offset scatters from -3 to +2.5 m and explains little of it:
#: yaw errors). Nor does the residual tell the two apart: a lever arm lowers it several-fold
#: for a body whose centroid obeys heading too, as it absorbs the filter's misfit.
LEVER_ESTIMATE = False
#: A second Savitzky-Golay order heading's scale may be fitted under (:func:`heading_interval`
#: takes the filter under which the body obeys heading best; the scorer's velocities,
#: :data:`bgrerun.core.family.SG_ORDER`, are order 2). Over the velocity window a turning
#: body's velocity is not a straight line: an order-2 filter (exact for quadratic paths)
#: leaves an error across the path that grows with the yaw acceleration and biases ``m`` as
#: a lever arm does, noise-free scenes included (``tests/scorer/test_lever_arm.py``); order
#: 4 removes it at a larger noise gain (accounted for). 2, i.e. the scorer's alone: on the
#: development scenes (``fit_scale_intervals.py --sg-order 4 --use-fit``) order 4 took the
#: median errors (clean / realistic / hard / Argoverse 2 / Argoverse 2 hard) from 0.014 /
#: 0.022 / 0.046 / 0.038 / 0.055 to 0.012 / 0.021 / 0.056 / 0.051 / 0.056; it pays only
#: together with the joint estimate (:data:`LEVER_ESTIMATE`), and there on simulated
#: motion alone.
SCALE_SG_ORDER = 2
#: A scale whose 90 % interval spans more than this in ``log m`` (a factor of e^1.4 = 4)
#: is reported as unobservable.
MAX_LOG_WIDTH = 1.4
#: Two criteria disagree when their estimates are further apart than the sum of their
#: interval half-widths times this.
DISAGREE = 1.0
#: Smallest direction misfit (variance, rad^2) :func:`heading_interval` assumes: about
#: half a degree, what a body obeying heading exactly still shows through smoothing.
MIN_MISFIT = 1e-4
#: Correlation assumed between the errors of two criteria's estimates of one object's scale
#: when they are averaged (they see the same frames and the same misfit).
CORRELATION = 0.5
#: Independence fixes ``m`` only where the object moves slower than the camera (its mean
#: speed in the hypothesis' frame at the estimate, over the camera's: :func:`speed_ratio`).
#: Its premise, an object's motion independent of the camera's, is a statement about the
#: coupling ``(m_true - m) b`` a wrong scale adds to the object's own motion; where the
#: object's own motion is as large as the camera's, that motion decides where the curve's
#: minimum lies, and any dependence between the two (traffic: cars that brake and speed up
#: with the vehicle carrying the camera, on the same road) moves the minimum by as much as
#: a factor of 2.8 while the bootstrap, which resamples the same dependence, sees nothing.
#: 1: the object as fast as the camera, set from that argument, not fitted. On the
#: development scenes (``fit_scale_intervals.py``, simulated seeds 300000-300059, Argoverse
#: 2 seeds 0-2) every limit from 0.6 to 1.2 gives the same medians (Argoverse 2 0.038 ->
#: 0.030, at hard noise 0.055 -> 0.042; the simulated tiers unchanged or better: what it
#: removes were independence's worst estimates in every tier, errors of 0.2-2.6 in
#: ``log m``).
MAX_SPEED_RATIO = 1.0
#: Heading residual below which an object counts as obeying heading for its scale.
HEADING_OBEYS = 0.05
#: Non-planarity below which a path counts as planar for its scale.
PLANAR_FOR_SCALE = 0.02


@dataclass(frozen=True, slots=True)
class Interval:
    """A criterion's estimate of ``log m`` (normalised) and what its 90 % interval is made of.

    ``q_lo`` and ``q_hi`` are the distances from the estimate down to the replicates' 5 %
    and up to their 95 % quantile (each measured from the replicates' median; infinite when
    the curve is flat on that side), ``misfit`` the half-width of the curve's minimum at
    the level of the minimum itself (see :func:`_interval`), ``flat`` the share of
    replicates whose minimum fell on the edge of the local grid, ``blocks`` how many blocks
    of frames were resampled; for heading, ``lever`` the estimate's offset of the heading
    point from the centroid along the heading and ``lever_range`` the admissible ones
    (segment-normalised units, :func:`heading_interval`).
    """

    log_m: float
    q_lo: float
    q_hi: float
    misfit: float
    flat: float
    blocks: int
    lever: float = 0.0
    lever_range: tuple[float, float] = (0.0, 0.0)
    level: float = 0.0

    def bounds(self, spread: tuple[float, float]) -> tuple[float, float]:
        """The 90 % interval ``(lo, hi)`` in ``log m`` for a criterion's ``(f, k)`` of
        :data:`SPREAD`: each side ``sqrt((f q)^2 + (k misfit)^2)``, at least
        :data:`MIN_HALF_WIDTH`."""
        f, k = spread

        def side(q: float) -> float:
            return max(float(np.hypot(f * q, k * self.misfit)), MIN_HALF_WIDTH)

        return self.log_m - side(self.q_lo), self.log_m + side(self.q_hi)


def block_weights(n: int, block: int, replicates: int, rng: np.random.Generator) -> F64:
    """Moving-block bootstrap weights ``(replicates, n)``: each row counts how often each
    frame is drawn when ``ceil(n / block)`` blocks of ``block`` consecutive frames are
    drawn with replacement (rows sum to about ``n``)."""
    block = max(1, min(block, n))
    nb = int(np.ceil(n / block))
    starts = rng.integers(0, n - block + 1, size=(replicates, nb))
    idx = (starts[:, :, None] + np.arange(block)[None, None, :]).reshape(replicates, -1)
    flat = (idx + (np.arange(replicates) * n)[:, None]).ravel()
    counts = np.bincount(flat, minlength=replicates * n).reshape(replicates, n)
    return np.asarray(counts, dtype=np.float64)


def sym3_eigvalsh(s: F64) -> F64:
    """Eigenvalues ``(..., 3)`` (ascending) of symmetric 3x3 matrices ``(..., 3, 3)``, in
    closed form (the trigonometric solution of the characteristic cubic): far faster than
    LAPACK on many small matrices, to about 1e-12 relative."""
    a00, a11, a22 = s[..., 0, 0], s[..., 1, 1], s[..., 2, 2]
    a01, a02, a12 = s[..., 0, 1], s[..., 0, 2], s[..., 1, 2]
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02))
    r = np.clip(det / (2.0 * _cube_of_positive(p)), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    e2 = q + 2.0 * p * np.cos(phi)
    e0 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e1 = 3.0 * q - e0 - e2
    return np.asarray(np.stack([e0, e1, e2], axis=-1), dtype=np.float64)


_UPPER = UPPER3


def _sym_top_eig(six: F64) -> F64:
    """The largest eigenvalue ``(...)`` of symmetric 3x3 matrices given by their upper
    triangles ``(6, ...)`` (``00 01 02 11 12 22``), in closed form (as
    :func:`sym3_eigvalsh`), :data:`EIG_CHUNK` matrices at a time in a few buffers that stay
    in cache (the bootstrap's hundred thousand at once made a fresh array of each of some
    thirty temporaries: the same numbers, several times slower)."""
    flat = six.reshape(6, -1)
    n = flat.shape[1]
    out = np.empty(n)
    size = min(n, EIG_CHUNK)
    bufs = np.empty((9, size))
    for s in range(0, n, EIG_CHUNK):
        e = min(s + EIG_CHUNK, n)
        a00, a01, a02, a11, a12, a22 = flat[:, s:e]
        q, p1, b00, b11, b22, p, det, t, u = bufs[:, : e - s]
        # q = (a00 + a11 + a22) / 3
        np.add(a00, a11, out=q)
        q += a22
        q /= 3.0
        # p1 = a01 a01 + a02 a02 + a12 a12
        np.multiply(a01, a01, out=p1)
        p1 += np.multiply(a02, a02, out=t)
        p1 += np.multiply(a12, a12, out=t)
        np.subtract(a00, q, out=b00)
        np.subtract(a11, q, out=b11)
        np.subtract(a22, q, out=b22)
        # p = sqrt((b00 b00 + b11 b11 + b22 b22 + 2 p1) / 6)
        np.multiply(b00, b00, out=p)
        p += np.multiply(b11, b11, out=t)
        p += np.multiply(b22, b22, out=t)
        p += np.multiply(p1, 2.0, out=t)
        p /= 6.0
        np.sqrt(p, out=p)
        # det = b00 (b11 b22 - a12 a12) - a01 (a01 b22 - a12 a02) + a02 (a01 a12 - b11 a02)
        np.multiply(b11, b22, out=det)
        det -= np.multiply(a12, a12, out=t)
        det *= b00
        np.multiply(a01, b22, out=t)
        t -= np.multiply(a12, a02, out=u)
        t *= a01
        det -= t
        np.multiply(a01, a12, out=t)
        t -= np.multiply(b11, a02, out=u)
        t *= a02
        det += t
        # r = clip(det / (2 p^3), -1, 1) (p^3 as 1 where p is 0)
        _cube_of_positive(p, out=u, work=t)
        u *= 2.0
        det /= u
        np.clip(det, -1.0, 1.0, out=det)
        # q + 2 p cos(arccos(r) / 3)
        np.arccos(det, out=det)
        det /= 3.0
        np.cos(det, out=det)
        np.multiply(p, 2.0, out=t)
        t *= det
        np.add(q, t, out=out[s:e])
    return out.reshape(six.shape[1:])


#: Matrices :func:`_sym_top_eig` works on at a time.
EIG_CHUNK = 8192
#: Bootstrap replicates whose heading curves :func:`_heading_fits` makes at a time.
REPLICATE_CHUNK = 16


def _cube_of_positive(p: F64, *, out: F64 | None = None, work: F64 | None = None) -> F64:
    """``p ** 3`` where ``p > 0``, 1 elsewhere, as two products (``**`` calls ``pow``: about
    40 times slower; equal within an ulp), into ``out`` (``work`` a buffer like ``p``)."""
    if work is None:
        safe = p.copy()
    else:
        np.copyto(work, p)
        safe = work
    safe[~(p > 0)] = 1.0  # as np.where(p > 0, p, 1): NaN too
    cube = np.multiply(safe, safe, out=out)
    cube *= safe
    return cube


def _local_grid(log_m: float) -> F64:
    lo = max(log_m - LOCAL_HALF_WIDTH, LOG_M_RANGE[0])
    hi = min(log_m + LOCAL_HALF_WIDTH, LOG_M_RANGE[1])
    return np.arange(lo, hi + 0.5 * LOCAL_STEP, LOCAL_STEP)


def _argmin_refined(curves: F64, grid: F64) -> tuple[F64, F64]:
    """Per row of ``curves`` ``(B, G)``: the minimiser on ``grid`` refined by a parabola
    through its neighbours (:func:`_parabola`), and whether it lies on the grid's edge."""
    j, shift, _ = _parabola(curves)
    edge = (j == 0) | (j == grid.size - 1)
    x = grid[j] + shift * (grid[1] - grid[0])
    return np.asarray(x, dtype=np.float64), np.asarray(edge, dtype=np.float64)


def _parabola(curves: F64) -> tuple[np.ndarray, F64, F64]:
    """Where each curve of ``curves`` ``(..., n)`` is smallest along its last axis: the grid
    index ``j`` of its smallest finite value, the shift (in grid steps, within one) of the
    vertex of the parabola through it and its neighbours, and the curve's value there (the
    smallest value itself where the parabola does not open upwards). On either edge of the
    grid, or with fewer than three points, the shift is 0."""
    finite = np.isfinite(curves)
    # a copy only where some value is not finite (the bootstrap's curves: 0.8 MB a pair)
    v = curves if bool(finite.all()) else np.where(finite, curves, np.inf)
    del finite
    n = v.shape[-1]
    j = np.argmin(v, axis=-1)
    best = np.take_along_axis(v, j[..., None], axis=-1)[..., 0]
    if n < 3:
        return j, np.zeros(best.shape), best
    jc = np.clip(j, 1, n - 2)
    y0 = np.take_along_axis(v, (jc - 1)[..., None], axis=-1)[..., 0]
    y1 = np.take_along_axis(v, jc[..., None], axis=-1)[..., 0]
    y2 = np.take_along_axis(v, (jc + 1)[..., None], axis=-1)[..., 0]
    den = y0 - 2.0 * y1 + y2
    inner = (j == jc) & (den > 0) & np.isfinite(den)
    with np.errstate(invalid="ignore", divide="ignore"):
        shift = np.where(inner, np.clip(0.5 * (y0 - y2) / np.where(inner, den, 1.0), -1, 1), 0.0)
        low = np.where(inner, y1 + 0.5 * shift * (y2 - y0) + 0.5 * shift * shift * den, best)
    return j, shift, np.minimum(low, best)


def _interval(curves: F64, grid: F64, blocks: int) -> Interval:
    """Row 0 of ``curves`` is the curve on every frame (the estimate), the other rows the
    bootstrap replicates (its spread). A minimum on the edge of the local grid means the
    curve falls on beyond it: that side of the interval is unbounded.

    The replicates share the estimate's systematic misfit (a lever arm, a road that is not
    quite a plane), which moves the minimum the more, the flatter the curve is where the
    misfit sits: ``misfit`` is how far from the minimum the parabola through it rises by
    the minimum's own value (a curve that is zero at its minimum, a perfect fit, has none).
    """
    x, edge = _argmin_refined(curves, grid)
    est = float(x[0])
    side = np.where(x <= grid[0], -np.inf, np.where(x >= grid[-1], np.inf, 0.0))
    boot = np.where(edge[1:] > 0, side[1:], x[1:] - np.median(x[1:][edge[1:] == 0])
                    if np.any(edge[1:] == 0) else 0.0)
    # no interpolation between order statistics: some may be infinite
    q_lo = float(np.quantile(boot, QUANTILES[0], method="lower")) if boot.size else 0.0
    q_hi = float(np.quantile(boot, QUANTILES[1], method="higher")) if boot.size else 0.0
    d_lo, d_hi = -q_lo, q_hi
    if edge[0]:
        d_lo, d_hi = (np.inf, d_hi) if side[0] < 0 else (d_lo, np.inf)
    # the width of the minimum at its own level
    row = np.where(np.isfinite(curves[0]), curves[0], np.inf)
    i = int(np.clip(np.argmin(row), 1, grid.size - 2))
    step = float(grid[1] - grid[0])
    curv = (row[i - 1] - 2.0 * row[i] + row[i + 1]) / step ** 2
    level = max(float(row[i]), 0.0)
    misfit = (float(np.sqrt(2.0 * level / curv)) if curv > 0 and np.isfinite(curv)
              else LOCAL_HALF_WIDTH)
    return Interval(log_m=est, q_lo=float(d_lo), q_hi=float(d_hi), level=level,
                    misfit=min(misfit, LOCAL_HALF_WIDTH), flat=float(edge[1:].mean()),
                    blocks=blocks)


def _weights(n: int, block: int, replicates: int, rng: np.random.Generator) -> F64:
    """Every frame once (row 0), then ``replicates`` moving-block bootstrap rows."""
    return np.vstack([np.ones((1, n)), block_weights(n, block, replicates, rng)])


def _frames(mask: np.ndarray) -> np.ndarray:
    idx = np.flatnonzero(mask)
    if idx.size > MAX_FRAMES:
        idx = idx[:: int(np.ceil(idx.size / MAX_FRAMES))]
    return idx


def _block_frames(fam: PairFamily, idx: np.ndarray) -> int:
    """Frames of ``idx`` (a subsample of ``fam``'s) within one velocity window."""
    if idx.size < 2:
        return 1
    dt = float(np.median(np.diff(fam.stamps_ns[idx]))) * 1e-9
    return max(2, round(fam.window_s / max(dt, 1e-9)))


def _profile(curves: F64) -> tuple[F64, F64]:
    """The minimum over the last axis of ``curves`` ``(..., L)`` (a grid of lever arms),
    refined by a parabola through the neighbours of the smallest (:func:`_parabola`), and
    where it lies (in grid steps from the first)."""
    j, shift, low = _parabola(curves)
    return low, j + shift


def _scale_velocities(fam: PairFamily, order: int) -> tuple[F64, F64, float]:
    """``a`` and ``b`` of ``fam`` from a Savitzky-Golay derivative of ``order`` over the
    same window (runs split at gaps as the scorer's are; valid where the scorer's are), and
    the ratio of its noise gain to the scorer's."""
    def make() -> tuple[F64, F64, float]:
        if order == SG_ORDER or fam.frames < 5:
            return fam.a, fam.b, 1.0
        (a, b), gain = derivative_of_order((fam.t, fam.u), fam.stamps_ns,
                                           window_s=fam.window_s, order=order)
        return a, b, gain

    return fam.cached(("scale.velocities", order), make)


def _lever_grid(fam: PairFamily, f: F64) -> F64:
    """The admissible offsets ``alpha`` of the heading point along ``f`` (segment-normalised
    units, :func:`bgrerun.core.criteria.heading.lever_bounds`), :data:`LEVER_STEPS` of them;
    ``[0]`` without the body's extent."""
    lo, hi = lever_bounds(fam.body_points, f)
    if hi - lo <= 0.0:
        return np.zeros(1)
    return np.linspace(lo, hi, LEVER_STEPS)


def _cover_lever(at_centroid: Interval, joint: Interval) -> Interval:
    """The centroid's estimate (``alpha = 0``) with an interval that also covers the joint
    fit's: each side's bootstrap distance reaches the joint fit's replicates' quantile
    measured from the centroid's estimate, and the minimum's width is the wider one."""
    d = joint.log_m - at_centroid.log_m
    return replace(at_centroid, q_lo=max(at_centroid.q_lo, joint.q_lo - d),
                   q_hi=max(at_centroid.q_hi, joint.q_hi + d),
                   misfit=max(at_centroid.misfit, joint.misfit), flat=max(
                       at_centroid.flat, joint.flat),
                   lever=joint.lever, lever_range=joint.lever_range)


def heading_interval(fam: PairFamily, log_m: float, rng: np.random.Generator,
                     *, misfit: float = 0.0, replicates: int = REPLICATES) -> Interval | None:
    """Heading's estimate and interval, the model chosen by what the data support.

    Under each velocity filter (the scorer's, order :data:`bgrerun.core.family.SG_ORDER`,
    and :data:`SCALE_SG_ORDER`) heading is fitted at the centroid and jointly with a lever
    arm (:func:`joint_heading_interval`); the filter is the one under which the body obeys
    heading best (the smaller noise-corrected residual of the joint fit: a sharper filter
    removes the smoothing misfit of a turning body and passes more of the noise). The
    estimate is the centroid's, with an interval widened to cover the joint fit's too
    (:func:`_cover_lever`): where the data cannot tell the lever arm from ``m``, or what
    they show across the heading is no lever arm (annotated tracks' yaw errors), either
    may be right; with :data:`LEVER_ESTIMATE` the joint fit's. With :data:`LEVER` off: the
    centroid's, under the scorer's filter.
    """
    if not LEVER:
        return joint_heading_interval(fam, log_m, rng, misfit=misfit, replicates=replicates,
                                      lever=False)
    state = rng.bit_generator.state
    best: tuple[Interval, Interval | None] | None = None
    for order in dict.fromkeys((SG_ORDER, SCALE_SG_ORDER)):
        # the same bootstrap draws for every filter (the spread of one estimate)
        rng.bit_generator.state = state
        fits = _heading_fits(fam, log_m, rng, misfit=misfit, replicates=replicates,
                             lever=True, order=order)
        if fits is None:
            return None
        if best is None or fits[0].level < best[0].level:
            best = fits
    assert best is not None
    joint, centroid = best
    if centroid is None or LEVER_ESTIMATE:
        return joint
    return _cover_lever(centroid, joint)


def joint_heading_interval(fam: PairFamily, log_m: float, rng: np.random.Generator,
                           *, misfit: float = 0.0, replicates: int = REPLICATES,
                           lever: bool = True, order: int = SG_ORDER) -> Interval | None:
    """The bootstrap interval of heading's minimiser around ``log_m`` (normalised), jointly
    with where along the heading the point that obeys it lies (with ``lever``; else at the
    centroid): the first of :func:`_heading_fits`."""
    fits = _heading_fits(fam, log_m, rng, misfit=misfit, replicates=replicates, lever=lever,
                         order=order)
    return None if fits is None else fits[0]


def _heading_fits(fam: PairFamily, log_m: float, rng: np.random.Generator, *, misfit: float,
                  replicates: int, lever: bool, order: int
                  ) -> tuple[Interval, Interval | None] | None:
    """Heading's intervals from one set of bootstrap moments: the fit profiled over the
    admissible lever arms, and the centroid's (``alpha = 0``) beside it; the second is
    ``None`` where there is no lever arm to profile (``lever`` off, or the body has no
    extent), and the first is then the centroid's.

    The objective is heading's residual weighted by what each frame's direction is worth:
    the component of the body-frame velocity ``w = A - m B`` across the heading ``f``
    (``f`` the top eigenvector of the weighted scatter) has, per frame, the pose noise's
    variance ``var_a + m^2 var_b`` on each axis plus the body's own misfit, a direction
    error of variance ``misfit`` (heading's residual beyond noise) that grows with the
    speed, ``misfit |w|^2``. Each frame is weighted by the inverse of that sum (at the
    starting estimate ``log_m``), and the residual is the weighted scatter's share across
    the heading, with what the noise alone adds taken out of both parts (``2`` and ``3``
    times ``var_a + m^2 var_b``). Where the noise dominates this is the maximum-likelihood
    fit of a constant heading (slow frames say as much as fast ones about ``m``); where
    the misfit dominates it is heading's own residual of unit directions (noise-free
    scenes). The plain speed-weighted residual weighs frames the same whatever the noise.

    The point that obeys heading is not the centroid (a car's rear axle) but lies on the
    body along its heading, ``alpha`` from the centroid (segment units; ``m alpha`` in the
    hypothesis'): its velocity is ``w + m alpha (omega_b x f)``, which only a turn tells
    apart from ``w``. The curve is computed on a grid of ``(log m, alpha)``, ``alpha`` over
    the body's extent along ``f`` (:func:`_lever_grid`), and profiled over ``alpha`` (its
    minimum for each ``m``), in the estimate and in every replicate: where the data cannot
    separate the lever arm from ``m`` (a car that barely turns) the profile is flat and the
    replicates spread along it, so the interval covers every ``m`` an admissible lever arm
    allows instead of sitting tightly on the biased ``alpha = 0`` minimum. The scatter is
    quadratic in ``(m, beta = m alpha)``, so each replicate needs the weighted second
    moments of ``(A, B, omega_b x f)`` only: one matrix product.
    """
    idx = _frames(fam.vel_ok)
    block = _block_frames(fam, idx)
    blocks = idx.size // block
    if idx.size < 10:
        return None
    rot = fam.rot_o(idx)
    vel_a, vel_b, gain = _scale_velocities(fam, order)
    a_body = (rot.transpose(0, 2, 1) @ vel_a[idx][:, :, None])[:, :, 0]
    b_body = (rot.transpose(0, 2, 1) @ vel_b[idx][:, :, None])[:, :, 0]
    grid = _local_grid(log_m)
    var_a, var_b = velocity_noise(fam) if DEBIAS else (0.0, 0.0)
    var_a, var_b = var_a * gain, var_b * gain
    var = var_a + np.exp(2.0 * grid) * var_b  # (G,)
    # each frame's weight, at the starting estimate (weights that moved with m would move
    # the minimum: iteratively reweighted, not a likelihood of m)
    m0 = float(np.exp(log_m))
    w0 = a_body - m0 * b_body
    g = 1.0 / np.maximum(var_a + m0 * m0 * var_b + max(misfit, MIN_MISFIT)
                         * (w0 * w0).sum(axis=1), 1e-300)  # (n,)
    # the heading at the start (the lever arm moves w across it only) and the body's turn
    f = np.linalg.eigh((w0 * g[:, None]).T @ w0)[1][:, -1]
    f = f if float(np.sum(g * (w0 @ f))) >= 0.0 else -f  # forward: alpha > 0 ahead
    omega = fam.cached(("scale.body_rates", idx.size), lambda: body_rates_at(
        fam.q_o, fam.stamps_ns, idx))
    c = np.cross(omega, f)
    alphas = _lever_grid(fam, f) if lever else np.zeros(1)
    x = np.concatenate([a_body, b_body, c], axis=1)  # (n, 9)
    # per replicate, the six distinct entries of each block of the weighted second moments
    # of (A, B, C) that the scatter of A - m B + beta C combines: AA, AB + BA, BB, AC + CA,
    # BC + CB, CC
    iu, ju = _UPPER
    blocks6 = []
    for p, q in ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)):
        xp, xq = x[:, 3 * p:3 * p + 3], x[:, 3 * q:3 * q + 3]
        term = xp[:, iu] * xq[:, ju]
        if p != q:
            term = term + xp[:, ju] * xq[:, iu]
        blocks6.append(term * g[:, None])
    outer = np.concatenate(blocks6, axis=1)  # (n, 36): term-major
    wts = _weights(idx.size, block, replicates, rng)
    mom = (wts @ outer).reshape(-1, 6, 6)  # (B + 1, term, entry)
    tot = np.maximum(wts @ g, 1e-300)[:, None, None]  # (B + 1, 1, 1): the rows' total weights
    v = var[None, :, None]
    m = np.exp(grid)[:, None]  # (G, 1)

    def ratios(lever_arms: F64) -> F64:
        """The curves ``(B + 1, G, L)`` on the lever arms ``(L,)``: the scatter's share
        across the heading, noise taken out; :data:`REPLICATE_CHUNK` replicates at a time
        (all of them at once held the scatters of every replicate, m and lever arm: some
        5 MB a pair, the peak of a worker's memory)."""
        beta = m * lever_arms[None, :]  # (G, L)
        ones = np.ones_like(beta)
        # each term's coefficient on the (G, L) grid: 1, -m, m^2, beta, -m beta, beta^2
        coef = np.stack([ones, -m * ones, m * m * ones, beta, -m * beta,
                         beta * beta]).reshape(6, -1)
        out = np.empty((mom.shape[0], *beta.shape))
        for r0 in range(0, mom.shape[0], REPLICATE_CHUNK):
            r1 = min(r0 + REPLICATE_CHUNK, mom.shape[0])
            flat = mom[r0:r1].transpose(2, 0, 1).reshape(-1, 6)
            # the scatter's six entries (00 01 02 11 12 22), each contiguous (b, G, L)
            s6 = (flat @ coef).reshape(6, r1 - r0, *beta.shape)
            top = _sym_top_eig(s6)
            # in place: perp = (trace - top) / tot - 2 v over
            # whole = max(trace / tot - 3 v, tiny)
            trace = np.add(s6[0], s6[3], out=s6[0])
            trace += s6[5]
            perp = np.subtract(trace, top, out=top)
            perp /= tot[r0:r1]
            perp -= 2.0 * v
            whole = np.divide(trace, tot[r0:r1], out=trace)
            whole -= 3.0 * v
            np.maximum(whole, 1e-300, out=whole)
            np.divide(perp, whole, out=out[r0:r1])
        return out

    joint = _profiled_interval(ratios(alphas), alphas, grid, blocks)
    if alphas.size == 1:
        return joint, None
    # the centroid's from the same moments (only the product with its coefficients again)
    return joint, _profiled_interval(ratios(np.zeros(1)), np.zeros(1), grid, blocks)


def _profiled_interval(ratio: F64, alphas: F64, grid: F64, blocks: int) -> Interval:
    """:func:`_interval` of heading's curves ``(B + 1, G, L)`` on the lever arms
    ``alphas`` ``(L,)``, profiled over them, with the estimate's lever arm."""
    step = float(alphas[1] - alphas[0]) if alphas.size > 1 else 0.0
    curves, where = _profile(ratio)  # (B + 1, G)
    iv = _interval(curves, grid, blocks)
    i = int(np.argmin(np.where(np.isfinite(curves[0]), curves[0], np.inf)))
    at = float(alphas[0] + where[0, i] * step) if alphas.size > 1 else 0.0
    return replace(iv, lever=at, lever_range=(float(alphas[0]), float(alphas[-1])))


def planarity_interval(fam: PairFamily, log_m: float, rng: np.random.Generator,
                       *, replicates: int = REPLICATES) -> Interval | None:
    """The bootstrap interval of planarity's minimiser around ``log_m`` (normalised)."""
    idx = _frames(np.ones(fam.frames, dtype=bool))
    if idx.size < 10:
        return None
    block = _block_frames(fam, idx)
    t, u = fam.t[idx], fam.u[idx]
    wts = _weights(idx.size, block, replicates, rng)
    wsum = wts.sum(axis=1, keepdims=True)
    mt, mu = (wts @ t) / wsum, (wts @ u) / wsum  # (B, 3)

    def second(x: F64, y: F64) -> F64:
        return np.asarray((wts @ (x[:, :, None] * y[:, None, :]).reshape(-1, 9))
                          .reshape(-1, 3, 3) / wsum[:, :, None], dtype=np.float64)

    ctt = second(t, t) - mt[:, :, None] * mt[:, None, :]
    ctu = second(t, u) - mt[:, :, None] * mu[:, None, :]
    cuu = second(u, u) - mu[:, :, None] * mu[:, None, :]
    grid = _local_grid(log_m)
    m = np.exp(grid)[None, :, None, None]
    sym = (ctu + ctu.transpose(0, 2, 1))[:, None]
    s = ctt[:, None] - m * sym + m * m * cuu[:, None]
    if DEBIAS:
        # the scatter of the position noise, (var_t + m^2 var_u) I, lifts the smallest
        # eigenvalue more at large m
        jt, ju = path_jitter(fam)
        var = jt + np.exp(2.0 * grid) * ju
        s = s - var[None, :, None, None] * np.eye(3)
    ev = sym3_eigvalsh(s)
    curves = ev[..., 0] / np.maximum(ev[..., 1], 1e-300)
    return _interval(curves, grid, idx.size // block)


def independence_interval(fam: PairFamily, log_m: float, rng: np.random.Generator,
                          *, replicates: int = REPLICATES) -> Interval | None:
    """The bootstrap interval of independence's minimiser around ``log_m`` (normalised)."""
    idx = _frames(fam.vel_ok)
    if idx.size < 10:
        return None
    block = _block_frames(fam, idx)
    a, b = fam.a[idx], fam.b[idx]
    wts = _weights(idx.size, block, replicates, rng)
    wsum = wts.sum(axis=1, keepdims=True)
    ma, mb = (wts @ a) / wsum, (wts @ b) / wsum

    def cov(x: F64, y: F64, mx: F64, my: F64) -> F64:
        raw = (wts @ (x[:, :, None] * y[:, None, :]).reshape(-1, 9)).reshape(-1, 3, 3)
        return np.asarray(raw / wsum[:, :, None] - mx[:, :, None] * my[:, None, :],
                          dtype=np.float64)

    saa, sab, sbb = cov(a, a, ma, ma), cov(a, b, ma, mb), cov(b, b, mb, mb)
    if DEBIAS:
        var_a, var_b = velocity_noise(fam)
        saa = saa - var_a * np.eye(3)
        sbb = sbb - var_b * np.eye(3)
    grid = _local_grid(log_m)
    m = np.exp(grid)[None, :, None, None]
    sxy = saa[:, None] - m * sab.transpose(0, 2, 1)[:, None]
    sxx = saa[:, None] - m * (sab + sab.transpose(0, 2, 1))[:, None] + m * m * sbb[:, None]
    curves = rv_coefficient(sxy, sxx, np.broadcast_to(saa[:, None], sxx.shape))
    return _interval(curves, grid, idx.size // block)


def speed_ratio(fam: PairFamily, log_m: float) -> float:
    """The object's mean speed in the hypothesis' frame at ``log m`` (normalised), over
    the camera's: the means of ``|a - m b|`` and ``|a|`` over the frames with velocities
    (infinite for a camera that does not move; NaN without velocities)."""
    idx = np.flatnonzero(fam.vel_ok)
    if idx.size == 0:
        return float("nan")
    m = float(np.exp(log_m))
    obj = cam = 0.0
    # a chunk of frames at a time: the velocities of all of them are not copied at once
    for lo in range(0, idx.size, SPEED_CHUNK):
        a, b = fam.a[idx[lo:lo + SPEED_CHUNK]], fam.b[idx[lo:lo + SPEED_CHUNK]]
        obj += float(np.sum(row_norms(a - m * b)))
        cam += float(np.sum(row_norms(a)))
    return obj / cam if cam > 0.0 else float("inf")


#: Frames :func:`speed_ratio` takes at a time.
SPEED_CHUNK = 8192


def _attach(p: PairScore, iv: Interval | None, to_raw: float, name: str,
            ratio: float | None = None) -> None:
    """Put ``iv`` into ``p.scale``, its 90 % interval from ``name``'s :data:`SPREAD`."""
    if iv is None:
        return
    lo, hi = iv.bounds(SPREAD[name])
    p.scale = ScaleEvidence(scale_m=float(np.exp(iv.log_m) * to_raw),
                            m_interval=(float(np.exp(lo) * to_raw), float(np.exp(hi) * to_raw)),
                            flat=iv.flat, blocks=iv.blocks,
                            spread=(iv.q_lo, iv.q_hi, iv.misfit), speed_ratio=ratio)


def scale_evidence(fam: PairFamily, scores: dict[str, PairScore],
                   rng: np.random.Generator) -> None:
    """Attach to each scale criterion's :class:`PairScore` of ``fam`` its estimate of the
    relative scale for :func:`choose_scale` and that estimate's 90 % interval
    (:attr:`PairScore.scale`)."""
    with blas_one_thread():
        _scale_evidence(fam, scores, rng)


def _scale_evidence(fam: PairFamily, scores: dict[str, PairScore],
                    rng: np.random.Generator) -> None:
    # only the criteria that choose_scale may use get an interval (the bootstrap is most of
    # a pair's cost): heading where the object obeys it and it or the camera turns (_turns),
    # planarity where the path is planar at a dip, independence at a real dip
    hd = scores.get("heading")
    if _heading_counts(hd):
        assert hd is not None
        assert hd.m is not None
        # the local grid around the residual's own minimiser (the joint fit with the lever
        # arm is heading_interval's)
        base = (hd.detail.m_no_lever_arm if isinstance(hd.detail, HeadingDetail)
                else None) or hd.m
        lm = float(np.log(base / fam.to_raw))
        _attach(hd, heading_interval(fam, lm, rng, misfit=float(hd.value)), fam.to_raw,
                "heading")
    pl = scores.get("planarity")
    if _planarity_counts(pl):
        assert pl is not None
        assert pl.m is not None
        _attach(pl, planarity_interval(fam, float(np.log(pl.m / fam.to_raw)), rng),
                fam.to_raw, "planarity")
    ind = scores.get("independence")
    if _independence_counts(ind):
        assert ind is not None
        assert ind.m is not None
        iv = independence_interval(fam, float(np.log(ind.m / fam.to_raw)), rng)
        _attach(ind, iv, fam.to_raw, "independence",
                None if iv is None else speed_ratio(fam, iv.log_m))


def _heading_counts(p: PairScore | None) -> bool:
    return (p is not None and p.m is not None and bool(np.isfinite(p.value))
            and p.value < HEADING_OBEYS and _turns(p))


def _turns(p: PairScore) -> bool:
    """Whether the object or the camera turns (by :data:`MIN_TURN_DEG` or more) over the
    pair's frames. Where neither does, a wrong ``m`` only adds to the object's velocity
    some of the camera's, along the camera's one direction: the sum keeps one direction
    wherever the two speeds keep their ratio, so heading's minimum rests on how the two
    speed profiles differ (independence's premise, not heading's), and on a road they do
    not differ by much (``straight co-driving``)."""
    turn, camera = _turn_angles(p)
    return turn >= MIN_TURN_DEG or camera >= MIN_TURN_DEG


def _turn_angles(p: PairScore) -> tuple[float, float]:
    """How far heading saw the object and the camera turn over the pair's frames (degrees;
    0 where its detail does not say)."""
    d = p.detail
    return (float(d.turn_deg) if isinstance(d, HeadingDetail) else 0.0,
            float(d.camera_turn_deg) if isinstance(d, HeadingCamera) else 0.0)


def _planarity_counts(p: PairScore | None) -> bool:
    return (p is not None and p.m is not None and p.informative
            and bool(np.isfinite(p.value)) and p.value < PLANAR_FOR_SCALE)


def _independence_counts(p: PairScore | None) -> bool:
    return (p is not None and p.m is not None and p.informative
            and bool(np.isfinite(p.value)))


@dataclass(frozen=True, slots=True)
class _Estimate:
    name: str
    log_m: float  # log of the relative scale in recording units
    lo: float
    hi: float
    blocks: int
    too_fast: bool = False

    @property
    def width(self) -> float:
        return self.hi - self.lo


def _estimate(name: str, p: PairScore | None) -> _Estimate | None:
    if p is None or p.m is None or not np.isfinite(p.value):
        return None
    ev = p.scale
    if ev is None:
        return None
    lo, hi = (float(np.log(v)) if 0.0 < v < np.inf else (-np.inf if v <= 0 else np.inf)
              for v in ev.m_interval)
    return _Estimate(name=name, log_m=float(np.log(ev.scale_m)), lo=lo, hi=hi,
                     blocks=int(ev.blocks), too_fast=too_fast(ev))


def too_fast(ev: ScaleEvidence) -> bool:
    """Whether ``ev`` is independence's for an object that moves at least as fast as the
    camera (:data:`MAX_SPEED_RATIO`; a ratio that could not be measured counts too), which
    :func:`choose_scale` never uses; the other criteria carry no ratio."""
    return ev.speed_ratio is not None and not ev.speed_ratio < MAX_SPEED_RATIO


def _bounded(e: _Estimate) -> bool:
    return bool(np.isfinite(e.lo) and np.isfinite(e.hi)) and e.blocks >= MIN_BLOCKS


def _unobservable(reason: str, interval: tuple[float, float] | None = None) -> ScaleChoice:
    return ScaleChoice(m=None, source=f"unobservable ({reason})", interval=interval,
                       reason=reason)


def _apart(a: _Estimate, b: _Estimate) -> bool:
    """Whether the intervals of ``a`` and ``b`` (each a 90 % interval) miss each other by
    more than :data:`DISAGREE` times the sides that face each other."""
    lo, hi = (a, b) if a.log_m <= b.log_m else (b, a)
    return hi.log_m - lo.log_m > DISAGREE * ((lo.hi - lo.log_m) + (hi.log_m - hi.lo))


def choose_scale(per_criterion: dict[str, PairScore]) -> ScaleChoice:
    """An object's relative scale under one hypothesis, with its 90 % interval, from what
    every criterion that can fix it says (see the module docstring).

    The criteria that may fix ``m``: heading where the object obeys it (residual below
    :data:`HEADING_OBEYS`) and it or the camera turns (:func:`_turns`), planarity where
    the path is planar (below :data:`PLANAR_FOR_SCALE`) at a real dip, and independence
    at a real dip where the object moves slower than the camera (:data:`MAX_SPEED_RATIO`).
    Every one whose interval is bounded on both sides, from at least :data:`MIN_BLOCKS`
    blocks of frames, and spanning at most :data:`MAX_LOG_WIDTH`, counts (independence
    only when neither of the others does): they are averaged in ``log m`` with
    inverse-variance weights (each interval a Gaussian's 90 % range; errors correlated by
    :data:`CORRELATION`). An estimate that misses the sharpest one is dropped when it is
    much vaguer (at least twice as wide) and makes the scale unobservable otherwise.
    Unobservable reasons: ``too few frames``, ``no turn``, ``straight co-driving``,
    ``criteria disagree``, ``flat minimum``, ``as fast as the camera`` (independence alone
    was narrow enough, but the object moves as fast as the camera or faster).
    """
    hd = per_criterion.get("heading")
    seen: list[_Estimate] = []
    for name, counts in (("heading", _heading_counts), ("planarity", _planarity_counts),
                         ("independence", _independence_counts)):
        p = per_criterion.get(name)
        e = _estimate(name, p) if counts(p) else None
        if e is not None:
            seen.append(e)
    narrow = [e for e in seen if _bounded(e) and e.width <= MAX_LOG_WIDTH]
    # independence only where the object is slower than the camera (MAX_SPEED_RATIO)
    bounded = [e for e in narrow if not e.too_fast]
    # independence only where the criteria of a physical model (a heading, a plane) give
    # nothing narrow enough: its premise, motions independent of each other, holds only
    # statistically, and where it fails (cars on one road) its estimate is biased
    usable = sorted((e for e in bounded if e.name != "independence"), key=lambda e: e.width)
    if not usable:
        usable = sorted(bounded, key=lambda e: e.width)
    if not usable:
        if any(e.too_fast for e in narrow):
            return _unobservable("as fast as the camera")
        return _unobservable(_why_not(hd, seen))
    best = usable[0]
    agree = [best]
    for e in usable[1:]:
        if not _apart(e, best):
            agree.append(e)
        elif e.width <= 2.0 * best.width:
            lo = min(x.lo for x in usable)
            hi = max(x.hi for x in usable)
            return _unobservable("criteria disagree", (float(np.exp(lo)), float(np.exp(hi))))
    sd = np.array([max(0.5 * e.width, 1e-3) for e in agree])
    w = 1.0 / sd ** 2
    centre = float(np.sum(w * [e.log_m for e in agree]) / w.sum())
    # the criteria see the same frames, so their errors are not independent: the weighted
    # mean's spread with a correlation of CORRELATION between any two of them
    cov = CORRELATION * np.outer(sd, sd)
    np.fill_diagonal(cov, sd ** 2)
    shrink = float(np.sqrt(w @ cov @ w) / w.sum()) / sd[0]
    lo = min(centre - (best.log_m - best.lo) * shrink, centre - MIN_HALF_WIDTH)
    hi = max(centre + (best.hi - best.log_m) * shrink, centre + MIN_HALF_WIDTH)
    if hi - lo > MAX_LOG_WIDTH:
        return _unobservable(_why_not(hd, seen), (float(np.exp(lo)), float(np.exp(hi))))
    return ScaleChoice(m=float(np.exp(centre)), source=" + ".join(e.name for e in agree),
                       interval=(float(np.exp(lo)), float(np.exp(hi))))


def _why_not(hd: PairScore | None, seen: list[_Estimate]) -> str:
    if seen and all(e.blocks < MIN_BLOCKS for e in seen):
        return "too few frames"
    if hd is None or not np.isfinite(hd.value):
        return "too few frames"
    turn, camera = _turn_angles(hd)
    if turn < MIN_TURN_DEG:
        return "straight co-driving" if camera < MIN_TURN_DEG else "no turn"
    return "flat minimum"
