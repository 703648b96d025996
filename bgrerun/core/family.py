"""The one-parameter family of object paths for every (hypothesis, segment) pair.

Notation (``docs/method.md``): under hypothesis ``h`` (segment ``h`` is the static
background, its frame is the world, its scale 1), for another segment ``k`` over their
common frames,

- ``R_o(i) = R_h(i) R_k(i)^T``: the object's rotation in the world (exact);
- ``u(i) = R_o(i) (t_k(i) - c_k)`` with ``c_k`` the centroid of ``k``'s points;
- ``x(m, i) = t_h(i) - m u(i)``: the centroid's world path at relative scale ``m``.

Each track is first normalised (centroid at the origin, median camera-to-centroid
distance 1), so ``m`` is searched on the same wide log range for every pair; results are
converted back to the recording's units with :attr:`PairFamily.to_raw`.

This module is numpy only and does no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from bgrerun.core.numerics import (
    convolve_nearest,
    rolling_median,
    row_norms,
    row_squares,
    savgol_derivative_kernel,
)
from bgrerun.errors import ScoringError
from readers.pairing import (
    match_stamps,
    median_of,
    median_period_ns,
    pair_tracks,
    tolerance_from_periods,
)
from readers.records import SegmentTrack

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]
T = TypeVar("T")


def _memo(store: dict[Any, Any], key: object, make: Callable[[], T]) -> T:
    """``store[key]``, made by ``make()`` the first time."""
    if key not in store:
        store[key] = make()
    return cast(T, store[key])

#: ``log m`` search range (normalised units), as the method recommends.
LOG_M_RANGE = (np.log(1e-3), np.log(1e3))


def quat_to_matrix(q: F64) -> F64:
    """Rotation matrices ``(N, 3, 3)`` from unit quaternions ``(N, 4)`` ``x, y, z, w``."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    out = np.empty((q.shape[0], 3, 3))
    out[:, 0, 0] = 1 - 2 * (yy + zz)
    out[:, 0, 1] = 2 * (xy - wz)
    out[:, 0, 2] = 2 * (xz + wy)
    out[:, 1, 0] = 2 * (xy + wz)
    out[:, 1, 1] = 1 - 2 * (xx + zz)
    out[:, 1, 2] = 2 * (yz - wx)
    out[:, 2, 0] = 2 * (xz - wy)
    out[:, 2, 1] = 2 * (yz + wx)
    out[:, 2, 2] = 1 - 2 * (xx + yy)
    return out


def rotation_log(r: F64) -> F64:
    """Rotation vectors ``(N, 3)`` of rotation matrices ``(N, 3, 3)`` (angle in radians)."""
    tr = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(tr)
    axis = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]],
                    axis=1)
    s = np.sin(ang)
    small = s < 1e-7
    factor = np.where(small, 0.5, ang / (2.0 * np.where(small, 1.0, s)))
    out = axis * factor[:, None]
    # near pi the antisymmetric part vanishes: fall back to the diagonal
    near_pi = ang > np.pi - 1e-4
    if np.any(near_pi):
        rp = r[near_pi]
        diag = np.clip((np.diagonal(rp, axis1=1, axis2=2) + 1.0) / 2.0, 0.0, None)
        ax = np.sqrt(diag)
        ax[:, 1] *= np.where(rp[:, 0, 1] + rp[:, 1, 0] >= 0, 1.0, -1.0)
        ax[:, 2] *= np.where(rp[:, 0, 2] + rp[:, 2, 0] >= 0, 1.0, -1.0)
        out[near_pi] = ax * ang[near_pi, None]
    return out


def quat_mul(p: F64, q: F64) -> F64:
    """Hamilton products ``p q`` row-wise of quaternions ``(N, 4)`` ``x, y, z, w``:
    ``R(p q) = R(p) R(q)``."""
    x1, y1, z1, w1 = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    x2, y2, z2, w2 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty((p.shape[0], 4))
    out[:, 0] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    out[:, 1] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    out[:, 2] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    out[:, 3] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    return out


def quat_mul_conj(p: F64, q: F64) -> F64:
    """``p q^*`` row-wise (``R(p) R(q)^T``), without forming the conjugate: the products of
    :func:`quat_mul` with ``q``'s vector part negated."""
    x1, y1, z1, w1 = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    x2, y2, z2, w2 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty((p.shape[0], 4))
    out[:, 0] = x1 * w2 - w1 * x2 - y1 * z2 + z1 * y2
    out[:, 1] = y1 * w2 - w1 * y2 + x1 * z2 - z1 * x2
    out[:, 2] = z1 * w2 - w1 * z2 - x1 * y2 + y1 * x2
    out[:, 3] = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    return out


def quat_conj(q: F64) -> F64:
    """Conjugates ``(N, 4)`` (the inverse rotations of unit quaternions)."""
    out = q.copy()
    out[:, :3] *= -1.0
    return out


def quat_log(q: F64) -> F64:
    """Rotation vectors ``(N, 3)`` of unit quaternions ``(N, 4)`` (angle in ``[0, pi]``,
    as :func:`rotation_log` of their matrices; well conditioned at every angle)."""
    v = q[:, :3]
    w = q[:, 3]
    s = np.sqrt(np.einsum("ij,ij->i", v, v))
    # q and -q are one rotation: take the half-angle in [0, pi/2]
    sign = np.where(w < 0.0, -1.0, 1.0)
    ang = 2.0 * np.arctan2(s, np.abs(w))
    small = s < 1e-12
    factor = np.where(small, 2.0 / np.maximum(np.abs(w), 1e-300),
                      ang / np.where(small, 1.0, s)) * sign
    return np.asarray(v * factor[:, None], dtype=np.float64)


