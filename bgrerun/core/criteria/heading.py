"""Criterion 2: the heading constraint (paper 3.2, non-accidentalness), asymmetric.

Cars, people and bikes move along their own frontal axis: the velocity in the body frame
keeps one direction, ``R_o(q) R_o(p)^T v(p) ∥ v(q)`` (paper Eq. 7). With
``v(m) = a - m b`` (``a``, ``b`` the smoothed derivatives of ``t`` and ``u``) and the body
frame velocity ``w(m) = R_o^T v(m) = A - m B``, two frames ``p, q`` give ``l w(p) = w(q)``:
linear in ``(l, l m, m)``, a 3x3 system. A sample is kept when ``m > 0``, ``l > 0``, the
system is well conditioned, the implied ``l m`` agrees with ``l`` times ``m``, and the body
turned by at least a few degrees between ``p`` and ``q``.

RANSAC-style random sampling over hundreds of frame pairs fills a histogram in ``log m``;
peak mass and spread describe it (paper Figs. 4, 5). The score is the heading residual
``1 - lambda_max`` of the speed-weighted scatter of unit body-frame velocities, refined
from the histogram peak (or the grid minimum when no pair turned enough).

The asymmetry is the point: an object obeying heading seen from the background complies;
the background seen from the object does not, once the object turns (paper Fig. 3).

Beside it, ``camera``: the heading residual of the camera itself in ``h``'s frame (no scale
needed; with a lever arm, as a vehicle's camera is not on its rear axle). A camera on a
vehicle obeys heading in the true background's frame only.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from bgrerun.core.criteria.base import (
    F64,
    CriterionResult,
    Curve,
    Feature,
    Histogram,
    JsonValue,
    PairContext,
    PairScore,
    margin_of,
    own_scores,
)
from bgrerun.core.family import (
    LOG_M_RANGE,
    OMEGA_LAG,
    PairFamily,
    camera_jitter,
    noise_gain,
    path_jitter,
    prefix_part,
    quat_to_matrix,
    rotation_log,
)
from bgrerun.core.numerics import UPPER3, minimize_bounded, row_norms, row_squares, symmetric3

NAME = "heading"
FLOOR = 0.005
#: Minimum rotation of the body between the two frames of a sample, degrees.
MIN_PAIR_ANGLE_DEG = 7.0
#: The body must turn at least this much over the common frames for heading to tell.
MIN_TURN_DEG = 15.0
#: A segment obeys heading when its residual is below this (simulated: at most 0.03 for cars
#: and people under the true background with 1.2 % pose noise; balls and drones rarely go
#: below it under any hypothesis).
COMPLIES = 0.03
#: Bodies rotating faster than this (RMS, degrees per second) have no heading.
MAX_SPIN_DEG_S = 90.0
#: Frames used for the residual curve over the grid (the refinement uses all).
CURVE_FRAMES = 500
#: Frames used at all (uniform subsample of longer pairs).
MAX_FRAMES = 1200
#: Frames used for the lever arm and the camera's own heading.
AUX_FRAMES = 600
BIN_WIDTH = 0.05
PEAK_HALF_WIDTH = 0.1
#: Fit the heading point's offset from the centroid along the heading, bounded by the
#: body's extent (see :func:`lever_arm_fit`); :mod:`bgrerun.core.scale` profiles it.
LEVER_ARM = True
#: The camera obeys heading in a hypothesis' frame when its own residual there is below
#: this (the combiner's scene context, :mod:`bgrerun.core.verdict`).
HEADING_CAMERA = 0.006
#: The camera's own heading decides between hypotheses (its feature counts as informative)
#: when it obeys heading clearly (below this) in some hypothesis' frame and not in another's.
#: Below it lie the true background's residuals on Argoverse 2 (0.0003-0.0013, the straight
#: drives 0.004) and the frames of cars driving parallel with the camera; above it, the
#: frames of objects moving across or turning apart (0.004-0.03).
CAMERA_DECISIVE = 0.003


@dataclass(frozen=True, slots=True)
class HeadingCamera:
    """The camera's own heading in the hypothesis' frame over one pair's frames (all the
    quick evidence-over-time scoring computes).

    Attributes
    ----------
    camera_residual:
        The camera's heading residual beyond pose noise, with a lever arm.
    camera_turn_deg:
        How far the camera turns in the hypothesis' frame (:func:`turn_span`).
    camera_forward:
        ``|cos|`` between its travel and its optical axis (:func:`_forward`).
    spinning:
        Whether the object spins too fast to have a heading (:data:`MAX_SPIN_DEG_S`).
    """

    camera_residual: float
    camera_turn_deg: float
    camera_forward: float
    spinning: bool

    def to_json(self) -> dict[str, JsonValue]:
        """The pair's JSON keys."""
        return {"camera_residual": self.camera_residual,
                "camera_turn_deg": self.camera_turn_deg,
                "camera_forward": self.camera_forward, "spinning": self.spinning}


