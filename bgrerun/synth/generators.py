"""Scene generators: camera paths, bodies, and whole scenes with ground truth.

Everything is seeded through an ``np.random.Generator`` passed in. Units are metres and
seconds in the world; each segment's reconstruction then gets its own random similarity
(:func:`bgrerun.synth.scene.reconstruct`).

Camera paths: ``hand-held`` (a walking person), ``orbit`` (around the scene), ``follow``
(keeps an object in view, so its motion depends on the object's), ``vehicle`` (mounted on a
car driving on the ground), ``static`` (tripod).

Bodies: ``car`` (ground plane, heading, turns), ``person`` (ground plane, heading, slight
bobbing), ``stairs`` (a person on a tilted plane, rotating about the vertical),
``ball`` (thrown and bouncing, spinning, no heading), ``drone`` (free 3-D path, yaws
independently of its direction of travel, no heading).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from bgrerun.synth.scene import (
    F64,
    I64,
    NOISE_TIERS,
    BodyMotion,
    CameraMotion,
    NoiseModel,
    Scene,
    reconstruct,
)

Z_UP = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------
# small helpers


def _smooth_noise(rng: np.random.Generator, n: int, dims: int, sigma_frames: float) -> F64:
    """Zero-mean, unit-std smooth random signal ``(n, dims)``."""
    pad = int(4 * sigma_frames) + 1
    raw = rng.normal(size=(n + 2 * pad, dims))
    out = gaussian_filter1d(raw, sigma_frames, axis=0, mode="wrap")[pad:-pad]
    out = out - out.mean(axis=0)
    std = out.std(axis=0)
    return np.asarray(out / np.where(std > 0, std, 1.0), dtype=np.float64)


def look_at(position: F64, target: F64, up: F64 = Z_UP) -> F64:
    """Camera orientations (camera -> world, optical axis +z, x right, y down) ``(N, 4)``.

    Parameters
    ----------
    position, target:
        ``(N, 3)`` camera centres and the points they look at.
    """
    z = target - position
    z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)
    x = np.cross(z, up)
    bad = np.linalg.norm(x, axis=1) < 1e-6
    x[bad] = np.cross(z[bad], np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    mats = np.stack([x, y, z], axis=2)  # columns are the camera axes in the world
    return np.asarray(Rotation.from_matrix(mats).as_quat(), dtype=np.float64)


def yaw_quat(yaw: F64) -> F64:
    """Rotations about the world z axis ``(N, 4)``."""
    rot = Rotation.from_euler("z", np.asarray(yaw)[:, None])
    return np.asarray(rot.as_quat(), dtype=np.float64)


def box_points(rng: np.random.Generator, size: tuple[float, float, float], count: int) -> F64:
    """Points on the surface of a box centred on its frame, ``(count, 3)``."""
    sx, sy, sz = size
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    face = rng.choice(6, size=count, p=areas / areas.sum())
    pts = rng.uniform(-0.5, 0.5, size=(count, 3)) * np.array(size)
    axis = face // 2
    sign = np.where(face % 2 == 0, -0.5, 0.5)
    pts[np.arange(count), axis] = sign * np.array(size)[axis]
    return np.asarray(pts, dtype=np.float64)


def sphere_points(rng: np.random.Generator, radius: float, count: int) -> F64:
    """Points on a sphere, ``(count, 3)``."""
    v = rng.normal(size=(count, 3))
    return np.asarray(radius * v / np.linalg.norm(v, axis=1, keepdims=True), dtype=np.float64)


def background_points(rng: np.random.Generator, count: int, extent: float = 25.0) -> F64:
    """A static scene: ground points and a few building facades, ``(count, 3)``."""
    n_ground = count // 2
    ground = np.column_stack(
        [rng.uniform(-extent, extent, n_ground), rng.uniform(-extent, extent, n_ground),
         rng.normal(0.0, 0.02, n_ground)]
    )
    n_wall = count - n_ground
    side = rng.integers(0, 4, n_wall)
    along = rng.uniform(-extent, extent, n_wall)
    height = rng.uniform(0.0, 8.0, n_wall)
    offset = extent * 1.1
    x = np.where(side == 0, offset, np.where(side == 1, -offset, along))
    y = np.where(side == 2, offset, np.where(side == 3, -offset, along))
    walls = np.column_stack([x, y, height])
    return np.vstack([ground, walls])


# --------------------------------------------------------------------------------------
# body trajectories


def _ground_walk(
    rng: np.random.Generator,
    t: F64,
    *,
    speed: float,
    turn_rate: float,
    start: F64,
    heading0: float,
    turns: int,
) -> tuple[F64, F64]:
    """A heading-compliant path on the ground: positions ``(N, 3)`` and yaw ``(N,)``.

    The yaw rate is piecewise smooth with ``turns`` turning episodes of up to ``turn_rate``
    rad/s; the speed varies smoothly by +-20 %.
    """
    n = t.shape[0]
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    rate = np.zeros(n)
    for _ in range(turns):
        centre = rng.uniform(0.1, 0.9) * n
        width = rng.uniform(0.05, 0.2) * n
        rate += rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0) * turn_rate * np.exp(
            -0.5 * ((np.arange(n) - centre) / width) ** 2
        )
    yaw = heading0 + np.cumsum(rate * dt)
    v = speed * (1.0 + 0.2 * _smooth_noise(rng, n, 1, n / 8)[:, 0])
    v = np.clip(v, 0.2 * speed, None)
    step = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(n)]) * (v * dt)[:, None]
    pos = start + np.cumsum(step, axis=0)
    return pos, yaw


def car_body(rng: np.random.Generator, t: F64, *, name: str, near: F64, points: int) -> BodyMotion:
    """A car driving on the ground plane and turning: obeys heading, planar."""
    speed = rng.uniform(3.0, 10.0)
    pos, yaw = _ground_walk(
        rng, t, speed=speed, turn_rate=rng.uniform(0.3, 0.7), start=near + np.array([0, 0, 0.75]),
        heading0=rng.uniform(-np.pi, np.pi), turns=int(rng.integers(1, 3)),
    )
    # the heading constraint holds for the rear axle; put the body origin there, the
    # centroid 1.3 m ahead (what SfM sees is the whole body)
    pts = box_points(rng, (4.5, 1.8, 1.5), points) + np.array([1.3, 0.0, 0.0])
    return BodyMotion(name=name, kind="car", quat_xyzw=yaw_quat(yaw), position=pos,
                      points_body=pts, visible=np.ones(t.shape[0], bool), heading=True,
                      planar=True)


def person_body(rng: np.random.Generator, t: F64, *, name: str, near: F64,
                points: int) -> BodyMotion:
    """A person walking on the ground with a small vertical bob: heading, near planar."""
    speed = rng.uniform(0.9, 1.7)
    pos, yaw = _ground_walk(
        rng, t, speed=speed, turn_rate=rng.uniform(0.4, 0.9), start=near + np.array([0, 0, 0.9]),
        heading0=rng.uniform(-np.pi, np.pi), turns=int(rng.integers(1, 4)),
    )
    pos[:, 2] += 0.03 * np.sin(2 * np.pi * 1.8 * t + rng.uniform(0, 2 * np.pi))
    pts = box_points(rng, (0.35, 0.5, 1.75), points)
    return BodyMotion(name=name, kind="person", quat_xyzw=yaw_quat(yaw), position=pos,
                      points_body=pts, visible=np.ones(t.shape[0], bool), heading=True,
                      planar=True)


def stairs_body(rng: np.random.Generator, t: F64, *, name: str, near: F64,
                points: int) -> BodyMotion:
    """A person walking on a staircase: a tilted plane (20-40 degrees), rotating about the
    vertical (so the background, seen from them, is not planar), heading along the path."""
    n = t.shape[0]
    slope = np.deg2rad(rng.uniform(20.0, 40.0))
    azimuth = rng.uniform(-np.pi, np.pi)
    # in-plane walk (2-D), then tilt the plane
    speed = rng.uniform(0.5, 0.9)
    flat, yaw = _ground_walk(
        rng, t, speed=speed, turn_rate=rng.uniform(0.3, 0.6), start=np.zeros(3),
        heading0=rng.uniform(-np.pi, np.pi), turns=int(rng.integers(1, 3)),
    )
    tilt = Rotation.from_euler("zy", [azimuth, -slope])
    pos = tilt.apply(flat) + near + np.array([0, 0, 0.9])
    pos[:, 2] += 0.02 * np.sin(2 * np.pi * 1.5 * t)
    # walking direction in the world, and the person stays upright: yaw about world z only
    d = np.gradient(pos, axis=0)
    body_yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    del yaw
    pts = box_points(rng, (0.35, 0.5, 1.75), points)
    return BodyMotion(name=name, kind="stairs", quat_xyzw=yaw_quat(body_yaw), position=pos,
                      points_body=pts, visible=np.ones(n, bool), heading=False, planar=True)


def ball_body(rng: np.random.Generator, t: F64, *, name: str, near: F64,
              points: int) -> BodyMotion:
    """A ball thrown about and bouncing, spinning at a random rate: no heading, not planar."""
    n = t.shape[0]
    # a smooth 3-D wander with bounces in z
    horiz = np.cumsum(_smooth_noise(rng, n, 2, n / 10), axis=0)
    horiz *= rng.uniform(2.0, 5.0) / max(np.ptp(horiz), 1e-9)
    period = rng.uniform(0.8, 1.6)
    phase = (t / period + rng.uniform()) % 1.0
    height = 0.2 + rng.uniform(1.0, 2.5) * 4 * phase * (1 - phase)
    pos = near + np.column_stack([horiz, height])
    spin_axis = rng.normal(size=3)
    spin_axis /= np.linalg.norm(spin_axis)
    wobble = 0.3 * _smooth_noise(rng, n, 3, n / 6)
    rotvec = (spin_axis * rng.uniform(2.0, 6.0))[None, :] * t[:, None] + wobble
    quat = Rotation.from_rotvec(rotvec).as_quat()
    pts = sphere_points(rng, rng.uniform(0.12, 0.35), points)
    return BodyMotion(name=name, kind="ball", quat_xyzw=quat, position=pos, points_body=pts,
                      visible=np.ones(n, bool), heading=False, planar=False)


def drone_body(rng: np.random.Generator, t: F64, *, name: str, near: F64,
               points: int) -> BodyMotion:
    """A drone on a free 3-D path, yawing independently of where it flies: no heading."""
    n = t.shape[0]
    path = _smooth_noise(rng, n, 3, n / 7) * np.array([4.0, 4.0, 1.5])
    pos = near + np.array([0.0, 0.0, 3.0]) + path
    yaw = np.cumsum(_smooth_noise(rng, n, 1, n / 10)[:, 0]) * (2.0 / n) * rng.uniform(2, 6)
    tilt = 0.1 * _smooth_noise(rng, n, 2, n / 20)
    quat = Rotation.from_euler("zyx", np.column_stack([yaw, tilt])).as_quat()
    pts = box_points(rng, (0.5, 0.5, 0.15), points)
    return BodyMotion(name=name, kind="drone", quat_xyzw=quat, position=pos, points_body=pts,
                      visible=np.ones(n, bool), heading=False, planar=False)


@dataclass(frozen=True, slots=True)
class Road:
    """A road centreline sampled every ``step`` metres of arc length.

    Attributes
    ----------
    s:
        ``(K,)`` arc length.
    xy:
        ``(K, 2)`` centreline positions.
    yaw:
        ``(K,)`` direction of the road.
    """

    s: F64
    xy: F64
    yaw: F64

    def at(self, s: F64, offset: float | F64 = 0.0) -> tuple[F64, F64]:
        """Positions ``(N, 3)`` (on the ground) and yaw ``(N,)`` at arc lengths ``s``, shifted
        ``offset`` metres (one, or one per position) to the left of the centreline."""
        s = np.clip(s, self.s[0], self.s[-1])
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        yaw = np.interp(s, self.s, self.yaw)
        left = np.column_stack([-np.sin(yaw), np.cos(yaw)])
        xy = np.column_stack([x, y]) + np.reshape(offset, (-1, 1)) * left
        return np.column_stack([xy, np.zeros(s.shape[0])]), yaw


def make_road(rng: np.random.Generator, length: float, *, step: float = 0.5) -> Road:
    """A road of ``length`` metres: straight stretches, intersections where it turns by 90
    degrees on a 10-20 m radius, and gentle curves."""
    s = np.arange(0.0, length + step, step)
    curvature = np.zeros_like(s)
    pos = rng.uniform(20.0, 60.0)
    while pos < length - 30.0:
        if rng.random() < 0.6:
            radius = rng.uniform(10.0, 20.0)
            angle = np.pi / 2
        else:
            radius = rng.uniform(40.0, 120.0)
            angle = rng.uniform(0.2, 0.6)
        arc = radius * angle
        sel = (s >= pos) & (s < pos + arc)
        curvature[sel] = rng.choice([-1.0, 1.0]) / radius
        pos += arc + rng.uniform(30.0, 90.0)
    yaw = rng.uniform(-np.pi, np.pi) + np.concatenate([[0.0], np.cumsum(curvature[1:] * step)])
    xy = np.cumsum(np.column_stack([np.cos(yaw), np.sin(yaw)]) * step, axis=0)
    xy -= xy[0]
    return Road(s=s, xy=xy, yaw=yaw)


def _arc_motion(rng: np.random.Generator, t: F64, *, speed: float, start: float,
                stops: bool) -> F64:
    """Arc length over time for a road user: smooth speed changes, maybe a stop."""
    n = t.shape[0]
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    v = speed * (1.0 + 0.25 * _smooth_noise(rng, n, 1, n / 6)[:, 0])
    if stops and rng.random() < 0.4:
        centre = rng.uniform(0.2, 0.8) * n
        width = rng.uniform(0.05, 0.12) * n
        v *= 1.0 - 0.95 * np.exp(-0.5 * ((np.arange(n) - centre) / width) ** 2)
    v = np.clip(v, 0.0, None)
    return np.asarray(start + np.cumsum(v * dt), dtype=np.float64)


def road_vehicle(rng: np.random.Generator, t: F64, road: Road, *, name: str, start: float,
                 speed: float, lane: float, oncoming: bool, points: int) -> BodyMotion:
    """A car following the road in a lane (``oncoming``: the other way), turning where the
    road turns, so it turns together with the ego vehicle at the same intersections."""
    arc = _arc_motion(rng, t, speed=speed, start=start, stops=True)
    if oncoming:
        arc = 2 * start - arc
    pos, yaw = road.at(arc, offset=lane)
    if oncoming:
        yaw = yaw + np.pi
    pos[:, 2] = 0.75
    pts = box_points(rng, (4.5, 1.8, 1.5), points) + np.array([1.3, 0.0, 0.0])
    return BodyMotion(name=name, kind="car", quat_xyzw=yaw_quat(np.unwrap(yaw)), position=pos,
                      points_body=pts, visible=np.ones(t.shape[0], bool), heading=True,
                      planar=True)


def road_pedestrian(rng: np.random.Generator, t: F64, road: Road, *, name: str, start: float,
                    points: int) -> BodyMotion:
    """A pedestrian on the pavement beside the road, maybe crossing it once."""
    n = t.shape[0]
    arc = _arc_motion(rng, t, speed=rng.uniform(0.9, 1.6), start=start, stops=False)
    side = rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 8.0)
    offset = np.full(n, side)
    if rng.random() < 0.4:
        # cross the road: the walking direction turns by 90 degrees
        c = int(rng.uniform(0.3, 0.7) * n)
        cross = np.clip((np.arange(n) - c) / (2 * abs(side) / 1.3 * (n / (t[-1] - t[0]))), 0, 1)
        offset = side * (1.0 - 2.0 * cross)
        arc = np.where(np.arange(n) > c, arc[c], arc)
    pos, _ = road.at(arc, offset)
    pos[:, 2] = 0.9 + 0.03 * np.sin(2 * np.pi * 1.8 * t)
    d = np.gradient(pos[:, :2], axis=0)
    moving = np.linalg.norm(d, axis=1) > 1e-6
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    if not moving.all():
        idx = np.flatnonzero(moving)
        yaw = np.interp(np.arange(n), idx, yaw[idx]) if idx.size else np.zeros(n)
    yaw = gaussian_filter1d(yaw, 2.0)
    pts = box_points(rng, (0.35, 0.5, 1.75), points)
    return BodyMotion(name=name, kind="person", quat_xyzw=yaw_quat(yaw), position=pos,
                      points_body=pts, visible=np.ones(n, bool), heading=True, planar=True)


def road_camera(rng: np.random.Generator, t: F64, road: Road, *, start: float,
                speed: float) -> CameraMotion:
    """A forward-looking camera on a car following the road (right lane)."""
    arc = _arc_motion(rng, t, speed=speed, start=start, stops=True)
    pos, yaw = road.at(arc, offset=-1.75)
    # the camera sits behind the windscreen, 1.5 m ahead of the rear axle (which is what
    # follows the road), so it slips sideways in turns
    ahead = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(yaw.shape[0])])
    pos = pos + 1.5 * ahead
    pos[:, 2] = 1.6
    fwd = np.column_stack([np.cos(yaw), np.sin(yaw), np.full(yaw.shape[0], -0.05)])
    quat = look_at(pos, pos + fwd)
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="vehicle")


def road_scene(rng: np.random.Generator, t: F64, *, counts: list[int]
               ) -> tuple[CameraMotion, list[BodyMotion], F64]:
    """An ego vehicle on a road with other road users that follow the same road: they drive
    straight and turn together, the hard case for every criterion but heading. Returns the
    camera, the moving bodies and the road-side background points."""
    duration = float(t[-1] - t[0])
    ego_speed = rng.uniform(4.0, 11.0)
    road = make_road(rng, 80.0 + 2.2 * ego_speed * duration)
    start = 40.0
    camera = road_camera(rng, t, road, start=start, speed=ego_speed)
    bodies: list[BodyMotion] = []
    for i, count in enumerate(counts):
        if i < len(counts) - 1:
            oncoming = bool(rng.random() < 0.3)
            lead = rng.uniform(8.0, 40.0) * rng.choice([1.0, 1.0, -0.5])
            spd = ego_speed * rng.uniform(0.7, 1.3)
            lane = rng.choice([-1.75, 1.75]) if not oncoming else 1.75
            s0 = start + lead + (ego_speed * duration * 0.6 if oncoming else 0.0)
            bodies.append(road_vehicle(rng, t, road, name=f"car{i + 1}", start=s0, speed=spd,
                                       lane=float(lane), oncoming=oncoming, points=count))
        else:
            s0 = start + rng.uniform(10.0, 0.8 * ego_speed * duration + 20.0)
            bodies.append(road_pedestrian(rng, t, road, name="person", start=s0, points=count))
    # buildings and ground along the road
    k = max(200, int(3 * max(counts)))
    sample = rng.uniform(road.s[0], road.s[-1], k)
    side = rng.choice([-1.0, 1.0], k) * rng.uniform(9.0, 20.0, k)
    pts, _ = road.at(sample, side)
    pts[:, 2] = np.where(rng.random(k) < 0.5, rng.uniform(0.0, 10.0, k), rng.normal(0, 0.02, k))
    return camera, bodies, pts


BODY_MAKERS: dict[str, Callable[..., BodyMotion]] = {
    "car": car_body,
    "person": person_body,
    "stairs": stairs_body,
    "ball": ball_body,
    "drone": drone_body,
}


# --------------------------------------------------------------------------------------
# cameras


def handheld_camera(rng: np.random.Generator, t: F64, *, target: Callable[[], F64]) -> CameraMotion:
    """A person walking slowly with a camera, looking around the action with jitter."""
    n = t.shape[0]
    start = rng.normal(0.0, 2.0, 3) * np.array([1, 1, 0]) + np.array([0, -10.0, 1.6])
    wander = np.cumsum(_smooth_noise(rng, n, 2, n / 12), axis=0)
    wander *= rng.uniform(3.0, 8.0) / max(np.ptp(wander), 1e-9)
    bob = 0.02 * np.sin(2 * np.pi * 1.8 * t)[:, None] * np.array([0, 0, 1.0])
    shake = 0.01 * _smooth_noise(rng, n, 3, 2.0)
    pos = start + np.column_stack([wander, np.zeros(n)]) + bob + shake
    look = target() + 1.0 * _smooth_noise(rng, n, 3, n / 15)
    quat = look_at(pos, look)
    jitter = Rotation.from_rotvec(np.deg2rad(0.5) * _smooth_noise(rng, n, 3, 3.0))
    quat = (jitter * Rotation.from_quat(quat)).as_quat()
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="hand-held")


def orbit_camera(rng: np.random.Generator, t: F64, *, centre: F64) -> CameraMotion:
    """A camera orbiting the scene centre at a few metres' height."""
    radius = rng.uniform(8.0, 15.0)
    rate = rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.4)
    ang = rng.uniform(0, 2 * np.pi) + rate * (t - t[0])
    height = rng.uniform(1.5, 4.0) + 0.3 * np.sin(0.5 * t)
    pos = centre + np.column_stack([radius * np.cos(ang), radius * np.sin(ang), height])
    quat = look_at(pos, np.broadcast_to(centre, pos.shape).copy())
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="orbit")


