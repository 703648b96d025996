"""Pairing two segments on common stamps.

Segments of one video are tracked over different frames (an object enters late, leaves
early, is occluded for a while) and real pipelines stamp them from different clocks or
rates. The scorer only ever compares two segments over the frames both are seen in;
this module is the one place that decides which frames those are.

Two modes:

- matching (default): each stamp of ``a`` is paired with the nearest stamp of ``b`` if they
  differ by at most ``tolerance_ns``; every sample is used at most once;
- interpolation: ``b`` is resampled at ``a``'s stamps (linear for positions, SLERP for
  rotations) wherever ``a``'s stamp lies between two samples of ``b`` no more than
  ``max_gap_ns`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from readers.records import F64, I64, SegmentTrack


@dataclass(frozen=True, eq=False)
class PairedFrames:
    """Two segments' poses over their common frames.

    Attributes
    ----------
    stamps_ns:
        ``(M,)`` int64: the stamps of ``a`` that were paired.
    index_a:
        ``(M,)`` int64 indices into ``a``'s samples.
    index_b:
        ``(M,)`` int64 indices into ``b``'s samples (the nearest one when interpolated).
    quat_a, pos_a, quat_b, pos_b:
        ``(M, 4)`` / ``(M, 3)`` float64 poses at those frames.
    interpolated:
        Whether ``b`` was interpolated.
    """

    stamps_ns: I64
    index_a: I64
    index_b: I64
    quat_a: F64
    pos_a: F64
    quat_b: F64
    pos_b: F64
    interpolated: bool

    @property
    def frames(self) -> int:
        """Number of common frames ``M``."""
        return int(self.stamps_ns.shape[0])


def median_period_ns(stamps_ns: I64) -> int:
    """Median difference between consecutive stamps (0 for fewer than two stamps)."""
    if stamps_ns.shape[0] < 2:
        return 0
    return int(median_of(np.diff(stamps_ns)))


def median_of(x: NDArray[np.float64] | NDArray[np.int64]) -> float:
    """``np.median(x)`` of a non-empty 1-D array without NaNs. Where the middle value is
    repeated (the steps of a regular clock) two counting passes prove it the median, with no
    partition; else the plain median."""
    n = x.shape[0]
    k = n // 2
    c = x[k]
    below = int(np.count_nonzero(x < c))
    above = int(np.count_nonzero(x > c))
    # the sorted k-th value (odd n), or both the (k-1)-th and k-th (even n), are c
    top = k if n % 2 == 1 else k - 1
    if below <= top and above <= top:
        return float(c)
    return float(np.median(x))


def default_tolerance_ns(a: I64, b: I64) -> int:
    """Default matching tolerance: a quarter of the shorter median period, at least 1 µs."""
    return tolerance_from_periods(median_period_ns(a), median_period_ns(b))


def tolerance_from_periods(period_a: int, period_b: int) -> int:
    """:func:`default_tolerance_ns` from the two median periods (for callers that pair one
    segment with many and keep its period)."""
    periods = [p for p in (period_a, period_b) if p > 0]
    if not periods:
        return 1_000
    return max(1_000, min(periods) // 4)


def nearest(a: I64, b: I64, j: I64 | None = None) -> tuple[I64, I64]:
    """For each stamp of ``a``, the index of the nearest stamp of ``b`` (non-empty, sorted
    ascending; the earlier one on a tie) and the distance to it. ``j`` is
    ``np.searchsorted(b, a)`` where the caller has it."""
    if j is None:
        j = np.searchsorted(b, a)
    lo = np.clip(j - 1, 0, b.shape[0] - 1)
    hi = np.clip(j, 0, b.shape[0] - 1)
    d_lo = np.abs(a - b[lo])
    d_hi = np.abs(b[hi] - a)
    return np.where(d_hi < d_lo, hi, lo), np.minimum(d_lo, d_hi)


def match_stamps(a: I64, b: I64, tolerance_ns: int) -> tuple[I64, I64]:
    """Indices ``(ia, ib)`` of one-to-one nearest matches within ``tolerance_ns``.

    Both inputs must be sorted ascending. Where several stamps of ``a`` would take the same
    stamp of ``b``, the closest one keeps it. Returned indices increase together.
    """
    if a.shape[0] == 0 or b.shape[0] == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    j = np.searchsorted(b, a)
    if j[-1] < b.shape[0] and np.array_equal(b[np.minimum(j, b.shape[0] - 1)], a):
        # fast path: every stamp of a is one of b's (the same clock, b a superset): the
        # nearest match is the exact one, and stamps increase strictly, so it is one-to-one
        return np.arange(a.shape[0], dtype=np.int64), j.astype(np.int64)
    pick, dist = nearest(a, b, j)
    ok = dist <= tolerance_ns
    ia = np.flatnonzero(ok).astype(np.int64)
    ib = pick[ok].astype(np.int64)
    dist = dist[ok]
    if ib.shape[0] > 1 and not bool(np.all(ib[1:] > ib[:-1])):
        # one-to-one: for each b index keep the a with the smallest distance (nothing to do
        # when no b index is taken twice, the common case of one clock)
        order = np.lexsort((dist, ib))
        first = np.ones(order.shape[0], dtype=bool)
        first[1:] = ib[order][1:] != ib[order][:-1]
        keep = np.sort(order[first])
        ia, ib = ia[keep], ib[keep]
    return ia, ib


def slerp(q0: F64, q1: F64, t: F64) -> F64:
    """Spherical linear interpolation, row-wise.

    Parameters
    ----------
    q0, q1:
        ``(M, 4)`` unit quaternions ``x, y, z, w``.
    t:
        ``(M,)`` fractions in ``[0, 1]``.

    Returns
    -------
    ``(M, 4)`` unit quaternions; the shorter arc is taken (``q ~ -q``).
    """
    dot = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where((dot < 0)[:, None], -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    out = w0[:, None] * q0 + w1[:, None] * q1
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return np.asarray(out, dtype=np.float64)


def pair_tracks(
    a: SegmentTrack,
    b: SegmentTrack,
    *,
    tolerance_ns: int | None = None,
    interpolate: bool = False,
    max_gap_ns: int | None = None,
) -> PairedFrames:
    """Pair segment ``a`` with segment ``b`` on common frames.

    Parameters
    ----------
    a, b:
        The two segments; their stamps must be strictly increasing (the readers ensure it).
    tolerance_ns:
        Matching tolerance; ``None`` means :func:`default_tolerance_ns`.
        Ignored when interpolating.
    interpolate:
        Resample ``b`` at ``a``'s stamps (linear positions, SLERP rotations).
    max_gap_ns:
        When interpolating, the longest gap between two samples of ``b`` that may be
        bridged; ``None`` means three times ``b``'s median period.

    Returns
    -------
    PairedFrames
        Possibly with zero frames; the caller decides how many are enough.
    """
    sa, sb = a.stamps_ns, b.stamps_ns
    if not interpolate:
        tol = default_tolerance_ns(sa, sb) if tolerance_ns is None else int(tolerance_ns)
        ia, ib = match_stamps(sa, sb, tol)
        return PairedFrames(
            stamps_ns=sa[ia],
            index_a=ia,
            index_b=ib,
            quat_a=a.quat_xyzw[ia],
            pos_a=a.position[ia],
            quat_b=b.quat_xyzw[ib],
            pos_b=b.position[ib],
            interpolated=False,
        )
    gap = 3 * median_period_ns(sb) if max_gap_ns is None else int(max_gap_ns)
    if sb.shape[0] < 2:
        ia, ib = match_stamps(sa, sb, 0)
        return PairedFrames(sa[ia], ia, ib, a.quat_xyzw[ia], a.position[ia],
                            b.quat_xyzw[ib], b.position[ib], interpolated=True)
    j = np.searchsorted(sb, sa, side="right")
    inside = (j >= 1) & (j <= sb.shape[0] - 1)
    exact_last = sa == sb[-1]
    j = np.where(exact_last, sb.shape[0] - 1, j)
    inside |= exact_last
    jj = np.clip(j, 1, sb.shape[0] - 1)
    t0, t1 = sb[jj - 1], sb[jj]
    bridged = (t1 - t0) <= gap
    ok = inside & bridged
    ia = np.flatnonzero(ok).astype(np.int64)
    j1 = jj[ok]
    j0 = j1 - 1
    frac = ((sa[ia] - sb[j0]) / np.maximum(sb[j1] - sb[j0], 1)).astype(np.float64)
    pos_b = b.position[j0] + frac[:, None] * (b.position[j1] - b.position[j0])
    quat_b = slerp(b.quat_xyzw[j0], b.quat_xyzw[j1], frac)
    nearest = np.where(frac > 0.5, j1, j0).astype(np.int64)
    return PairedFrames(
        stamps_ns=sa[ia],
        index_a=ia,
        index_b=nearest,
        quat_a=a.quat_xyzw[ia],
        pos_a=a.position[ia],
        quat_b=quat_b,
        pos_b=pos_b,
        interpolated=True,
    )
