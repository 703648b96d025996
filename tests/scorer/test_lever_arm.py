"""Heading's lever arm: the point that obeys heading lies on the body, along its heading.

A car's rear axle obeys heading, its centroid (what structure from motion reconstructs)
sits ahead of it, so the centroid's velocity has a lateral part ``alpha * yaw rate`` that a
fit of ``m`` alone absorbs into a biased ``m``. These tests generate such a car (its rear
axle 1.3 m behind the centroid, a vehicle's camera slower than it) and check the joint fit
of ``(m, alpha)`` and what the interval does with it.
"""

from __future__ import annotations

import numpy as np
import pytest

from bgrerun.core import scale
from bgrerun.core.criteria import heading
from bgrerun.core.criteria.heading import lever_arm_fit, lever_bounds, residual
from bgrerun.core.family import LOG_M_RANGE, OMEGA_LAG, PairFamily, angular_velocity, derivative
from bgrerun.synth.generators import box_points

#: The car: 4.5 m long, rear axle 1.3 m behind the centroid; 20 m to the hypothesis' unit.
METRES = 1.0 / 20.0
LENGTH, AXLE = 4.5, 1.3
M_TRUE = 2.0


def _rz(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((yaw.size, 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def _car(seed: int, *, yaw_amp: float, noise: float, n: int = 400, camera_speed: float = 0.2,
         axle: float = AXLE) -> tuple[PairFamily, float]:
    """A family (hypothesis: the true background) for a weaving car whose rear axle obeys
    heading, and the true lever arm ``alpha`` (segment units, negative: behind)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 10.0
    stamps = (t * 1e9).astype(np.int64)
    yaw = (yaw_amp * np.sin(2 * np.pi * t / 15.0)
           + 0.3 * yaw_amp * np.sin(2 * np.pi * t / 7.0 + rng.uniform(0, 6)))
    rate = np.gradient(yaw, t)
    speed = 7.0 * METRES * (1 + 0.2 * np.sin(0.4 * t))
    d = axle * METRES
    # the centroid's velocity in the body frame: the axle's along x, plus omega x (d x)
    w_c = np.column_stack([speed, d * rate, np.zeros(n)])
    r_o = _rz(yaw)
    v_c = (r_o @ w_c[:, :, None])[:, :, 0]
    cyaw = 0.6 * np.sin(2 * np.pi * t / 25.0 + rng.uniform(0, 6))
    v_cam = camera_speed * np.column_stack([np.cos(cyaw), np.sin(cyaw), np.zeros(n)])
    # x(m) = t - m u is the centroid's path: b = (a - v_c) / m
    pos_t = np.cumsum(v_cam, axis=0) * 0.1 + np.array([0.0, 0.0, 0.1])
    pos_u = np.cumsum((v_cam - v_c) / M_TRUE, axis=0) * 0.1 + np.array([0.5, 0.3, 0.0])
    pos_t = pos_t + rng.normal(0.0, noise, pos_t.shape)
    pos_u = pos_u + rng.normal(0.0, noise / M_TRUE, pos_u.shape)
    vel, ok = derivative(np.concatenate([pos_t, pos_u], axis=1), stamps)
    r_h = np.tile(np.eye(3), (n, 1, 1))
    omega_h, omega_ok = angular_velocity(r_h, stamps, OMEGA_LAG)
    omega_o, _ = angular_velocity(r_o, stamps, OMEGA_LAG)
    # the body's points around its centroid, in the segment's own units (hypothesis / m)
    pts = box_points(rng, (LENGTH, 1.8, 1.5), 400) * METRES
    pts = (pts - pts.mean(axis=0)) / M_TRUE
    # the family keeps quaternions: yaw about z, and the camera's identity
    q_o = np.column_stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)])
    q_h = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    fam = PairFamily(h="background", k="car", stamps_ns=stamps, t=pos_t, u=pos_u, q_o=q_o,
                     q_h=q_h, a=vel[:, :3], b=vel[:, 3:], vel_ok=ok, to_raw=1.0,
                     omega_h=omega_h, omega_o=omega_o, omega_ok=omega_ok, body_points=pts)
    return fam, -d / M_TRUE


def _exact(seed: int, *, yaw_amp: float = 1.0, axle: float = AXLE, noise: float = 1e-4
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """The same car's body-frame velocities ``A``, ``B`` and rates without smoothing (what
    the fit itself is given), with white noise; its points (segment units) and ``alpha``."""
    rng = np.random.default_rng(seed)
    n = 400
    t = np.arange(n) / 10.0
    yaw = yaw_amp * np.sin(2 * np.pi * t / 15.0) + 0.3 * np.sin(2 * np.pi * t / 7.0 + 1.0)
    rate = np.gradient(yaw, t)
    speed = 0.35 * (1 + 0.2 * np.sin(0.4 * t))
    cyaw = 0.6 * np.sin(2 * np.pi * t / 25.0 + 2.0)
    c, s = np.cos(yaw), np.sin(yaw)
    v_cam = 0.2 * np.column_stack([np.cos(cyaw), np.sin(cyaw)])
    a = np.column_stack([c * v_cam[:, 0] + s * v_cam[:, 1], -s * v_cam[:, 0] + c * v_cam[:, 1],
                         np.zeros(n)])
    d = axle * METRES
    w_c = np.column_stack([speed, d * rate, np.zeros(n)])
    b = (a - w_c) / M_TRUE
    a = a + rng.normal(0.0, noise, a.shape)
    b = b + rng.normal(0.0, noise / M_TRUE, b.shape)
    omega = np.column_stack([np.zeros(n), np.zeros(n), rate])
    pts = box_points(rng, (LENGTH, 1.8, 1.5), 400) * METRES
    return a, b, omega, (pts - pts.mean(axis=0)) / M_TRUE, -d / M_TRUE


def _centroid_fit(a: np.ndarray, b: np.ndarray) -> float:
    grid = np.linspace(np.log(M_TRUE) - 1.0, np.log(M_TRUE) + 1.0, 2001)
    return float(grid[np.argmin(residual(a, b, grid))])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_fit_recovers_scale_and_lever_arm(seed: int) -> None:
    a, b, omega, pts, alpha_true = _exact(seed)
    lm0 = _centroid_fit(a, b)
    # the centroid's own minimum is biased by the lever arm (what the joint fit removes)
    assert abs(lm0 - np.log(M_TRUE)) > 0.012
    lm, alpha, r = lever_arm_fit(a, b, omega, lm0, pts)
    assert abs(lm - np.log(M_TRUE)) < 0.004
    assert alpha == pytest.approx(alpha_true, rel=0.1)
    # r is the lever arm in the hypothesis' units, along the heading (x), behind
    assert np.linalg.norm(r) == pytest.approx(AXLE * METRES, rel=0.1)
    assert r[0] < -0.99 * np.linalg.norm(r)
    # without the body's extent there is no admissible lever arm: the centroid's bias stays
    lm_none, alpha_none, _ = lever_arm_fit(a, b, omega, lm0, np.zeros((0, 3)))
    assert alpha_none == 0.0
    assert abs(lm_none - np.log(M_TRUE)) > 0.012


def test_lever_arm_is_bounded_by_the_body() -> None:
    """The point that obeys heading lies on the body: a lever arm beyond its extent is
    clipped to the body's end (here the axle is 4 m behind the centroid of a 4.5 m body)."""
    a, b, omega, pts, alpha_true = _exact(3, axle=4.0, noise=0.0)
    lo, hi = lever_bounds(pts, np.array([1.0, 0.0, 0.0]))
    assert lo < 0.0 < hi
    assert lo == pytest.approx(-0.5 * LENGTH * METRES / M_TRUE, rel=0.1)
    assert alpha_true < lo
    _, alpha, _ = lever_arm_fit(a, b, omega, _centroid_fit(a, b), pts)
    assert alpha == pytest.approx(lo, rel=0.01)
    assert lever_bounds(np.zeros((3, 3)), np.array([1.0, 0.0, 0.0])) == (0.0, 0.0)


def _fits(fam: PairFamily, order: int = 2) -> tuple[scale.Interval, scale.Interval, float, float]:
    """Heading's interval at the centroid and the joint fit's, under the filter of
    ``order``; the pair's residual and the scorer's estimate (``log m``)."""
    grid = np.linspace(LOG_M_RANGE[0], LOG_M_RANGE[1], 61)
    hd = heading.score_pair(fam, grid, np.random.default_rng(0))
    assert hd.value < scale.HEADING_OBEYS
    assert isinstance(hd.detail, heading.HeadingDetail)
    lm = float(np.log(hd.detail.m_no_lever_arm))
    centroid = scale.joint_heading_interval(fam, lm, np.random.default_rng(1), misfit=hd.value,
                                            lever=False, order=order)
    joint = scale.joint_heading_interval(fam, lm, np.random.default_rng(1), misfit=hd.value,
                                         order=order)
    assert centroid is not None
    assert joint is not None
    return centroid, joint, float(hd.value), lm


@pytest.mark.parametrize("seed", [0, 1])
def test_a_sharper_filter_removes_the_smoothing_misfit(seed: int) -> None:
    """Through the scorer's velocities (a 2 s order-2 Savitzky-Golay filter) the weaving
    car's velocity is off across its path wherever the yaw rate changes, which biases the
    joint fit; under an order-4 filter the joint fit recovers ``m`` and the lever arm."""
    fam, alpha_true = _car(seed, yaw_amp=1.0, noise=1e-3)
    true = np.log(M_TRUE)
    _, joint2, _, _ = _fits(fam, order=2)
    _, joint4, _, _ = _fits(fam, order=4)
    assert abs(joint2.log_m - true) > 0.03
    assert abs(joint4.log_m - true) < 0.01
    lo, hi = joint4.bounds(scale.SPREAD["heading"])
    assert lo <= true <= hi
    assert joint4.lever == pytest.approx(alpha_true, rel=0.35)
    # the sharper filter's noise is accounted for: its residual is the smaller one
    assert joint4.level < joint2.level


@pytest.mark.parametrize("seed", [0, 4])
def test_interval_covers_the_admissible_lever_arms(seed: int) -> None:
    """The shipped heading interval keeps the centroid's estimate and covers what every
    admissible lever arm allows: the joint fit's estimate and its replicates too."""
    fam, _ = _car(seed, yaw_amp=1.0, noise=1e-3)
    centroid, joint, value, lm = _fits(fam)
    shipped = scale.heading_interval(fam, lm, np.random.default_rng(1), misfit=value)
    assert shipped is not None
    spread = scale.SPREAD["heading"]
    c_lo, c_hi = centroid.bounds(spread)
    s_lo, s_hi = shipped.bounds(spread)
    assert shipped.log_m == centroid.log_m
    assert s_lo <= min(c_lo, joint.log_m - f_q(joint.q_lo))
    assert s_hi >= max(c_hi, joint.log_m + f_q(joint.q_hi))
    assert s_lo <= np.log(M_TRUE) <= s_hi
    assert shipped.lever == joint.lever < 0.0  # behind the centroid


def f_q(q: float) -> float:
    """A bootstrap distance as heading's interval scales it (the misfit term aside)."""
    return scale.SPREAD["heading"][0] * q


def test_the_joint_estimate_when_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    """With :data:`~bgrerun.core.scale.LEVER_ESTIMATE` and the sharper filter, heading's
    estimate is the joint fit's: the rear axle's car gets its scale right."""
    monkeypatch.setattr(scale, "LEVER_ESTIMATE", True)
    monkeypatch.setattr(scale, "SCALE_SG_ORDER", 4)
    fam, _ = _car(0, yaw_amp=1.0, noise=1e-3)
    centroid, joint, value, lm = _fits(fam, order=4)
    got = scale.heading_interval(fam, lm, np.random.default_rng(1), misfit=value)
    assert got is not None
    assert got.log_m == pytest.approx(joint.log_m)
    assert abs(got.log_m - np.log(M_TRUE)) < 0.01 < abs(centroid.log_m - np.log(M_TRUE))