def follow_camera(rng: np.random.Generator, t: F64, *, leader: BodyMotion) -> CameraMotion:
    """A camera following an object (lagging behind and above), keeping it in view."""
    lag = int(rng.integers(5, 20))
    lead = np.vstack([np.repeat(leader.position[:1], lag, axis=0), leader.position[:-lag]])
    offset = np.array([0.0, 0.0, rng.uniform(1.5, 3.0)])
    side = rng.normal(0.0, 3.0, 2)
    pos = lead + offset + np.array([side[0], side[1], 0.0])
    pos = pos + 0.5 * _smooth_noise(rng, t.shape[0], 3, t.shape[0] / 10)
    quat = look_at(pos, leader.position)
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="follow")


def vehicle_camera(rng: np.random.Generator, t: F64) -> CameraMotion:
    """A forward-looking camera on a car driving on the ground plane."""
    pos, yaw = _ground_walk(
        rng, t, speed=rng.uniform(4.0, 10.0), turn_rate=rng.uniform(0.2, 0.5),
        start=np.array([0.0, -15.0, 1.6]), heading0=np.pi / 2 + rng.normal(0, 0.2), turns=1,
    )
    fwd = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)])
    quat = look_at(pos, pos + fwd + np.array([0.0, 0.0, -0.05]))
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="vehicle")