@dataclass(frozen=True, slots=True)
class HeadingDetail(HeadingCamera):
    """One fully scored pair's numbers beside its score.

    Attributes
    ----------
    residual:
        The heading residual beyond noise (the score).
    peak_mass, spread:
        The two-frame candidates' peak: the share within :data:`PEAK_HALF_WIDTH` of the
        mode, and the robust spread near it (``log m``).
    peak_m:
        The mode (recording units), ``None`` without candidates.
    samples:
        Candidates kept.
    turn_deg:
        How far the object turns over the frames.
    spin_deg_s:
        RMS rate of the object's rotation in the hypothesis' frame.
    lever_arm:
        Length of the fitted lever arm along the heading, within the body
        (:func:`lever_arm_fit`; the hypothesis' normalised units; 0 when not used).
    m_no_lever_arm:
        The residual's own minimiser (recording units), before the lever arm (where
        :mod:`bgrerun.core.scale` starts heading's scale and interval).
    """

    residual: float
    peak_mass: float
    spread: float
    peak_m: float | None
    samples: int
    turn_deg: float
    spin_deg_s: float
    lever_arm: float
    m_no_lever_arm: float

    def to_json(self) -> dict[str, JsonValue]:
        """The pair's JSON keys."""
        return {"residual": self.residual, "peak_mass": self.peak_mass,
                "spread": self.spread, "peak_m": self.peak_m, "samples": self.samples,
                "turn_deg": self.turn_deg, "spin_deg_s": self.spin_deg_s,
                "spinning": self.spinning, "camera_residual": self.camera_residual,
                "camera_turn_deg": self.camera_turn_deg,
                "camera_forward": self.camera_forward, "lever_arm": self.lever_arm,
                "m_no_lever_arm": self.m_no_lever_arm}


#: How the camera obeys heading in a frame: below :data:`CAMERA_DECISIVE` (``clearly``),
#: below :data:`HEADING_CAMERA` (``obeys``), or not (``no``).
Obeys = Literal["clearly", "obeys", "no"]


@dataclass(frozen=True, slots=True)
class CameraHeading:
    """The camera's own heading in one hypothesis' frame (means over its pairs)."""

    residual: float
    turn_deg: float
    forward: float

    @property
    def obeys(self) -> Obeys:
        """Whether it obeys heading there, and how clearly."""
        if self.residual < CAMERA_DECISIVE:
            return "clearly"
        return "obeys" if self.residual < HEADING_CAMERA else "no"


@dataclass(frozen=True, slots=True)
class HeadingExtra:
    """Per hypothesis: ``min`` (the best segment's residual), ``camera`` (the camera's own
    heading residual, mean over the pairs), ``camera_forward`` (mean), ``camera_turn``
    (degrees the camera turns in the hypothesis' frame, the most over its pairs)."""

    min: dict[str, float]
    camera: dict[str, float]
    camera_forward: dict[str, float]
    camera_turn: dict[str, float]

    def to_json(self) -> dict[str, dict[str, float]]:
        """The criterion's JSON ``extra``."""
        return {"min": self.min, "camera": self.camera, "camera_forward": self.camera_forward,
                "camera_turn": self.camera_turn}

    def camera_in(self, h: str) -> CameraHeading | None:
        """The camera's own heading in ``h``'s frame, ``None`` when not finite there."""
        res = self.camera.get(h)
        if res is None or not np.isfinite(res):
            return None
        return CameraHeading(residual=float(res),
                             turn_deg=float(self.camera_turn.get(h, float("nan"))),
                             forward=float(self.camera_forward.get(h, float("nan"))))


def extra_of(res: CriterionResult | None) -> HeadingExtra | None:
    """The heading result's extras (``None`` for another criterion's, or no result)."""
    return res.extra if res is not None and isinstance(res.extra, HeadingExtra) else None


def camera_residuals(res: CriterionResult | None) -> dict[str, float]:
    """The camera's own heading residual per hypothesis (finite ones) from the heading
    criterion's result."""
    ex = extra_of(res)
    if ex is None:
        return {}
    return {h: float(v) for h, v in ex.camera.items() if np.isfinite(v)}


def residual(a_body: F64, b_body: F64, log_m: F64) -> F64:
    """``1 - lambda_max`` of the speed-weighted scatter of unit ``A - m B``, per ``log m``.

    With ``w = A - m B`` the scatter is ``sum_n w w^T / |w| / sum_n |w|``.
    """
    m = np.exp(log_m)
    if m.shape[0] == 1:
        # one scale (the refinement's calls): the scatter as one 3 x n by n x 3 product
        w1 = a_body - m[0] * b_body
        sp = np.sqrt(np.einsum("ij,ij->i", w1, w1))
        s1 = (w1 / np.maximum(sp, 1e-300)[:, None]).T @ w1
        s1 /= max(float(sp.sum()), 1e-300)
        return np.asarray([1.0 - np.linalg.eigvalsh(s1)[-1]], dtype=np.float64)
    # axis-major (3, G, n): the six distinct entries of every scatter as dot products of
    # contiguous rows (a batched 3 x n by n x 3 product is slower)
    at, bt = np.ascontiguousarray(a_body.T), np.ascontiguousarray(b_body.T)
    w = at[:, None, :] - m[None, :, None] * bt[:, None, :]
    speed = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])  # (G, n)
    inv = 1.0 / np.maximum(speed, 1e-300)
    s = np.empty((m.shape[0], 3, 3))
    for i in range(3):
        wi = w[i] * inv
        for j in range(i, 3):
            s[:, i, j] = s[:, j, i] = np.einsum("gn,gn->g", wi, w[j])
    s /= np.maximum(speed.sum(axis=1), 1e-300)[:, None, None]
    lam = np.linalg.eigvalsh(s)[:, -1]
    return np.asarray(1.0 - lam, dtype=np.float64)


def body_rates(rot: F64, stamps_ns: F64, *, lag: int = 2) -> F64:
    """Body-frame angular velocities ``(n, 3)`` (rad/s): central differences over ``lag``."""
    n = rot.shape[0]
    out = np.zeros((n, 3))
    if n <= 2 * lag:
        return out
    rel = rot[:-2 * lag].transpose(0, 2, 1) @ rot[2 * lag:]
    dt = (stamps_ns[2 * lag:] - stamps_ns[:-2 * lag]) * 1e-9
    out[lag:-lag] = rotation_log(rel) / np.maximum(dt, 1e-12)[:, None]
    out[:lag] = out[lag]
    out[-lag:] = out[-lag - 1]
    return out