def rotate(r: F64, x: F64) -> F64:
    """``r_i x_i`` row-wise: rotations ``(N, 3, 3)`` applied to vectors ``(N, 3)``."""
    return np.asarray(np.einsum("nij,nj->ni", r, x), dtype=np.float64)


#: Rows a time that :func:`rotate_by_quat` turns into matrices.
ROTATE_CHUNK = 4096


def rotate_by_quat(q: F64, x: F64) -> F64:
    """``R(q_i) x_i`` row-wise for unit quaternions ``(N, 4)``: :func:`rotate` of their
    matrices (:func:`quat_to_matrix`, the same numbers bit for bit), made
    :data:`ROTATE_CHUNK` rows at a time so that the matrices of all rows (72 bytes a row)
    are never held."""
    out = np.empty((q.shape[0], 3))
    for lo in range(0, q.shape[0], ROTATE_CHUNK):
        hi = lo + ROTATE_CHUNK
        out[lo:hi] = rotate(quat_to_matrix(q[lo:hi]), x[lo:hi])
    return out


@dataclass(frozen=True, eq=False)
class Track:
    """A segment prepared for scoring.

    Attributes
    ----------
    name:
        Segment name.
    stamps_ns:
        ``(N,)`` stamps of the kept samples.
    pos:
        ``(N, 3)`` normalised camera centres ``(t - centroid) / scale``.
    centroid:
        ``(3,)`` centroid of the segment's points (raw units); the segment origin without points.
    scale:
        Median camera-to-centroid distance (raw units): the normalisation.
    outliers:
        Number of samples dropped as gross outliers.
    has_points:
        Whether the centroid comes from points.
    motion:
        Normalised camera motion in the segment: RMS distance of the (median-smoothed)
        camera centre from its mean (0 for a static camera).
    rotation_deg:
        90th percentile of the camera's rotation from its mean orientation, degrees.
    quat_xyzw:
        ``(N, 4)`` the kept orientations as unit quaternions (camera -> segment; as
        matrices: :attr:`rot`).
    body_points:
        ``(P, 3)`` at most :data:`BODY_POINTS` of the segment's points, ``(x - centroid) /
        scale`` (normalised like ``pos``; empty without points): the body's extent, which
        bounds where on it the point that obeys heading can be (:mod:`bgrerun.core.scale`).
    """

    name: str
    stamps_ns: I64
    pos: F64
    centroid: F64
    scale: float
    outliers: int
    has_points: bool
    motion: float
    rotation_deg: float
    quat_xyzw: F64
    body_points: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    #: Quantities of this segment over all its frames that every pair with it as the
    #: hypothesis shares (:func:`pair_family`): computed once, on first use.
    memo: dict[Any, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def frames(self) -> int:
        """Number of kept samples."""
        return int(self.stamps_ns.shape[0])

    @property
    def rot(self) -> F64:
        """``(N, 3, 3)`` camera -> segment rotations, from :attr:`quat_xyzw` on each use:
        not kept (72 bytes a frame, more than the segment's decoded poses), as most users
        want a few rows (:meth:`rot_at`)."""
        return quat_to_matrix(self.quat_xyzw)

    def rot_at(self, rows: np.ndarray) -> F64:
        """The rotations of :attr:`rot` at ``rows`` (indices), equal to ``rot[rows]`` bit
        for bit (each matrix depends on its own quaternion only)."""
        return quat_to_matrix(np.take(self.quat_xyzw, rows, axis=0))

    @property
    def period_ns(self) -> int:
        """Median stamp difference (0 for fewer than two samples), computed once."""
        return _memo(self.memo, "period_ns", lambda: median_period_ns(self.stamps_ns))

    def as_segment(self) -> SegmentTrack:
        """The kept samples as a :class:`SegmentTrack` (for pairing); positions normalised."""
        return SegmentTrack(
            name=self.name, pose_topic="", points_topic=None, frame_id=self.name,
            stamps_ns=self.stamps_ns, quat_xyzw=self.quat_xyzw, position=self.pos,
        )


def _outlier_mask(pos: F64, window: int = 7, k: float = 6.0, floor: float = 0.02) -> Bool:
    """Samples whose position departs from a running median by more than ``k`` robust
    sigmas and by more than ``floor`` (normalised units: a fraction of the median
    camera-to-centroid distance), so that a smooth, noise-free path loses nothing."""
    n = pos.shape[0]
    if n < 2 * window + 1:
        return np.zeros(n, dtype=bool)
    med = rolling_median(pos, window)
    r = row_norms(pos - med)
    mad = _median_1d(r.copy())
    return np.asarray(r > max(k * 1.4826 * mad, floor), dtype=bool)


def _robust_motion(pos: F64, quat: F64) -> tuple[float, float]:
    """RMS spread of the median-smoothed camera centres, and the 90th percentile of the
    camera's rotation from its mean orientation (degrees; ``quat``: the unit quaternions):
    robust to pose noise."""
    if pos.shape[0] == 0:
        return 0.0, 0.0
    size = min(7, pos.shape[0] - (1 - pos.shape[0] % 2))
    smooth = rolling_median(pos, max(size, 1))
    motion = float(np.sqrt(np.mean(row_squares(smooth - smooth.mean(axis=0)))))
    del smooth
    # the matrices made after the median's temporaries are gone (they are the larger part)
    rot = quat_to_matrix(quat)
    u, _, vt = np.linalg.svd(rot.sum(axis=0))
    mean = u @ np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))]) @ vt
    # the angles of mean^T R alone, from their traces (one product, no logarithms)
    tr = rot.reshape(-1, 9) @ mean.reshape(9)
    ang = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
    return motion, float(np.rad2deg(np.percentile(ang, 90)))