def static_camera(rng: np.random.Generator, t: F64, *, centre: F64) -> CameraMotion:
    """A camera on a tripod looking at the scene centre."""
    n = t.shape[0]
    p = centre + np.array([rng.uniform(-3, 3), -12.0, 2.0])
    pos = np.repeat(p[None, :], n, axis=0)
    quat = look_at(pos, np.broadcast_to(centre, pos.shape).copy())
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="static")


def _stamps(t: F64) -> I64:
    return np.asarray(np.round(t * 1e9), dtype=np.int64)


# --------------------------------------------------------------------------------------
# scenes


@dataclass(frozen=True, slots=True)
class Recipe:
    """A scene recipe: a camera kind and the kinds of the moving bodies."""

    name: str
    camera: str
    bodies: tuple[str, ...]
    description: str


RECIPES: dict[str, Recipe] = {
    "street": Recipe("street", "hand-held", ("car", "person"),
                     "hand-held camera, a car turning and a person walking"),
    "stairs": Recipe("stairs", "hand-held", ("stairs", "person"),
                     "hand-held camera, a person on stairs and a person on the ground"),
    "demo": Recipe("demo", "hand-held", ("car", "stairs"),
                   "hand-held camera, a car turning and a person on stairs"),
    "playground": Recipe("playground", "orbit", ("ball", "person", "drone"),
                         "orbiting camera, a bouncing ball, a person and a drone"),
    "follow": Recipe("follow", "follow", ("car", "person"),
                     "camera following a car, and a person walking"),
    "driving": Recipe("driving", "vehicle", ("car", "car", "person"),
                      "camera on a car, two other cars and a pedestrian"),
    "road": Recipe("road", "road", ("car", "car", "person"),
                   "camera on a car on a road, two cars on the same road (turning together) "
                   "and a pedestrian"),
    "tripod": Recipe("tripod", "static", ("car", "person"),
                     "static camera on a tripod, a car and a person"),
    "aerial": Recipe("aerial", "hand-held", ("drone", "ball"),
                     "hand-held camera, a drone and a thrown ball (no heading objects)"),
}