def body_rates_at(quat: F64, stamps_ns: NDArray[np.int64], rows: NDArray[np.intp], *,
                  lag: int = 2) -> F64:
    """``body_rates(quat_to_matrix(quat), stamps_ns.astype(float))[rows]`` (bit for bit)
    from the rotations next to ``rows`` alone: each row's rate is the central difference of
    the rotations ``lag`` frames either side (the first and last ``lag`` rows repeat their
    neighbour's), so only those are made into matrices."""
    n = quat.shape[0]
    if n <= 2 * lag:
        return np.zeros((rows.shape[0], 3))
    c = np.clip(rows, lag, n - lag - 1)
    lo, hi = c - lag, c + lag
    rel = (quat_to_matrix(np.take(quat, lo, axis=0)).transpose(0, 2, 1)
           @ quat_to_matrix(np.take(quat, hi, axis=0)))
    t = stamps_ns.astype(np.float64)
    dt = (t[hi] - t[lo]) * 1e-9
    return np.asarray(rotation_log(rel) / np.maximum(dt, 1e-12)[:, None], dtype=np.float64)


def _principal(w: F64) -> tuple[F64, F64]:
    """The main direction ``(3,)`` of velocities ``w`` ``(n, 3)`` (the top eigenvector of
    their speed-weighted scatter, as in :func:`residual`), and their speeds ``(n,)``."""
    speed = row_norms(w)
    s = (w / np.maximum(speed, 1e-300)[:, None]).T @ w
    return np.linalg.eigh(s)[1][:, -1], speed


def _skew(w: F64) -> F64:
    z = np.zeros(w.shape[0])
    return np.stack([np.stack([z, -w[:, 2], w[:, 1]], 1),
                     np.stack([w[:, 2], z, -w[:, 0]], 1),
                     np.stack([-w[:, 1], w[:, 0], z], 1)], 1)


#: Quantiles of the body's points projected on its heading that bound where along it the
#: point obeying heading may lie (:func:`lever_bounds`): the point is on the body.
EXTENT_QUANTILES = (0.02, 0.98)
#: Fewest points for a body's extent (fewer: no lever arm).
MIN_BODY_POINTS = 8


def lever_bounds(body_points: F64, f: F64) -> tuple[float, float]:
    """Where along the heading ``f`` (body frame, unit) the point that obeys heading may lie,
    as offsets from the centroid in the segment's own normalised units: the
    :data:`EXTENT_QUANTILES` of the body's points (``body_points``, centroid-relative)
    projected on ``f``, widened to include 0. ``(0, 0)`` without enough points."""
    if body_points.shape[0] < MIN_BODY_POINTS:
        return 0.0, 0.0
    proj = body_points @ f
    lo, hi = np.quantile(proj, EXTENT_QUANTILES)
    return min(float(lo), 0.0), max(float(hi), 0.0)


def lever_arm_fit(a_body: F64, b_body: F64, omega: F64, log_m0: float,
                  body_points: F64, *, iterations: int = 4) -> tuple[float, float, F64]:
    """Heading with a lever arm along the heading, bounded by the body.

    The point that obeys heading (a car's rear axle) is not the centroid but lies on the
    body somewhere along its heading ``f``, ``alpha`` from the centroid in the segment's own
    normalised units (``m alpha`` in the hypothesis'), so its body-frame velocity is
    ``A - m B + m alpha (omega_b x f)``. Only an offset along ``f`` changes the lateral
    velocity of a yawing body (one across it changes the speed, one along the yaw axis
    nothing): the component of that velocity across ``f`` vanishes, linear in
    ``(m, beta = m alpha)``. Alternates ``f`` (the principal direction) and that least
    squares, ``alpha`` clipped to the body's extent (:func:`lever_bounds`; 0 without
    points), ``m`` refitted when clipped.

    Returns ``(log m, alpha, r (3,))``; ``r = m alpha f`` is the lever arm in the
    hypothesis' normalised units.
    """
    m = float(np.exp(log_m0))
    alpha = 0.0
    c = np.zeros_like(a_body)
    f = np.zeros(3)
    for _ in range(iterations):
        w = a_body - m * b_body + m * alpha * c
        f_new, speed = _principal(w)
        if not np.all(np.isfinite(f_new)):
            break
        # forward (alpha > 0 ahead of the centroid)
        f = f_new if float(np.sum(w @ f_new)) >= 0.0 else -f_new
        c = np.cross(omega, f)
        lo, hi = lever_bounds(body_points, f)
        p = np.eye(3) - np.outer(f, f)
        pa, pb, pc = a_body @ p.T, b_body @ p.T, c @ p.T
        weight = np.repeat(1.0 / np.maximum(speed, 1e-9 * max(float(speed.max()), 1e-300)), 3)
        # p (A - m B + beta C) = 0  ->  [p B, -p C] [m, beta] = p A
        design = np.stack([pb.reshape(-1), -pc.reshape(-1)], axis=1) * weight[:, None]
        rhs = pa.reshape(-1) * weight
        sol, *_ = np.linalg.lstsq(design, rhs, rcond=None)
        if not np.all(np.isfinite(sol)) or sol[0] <= 0:
            break
        m_new, a_new = float(sol[0]), float(sol[1] / sol[0])
        if not lo <= a_new <= hi:
            # on the body's edge: m alone with the lever arm held there
            a_new = float(np.clip(a_new, lo, hi))
            col = (pb - a_new * pc).reshape(-1) * weight
            den = float(col @ col)
            if den <= 0:
                break
            m_new = float(col @ rhs) / den
            if m_new <= 0:
                break
        m, alpha = m_new, a_new
    return float(np.log(m)), alpha, np.asarray(m * alpha * f, dtype=np.float64)