def prepare_track(seg: SegmentTrack, *, drop_outliers: bool = True) -> Track:
    """Normalise a segment and drop gross outlier poses.

    Raises
    ------
    ScoringError
        Non-finite values or zero quaternions.
    """
    if not (np.all(np.isfinite(seg.position)) and np.all(np.isfinite(seg.quat_xyzw))):
        msg = f"segment {seg.name!r} holds non-finite poses"
        raise ScoringError(msg)
    norms = row_norms(seg.quat_xyzw)
    if np.any(norms < 1e-6):
        msg = f"segment {seg.name!r} holds zero quaternions"
        raise ScoringError(msg)
    has_points = seg.points.shape[0] > 0 and bool(np.all(np.isfinite(seg.points)))
    centroid = seg.points.mean(axis=0) if has_points else np.zeros(3)
    rel = seg.position - centroid
    scale = _median_1d(row_norms(rel)) if seg.frames else 1.0
    if not np.isfinite(scale) or scale <= 1e-12:
        # a camera sitting on the centroid (or no usable samples): fall back to the spread
        spread = float(np.sqrt(np.mean(np.sum((rel - rel.mean(axis=0)) ** 2, axis=1))))
        scale = spread if spread > 1e-12 else 1.0
    pos = rel / scale
    del rel
    keep = ~_outlier_mask(pos) if drop_outliers else np.ones(seg.frames, dtype=bool)
    # the kept rows only, each normalised as on its own (the same values as normalising
    # every row and dropping some): no array of every row held while the mask is made
    q = seg.quat_xyzw[keep] / norms[keep, None]
    pos = pos[keep]
    motion, rotation_deg = _robust_motion(pos, q)
    return Track(
        name=seg.name,
        stamps_ns=seg.stamps_ns[keep],
        pos=pos,
        centroid=centroid,
        scale=scale,
        outliers=int((~keep).sum()),
        has_points=has_points,
        motion=motion,
        rotation_deg=rotation_deg,
        quat_xyzw=q,
        body_points=_body_points(seg.points, centroid, scale) if has_points
        else np.zeros((0, 3)),
    )


#: Most points a :class:`Track` keeps for its body's extent (a uniform subsample).
BODY_POINTS = 512


def _body_points(points: F64, centroid: F64, scale: float) -> F64:
    step = max(1, int(np.ceil(points.shape[0] / BODY_POINTS)))
    return np.asarray((points[::step] - centroid) / scale, dtype=np.float64)


#: Lag (frames) of the angular velocities.
OMEGA_LAG = 3


def _lag_steps(stamps_ns: I64, lag: int) -> tuple[F64, Bool]:
    """Seconds spanned by every ``lag`` frames ``(M - lag,)``, and where that spans no gap."""
    dt = (stamps_ns[lag:] - stamps_ns[:-lag]).astype(np.float64) * 1e-9
    period = median_of(dt) if dt.size else 1.0
    ok = (dt > 0) & (dt <= 2.0 * period)
    return dt, ok


def _angular_velocity(rot: F64, lag: int, steps: tuple[F64, Bool]) -> tuple[F64, Bool]:
    if rot.shape[0] <= lag:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    dt, ok = steps
    d = rot[lag:] @ rot[:-lag].transpose(0, 2, 1)
    w = rotation_log(d) / np.maximum(dt, 1e-12)[:, None]
    return w, ok


def _angular_velocity_q(quat: F64, lag: int, steps: tuple[F64, Bool]) -> tuple[F64, Bool]:
    """:func:`_angular_velocity` from unit quaternions ``(M, 4)`` (the same rotation
    vectors of ``R(i + lag) R(i)^T``, without 3x3 products)."""
    if quat.shape[0] <= lag:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    dt, ok = steps
    return _rotation_rates(quat[lag:], quat[:-lag], dt), ok


def _rotation_rates(q_end: F64, q_start: F64, dt: F64) -> F64:
    """The rotation vectors of ``R(end) R(start)^T`` from unit quaternions ``(n, 4)``, over
    the seconds ``dt`` ``(n,)`` between them (rad/s)."""
    rates = np.empty((q_end.shape[0], 3))
    # a chunk of rows at a time (each row its own): the products and logarithms' temporaries
    # of a few thousand rows held, not of all
    for lo in range(0, q_end.shape[0], ROTATE_CHUNK):
        hi = lo + ROTATE_CHUNK
        r = quat_log(quat_mul_conj(q_end[lo:hi], q_start[lo:hi]))
        r /= np.maximum(dt[lo:hi], 1e-12)[:, None]
        rates[lo:hi] = r
    return rates


def angular_velocity_q(quat: F64, stamps_ns: I64, lag: int) -> tuple[F64, Bool]:
    """:func:`angular_velocity` of the rotations of unit quaternions ``(M, 4)``: what
    :func:`pair_family` computes (equal within rounding, ``tests/scorer/test_family.py``)."""
    if quat.shape[0] <= lag:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    return _angular_velocity_q(quat, lag, _lag_steps(stamps_ns, lag))


def angular_velocity(rot: F64, stamps_ns: I64, lag: int) -> tuple[F64, Bool]:
    """Spatial angular velocities ``(M - lag, 3)`` (rad/s) of rotations ``(M, 3, 3)`` over
    ``lag`` frames, and where they are valid (the lag spans no gap)."""
    if rot.shape[0] <= lag:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    return _angular_velocity(rot, lag, _lag_steps(stamps_ns, lag))


#: Polynomial order of the Savitzky-Golay velocity filter.
SG_ORDER = 2


def _sg_kernel(window: int, period_ns: int, order: int) -> F64:
    """Savitzky-Golay first-derivative kernel for convolution (cached by
    :func:`bgrerun.core.numerics.savgol_derivative_kernel`)."""
    return savgol_derivative_kernel(window, order, period_ns * 1e-9)