#: How often each recipe appears in :func:`random_scene` (relative weights).
RECIPE_WEIGHTS: dict[str, float] = {
    "street": 3.0, "stairs": 2.0, "demo": 2.0, "playground": 2.0, "follow": 1.0,
    "driving": 1.0, "road": 2.0, "tripod": 0.5, "aerial": 1.0,
}


def make_scene(
    recipe: str | Recipe,
    *,
    rng: np.random.Generator,
    noise: NoiseModel | str = "realistic",
    frames: int | None = None,
    rate_hz: float = 15.0,
    partial: bool = True,
    split_background: bool = False,
    points_scale: float = 1.0,
    largest_is_background: bool | None = None,
) -> Scene:
    """Build one scene from a recipe.

    Parameters
    ----------
    recipe:
        A name of :data:`RECIPES` or a :class:`Recipe`.
    rng:
        Seeded generator.
    noise:
        A :class:`NoiseModel` or a tier name of :data:`NOISE_TIERS`.
    frames:
        Number of camera frames (default: 150 to 450, random).
    rate_hz:
        Frame rate.
    partial:
        Let objects enter late or leave early (each tracked over 60 to 100 % of the frames).
    split_background:
        Split the static scene into two segments (over-segmentation), both background.
    points_scale:
        Multiplies every point count.
    largest_is_background:
        Force whether the background has the most points (default: a fair coin).
    """
    rec = RECIPES[recipe] if isinstance(recipe, str) else recipe
    nm = NOISE_TIERS[noise] if isinstance(noise, str) else noise
    n = int(frames if frames is not None else rng.integers(150, 451))
    t = np.arange(n) / rate_hz + float(rng.uniform(0, 1000))
    centre = np.array([0.0, 0.0, 0.0])
    if largest_is_background is None:
        largest_is_background = bool(rng.random() < 0.5)
    counts_obj = [int(rng.integers(150, 2500) * points_scale) for _ in rec.bodies]
    top = max(counts_obj)
    if largest_is_background:
        bg_count = int(top * rng.uniform(1.1, 3.0))
    else:
        bg_count = int(max(60, top * rng.uniform(0.2, 0.95)))
    bodies: list[BodyMotion] = []
    road_points: F64 | None = None
    if rec.camera == "road":
        camera, bodies, road_points = road_scene(rng, t, counts=counts_obj)
    else:
        used: dict[str, int] = {}
        for kind, count in zip(rec.bodies, counts_obj, strict=True):
            used[kind] = used.get(kind, 0) + 1
            name = kind if rec.bodies.count(kind) == 1 else f"{kind}{used[kind]}"
            near = np.array([rng.uniform(-6, 6), rng.uniform(-4, 8), 0.0])
            bodies.append(BODY_MAKERS[kind](rng, t, name=name, near=near, points=count))
    if partial:
        bodies = [_partial(rng, b) for b in bodies]
    if rec.camera == "hand-held":
        def target() -> F64:
            return np.mean([b.position for b in bodies], axis=0)  # type: ignore[no-any-return]
        camera = handheld_camera(rng, t, target=target)
    elif rec.camera == "orbit":
        camera = orbit_camera(rng, t, centre=centre)
    elif rec.camera == "follow":
        camera = follow_camera(rng, t, leader=bodies[0])
    elif rec.camera == "vehicle":
        camera = vehicle_camera(rng, t)
        # put the other road users ahead of the ego vehicle
        bodies = [_recentre(b, camera.position.mean(axis=0), rng) for b in bodies]
    elif rec.camera == "static":
        camera = static_camera(rng, t, centre=centre)
    elif rec.camera != "road":  # pragma: no cover - recipes are fixed (the road brings its own)
        msg = f"unknown camera kind {rec.camera!r}"
        raise ValueError(msg)
    identity = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (n, 1))
    zeros = np.zeros((n, 3))
    if road_points is not None:
        total = road_points.shape[0]
        pick = rng.choice(total, size=bg_count, replace=bg_count > total)
        bg_pts = road_points[pick]
    else:
        bg_pts = background_points(rng, bg_count)
    co_moving: tuple[tuple[str, ...], ...] = ()
    if split_background:
        half = bg_pts[:, 0] > np.median(bg_pts[:, 0])
        statics = [
            BodyMotion("background", "background", identity, zeros, bg_pts[~half],
                       np.ones(n, bool)),
            BodyMotion("background_b", "background", identity, zeros, bg_pts[half],
                       np.ones(n, bool)),
        ]
        co_moving = (("background", "background_b"),)
    else:
        statics = [BodyMotion("background", "background", identity, zeros, bg_pts,
                              np.ones(n, bool))]
    order = list(rng.permutation(len(statics) + len(bodies)))
    everything = statics + bodies
    shuffled = [everything[i] for i in order]
    desc = rec.description + (" (background split in two)" if split_background else "")
    return reconstruct(
        camera, shuffled, background="background", rng=rng, noise=nm, co_moving=co_moving,
        description=desc, source=f"synthetic:{rec.name}",
    )