def camera_heading(cam_body: F64, omega: F64, *, iterations: int = 3) -> tuple[float, F64]:
    """The camera's own heading residual, with a lever arm.

    A camera on a vehicle sits ahead of (or beside) the point that obeys heading, the rear
    axle, so in its own frame it moves as ``s(i) f + omega(i) x r``. Alternates the
    direction ``f`` and the least squares for ``r`` perpendicular to it (no scale is
    involved); returns the residual of ``cam_body - omega x r`` and ``r``.
    """
    om = _skew(omega)
    r = np.zeros(3)
    zeros = np.zeros_like(cam_body)
    best = float(residual(cam_body, zeros, np.zeros(1))[0])
    best_r = r
    for _ in range(iterations):
        f, speed = _principal(cam_body - om @ r)
        p = np.eye(3) - np.outer(f, f)
        design = (p @ om).reshape(-1, 3)
        rhs = (cam_body @ p.T).reshape(-1)
        weight = np.repeat(1.0 / np.maximum(speed, 1e-9 * max(float(speed.max()), 1e-300)), 3)
        sol, *_ = np.linalg.lstsq(design * weight[:, None], rhs * weight, rcond=None)
        if not np.all(np.isfinite(sol)):
            break
        r = np.asarray(sol, dtype=np.float64)
        val = float(residual(cam_body - om @ r, zeros, np.zeros(1))[0])
        if val < best:
            best, best_r = val, r
    return best, best_r


def noise_residual(w: F64, velocity_var: float) -> float:
    """The heading residual that noise alone gives to velocities ``w`` ``(n, 3)`` whose
    per-axis noise variance is ``velocity_var``: ``2 velocity_var sum(1/|w|) / sum(|w|)``
    (the direction of a slow velocity is the noisier)."""
    speed = row_norms(w)
    speed = speed[speed > 0]
    if speed.size == 0:
        return 0.0
    return float(2.0 * velocity_var * np.sum(1.0 / speed) / np.sum(speed))


#: How well :func:`noise_residual` predicts what noise alone gives (the prediction is off
#: by up to about a quarter: ``tests/scorer/test_criteria.py``), so what is left after
#: subtracting it is never taken as smaller than this fraction of it. A residual that pose
#: noise explains entirely shows no violation but no compliance either: a pedestrian 50 m
#: away, whose reconstruction is noisy, would otherwise see the camera obey heading exactly.
NOISE_RESOLUTION = 0.25


def beyond_noise(raw: float, noise: float) -> float:
    """A heading residual less what noise alone gives, but at least
    :data:`NOISE_RESOLUTION` times that noise."""
    return max(raw - noise, NOISE_RESOLUTION * noise, 0.0)


def velocity_noise(fam: PairFamily) -> tuple[float, float]:
    """Per-axis noise variances of the smoothed velocities ``a`` and ``b`` of ``fam``: the
    jitter of ``t`` and ``u`` (:func:`bgrerun.core.family.path_jitter`) passed through the
    derivative (:func:`bgrerun.core.family.noise_gain`). The velocity ``a - m b``
    has ``var_a + m^2 var_b``."""
    if fam.t.shape[0] < 5:
        return 0.0, 0.0
    # the gain from the period the family's derivative was planned with; the camera's side
    # is the hypothesis' alone: shared by its families
    gain = noise_gain(fam)
    jt, ju = path_jitter(fam)
    return gain * jt, gain * ju


#: Rotations :func:`turn_span` compares (evenly spaced): all pairs of them.
TURN_SPAN_FRAMES = 150


def turn_span(rot: F64) -> float:
    """How far a rotation track ``(n, 3, 3)`` turns: the largest angle (degrees) between any
    two of its rotations (robust to frame-to-frame noise, unlike the summed increments),
    over at most :data:`TURN_SPAN_FRAMES` evenly spaced ones."""
    if rot.shape[0] < 2:
        return 0.0
    n = rot.shape[0]
    rot = rot[np.unique(np.linspace(0, n - 1, min(n, TURN_SPAN_FRAMES)).round().astype(int))]
    flat = rot.reshape(rot.shape[0], 9)
    cos = np.clip((flat @ flat.T - 1.0) / 2.0, -1.0, 1.0)  # tr(R_i^T R_j) = 1 + 2 cos
    return float(np.rad2deg(np.arccos(cos.min())))


def _forward(cam_body: F64) -> float:
    """``|cos|`` of the angle between the camera's main direction of travel (in its own
    frame) and its optical axis ``z``: 1 for a camera looking where it goes (a vehicle's
    front or rear camera), 0 for one moving sideways (an orbit, a dolly)."""
    f, speed = _principal(cam_body)
    return float(abs(f[2])) if np.any(speed > 0) else 0.0


