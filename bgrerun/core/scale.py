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

- ``heading``: the speed-weighted scatter of the unit body-frame velocities ``A - m B``
  (the criterion's own residual, :func:`bgrerun.core.criteria.heading.residual`); the shift the
  lever arm makes to the estimate is added to the interval as a systematic term.
- ``planarity``: the scatter of ``t - m u`` (weighted moments of ``t`` and ``u``).
- ``independence``: the RV coefficient of the velocity covariances.

:func:`scale_evidence` attaches the interval to each criterion's :class:`PairScore`
(:attr:`PairScore.scale`, a :class:`ScaleEvidence`, in recording units);
:func:`choose_scale` combines them: the criteria that can fix ``m`` in this pair (heading
where the object obeys heading and the replicates agree, planarity where the path is
planar at a real dip, independence at a real dip as a last resort) are averaged in
``log m`` with inverse-variance weights when their intervals agree, and the pair is
*unobservable* when none is left, when the interval is wider than
:data:`MAX_LOG_WIDTH`, or when they disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bgrerun.core.analysis import ScaleChoice
from bgrerun.core.criteria.base import F64, PairScore, ScaleEvidence, rv_coefficient
from bgrerun.core.criteria.heading import (
    MIN_TURN_DEG,
    HeadingCamera,
    HeadingDetail,
    velocity_noise,
)
from bgrerun.core.family import LOG_M_RANGE, PairFamily, jitter_var
from bgrerun.core.numerics import blas_one_thread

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
MIN_HALF_WIDTH = 0.02
#: Fewest blocks of independent-ish frames for an interval to mean anything.
MIN_BLOCKS = 2
#: Quantiles of the 90 % interval.
QUANTILES = (0.05, 0.95)
#: Per criterion, the bootstrap spread is multiplied by this. The replicates share the
#: estimate's systematic misfit (a lever arm, a road that is not quite a plane, motion that
#: is not quite independent), so their spread is narrower than the error: the bare 5-95 %
#: bootstrap range covered the truth for only 55-65 % of objects. The factors were
#: measured on development scenes (simulated seeds 300000-300059 of every tier, Argoverse 2
#: seeds 0-2), never on the seeds ``benchmarks/bench_accuracy.py`` reports.
INFLATE = {"heading": 2.0, "planarity": 2.0, "independence": 3.0}
#: Take out of each curve what pose noise alone adds to it (it depends on ``m``, so it
#: moves the minimum: the larger the noise, the more).
DEBIAS = True
#: Apply the heading lever arm's correction (:func:`bgrerun.core.criteria.heading.lever_arm_fit`)
#: to the heading estimate. Off: on development scenes the noise-corrected residual's own
#: minimum was closer to the truth without it at every noise level (median error 0.019
#: against 0.025 realistic, 0.050 against 0.053 hard, 0.038 against 0.046 on Argoverse 2
#: motion) and the same on clean scenes (0.010 against 0.009).
LEVER_SHIFT = False
#: A scale whose 90 % interval spans more than this in ``log m`` (a factor of e^1.4 = 4)
#: is reported as unobservable.
MAX_LOG_WIDTH = 1.4
#: Two criteria disagree when their estimates are further apart than the sum of their
#: interval half-widths times this.
DISAGREE = 1.0
#: Heading residual below which an object counts as obeying heading for its scale.
HEADING_OBEYS = 0.05
#: Non-planarity below which a path counts as planar for its scale.
PLANAR_FOR_SCALE = 0.02


@dataclass(frozen=True, slots=True)
class Interval:
    """A criterion's estimate of ``log m`` (normalised) with its 90 % bootstrap interval.

    ``flat`` is the share of replicates whose minimum fell on the edge of the local grid.
    """

    log_m: float
    lo: float
    hi: float
    flat: float
    blocks: int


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
    safe = np.where(p > 0, p, 1.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02))
    r = np.clip(det / (2.0 * safe ** 3), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    e2 = q + 2.0 * p * np.cos(phi)
    e0 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e1 = 3.0 * q - e0 - e2
    return np.asarray(np.stack([e0, e1, e2], axis=-1), dtype=np.float64)


_UPPER = (np.array([0, 0, 0, 1, 1, 2]), np.array([0, 1, 2, 1, 2, 2]))


def _symmetric(six: F64) -> F64:
    """Symmetric 3x3 matrices ``(..., 3, 3)`` from their upper triangles ``(..., 6)``."""
    out = np.empty((*six.shape[:-1], 3, 3))
    iu, ju = _UPPER
    out[..., iu, ju] = six
    out[..., ju, iu] = six
    return out


def _local_grid(log_m: float) -> F64:
    lo = max(log_m - LOCAL_HALF_WIDTH, LOG_M_RANGE[0])
    hi = min(log_m + LOCAL_HALF_WIDTH, LOG_M_RANGE[1])
    return np.arange(lo, hi + 0.5 * LOCAL_STEP, LOCAL_STEP)


def _argmin_refined(curves: F64, grid: F64) -> tuple[F64, F64]:
    """Per row of ``curves`` ``(B, G)``: the minimiser on ``grid`` refined by a parabola
    through its neighbours, and whether it lies on the grid's edge."""
    v = np.where(np.isfinite(curves), curves, np.inf)
    i = np.argmin(v, axis=1)
    edge = (i == 0) | (i == grid.size - 1)
    j = np.clip(i, 1, grid.size - 2)
    rows = np.arange(v.shape[0])
    y0, y1, y2 = v[rows, j - 1], v[rows, j], v[rows, j + 1]
    den = y0 - 2.0 * y1 + y2
    with np.errstate(invalid="ignore", divide="ignore"):
        shift = np.where((den > 0) & np.isfinite(den), 0.5 * (y0 - y2) / den, 0.0)
    x = grid[j] + np.clip(shift, -1.0, 1.0) * (grid[1] - grid[0])
    x = np.where(edge, grid[i], x)
    return np.asarray(x, dtype=np.float64), np.asarray(edge, dtype=np.float64)


def _interval(curves: F64, grid: F64, blocks: int, inflate: float) -> Interval:
    """Row 0 of ``curves`` is the curve on every frame (the estimate), the other rows the
    bootstrap replicates (its spread). A minimum on the edge of the local grid means the
    curve falls on beyond it: that side of the interval is unbounded."""
    x, edge = _argmin_refined(curves, grid)
    est = float(x[0])
    side = np.where(x <= grid[0], -np.inf, np.where(x >= grid[-1], np.inf, 0.0))
    boot = np.where(edge[1:] > 0, side[1:], x[1:] - np.median(x[1:][edge[1:] == 0])
                    if np.any(edge[1:] == 0) else 0.0)
    # no interpolation between order statistics: some may be infinite
    q_lo = float(np.quantile(boot, QUANTILES[0], method="lower")) if boot.size else 0.0
    q_hi = float(np.quantile(boot, QUANTILES[1], method="higher")) if boot.size else 0.0
    lo = est + inflate * float(q_lo) if np.isfinite(q_lo) else -np.inf
    hi = est + inflate * float(q_hi) if np.isfinite(q_hi) else np.inf
    if edge[0]:
        lo, hi = (-np.inf, hi) if side[0] < 0 else (lo, np.inf)
    return Interval(log_m=est, lo=lo, hi=hi, flat=float(edge[1:].mean()), blocks=blocks)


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


def heading_interval(fam: PairFamily, log_m: float, rng: np.random.Generator,
                     *, replicates: int = REPLICATES) -> Interval | None:
    """The bootstrap interval of heading's minimiser around ``log_m`` (normalised)."""
    idx = _frames(fam.vel_ok)
    block = _block_frames(fam, idx)
    blocks = idx.size // block
    if idx.size < 10:
        return None
    rot = fam.r_o[idx]
    a_body = (rot.transpose(0, 2, 1) @ fam.a[idx][:, :, None])[:, :, 0]
    b_body = (rot.transpose(0, 2, 1) @ fam.b[idx][:, :, None])[:, :, 0]
    grid = _local_grid(log_m)
    m = np.exp(grid)[:, None, None]
    w = a_body[None] - m * b_body[None]  # (G, n, 3)
    speed = np.sqrt((w * w).sum(axis=2))  # (G, n)
    inv = 1.0 / np.maximum(speed, 1e-300)
    iu, ju = _UPPER
    outer = w[:, :, iu] * w[:, :, ju] * inv[:, :, None]  # (G, n, 6): the scatter's terms
    wts = _weights(idx.size, block, replicates, rng)
    g, n = speed.shape
    six = (wts @ outer.transpose(1, 0, 2).reshape(n, g * 6)).reshape(-1, g, 6)
    tot = np.maximum(wts @ speed.T, 1e-300)  # (B + 1, G)
    s = _symmetric(six / tot[:, :, None])
    curves = 1.0 - sym3_eigvalsh(s)[..., -1]
    if DEBIAS:
        # what pose noise alone adds to the residual at each m (noise_residual): it grows
        # with m, so left in it pulls the minimum towards small m
        var_a, var_b = velocity_noise(fam)
        var = var_a + np.exp(2.0 * grid) * var_b
        curves = curves - 2.0 * var[None, :] * (wts @ inv.T) / tot
    return _interval(curves, grid, blocks, INFLATE["heading"])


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
        var = float(np.mean(jitter_var(fam.t))) + np.exp(2.0 * grid) * float(
            np.mean(jitter_var(fam.u)))
        s = s - var[None, :, None, None] * np.eye(3)
    ev = sym3_eigvalsh(s)
    curves = ev[..., 0] / np.maximum(ev[..., 1], 1e-300)
    return _interval(curves, grid, idx.size // block, INFLATE["planarity"])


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
    return _interval(curves, grid, idx.size // block, INFLATE["independence"])


def _attach(p: PairScore, iv: Interval | None, to_raw: float, *,
            shift: float = 0.0) -> None:
    """Put ``iv`` (plus a systematic ``shift`` of the estimate, whose start is kept in the
    interval) into ``p.scale``."""
    if iv is None:
        return
    est = iv.log_m + shift
    lo = min(iv.lo + shift, iv.lo, est - MIN_HALF_WIDTH)
    hi = max(iv.hi + shift, iv.hi, est + MIN_HALF_WIDTH)
    p.scale = ScaleEvidence(scale_m=float(np.exp(est) * to_raw),
                            m_interval=(float(np.exp(lo) * to_raw), float(np.exp(hi) * to_raw)),
                            flat=iv.flat, blocks=iv.blocks)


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
    # a pair's cost): heading where the object obeys it, planarity where the path is planar
    # at a dip, independence only when neither gives a usable estimate
    hd = scores.get("heading")
    if _heading_counts(hd):
        assert hd is not None
        assert hd.m is not None
        base = (hd.detail.m_no_lever_arm if isinstance(hd.detail, HeadingDetail)
                else None) or hd.m
        lm = float(np.log(base / fam.to_raw))
        # the lever arm moves the estimate (a systematic correction, kept with its start)
        shift = float(np.log(hd.m / base)) if LEVER_SHIFT else 0.0
        _attach(hd, heading_interval(fam, lm, rng), fam.to_raw, shift=shift)
    pl = scores.get("planarity")
    if _planarity_counts(pl):
        assert pl is not None
        assert pl.m is not None
        _attach(pl, planarity_interval(fam, float(np.log(pl.m / fam.to_raw)), rng),
                fam.to_raw)
    strong = [e for e in (_estimate("heading", hd) if _heading_counts(hd) else None,
                          _estimate("planarity", pl) if _planarity_counts(pl) else None)
              if e is not None and _usable(e)]
    ind = scores.get("independence")
    if not strong and _independence_counts(ind):
        assert ind is not None
        assert ind.m is not None
        _attach(ind, independence_interval(fam, float(np.log(ind.m / fam.to_raw)), rng),
                fam.to_raw)


def _heading_counts(p: PairScore | None) -> bool:
    return (p is not None and p.m is not None and bool(np.isfinite(p.value))
            and p.value < HEADING_OBEYS)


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
                     blocks=int(ev.blocks))


def _usable(e: _Estimate) -> bool:
    return e.width <= MAX_LOG_WIDTH and e.blocks >= MIN_BLOCKS


def _unobservable(reason: str, interval: tuple[float, float] | None = None) -> ScaleChoice:
    return ScaleChoice(m=None, source=f"unobservable ({reason})", interval=interval,
                       reason=reason)


def choose_scale(per_criterion: dict[str, PairScore]) -> ScaleChoice:
    """An object's relative scale under one hypothesis, with its 90 % interval, from what
    every criterion that can fix it says (see the module docstring).

    The criteria that may fix ``m``: heading where the object obeys it (residual below
    :data:`HEADING_OBEYS`), planarity where the path is planar (below
    :data:`PLANAR_FOR_SCALE`) at a real dip, and, only when neither does, independence at
    a real dip. Each needs an interval narrower than :data:`MAX_LOG_WIDTH` from at least
    :data:`MIN_BLOCKS` blocks of frames. Agreeing estimates are averaged in ``log m`` with
    inverse-variance weights; estimates that disagree make the scale unobservable.
    Unobservable reasons: ``too few frames``, ``no turn``, ``straight co-driving``,
    ``criteria disagree``, ``flat minimum``.
    """
    hd = per_criterion.get("heading")
    pl = per_criterion.get("planarity")
    ind = per_criterion.get("independence")
    strong: list[_Estimate] = []
    weak: list[_Estimate] = []
    seen: list[_Estimate] = []
    for name, p, counts, into in (("heading", hd, _heading_counts, strong),
                                  ("planarity", pl, _planarity_counts, strong),
                                  ("independence", ind, _independence_counts, weak)):
        e = _estimate(name, p) if counts(p) else None
        if e is not None:
            seen.append(e)
            into.append(e)
    usable = [e for e in strong if _usable(e)]
    if not usable:
        usable = [e for e in weak if _usable(e)]
    if not usable:
        return _unobservable(_why_not(hd, seen))
    usable.sort(key=lambda e: e.width)
    best = usable[0]
    agree = [best]
    for e in usable[1:]:
        gap = abs(e.log_m - best.log_m)
        if gap <= DISAGREE * 0.5 * (e.width + best.width):
            agree.append(e)
        elif e.width <= 2.0 * best.width:
            lo = min(x.lo for x in usable)
            hi = max(x.hi for x in usable)
            return _unobservable("criteria disagree", (float(np.exp(lo)), float(np.exp(hi))))
    w = np.array([1.0 / max(0.5 * e.width, 1e-3) ** 2 for e in agree])
    centre = float(np.sum(w * [e.log_m for e in agree]) / w.sum())
    shrink = float(np.sqrt(1.0 / w.sum())) / max(0.5 * best.width, 1e-3)
    lo = min(centre - (best.log_m - best.lo) * shrink, centre - MIN_HALF_WIDTH)
    hi = max(centre + (best.hi - best.log_m) * shrink, centre + MIN_HALF_WIDTH)
    return ScaleChoice(m=float(np.exp(centre)), source=" + ".join(e.name for e in agree),
                       interval=(float(np.exp(lo)), float(np.exp(hi))))


def _why_not(hd: PairScore | None, seen: list[_Estimate]) -> str:
    if seen and all(e.blocks < MIN_BLOCKS for e in seen):
        return "too few frames"
    if hd is None or not np.isfinite(hd.value):
        return "too few frames"
    d = hd.detail
    turn = float(d.turn_deg) if isinstance(d, HeadingDetail) else 0.0
    if turn < MIN_TURN_DEG:
        if (float(d.camera_turn_deg) if isinstance(d, HeadingCamera) else 0.0) < MIN_TURN_DEG:
            return "straight co-driving"
        return "no turn"
    return "flat minimum"