def _partial(rng: np.random.Generator, body: BodyMotion) -> BodyMotion:
    n = body.visible.shape[0]
    span = int(n * rng.uniform(0.6, 1.0))
    start = int(rng.integers(0, n - span + 1))
    vis = np.zeros(n, bool)
    vis[start:start + span] = True
    return BodyMotion(body.name, body.kind, body.quat_xyzw, body.position, body.points_body,
                      vis, body.heading, body.planar)


def _recentre(body: BodyMotion, centre: F64, rng: np.random.Generator) -> BodyMotion:
    shift = centre - body.position.mean(axis=0) + np.array([rng.normal(0, 6), rng.normal(0, 6), 0])
    shift[2] = 0.0
    return BodyMotion(body.name, body.kind, body.quat_xyzw, body.position + shift,
                      body.points_body, body.visible, body.heading, body.planar)


def random_scene(
    seed: int,
    *,
    noise: NoiseModel | str = "realistic",
    recipes: dict[str, float] | None = None,
    split_probability: float = 0.1,
) -> Scene:
    """A random scene for a seed: recipe drawn by :data:`RECIPE_WEIGHTS`, maybe a split
    background. Deterministic for ``(seed, noise, recipes)``."""
    rng = np.random.default_rng(seed)
    weights = recipes or RECIPE_WEIGHTS
    names = sorted(weights)
    p = np.array([weights[k] for k in names], dtype=float)
    name = names[int(rng.choice(len(names), p=p / p.sum()))]
    split = bool(rng.random() < split_probability)
    return make_scene(name, rng=rng, noise=noise, split_background=split)