def candidates(
    a_body: F64, b_body: F64, rot: F64, rng: np.random.Generator, *, samples: int
) -> tuple[F64, int]:
    """Two-frame relative-scale candidates ``log m`` (normalised) and how many were tried."""
    n = a_body.shape[0]
    if n < 4:
        return np.zeros(0), 0
    tries = samples * 4
    p = rng.integers(0, n, size=tries)
    q = rng.integers(0, n, size=tries)
    # the angle of R_p^T R_q from its trace alone (what the norm of its logarithm gives)
    tr = np.einsum("nij,nij->n", np.take(rot, p, axis=0), np.take(rot, q, axis=0))
    ang = np.rad2deg(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))
    keep = ang >= MIN_PAIR_ANGLE_DEG
    p, q = p[keep][:samples], q[keep][:samples]
    if p.size == 0:
        return np.zeros(0), 0
    mat = np.stack([a_body[p], -b_body[p], b_body[q]], axis=2)  # (S, 3, 3)
    rhs = a_body[q]
    det = np.linalg.det(mat)
    scale = np.prod(np.linalg.norm(mat, axis=1), axis=1)
    good = np.abs(det) > 1e-6 * np.maximum(scale, 1e-300)
    sol = np.full((mat.shape[0], 3), np.nan)
    if np.any(good):
        sol[good] = np.linalg.solve(mat[good], rhs[good][:, :, None])[:, :, 0]
    l_, lm_, m_ = sol[:, 0], sol[:, 1], sol[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        consistent = np.abs(lm_ - l_ * m_) <= 0.25 * np.abs(l_ * m_)
        ok = good & (m_ > 0) & (l_ > 0) & consistent & np.isfinite(m_)
        out = np.log(m_[ok])
    inside = (out > LOG_M_RANGE[0]) & (out < LOG_M_RANGE[1])
    return np.asarray(out[inside], dtype=np.float64), int(p.size)


def _peak(samples: F64) -> tuple[float, float, float]:
    """Mode, peak mass (fraction within +-PEAK_HALF_WIDTH) and robust spread near the mode."""
    if samples.size == 0:
        return float("nan"), 0.0, float("nan")
    edges = np.arange(LOG_M_RANGE[0], LOG_M_RANGE[1] + BIN_WIDTH, BIN_WIDTH)
    counts, _ = np.histogram(samples, bins=edges)
    kernel = np.array([1.0, 2.0, 3.0, 2.0, 1.0])
    smooth = np.convolve(counts, kernel / kernel.sum(), mode="same")
    i = int(np.argmax(smooth))
    mode = 0.5 * (edges[i] + edges[i + 1])
    near = samples[np.abs(samples - mode) <= PEAK_HALF_WIDTH]
    if near.size:
        mode = float(np.median(near))
    mass = float(np.mean(np.abs(samples - mode) <= PEAK_HALF_WIDTH))
    wide = samples[np.abs(samples - mode) <= 0.5]
    spread = float(1.4826 * np.median(np.abs(wide - mode))) if wide.size else float("nan")
    return mode, mass, spread


def _camera_side(fam: PairFamily, idx: NDArray[np.intp], var_a: float
                 ) -> tuple[float, float, float]:
    """The camera's own heading residual beyond noise, how far it turns and how forward it
    looks, over the frames ``idx`` (the hypothesis' side alone: ``q_h``, ``a``, stamps)."""
    # the camera itself: on a vehicle it obeys heading in the background's frame (no scale)
    cidx = idx[:: max(1, idx.size // AUX_FRAMES)]
    r_h = fam.rot_h(cidx)
    cam_body = (r_h.transpose(0, 2, 1) @ fam.a[cidx][:, :, None])[:, :, 0]
    cam_omega = body_rates(r_h, fam.stamps_ns[cidx].astype(np.float64))
    camera_raw, cam_arm = camera_heading(cam_body, cam_omega)
    camera_residual = beyond_noise(camera_raw, noise_residual(
        cam_body - _skew(cam_omega) @ cam_arm, var_a))
    camera_forward = _forward(cam_body)
    # how far the camera turns in h's frame over these frames: obeying heading while
    # turning is what tells a vehicle's frame (driving straight, anything complies)
    camera_turn = turn_span(r_h)
    return camera_residual, camera_turn, camera_forward


def _velocity_frames(fam: PairFamily) -> NDArray[np.intp]:
    """The frames heading scores ``fam`` on: those with velocities, a uniform subsample of
    at most :data:`MAX_FRAMES` (velocities are smoothed over seconds: it loses nothing)."""
    idx = np.flatnonzero(fam.vel_ok)
    if idx.size > MAX_FRAMES:
        idx = idx[:: int(np.ceil(idx.size / MAX_FRAMES))]
    return idx


def camera_side(fam: PairFamily) -> tuple[float, float, float] | None:
    """What heading sees of the camera alone over ``fam``'s frames, as :func:`score_pair`
    computes it (its own heading residual beyond noise, how far it turns, how forward it
    looks; ``None`` with too few frames), kept in the family's hypothesis-side memo under
    the key :func:`score_pair` reads: a caller may compute it on another family over the
    same hypothesis frames and hand it on (the scorer's evidence over time does)."""
    idx = _velocity_frames(fam)
    if idx.size < 10:
        return None
    var_a = noise_gain(fam) * camera_jitter(fam)
    return fam.shared("heading.camera", lambda: _camera_side(fam, idx, var_a))


def score_pair(fam: PairFamily, grid: F64, rng: np.random.Generator,
               *, samples: int = 400, quick: bool = False) -> PairScore:
    """Heading compliance of ``fam.k`` under hypothesis ``fam.h``.

    ``quick`` (for the evidence over time) skips the two-frame candidates, the refinement
    and the lever arm: the value is the residual curve's minimum on the grid.
    """
    idx = _velocity_frames(fam)
    if idx.size < 10:
        return PairScore(value=float("nan"), informative=False,
                         reasons=("too few frames with velocities",))
    rot = fam.rot_o(idx)
    a_body = (rot.transpose(0, 2, 1) @ fam.a[idx][:, :, None])[:, :, 0]
    b_body = (rot.transpose(0, 2, 1) @ fam.b[idx][:, :, None])[:, :, 0]
    ref = rot[idx.size // 2]
    turn = float(np.rad2deg(row_norms(rotation_log(ref.T @ rot)).max()))
    # What pose noise alone gives: a slow camera's direction is noisier, which would
    # favour frames in which it moves fast (another car's) over the true one.
    var_a, var_b = velocity_noise(fam)
    camera_residual, camera_turn, camera_forward = fam.shared(
        "heading.camera", lambda: _camera_side(fam, idx, var_a))
    stride = max(1, idx.size // CURVE_FRAMES)
    curve = residual(a_body[::stride], b_body[::stride], grid)
    # RMS rate of the object's rotation in h's frame, degrees per second
    ok_w = fam.omega_o[fam.omega_ok]
    spin = float(np.rad2deg(np.sqrt(np.mean(np.sum(ok_w * ok_w, axis=1))))) if ok_w.size else 0.0
    if quick:
        i = int(np.argmin(curve))
        m_q = float(np.exp(grid[i]))
        quick_val = beyond_noise(float(curve[i]), noise_residual(
            a_body - m_q * b_body, var_a + m_q * m_q * var_b))
        return PairScore(value=quick_val, m=m_q * fam.to_raw,
                         informative=turn >= MIN_TURN_DEG and spin <= MAX_SPIN_DEG_S,
                         detail=HeadingCamera(camera_residual=camera_residual,
                                              camera_turn_deg=camera_turn,
                                              camera_forward=camera_forward,
                                              spinning=spin > MAX_SPIN_DEG_S))
    cand, attempts = candidates(a_body, b_body, rot, rng, samples=samples)
    mode, mass, spread = _peak(cand)

    def f(lm: float) -> float:
        return float(residual(a_body, b_body, np.array([lm]))[0])

    if np.isfinite(mode):
        lo, hi = mode - 0.3, mode + 0.3
    else:
        i = int(np.argmin(curve))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    lm, val = minimize_bounded(f, float(lo), float(hi), xatol=3e-3)
    i = int(np.argmin(curve))
    if curve[i] < val - 0.02:
        # the histogram peak is not where the residual is smallest: trust the residual
        lm2, val2 = float(grid[i]), float(curve[i])
        x2, f2 = minimize_bounded(f, float(grid[max(i - 1, 0)]),
                                  float(grid[min(i + 1, grid.size - 1)]), xatol=1e-4)
        lm, val = (x2, f2) if f2 < val2 else (lm2, val2)
    # the score stays the plain residual (a lever arm would let wrong hypotheses fit
    # too); the pair's m is the lever arm's fit where it lowers the residual (the scale
    # reported per object is bgrerun.core.scale's, which starts from m_no_lever_arm)
    lever = np.zeros(3)
    lm_scale = lm
    if LEVER_ARM and turn >= MIN_TURN_DEG:
        sub = slice(None, None, max(1, idx.size // AUX_FRAMES))
        omega = body_rates(rot[sub], fam.stamps_ns[idx][sub].astype(np.float64))
        lm2, _, arm = lever_arm_fit(a_body[sub], b_body[sub], omega, lm, fam.body_points)
        if LOG_M_RANGE[0] < lm2 < LOG_M_RANGE[1] and abs(lm2 - lm) < 1.0:
            # the heading point's velocity: the centroid's plus omega x r
            a_fix = a_body[sub] + np.cross(omega, arm)
            if (float(residual(a_fix, b_body[sub], np.array([lm2]))[0])
                    < float(residual(a_body[sub], b_body[sub], np.array([lm]))[0])):
                lm_scale, lever = lm2, arm
    reasons: list[str] = []
    informative = True
    if turn < MIN_TURN_DEG:
        reasons.append(f"the object turns by only {turn:.0f} degrees")
        informative = False
    if spin > MAX_SPIN_DEG_S:
        # a spinning body has no frontal axis; seen from it, anything moves along
        # omega x r, which looks like a steady heading
        reasons.append(f"the object spins at {spin:.0f} deg/s: no heading")
        informative = False
    if cand.size < 20:
        reasons.append("fewer than 20 two-frame candidates")
    edges = np.arange(LOG_M_RANGE[0], LOG_M_RANGE[1] + BIN_WIDTH, BIN_WIDTH) + np.log(fam.to_raw)
    counts, _ = np.histogram(cand + np.log(fam.to_raw), bins=edges)
    # what pose noise alone gives at that scale (slow relative motion is noisier)
    m_n = float(np.exp(lm))
    val = beyond_noise(val, noise_residual(a_body - m_n * b_body, var_a + m_n * m_n * var_b))
    return PairScore(
        value=val,
        m=float(np.exp(lm_scale) * fam.to_raw),
        informative=informative,
        reasons=tuple(reasons),
        curve=Curve(log_m=grid, value=curve, to_raw=fam.to_raw),
        histogram=Histogram(edges_log_m=edges, counts=counts.astype(np.float64),
                            samples=int(cand.size), attempts=attempts),
        detail=HeadingDetail(
            residual=val, peak_mass=mass, spread=spread,
            peak_m=float(np.exp(mode) * fam.to_raw) if np.isfinite(mode) else None,
            samples=int(cand.size), turn_deg=turn, spin_deg_s=spin,
            spinning=spin > MAX_SPIN_DEG_S,
            camera_residual=camera_residual,
            camera_turn_deg=camera_turn,
            camera_forward=camera_forward,
            lever_arm=float(np.linalg.norm(lever)),
            m_no_lever_arm=float(np.exp(lm) * fam.to_raw)),
    )


def aggregate(pairs: dict[tuple[str, str], PairScore], hypotheses: list[str]) -> CriterionResult:
    """Per hypothesis: the mean heading residual over its segments (spinning ones left out).

    ``extra``: ``min`` (the best segment's residual), ``camera`` (the camera's own heading
    residual, mean over the pairs), ``camera_forward`` (mean), ``camera_turn`` (degrees the
    camera turns in the hypothesis' frame, :func:`turn_span`, the most over its pairs'
    common frames).
    """
    scores: dict[str, float] = {}
    best_obj: dict[str, float] = {}
    camera: dict[str, float] = {}
    forward: dict[str, float] = {}
    camera_turn: dict[str, float] = {}

    def detail(h: str, key: Callable[[HeadingCamera], float],
               how: Callable[[list[float]], float]) -> float:
        vals = [key(p.detail) for (hh, _), p in pairs.items()
                if hh == h and isinstance(p.detail, HeadingCamera)]
        return float(how(vals)) if vals else float("nan")

    for h in hypotheses:
        camera[h] = detail(h, lambda d: d.camera_residual, np.mean)
        camera_turn[h] = detail(h, lambda d: d.camera_turn_deg, max)
        forward[h] = detail(h, lambda d: d.camera_forward, np.mean)
        # a spinning segment has no heading: its pair says nothing (and a hypothesis under
        # which everything spins gets no heading support at all)
        own = [p.value for (hh, _), p in pairs.items()
               if hh == h and np.isfinite(p.value)
               and not (isinstance(p.detail, HeadingCamera) and p.detail.spinning)]
        scores[h] = float(np.mean(own)) if own else float("nan")
        best_obj[h] = float(np.min(own)) if own else float("nan")
    best, margin = margin_of(scores, floor=FLOOR)
    reasons: list[str] = []
    turning = [p for p in pairs.values() if p.informative]
    if not turning:
        reasons.append("no object turns enough for heading to tell")
    finite = [v for v in best_obj.values() if np.isfinite(v)]
    complies = bool(finite) and min(finite) < COMPLIES
    if turning and not complies:
        reasons.append("no segment obeys heading under any hypothesis (best residual "
                       f"{min(finite) if finite else float('nan'):.3f})")
    informative = best is not None and bool(turning) and complies
    return CriterionResult(
        name=NAME, scores=scores, background=best if informative else None,
        informative=informative, margin=margin, reasons=tuple(reasons), pairs=pairs,
        extra=HeadingExtra(min=best_obj, camera=camera, camera_forward=forward,
                           camera_turn=camera_turn),
    )


def camera_decisive(res: CriterionResult) -> bool:
    """Whether the camera obeys heading in some hypothesis' frame and breaks it in another's
    (see :data:`CAMERA_DECISIVE`)."""
    cams = camera_residuals(res).values()
    return bool(cams) and min(cams) < CAMERA_DECISIVE <= max(cams)


def supported_turn(res: CriterionResult, hypotheses: Sequence[str]) -> dict[str, float]:
    """The degrees the camera turns in each hypothesis' frame where it obeys heading clearly
    there (below :data:`CAMERA_DECISIVE`; 0 elsewhere, and where missing or not finite)."""
    cams = camera_residuals(res)
    ex = extra_of(res)
    turns = ex.camera_turn if ex is not None else {}
    out = {}
    for h in hypotheses:
        v = float(turns.get(h, 0.0))
        out[h] = max(v, 0.0) if np.isfinite(v) and cams.get(h, np.inf) < CAMERA_DECISIVE else 0.0
    return out


#: Frames of a prefix heading's evidence looks at the camera alone on (a uniform subsample
#: of the prefix, :func:`bgrerun.core.family.prefix_part`).
PREFIX_CAMERA_FRAMES = 300


def prefix_camera_key(n: int) -> tuple[str, int]:
    """The hypothesis-side memo key (:meth:`PairFamily.shared`) under which
    :func:`score_prefixes` finds the camera of the prefix of ``n`` frames (a caller that has
    it from elsewhere, the hypothesis' own frames, hands it in there)."""
    return ("evidence.camera", int(n))


def score_prefixes(fam: PairFamily, grid: F64, ns: Sequence[int]) -> list[PairScore]:
    """Heading's quick score (:func:`score_pair` with ``quick``) of the pair's first ``n``
    frames for every ``n`` of ``ns``, from running sums over one subsample.

    The frames are heading's own subsample of the whole pair (:func:`_velocity_frames`), so
    each prefix's frames are those of it before ``n``: per ``log m`` of ``grid`` and frame,
    the speed-weighted scatter's six entries of the unit ``A - m B``, its speed and the
    inverse of its speed are summed cumulatively once, and every prefix's curve, minimum and
    noise residual (:func:`noise_residual`) are read off at its last frame. The noise level
    is the pair's over all its frames (:func:`velocity_noise`: pose noise does not change
    along the recording); the object's spin is the RMS of its angular velocities over the
    prefix, its turn the largest angle from the prefix's middle frame, as in
    :func:`score_pair`. What it sees of the camera alone on a prefix is
    :func:`camera_side` on a uniform subsample of :data:`PREFIX_CAMERA_FRAMES` of the
    prefix's frames, unless the family's hypothesis-side memo holds it already
    (:func:`prefix_camera_key`)."""
    idx = _velocity_frames(fam)
    out: list[PairScore] = []
    few = PairScore(value=float("nan"), informative=False,
                    reasons=("too few frames with velocities",))
    if idx.size < 10:
        return [few for _ in ns]
    rot = fam.rot_o(idx)
    rt = rot.transpose(0, 2, 1)
    a_body = (rt @ fam.a[idx][:, :, None])[:, :, 0]
    b_body = (rt @ fam.b[idx][:, :, None])[:, :, 0]
    var_a, var_b = velocity_noise(fam)
    m = np.exp(grid)
    # (3, G, n): w = A - m B per scale and frame
    w = a_body.T[:, None, :] - m[None, :, None] * b_body.T[:, None, :]
    speed = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])  # (G, n)
    moving = speed > 0
    inv = np.divide(1.0, speed, out=np.zeros_like(speed), where=moving)
    six = np.cumsum(np.stack([w[i] * w[j] * inv for i, j in zip(*UPPER3, strict=True)]),
                    axis=-1)  # (6, G, n)
    speeds = np.cumsum(speed, axis=-1)
    invs = np.cumsum(inv, axis=-1)
    flat = rot.reshape(-1, 9)
    # the object's spin over the prefix, from every valid angular velocity before it
    spin2 = np.cumsum(np.where(fam.omega_ok, row_squares(fam.omega_o), 0.0))
    spins = np.cumsum(fam.omega_ok)
    for n in ns:
        c = int(np.searchsorted(idx, n))  # heading's frames before n
        if c < 10:
            out.append(few)
            continue
        sc = symmetric3(six[:, :, c - 1].T)
        sc /= np.maximum(speeds[:, c - 1], 1e-300)[:, None, None]
        curve = 1.0 - np.linalg.eigvalsh(sc)[:, -1]
        i = int(np.argmin(curve))
        m_q = float(m[i])
        noise = (2.0 * (var_a + m_q * m_q * var_b) * float(invs[i, c - 1])
                 / max(float(speeds[i, c - 1]), 1e-300))
        # the largest angle from the prefix's middle frame (traces of R_ref^T R)
        tr = flat[:c] @ flat[c // 2]
        turn = float(np.rad2deg(np.arccos(np.clip((tr.min() - 1.0) / 2.0, -1.0, 1.0))))
        lag_n = max(n - OMEGA_LAG, 0)
        count = int(spins[lag_n - 1]) if lag_n > 0 and fam.omega_ok.size else 0
        spin = (float(np.rad2deg(np.sqrt(spin2[lag_n - 1] / count))) if count else 0.0)
        camera = _prefix_camera(fam, n)
        cam = camera if camera is not None else (float("nan"),) * 3
        out.append(PairScore(
            value=beyond_noise(float(curve[i]), noise), m=m_q * fam.to_raw,
            informative=turn >= MIN_TURN_DEG and spin <= MAX_SPIN_DEG_S,
            detail=HeadingCamera(camera_residual=cam[0], camera_turn_deg=cam[1],
                                 camera_forward=cam[2], spinning=spin > MAX_SPIN_DEG_S)))
    return out


def _prefix_camera(fam: PairFamily, n: int) -> tuple[float, float, float] | None:
    """:func:`camera_side` on a uniform subsample of :data:`PREFIX_CAMERA_FRAMES` of the
    first ``n`` frames, unless the hypothesis-side memo holds it (:func:`prefix_camera_key`)."""
    key = prefix_camera_key(n)

    def make() -> tuple[float, float, float] | None:
        return camera_side(prefix_part(fam, n, PREFIX_CAMERA_FRAMES))

    return fam.shared(key, make)


def _extra(get: Callable[[HeadingExtra], dict[str, float]]
           ) -> Callable[[CriterionResult, Sequence[str]], Mapping[str, float]]:
    def values(res: CriterionResult, hypotheses: Sequence[str]) -> Mapping[str, float]:
        ex = extra_of(res)
        return get(ex) if ex is not None else {}
    return values


class Heading:
    """The heading criterion (:class:`bgrerun.core.criteria.base.Criterion`)."""

    name = NAME
    section = "paper 3.2"
    description = "body-frame velocity direction"
    needs_scale = True
    scale = True
    features = (
        Feature("scores", FLOOR, own_scores),
        Feature("min", 0.002, _extra(lambda ex: ex.min)),
        # the camera's own heading decides only where it obeys heading in one frame and
        # breaks it in another
        Feature("camera", 0.002, _extra(lambda ex: ex.camera), informative=camera_decisive),
        # more is better: turning while obeying heading is what singles out a vehicle's
        # background (driving straight, anything driving straight complies)
        Feature("camera_turn", 10.0, supported_turn, support=True),
    )

    def score(self, fam: PairFamily, ctx: PairContext) -> PairScore:
        """:func:`score_pair` on the scorer's heading grid with the pair's generator."""
        return score_pair(fam, ctx.heading_grid, ctx.rng, samples=ctx.heading_samples,
                          quick=ctx.quick)

    def score_prefixes(self, fam: PairFamily, ns: tuple[int, ...],
                       ctx: PairContext) -> list[PairScore]:
        """:func:`score_prefixes` on the scorer's heading grid."""
        return score_prefixes(fam, ctx.heading_grid, ns)

    def aggregate(self, pairs: dict[tuple[str, str], PairScore],
                  hypotheses: list[str]) -> CriterionResult:
        """:func:`aggregate`."""
        return aggregate(pairs, hypotheses)


CRITERION = Heading()