def _period_ns(dt_all: I64) -> int:
    """The median frame period of stamp differences (at least 1 ns)."""
    return max(int(median_of(dt_all)) if dt_all.size else 1, 1)


def _window_frames(period_ns: int, window_s: float) -> int:
    """Frames of :func:`derivative`'s window: about ``window_s`` seconds, odd, at least 5."""
    return max(5, round(window_s / (period_ns * 1e-9)) | 1)


def derivative_noise_gain(stamps_ns: I64, *, window_s: float = 2.0) -> float:
    """How :func:`derivative` passes white position noise on: per axis, noise of variance
    ``s^2`` becomes velocity noise of variance ``s^2`` times this (1/s^2, the squared norm
    of its Savitzky-Golay kernel for these stamps)."""
    return _noise_gain(_period_ns(np.diff(stamps_ns)), window_s)


def _noise_gain(period_ns: int, window_s: float) -> float:
    window = _window_frames(period_ns, window_s)
    kernel = _sg_kernel(window, period_ns, min(SG_ORDER, window - 2))
    return float(np.sum(kernel * kernel))


#: The key of :func:`noise_gain` in a family's memo.
_GAIN = "derivative_noise_gain"


def noise_gain(fam: PairFamily) -> float:
    """:func:`derivative_noise_gain` of the family's stamps and window: seeded by
    :func:`pair_family` from the period its derivative was planned with (no second median
    of the stamps' differences), else computed once."""
    return fam.cached(_GAIN, lambda: derivative_noise_gain(fam.stamps_ns,
                                                           window_s=fam.window_s))


def jitter_var(x: F64) -> F64:
    """Per-axis variance ``(D,)`` of the frame-to-frame noise of a path ``x`` ``(M, D)``:
    the robust spread (MAD) of its second differences, divided by sqrt(6) (what white
    noise of that standard deviation gives). Smooth motion adds little; zeros for fewer
    than 5 frames."""
    if x.shape[0] < 5:
        return np.zeros(x.shape[1])
    # one axis at a time, each a contiguous row partitioned in place (what
    # np.median(axis=0) gives, without its copies; a row's worth of temporaries held)
    mad = np.empty(x.shape[1])
    for j in range(x.shape[1]):
        col = x[:, j]
        d2 = col[2:] - 2.0 * col[1:-1]
        d2 += col[:-2]
        med = _median_1d(d2)  # reorders d2: the deviations' median does not mind
        d2 -= med
        np.abs(d2, out=d2)
        mad[j] = _median_1d(d2)
    mad *= 1.4826 / np.sqrt(6.0)
    return np.asarray(mad * mad, dtype=np.float64)


def path_jitter(fam: PairFamily) -> tuple[float, float]:
    """The mean over the axes of :func:`jitter_var` of ``fam.t`` and of ``fam.u``, each
    computed once per family (``t``'s shared with the hypothesis' other families over the
    same frames, :func:`camera_jitter`): heading's velocity noise and planarity's interval
    both use them."""
    return camera_jitter(fam), fam.cached("jitter.u", lambda: float(np.mean(jitter_var(fam.u))))


def camera_jitter(fam: PairFamily) -> float:
    """The mean over the axes of :func:`jitter_var` of ``fam.t`` (the camera's side alone),
    once per family and shared with the hypothesis' other families over the same frames."""
    return fam.shared("jitter.t", lambda: float(np.mean(jitter_var(fam.t))))


#: Rows from which :func:`_median_1d` selects among candidates near a sample's median.
_SELECT_ROWS = 4096


def _median_1d(row: F64) -> float:
    """``np.median(row)`` of finite values, exactly: the order statistics are selected
    among the values between two quantiles of a strided sample (a few percent of them),
    after counting those below; the whole row is partitioned only when the sample's
    bracket misses them (then in place)."""
    n = row.shape[0]
    k = n // 2
    ks = [k] if n % 2 == 1 else [k - 1, k]
    if n >= _SELECT_ROWS:
        sample = np.sort(row[:: max(1, n // 512)])
        ns = sample.shape[0]
        half = int(3.0 * np.sqrt(ns) / 2.0) + 2
        lo = sample[max(ns // 2 - half, 0)]
        hi = sample[min(ns // 2 + half, ns - 1)]
        below = int(np.count_nonzero(row < lo))
        cand = row[(row >= lo) & (row <= hi)]
        if below <= ks[0] and ks[-1] < below + cand.shape[0]:
            idx = [j - below for j in ks]
            cand.partition(idx)
            return float(cand[idx[0]]) if len(idx) == 1 else float(
                (cand[idx[0]] + cand[idx[1]]) / 2.0)
    row.partition(ks)
    return float(row[k]) if len(ks) == 1 else float((row[k - 1] + row[k]) / 2.0)


@dataclass(frozen=True, eq=False)
class _DerivativePlan:
    """How :func:`derivative` filters a set of stamps: per run of frames, its start, end and
    kernel, and the validity mask."""

    runs: tuple[tuple[int, int, F64], ...]
    valid: Bool
    #: The median frame period the kernels are for (0 for fewer than 5 frames).
    period_ns: int = 0


def _derivative_plan(stamps_ns: I64, window_s: float, sg_order: int = SG_ORDER
                     ) -> _DerivativePlan:
    m = stamps_ns.shape[0]
    valid = np.zeros(m, dtype=bool)
    if m < 5:
        return _DerivativePlan((), valid)
    dt_all = np.diff(stamps_ns)
    period = _period_ns(dt_all)
    window = _window_frames(period, window_s)
    breaks = np.flatnonzero(dt_all > 5 * period) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [m]])
    runs: list[tuple[int, int, F64]] = []
    for s, e in zip(starts, ends, strict=True):
        n = int(e - s)
        w = min(window, n if n % 2 == 1 else n - 1)
        if w < 5:
            continue
        runs.append((int(s), int(e), _sg_kernel(w, period, min(sg_order, w - 2))))
        valid[s:e] = True
        # within half a window of a run's end the padding biases the fit
        valid[s : s + w // 2] = False
        valid[e - w // 2 : e] = False
    return _DerivativePlan(tuple(runs), valid, period)


def _apply_plan(x: F64, plan: _DerivativePlan) -> F64:
    out = np.zeros_like(x)
    for s, e, kernel in plan.runs:
        convolve_nearest(x[s:e], kernel, out=out[s:e])
    return out


def derivative_of_order(xs: Sequence[F64], stamps_ns: I64, *, window_s: float, order: int
                        ) -> tuple[list[F64], float]:
    """:func:`derivative` of each of ``xs`` (each ``(M, D)``, ``M >= 5``) under a
    Savitzky-Golay filter of another polynomial ``order``, over the same runs and windows,
    and the largest ratio over the runs of its noise gain to :func:`derivative`'s (what it
    does to white noise). Each series on its own: column by column the same numbers as
    joining them, without the joined copy."""
    plan = _derivative_plan(stamps_ns, window_s, order)
    plain = _derivative_plan(stamps_ns, window_s)
    gains = [float(np.sum(k ** 2) / max(np.sum(k0 ** 2), 1e-300))
             for (_, _, k), (_, _, k0) in zip(plan.runs, plain.runs, strict=True)]
    return [_apply_plan(x, plan) for x in xs], max(gains) if gains else 1.0


def derivative(x: F64, stamps_ns: I64, *, window_s: float = 2.0) -> tuple[F64, Bool]:
    """Smoothed time derivative (Savitzky-Golay, order 2) of ``x`` ``(M, D)`` per second.

    The window spans about ``window_s`` seconds (an odd number of frames, at least 5).
    Frames are split into runs at gaps longer than five median periods (a few dropped
    frames inside a run are ignored); runs shorter than five frames get no derivative, and
    half a window at each end of a run is marked invalid. Returns the derivative
    ``(M, D)`` and a validity mask ``(M,)``.
    """
    if x.shape[0] < 5:
        return np.zeros_like(x), np.zeros(x.shape[0], dtype=bool)
    plan = _derivative_plan(stamps_ns, window_s)
    return _apply_plan(x, plan), plan.valid


@dataclass(frozen=True, eq=False)
class _HypothesisSide:
    """What a family takes from its hypothesis alone when it spans all of the hypothesis'
    frames (the common case): shared by every such family of that hypothesis."""

    plan: _DerivativePlan
    a: F64
    steps: tuple[F64, Bool]
    omega: F64
    memo: dict[Any, Any]


def _hypothesis_side(th: Track, window_s: float) -> _HypothesisSide:
    def make() -> _HypothesisSide:
        plan = _derivative_plan(th.stamps_ns, window_s)
        a = (_apply_plan(th.pos, plan) if th.pos.shape[0] >= 5 else np.zeros_like(th.pos))
        steps, omega = _hypothesis_omega(th)
        return _HypothesisSide(plan=plan, a=a, steps=steps, omega=omega, memo={})

    return _memo(th.memo, ("side", float(window_s)), make)


def _hypothesis_omega(th: Track) -> tuple[tuple[F64, Bool], F64]:
    """The lag steps and angular velocities of ``th`` over all its frames (computed once)."""
    def make() -> tuple[tuple[F64, Bool], F64]:
        steps = (_lag_steps(th.stamps_ns, OMEGA_LAG) if th.frames > OMEGA_LAG
                 else (np.zeros(0), np.zeros(0, dtype=bool)))
        omega, _ = _angular_velocity_q(th.quat_xyzw, OMEGA_LAG, steps)
        return steps, omega

    return _memo(th.memo, "omega", make)


def _gathered_omega(th: Track, ia: I64, q_h: F64, steps: tuple[F64, Bool]) -> F64:
    """:func:`_angular_velocity_q` of ``q_h`` (``th``'s quaternions at its frames ``ia``,
    increasing) over :data:`OMEGA_LAG` frames with the lag ``steps`` of those frames: where
    the lag spans consecutive frames of ``th`` (all but a few: a pair misses only the frames
    the other segment dropped) the same rotation vectors ``th`` has over all its frames,
    taken from there (the same products of the same numbers), the rest computed."""
    dt, _ = steps
    _, full = _hypothesis_omega(th)
    start = ia[:-OMEGA_LAG]
    out = np.take(full, start, axis=0)
    # a stretch of lag+1 consecutive frames of th, th's own lag step there
    apart = np.flatnonzero(ia[OMEGA_LAG:] - start != OMEGA_LAG)
    if apart.size:
        out[apart] = _rotation_rates(q_h[apart + OMEGA_LAG], q_h[apart], dt[apart])
    return out


@dataclass(frozen=True, slots=True)
class Moments:
    """First and second moments of a series of 6-vectors ``z = [x, y]`` over some frames:
    the sufficient statistics of every criterion that is a quadratic form in ``m``.

    Attributes
    ----------
    count:
        Frames summed.
    ref:
        ``(6,)`` the point the moments are taken about (for accuracy: near the mean).
    s1:
        ``(6,)`` mean of ``z - ref``.
    s2:
        ``(6, 6)`` mean of ``(z - ref)(z - ref)^T``.
    """

    count: int
    ref: F64
    s1: F64
    s2: F64

    def cov(self) -> F64:
        """``(6, 6)`` covariance (about the mean, divided by the count)."""
        return np.asarray(self.s2 - np.outer(self.s1, self.s1), dtype=np.float64)

    def second(self) -> F64:
        """``(6, 6)`` second moment about the origin, ``mean(z z^T)``."""
        r, m = self.ref, self.s1
        return np.asarray(self.s2 + np.outer(r, m) + np.outer(m, r) + np.outer(r, r),
                          dtype=np.float64)


def prefix_moments(z: F64, mask: Bool | None, ns: tuple[int, ...], ref: F64
                   ) -> list[Moments]:
    """:class:`Moments` of ``z[:n]`` (the rows where ``mask``) for every ``n`` of ``ns``
    (non-decreasing), by running sums: each frame is summed once."""
    out: list[Moments] = []
    cnt, prev = 0, 0
    s1 = np.zeros(z.shape[1])
    s2 = np.zeros((z.shape[1], z.shape[1]))
    for n in ns:
        if n > prev:
            blk = z[prev:n] if mask is None else z[prev:n][mask[prev:n]]
            if np.any(ref):
                blk = blk - ref
            cnt += blk.shape[0]
            s1 = s1 + blk.sum(axis=0)
            s2 = s2 + blk.T @ blk
            prev = n
        c = max(cnt, 1)
        out.append(Moments(count=cnt, ref=ref, s1=s1 / c, s2=s2 / c))
    return out


def _joined_rows(x: F64, y: F64, mask: Bool) -> F64:
    """``np.compress(mask, np.concatenate([x, y], axis=1), axis=0)`` (the same numbers),
    gathered straight into one array: the joined copy of every row is never made."""
    count = int(np.count_nonzero(mask))
    rows = np.empty((count, x.shape[1] + y.shape[1]))
    np.compress(mask, x, axis=0, out=rows[:, : x.shape[1]])
    np.compress(mask, y, axis=0, out=rows[:, x.shape[1]:])
    return rows


def centred_moments(z: F64, mask: Bool | None, *, scratch: bool = False) -> Moments:
    """:class:`Moments` of all rows of ``z`` (where ``mask``) about their mean: ``s1`` zero,
    ``s2`` the Gram matrix of the centred rows (the covariance, never indefinite).
    ``scratch``: ``z`` is the caller's to overwrite (centred in place)."""
    rows = z if mask is None else np.compress(mask, z, axis=0)
    own = scratch or mask is not None
    n = rows.shape[0]
    if n == 0:
        return Moments(count=0, ref=np.zeros(z.shape[1]), s1=np.zeros(z.shape[1]),
                       s2=np.zeros((z.shape[1], z.shape[1])))
    # the mean as a product with ones (numpy's mean over the rows is several times slower)
    ref = (np.ones(n) @ rows) / n
    c = np.subtract(rows, ref, out=rows) if own else rows - ref
    return Moments(count=n, ref=ref, s1=np.zeros(z.shape[1]), s2=(c.T @ c) / n)


@dataclass(frozen=True, slots=True)
class FamilyMoments:
    """A family's sufficient statistics over its first ``n`` frames, for some ``n``.

    Attributes
    ----------
    frames:
        The ``n``.
    pos:
        Of ``[t, u]`` over every frame.
    vel:
        Of ``[a, b]`` over the frames with velocities (``vel_ok``).
    rot:
        Of ``[omega_h, omega_o]`` over the valid angular velocities (``omega_ok``; the
        first ``n - OMEGA_LAG``).
    """

    frames: tuple[int, ...]
    pos: list[Moments]
    vel: list[Moments]
    rot: list[Moments]


@dataclass(frozen=True, eq=False)
class PairFamily:
    """Hypothesis ``h`` and segment ``k`` over their common frames (normalised units).

    Attributes
    ----------
    h, k:
        Segment names.
    stamps_ns:
        ``(M,)`` common stamps.
    t:
        ``(M, 3)`` camera centre in ``h``'s frame.
    u:
        ``(M, 3)`` ``R_o (t_k - c_k)`` (normalised by ``k``'s scale).
    q_o:
        ``(M, 4)`` object rotation in ``h``'s frame, unit quaternions ``x, y, z, w``
        (``R_o = R_h R_k^T``; as matrices: :meth:`rot_o`).
    q_h:
        ``(M, 4)`` camera rotation in ``h``'s frame, unit quaternions (:meth:`rot_h`).
    a, b:
        ``(M, 3)`` time derivatives of ``t`` and ``u`` (per second).
    vel_ok:
        ``(M,)`` where ``a`` and ``b`` are valid.
    omega_h, omega_o:
        ``(M - lag, 3)`` spatial angular velocities (rad/s) of the camera and of the object
        in ``h``'s frame, over :data:`OMEGA_LAG` frames.
    omega_ok:
        ``(M - lag,)`` where those are valid (no gap).
    to_raw:
        ``m_raw = m * to_raw``: converts a normalised relative scale into the recording's units
        (``scale_h / scale_k``).
    window_s:
        The smoothing window (seconds) ``a`` and ``b`` were derived with.
    body_points:
        ``(P, 3)`` ``k``'s points in its own frame, normalised by ``k``'s scale
        (:attr:`Track.body_points`; empty without points).
    """

    h: str
    k: str
    stamps_ns: I64
    t: F64
    u: F64
    q_o: F64
    q_h: F64
    a: F64
    b: F64
    vel_ok: Bool
    to_raw: float
    omega_h: F64
    omega_o: F64
    omega_ok: Bool
    window_s: float = 2.0
    body_points: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    #: Derived quantities of this family (not copied by :func:`dataclasses.replace`).
    _memo: dict[Any, Any] = field(default_factory=dict, init=False, repr=False,
                                  compare=False)
    #: Quantities of the hypothesis' side alone, shared with every family over all of the
    #: hypothesis' frames (a fresh, unshared one after :func:`dataclasses.replace`).
    _shared: dict[Any, Any] = field(default_factory=dict, init=False, repr=False,
                                    compare=False)

    @property
    def frames(self) -> int:
        """Common frames ``M``."""
        return int(self.stamps_ns.shape[0])

    def rot_o(self, rows: np.ndarray | None = None) -> F64:
        """``(n, 3, 3)`` the object's rotations in ``h``'s frame at ``rows`` (indices; all
        frames without), made from :attr:`q_o` on each call: a family keeps 4 floats a
        frame, not 9, and most users want a subsample."""
        return quat_to_matrix(self.q_o if rows is None else np.take(self.q_o, rows, axis=0))

    def rot_h(self, rows: np.ndarray | None = None) -> F64:
        """``(n, 3, 3)`` the camera's rotations in ``h``'s frame at ``rows`` (:meth:`rot_o`)."""
        return quat_to_matrix(self.q_h if rows is None else np.take(self.q_h, rows, axis=0))

    def cached(self, key: object, make: Callable[[], T]) -> T:
        """A quantity of this family, made by ``make()`` on first use."""
        return _memo(self._memo, key, make)

    def shared(self, key: object, make: Callable[[], T]) -> T:
        """A quantity of the hypothesis' side alone (``t``, ``q_h``, ``a``, ``omega_h``,
        ``vel_ok``, the stamps), made by ``make()`` on first use and shared with every
        family of the same hypothesis over the same (all of its) frames."""
        return _memo(self._shared, key, make)

    def moments(self, ns: tuple[int, ...] | None = None) -> FamilyMoments:
        """The sufficient statistics over the first ``n`` frames for every ``n`` of ``ns``
        (non-decreasing; default: all frames), computed once per ``ns``."""
        key = (self.frames,) if ns is None else tuple(int(n) for n in ns)

        def make() -> FamilyMoments:
            if key == (self.frames,):
                # all frames (what the criteria score): the Gram matrices of the centred
                # rows, positive semi-definite however degenerate (a static camera); each
                # pair of series joined only while its moments are taken
                return FamilyMoments(
                    frames=key,
                    pos=[centred_moments(np.concatenate([self.t, self.u], axis=1), None,
                                         scratch=True)],
                    vel=[centred_moments(_joined_rows(self.a, self.b, self.vel_ok), None,
                                         scratch=True)],
                    rot=[centred_moments(_joined_rows(self.omega_h, self.omega_o,
                                                      self.omega_ok), None, scratch=True)])
            pos = np.concatenate([self.t, self.u], axis=1)
            vel = np.concatenate([self.a, self.b], axis=1)
            rot = np.concatenate([self.omega_h, self.omega_o], axis=1)
            ref = pos.mean(axis=0) if pos.shape[0] else np.zeros(6)
            zero = np.zeros(6)
            omega_ns = tuple(max(n - OMEGA_LAG, 0) for n in key)
            return FamilyMoments(
                frames=key, pos=prefix_moments(pos, None, key, ref),
                vel=prefix_moments(vel, self.vel_ok, key, zero),
                rot=prefix_moments(rot, self.omega_ok, omega_ns, zero))

        return self.cached(("moments", key), make)

    def x(self, m: float) -> F64:
        """The centroid path ``t - m u`` ``(M, 3)`` at normalised relative scale ``m``."""
        return np.asarray(self.t - m * self.u, dtype=np.float64)


def pair_family(
    th: Track,
    tk: Track,
    *,
    tolerance_ns: int | None = None,
    interpolate: bool = False,
    window_s: float = 2.0,
    geometry_only: bool = False,
) -> PairFamily:
    """Build the family for hypothesis ``th`` and segment ``tk`` over their common frames.

    ``geometry_only`` skips the velocities and angular velocities (left empty), for callers
    that only place things (the report).
    """
    tol = tolerance_ns
    if tol is None and not interpolate:
        # the pairing's default (a quarter of the shorter median period), from the periods
        # each track computes once
        tol = tolerance_from_periods(th.period_ns, tk.period_ns)
    if interpolate:
        paired = pair_tracks(th.as_segment(), tk.as_segment(), tolerance_ns=tol,
                             interpolate=True)
        ia = paired.index_a
        q_k = paired.quat_b
        t_k = paired.pos_b
    else:
        # the indices alone (no poses gathered that the family does not use)
        ia, ib = match_stamps(th.stamps_ns, tk.stamps_ns, int(cast(int, tol)))
        # np.take: several times faster than fancy indexing of rows
        q_k = np.take(tk.quat_xyzw, ib, axis=0)
        t_k = np.take(tk.pos, ib, axis=0)
    # the common frames are all of h's (indices increase strictly): share h's side
    whole = ia.shape[0] == th.frames
    t = th.pos if whole else np.take(th.pos, ia, axis=0)
    q_h = th.quat_xyzw if whole else np.take(th.quat_xyzw, ia, axis=0)
    # R_o = R_h R_k^T from the quaternions (one product of 4-vectors, not of 3x3 matrices)
    q_o = quat_mul_conj(q_h, q_k)
    u = rotate_by_quat(q_o, t_k)
    del q_k, t_k  # the gathered poses of k: not held while the derivatives are made
    stamps = th.stamps_ns if whole else np.take(th.stamps_ns, ia)
    to_raw = th.scale / tk.scale
    if geometry_only:
        zeros = np.zeros((stamps.shape[0], 6))
        none = np.zeros((0, 3))
        return PairFamily(
            h=th.name, k=tk.name, stamps_ns=stamps, t=t, u=u, q_o=q_o, q_h=q_h,
            a=zeros[:, :3], b=zeros[:, 3:], vel_ok=np.zeros(stamps.shape[0], dtype=bool),
            to_raw=to_raw, omega_h=none, omega_o=none,
            omega_ok=np.zeros(0, dtype=bool), body_points=tk.body_points,
        )
    if whole:
        side = _hypothesis_side(th, window_s)
        b = (_apply_plan(u, side.plan) if u.shape[0] >= 5 else np.zeros_like(u))
        omega_o, _ = _angular_velocity_q(q_o, OMEGA_LAG, side.steps)
        fam = PairFamily(
            h=th.name, k=tk.name, stamps_ns=stamps, t=t, u=u, q_o=q_o, q_h=q_h,
            a=side.a, b=b, vel_ok=side.plan.valid, to_raw=to_raw,
            omega_h=side.omega, omega_o=omega_o, omega_ok=side.steps[1], window_s=window_s,
            body_points=tk.body_points,
        )
        object.__setattr__(fam, "_shared", side.memo)
        if side.plan.period_ns > 0:
            fam._memo[_GAIN] = _noise_gain(side.plan.period_ns, window_s)
        return fam
    plan: _DerivativePlan | None = None
    if stamps.shape[0] >= 5:
        plan = _derivative_plan(stamps, window_s)
        # each series on its own: column by column the same numbers as joining them
        a, b = _apply_plan(t, plan), _apply_plan(u, plan)
        ok = plan.valid
    else:
        a, b = np.zeros((stamps.shape[0], 3)), np.zeros((stamps.shape[0], 3))
        ok = np.zeros(stamps.shape[0], dtype=bool)
    if stamps.shape[0] > OMEGA_LAG:
        # one set of lag steps for both angular velocities (the same stamps); the camera's
        # mostly from its hypothesis' own, shared by its pairs
        steps = _lag_steps(stamps, OMEGA_LAG)
        omega_ok = steps[1]
        omega_h = _gathered_omega(th, ia, q_h, steps)
        omega_o, _ = _angular_velocity_q(q_o, OMEGA_LAG, steps)
    else:
        omega_h = omega_o = np.zeros((0, 3))
        omega_ok = np.zeros(0, dtype=bool)
    fam = PairFamily(
        h=th.name, k=tk.name, stamps_ns=stamps, t=t, u=u, q_o=q_o, q_h=q_h,
        a=a, b=b, vel_ok=ok, to_raw=to_raw,
        omega_h=omega_h, omega_o=omega_o, omega_ok=omega_ok, window_s=window_s,
        body_points=tk.body_points,
    )
    if plan is not None and plan.period_ns > 0:
        fam._memo[_GAIN] = _noise_gain(plan.period_ns, window_s)
    return fam


def hypothesis_family(th: Track, window_s: float = 2.0) -> PairFamily:
    """``th`` over all its frames as a family's hypothesis side (``t``, ``q_h``, ``a``,
    ``vel_ok``, ``omega_h``, the stamps: what :func:`pair_family` shares between the
    hypothesis' families), for what is computed from that side alone; the object's side is
    the camera's own (``k`` is ``h``, the object's rotation the camera's), which such
    callers do not read. Its hypothesis-side memo is the one every family over all of
    ``th``'s frames shares."""
    side = _hypothesis_side(th, window_s)
    fam = PairFamily(
        h=th.name, k=th.name, stamps_ns=th.stamps_ns, t=th.pos, u=th.pos,
        q_o=th.quat_xyzw, q_h=th.quat_xyzw, a=side.a, b=side.a, vel_ok=side.plan.valid,
        to_raw=1.0, omega_h=side.omega, omega_o=side.omega, omega_ok=side.steps[1],
        window_s=window_s, body_points=th.body_points,
    )
    object.__setattr__(fam, "_shared", side.memo)
    if side.plan.period_ns > 0:
        fam._memo[_GAIN] = _noise_gain(side.plan.period_ns, window_s)
    return fam


def select_frames(fam: PairFamily, frames: slice | np.ndarray,
                  omega: slice | np.ndarray) -> PairFamily:
    """``fam`` on some of its frames (``frames``) and angular velocities (``omega``)."""
    return replace(
        fam, stamps_ns=fam.stamps_ns[frames], t=fam.t[frames], u=fam.u[frames],
        q_o=fam.q_o[frames], q_h=fam.q_h[frames], a=fam.a[frames], b=fam.b[frames],
        vel_ok=fam.vel_ok[frames], omega_h=fam.omega_h[omega], omega_o=fam.omega_o[omega],
        omega_ok=fam.omega_ok[omega],
    )


def prefix_part(fam: PairFamily, n: int, max_frames: int) -> PairFamily:
    """``fam`` on a uniform subsample of at most ``max_frames`` of its first ``n`` frames
    (selected in one step), its angular velocities as computed on all frames.

    The part's hypothesis-side memo (:meth:`PairFamily.shared`) is kept in ``fam``'s own
    under ``n``: a family over all of its hypothesis' frames shares that with every such
    family of the hypothesis, whose parts at ``n`` have the same frames, so the camera's own
    heading and noise levels on a prefix are computed once per hypothesis, not per pair."""
    lag_n = max(n - OMEGA_LAG, 0)
    if n <= max_frames:
        part = select_frames(fam, slice(None, n), slice(None, lag_n))
    else:
        idx = np.unique(np.linspace(0, n - 1, max_frames).round().astype(np.int64))
        part = select_frames(fam, idx, idx[idx < lag_n])
    object.__setattr__(part, "_shared", fam.shared(("evidence.prefix", n, max_frames), dict))
    return part


def log_grid(points: int = 241) -> F64:
    """The ``log m`` grid over :data:`LOG_M_RANGE`."""
    return np.linspace(LOG_M_RANGE[0], LOG_M_RANGE[1], points)
