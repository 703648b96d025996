"""Long recordings: minutes of driving or walking, dozens of short-lived segments.

What the scenes of :mod:`bgrerun.synth.generators` are not: they last tens of seconds and
fix the number of turns per body whatever the duration. Here every motion is specified
per second or per minute, so a 20-minute drive has as many stops and turns per minute as
a 5-minute one:

- the **vehicle** camera drives a road (:func:`~bgrerun.synth.generators.make_road`:
  an intersection or a curve every 30-90 m), stops 0.3-1.2 times a minute for 3-25 s,
  changes lane 0.2-1 times a minute (3.5 m over 3-5 s); the other road users are cars in
  the same direction (following the ego's progress at a lead that wanders between 6 and
  60 m, so they stop and turn with it, as traffic does), oncoming cars (their own speed,
  seen until they pass) and pedestrians on the pavement;
- the **hand-held** camera is a person walking in bouts (walk 10-60 s at 0.8-1.5 m/s,
  stand 3-20 s), turning 1-4 times a minute by 20-120 degrees, looking around; the other
  segments are pedestrians (bouts and turns of their own) and cars on nearby streets
  (a 90 degree turn 0.5-2 times a minute, stops).

Objects appear and leave: each is tracked over one interval whose length is log-uniform
in 3-120 s (an oncoming car no longer than it takes to pass). The static scene is
reconstructed over the whole recording; in a third of the scenes (``split``) the map
restarts, and the background arrives as 2-4 segments that follow each other in time,
each with its own similarity, abutting or overlapping by up to 5 s.

Every segment goes through :func:`~bgrerun.synth.scene.reconstruct` on its own interval
(its own similarity and noise; a background's noise is scaled to the viewing depth of
the scene near the camera, not to its distant centroid, as SLAM noise is).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from bgrerun.synth.generators import (
    Road,
    _stamps,
    background_points,
    box_points,
    look_at,
    make_road,
    yaw_quat,
)
from bgrerun.synth.scene import (
    F64,
    NOISE_TIERS,
    BodyMotion,
    CameraMotion,
    NoiseModel,
    Scene,
    SceneTruth,
    reconstruct,
)
from readers.records import Provenance, Recording, SegmentTrack

#: Shortest and longest object lifetime, seconds (log-uniform in between).
LIFETIME_S = (3.0, 120.0)
#: An object that travels less than this while tracked (a person standing throughout) is
#: part of the static scene in the truth (:attr:`LongScene.static_names`).
STILL_TRAVEL_M = 0.3


@dataclass(frozen=True, slots=True)
class BackgroundSpan:
    """One background segment of the truth and the time it covers (ns, both ends in)."""

    segment: str
    start_ns: int
    end_ns: int


@dataclass(frozen=True, eq=False)
class LongScene:
    """A long scene: the recording, its truth and the background over time."""

    scene: Scene
    spans: tuple[BackgroundSpan, ...]
    camera_kind: str
    duration_s: float
    rate_hz: float
    scales: dict[str, float]
    still_objects: tuple[str, ...] = ()

    def relative_scale(self, background: str, k: str) -> float:
        """The true ``m`` of segment ``k`` under background segment ``background``."""
        return self.scales[background] / self.scales[k]

    @property
    def static_names(self) -> set[str]:
        """Segments of the static scene: the background segments, and objects that did not
        move at all while they were tracked (a person standing, a parked car): those move
        rigidly with the static scene and are rightly taken for it."""
        return {s.segment for s in self.spans} | set(self.still_objects)

    @property
    def recording(self) -> Recording:
        """The recording (as :attr:`Scene.recording`)."""
        return self.scene.recording

    @property
    def truth(self) -> SceneTruth:
        """The truth (``background``: the longest background segment)."""
        return self.scene.truth

    def background_at(self, stamp_ns: int) -> set[str]:
        """The background segments alive at a stamp (two during an overlap)."""
        return {s.segment for s in self.spans if s.start_ns <= stamp_ns <= s.end_ns}


# --------------------------------------------------------------------------------------
# motion in seconds


def _events(rng: np.random.Generator, duration: float, per_minute: float) -> F64:
    """Poisson event times over ``[0, duration]`` at ``per_minute``."""
    count = int(rng.poisson(per_minute * duration / 60.0))
    return np.sort(rng.uniform(0.0, duration, count))


def _bumps(t: F64, centres: F64, widths: F64, heights: F64) -> F64:
    """Sum of smooth steps-in-rate: raised-cosine pulses of unit area times ``heights``."""
    out = np.zeros_like(t)
    for c, w, h in zip(centres, widths, heights, strict=True):
        sel = np.abs(t - c) < w / 2
        out[sel] += h * (1.0 + np.cos(2 * np.pi * (t[sel] - c) / w)) / w
    return out


def _speed_profile(rng: np.random.Generator, t: F64, *, speed: float, stops_per_min: float,
                   stop_s: tuple[float, float], ramp_s: float) -> F64:
    """Speed over time (m/s): smooth +-20 % wander, and stops at a rate per minute."""
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 0.1
    duration = float(t[-1] - t[0]) if t.shape[0] > 1 else 0.0
    wander = gaussian_filter1d(rng.normal(size=t.shape[0]), max(1.0, 8.0 / dt))
    wander /= max(float(np.std(wander)), 1e-9)
    v = speed * (1.0 + 0.2 * np.clip(wander, -2.5, 2.5))
    gate = np.ones_like(t)
    tt = t - t[0]
    for start in _events(rng, duration, stops_per_min):
        hold = rng.uniform(*stop_s)
        down = np.clip((tt - start) / ramp_s, 0.0, 1.0)
        up = np.clip((tt - start - ramp_s - hold) / ramp_s, 0.0, 1.0)
        shape = 0.5 - 0.5 * np.cos(np.pi * down) - (0.5 - 0.5 * np.cos(np.pi * up))
        gate = np.minimum(gate, 1.0 - shape)
    return np.asarray(np.clip(v * gate, 0.0, None), dtype=np.float64)


def _bouts(rng: np.random.Generator, t: F64, *, speed: tuple[float, float],
           walk_s: tuple[float, float], stand_s: tuple[float, float]) -> F64:
    """Walking speed over time: bouts of walking and standing (smooth 1 s transitions)."""
    tt = t - t[0]
    v = np.zeros_like(t)
    now = -rng.uniform(0.0, walk_s[1])
    while now < tt[-1]:
        walk = rng.uniform(*walk_s)
        sel = (tt >= now) & (tt < now + walk)
        v[sel] = rng.uniform(*speed)
        now += walk + rng.uniform(*stand_s)
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 0.1
    return np.asarray(gaussian_filter1d(v, max(1.0, 0.5 / dt)), dtype=np.float64)


def _free_path(rng: np.random.Generator, t: F64, v: F64, *, start: F64, heading0: float,
               turns_per_min: float, turn_deg: tuple[float, float],
               turn_s: tuple[float, float]) -> tuple[F64, F64]:
    """A heading-compliant ground path from a speed profile and turns at a rate per
    minute: positions ``(N, 3)`` (z from ``start``) and yaw ``(N,)``."""
    tt = t - t[0]
    centres = _events(rng, float(tt[-1]) if tt.shape[0] > 1 else 0.0, turns_per_min)
    widths = np.asarray(rng.uniform(*turn_s, centres.shape[0]), dtype=np.float64)
    angles = np.asarray(np.deg2rad(rng.uniform(*turn_deg, centres.shape[0]))
                        * rng.choice([-1.0, 1.0], centres.shape[0]), dtype=np.float64)
    dt = np.diff(tt, prepend=tt[0] - (tt[1] - tt[0] if tt.shape[0] > 1 else 0.1))
    yaw = heading0 + np.cumsum(_bumps(tt, centres, widths, angles) * dt)
    step = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)]) * (v * dt)[:, None]
    pos = start + np.cumsum(step, axis=0)
    return np.asarray(pos, dtype=np.float64), np.asarray(yaw, dtype=np.float64)


def _lane_offset(rng: np.random.Generator, t: F64, *, base: float, per_min: float) -> F64:
    """Lateral offset (m) with lane changes of 3.5 m over 3-5 s at a rate per minute."""
    tt = t - t[0]
    off = np.full_like(t, base)
    side = 0.0
    for c in _events(rng, float(tt[-1]) if tt.shape[0] > 1 else 0.0, per_min):
        w = rng.uniform(3.0, 5.0)
        target = 3.5 if side == 0.0 else 0.0
        ramp = np.clip((tt - c) / w, 0.0, 1.0)
        off += (target - side) * (0.5 - 0.5 * np.cos(np.pi * ramp))
        side = target
    return off


def _yaw_of(pos: F64) -> F64:
    d = np.gradient(pos[:, :2], axis=0)
    speed = np.linalg.norm(d, axis=1)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    moving = speed > 1e-4
    if moving.any() and not moving.all():
        idx = np.flatnonzero(moving)
        yaw = np.interp(np.arange(pos.shape[0]), idx, np.unwrap(yaw[idx]))
    return np.unwrap(yaw)


# --------------------------------------------------------------------------------------
# cameras


def _vehicle_camera(rng: np.random.Generator, t: F64, road: Road) -> tuple[CameraMotion, F64]:
    """The ego camera on the road, and its arc length over time."""
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    v = _speed_profile(rng, t, speed=rng.uniform(6.0, 13.0),
                       stops_per_min=rng.uniform(0.3, 1.2), stop_s=(3.0, 25.0), ramp_s=4.0)
    arc = 30.0 + np.cumsum(v * dt)
    lane = _lane_offset(rng, t, base=-1.75, per_min=rng.uniform(0.2, 1.0))
    pos, yaw = road.at(arc, offset=lane)
    ahead = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(yaw.shape[0])])
    pos = pos + 1.5 * ahead
    pos[:, 2] = 1.6
    yaw = _yaw_of(pos)
    fwd = np.column_stack([np.cos(yaw), np.sin(yaw), np.full(yaw.shape[0], -0.05)])
    quat = look_at(pos, pos + fwd)
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos,
                        kind="vehicle"), arc


def _handheld_camera(rng: np.random.Generator, t: F64) -> CameraMotion:
    """A person walking in bouts with a camera, looking around."""
    n = t.shape[0]
    v = _bouts(rng, t, speed=(0.8, 1.5), walk_s=(10.0, 60.0), stand_s=(3.0, 20.0))
    pos, yaw = _free_path(rng, t, v, start=np.array([0.0, 0.0, 1.6]),
                          heading0=rng.uniform(-np.pi, np.pi),
                          turns_per_min=rng.uniform(1.0, 4.0), turn_deg=(20.0, 120.0),
                          turn_s=(2.0, 6.0))
    dt = float(np.median(np.diff(t)))
    look = gaussian_filter1d(rng.normal(size=n), 3.0 / dt)
    look = 0.6 * look / max(float(np.std(look)), 1e-9)
    pos[:, 2] += 0.02 * np.sin(2 * np.pi * 1.8 * t)
    pos += 0.01 * gaussian_filter1d(rng.normal(size=(n, 3)), 2.0, axis=0)
    gaze = yaw + look
    fwd = np.column_stack([np.cos(gaze), np.sin(gaze), np.full(n, -0.1)])
    quat = look_at(pos, pos + fwd)
    return CameraMotion(stamps_ns=_stamps(t), quat_xyzw=quat, position=pos, kind="hand-held")


# --------------------------------------------------------------------------------------
# objects (motion over their own lifetime only)


def _car_points(rng: np.random.Generator) -> F64:
    pts = box_points(rng, (4.5, 1.8, 1.5), int(rng.integers(150, 1200)))
    return np.asarray(pts + np.array([1.3, 0.0, 0.0]), dtype=np.float64)


def _person_points(rng: np.random.Generator) -> F64:
    return box_points(rng, (0.35, 0.5, 1.75), int(rng.integers(80, 500)))


def _road_user(rng: np.random.Generator, t: F64, sl: slice, *, road: Road, ego_arc: F64,
               kind: str, name: str) -> BodyMotion:
    tt = t[sl]
    n = tt.shape[0]
    dt = np.diff(tt, prepend=tt[0] - (tt[1] - tt[0]))
    if kind == "car":
        lead = rng.uniform(6.0, 60.0) * rng.choice([1.0, 1.0, -0.4])
        drift = gaussian_filter1d(rng.normal(size=n), max(1.0, 6.0 / float(np.median(dt))))
        drift = np.cumsum(drift * dt) * rng.uniform(0.2, 1.0)
        arc = ego_arc[sl] + lead + drift
        lane = _lane_offset(rng, tt, base=float(rng.choice([-1.75, 1.75])),
                            per_min=rng.uniform(0.0, 0.6))
        pos, _ = road.at(arc, offset=lane)
        pos[:, 2] = 0.75
        return BodyMotion(name, "car", yaw_quat(_yaw_of(pos)), pos, _car_points(rng),
                          np.ones(n, bool), heading=True, planar=True)
    if kind == "oncoming":
        v = _speed_profile(rng, tt, speed=rng.uniform(6.0, 14.0), stops_per_min=0.2,
                           stop_s=(2.0, 8.0), ramp_s=3.0)
        arc = ego_arc[sl][0] + rng.uniform(40.0, 90.0) - np.cumsum(v * dt)
        pos, _ = road.at(arc, offset=1.75)
        pos[:, 2] = 0.75
        return BodyMotion(name, "car", yaw_quat(_yaw_of(pos)), pos, _car_points(rng),
                          np.ones(n, bool), heading=True, planar=True)
    # a pedestrian on the pavement, walking in bouts, maybe crossing
    v = _bouts(rng, tt, speed=(0.9, 1.6), walk_s=(5.0, 40.0), stand_s=(2.0, 15.0))
    arc = ego_arc[sl][0] + rng.uniform(5.0, 40.0) + rng.choice([-1.0, 1.0]) * np.cumsum(v * dt)
    side = float(rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 8.0))
    offset = np.full(n, side)
    if rng.random() < 0.3 and n > 4:
        c = int(rng.uniform(0.2, 0.7) * n)
        rate = 1.3 * float(np.median(dt)) / (2 * abs(side))
        cross = np.clip((np.arange(n) - c) * rate, 0.0, 1.0)
        offset = side * (1.0 - 2.0 * cross)
        arc = np.where(np.arange(n) > c, arc[c], arc)
    pos, _ = road.at(arc, offset)
    pos[:, 2] = 0.9 + 0.03 * np.sin(2 * np.pi * 1.8 * tt)
    return BodyMotion(name, "person", yaw_quat(gaussian_filter1d(_yaw_of(pos), 2.0)), pos,
                      _person_points(rng), np.ones(n, bool), heading=True, planar=True)


def _street_user(rng: np.random.Generator, t: F64, sl: slice, *, camera: CameraMotion,
                 kind: str, name: str) -> BodyMotion:
    tt = t[sl]
    n = tt.shape[0]
    here = camera.position[sl][0]
    ang = rng.uniform(-np.pi, np.pi)
    if kind == "car":
        start = here + rng.uniform(12.0, 35.0) * np.array([np.cos(ang), np.sin(ang), 0.0])
        start[2] = 0.75
        v = _speed_profile(rng, tt, speed=rng.uniform(3.0, 10.0),
                           stops_per_min=rng.uniform(0.2, 1.0), stop_s=(2.0, 15.0), ramp_s=2.0)
        pos, yaw = _free_path(rng, tt, v, start=start, heading0=rng.uniform(-np.pi, np.pi),
                              turns_per_min=rng.uniform(0.5, 2.0), turn_deg=(80.0, 100.0),
                              turn_s=(3.0, 6.0))
        return BodyMotion(name, "car", yaw_quat(yaw), pos, _car_points(rng),
                          np.ones(n, bool), heading=True, planar=True)
    start = here + rng.uniform(4.0, 20.0) * np.array([np.cos(ang), np.sin(ang), 0.0])
    start[2] = 0.9
    v = _bouts(rng, tt, speed=(0.9, 1.6), walk_s=(5.0, 40.0), stand_s=(2.0, 15.0))
    pos, yaw = _free_path(rng, tt, v, start=start, heading0=rng.uniform(-np.pi, np.pi),
                          turns_per_min=rng.uniform(1.0, 4.0), turn_deg=(20.0, 120.0),
                          turn_s=(1.5, 4.0))
    pos[:, 2] += 0.03 * np.sin(2 * np.pi * 1.8 * tt + rng.uniform(0, 2 * np.pi))
    return BodyMotion(name, "person", yaw_quat(yaw), pos, _person_points(rng),
                      np.ones(n, bool), heading=True, planar=True)


# --------------------------------------------------------------------------------------
# the scene


def _segment(rng: np.random.Generator, camera: CameraMotion, body: BodyMotion, sl: slice, *,
             noise: NoiseModel, scale: float) -> SegmentTrack:
    """One body's reconstruction over its interval (its own similarity and noise)."""
    cam = CameraMotion(camera.stamps_ns[sl], camera.quat_xyzw[sl], camera.position[sl],
                       camera.kind)
    sc = reconstruct(cam, [body], background=body.name, rng=rng, noise=noise,
                     scale_range=(scale, scale))
    return sc.recording.segments[0]


def _background_noise(noise: NoiseModel, camera: CameraMotion, sl: slice, pts: F64
                      ) -> NoiseModel:
    """The background's noise relative to the nearby scene (15 m), not its far centroid."""
    if pts.shape[0] == 0:
        return noise
    depth = float(np.median(np.linalg.norm(camera.position[sl] - pts.mean(axis=0), axis=1)))
    k = min(1.0, 15.0 / max(depth, 1e-6))
    return replace(noise, position_rel=noise.position_rel * k, points_rel=noise.points_rel * k,
                   outlier_rel=noise.outlier_rel * k)


def _thin(rng: np.random.Generator, seg: SegmentTrack, count: int) -> SegmentTrack:
    """``seg`` with ``count`` of its points (drawn with replacement when it has fewer)."""
    pts = seg.points
    if pts.shape[0] == 0 or count <= 0:
        return seg
    pick = rng.choice(pts.shape[0], size=count, replace=count > pts.shape[0])
    return replace(seg, points=np.ascontiguousarray(pts[pick]))


def long_scene(
    seed: int,
    *,
    noise: NoiseModel | str = "realistic",
    duration_s: float | None = None,
    rate_hz: float | None = None,
    objects: int | None = None,
    camera: str | None = None,
    split: bool | None = None,
    companion: bool = False,
) -> LongScene:
    """A long scene for a seed (deterministic for its arguments).

    Parameters
    ----------
    seed:
        Seed of everything drawn.
    noise:
        A :class:`NoiseModel` or a tier of :data:`NOISE_TIERS`.
    duration_s:
        Length of the recording (default: 5 to 20 minutes, uniform).
    rate_hz:
        Frame rate (default: 10, 15, 20 or 30 Hz).
    objects:
        Moving segments (default: 20 to 200, growing with the duration).
    camera:
        ``vehicle`` or ``hand-held`` (default: a coin with 60 % vehicle).
    split:
        Whether the map restarts (background in 2-4 segments; default: a third of seeds).
    companion:
        Add a person (``companion``) walking beside the camera, 1-1.5 m to its side, over
        the middle 70 % of the recording (through any map restart): the camera stands
        still in its frame throughout. Drawn from a generator of its own, so the rest of
        the scene is the same with or without it.
    """
    rng = np.random.default_rng([seed, 16])
    nm = NOISE_TIERS[noise] if isinstance(noise, str) else noise
    dur = float(duration_s if duration_s is not None else rng.uniform(300.0, 1200.0))
    hz = float(rate_hz if rate_hz is not None else rng.choice([10.0, 15.0, 20.0, 30.0]))
    cam_kind = camera or ("vehicle" if rng.random() < 0.6 else "hand-held")
    do_split = bool(split if split is not None else rng.random() < 1.0 / 3.0)
    n_obj = int(objects if objects is not None
                else np.clip(rng.uniform(4.0, 10.0) * dur / 60.0, 20, 200))
    n = int(dur * hz)
    t = np.arange(n) / hz + float(rng.uniform(0, 1000))
    road: Road | None = None
    ego_arc: F64 | None = None
    if cam_kind == "vehicle":
        road = make_road(rng, 100.0 + 14.0 * dur)
        cam, ego_arc = _vehicle_camera(rng, t, road)
    else:
        cam = _handheld_camera(rng, t)
    segments: list[SegmentTrack] = []
    scales: dict[str, float] = {}
    kinds: dict[str, str] = {}
    still: list[str] = []
    lo, hi = np.log(0.05), np.log(20.0)
    # objects: one interval each, log-uniform lifetime
    for i in range(n_obj):
        life = float(np.exp(rng.uniform(np.log(LIFETIME_S[0]), np.log(LIFETIME_S[1]))))
        if cam_kind == "vehicle":
            kind = str(rng.choice(["car", "car", "oncoming", "person"]))
            if kind == "oncoming":
                life = min(life, rng.uniform(3.0, 12.0))
        else:
            kind = str(rng.choice(["person", "person", "car"]))
        frames = max(int(life * hz), 8)
        a = int(rng.integers(0, max(n - frames, 1)))
        sl = slice(a, min(a + frames, n))
        name = f"{'car' if kind == 'oncoming' else kind}{i + 1:03d}"
        if road is not None and ego_arc is not None:
            body = _road_user(rng, t, sl, road=road, ego_arc=ego_arc, kind=kind, name=name)
        else:
            body = _street_user(rng, t, sl, camera=cam, kind=kind, name=name)
        s_k = float(np.exp(rng.uniform(lo, hi)))
        segments.append(_segment(rng, cam, body, sl, noise=nm, scale=s_k))
        scales[name] = s_k
        kinds[name] = body.kind
        travel = float(np.max(np.linalg.norm(body.position - body.position[0], axis=1)))
        if travel < STILL_TRAVEL_M:
            still.append(name)
    # the static scene, whole or restarting 1-3 times
    pieces = int(rng.integers(2, 5)) if do_split else 1
    # restarts at least a tenth of the recording apart (each map lives a while)
    cuts = np.zeros(0)
    while pieces > 1:
        cuts = np.sort(rng.uniform(0.15, 0.85, pieces - 1))
        if np.all(np.diff(cuts) >= 0.1):
            break
    cuts = cuts * n
    bounds = [0, *[int(c) for c in cuts], n]
    spans: list[BackgroundSpan] = []
    for j in range(pieces):
        overlap = int(rng.uniform(0.0, 5.0) * hz) if (j > 0 and rng.random() < 0.5) else 0
        a, b = max(0, bounds[j] - overlap), bounds[j + 1]
        sl = slice(a, b)
        if road is not None and ego_arc is not None:
            k = int(rng.integers(1500, 4000))
            s = rng.uniform(ego_arc[a] - 30.0, ego_arc[b - 1] + 60.0, k)
            side = rng.choice([-1.0, 1.0], k) * rng.uniform(9.0, 20.0, k)
            pts, _ = road.at(s, side)
            pts[:, 2] = np.where(rng.random(k) < 0.5, rng.uniform(0.0, 10.0, k),
                                 rng.normal(0, 0.02, k))
        else:
            centre = cam.position[sl].mean(axis=0) * np.array([1.0, 1.0, 0.0])
            extent = max(25.0, float(np.ptp(cam.position[sl, :2], axis=0).max()) / 2 + 20.0)
            pts = background_points(rng, int(rng.integers(1500, 4000)), extent) + centre
        name = "background" if pieces == 1 else f"background_{chr(ord('a') + j)}"
        ident = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (b - a, 1))
        body = BodyMotion(name, "background", ident, np.zeros((b - a, 3)), pts,
                          np.ones(b - a, bool))
        s_k = float(np.exp(rng.uniform(lo, hi)))
        segments.append(_segment(rng, cam, body, sl,
                                 noise=_background_noise(nm, cam, sl, pts), scale=s_k))
        scales[name] = s_k
        kinds[name] = "background"
        spans.append(BackgroundSpan(name, int(cam.stamps_ns[a]), int(cam.stamps_ns[b - 1])))
    # the static scene has the most points in half of the scenes only (as in the other
    # tiers: "most points" is no answer)
    top = max(int(sg.points.shape[0]) for sg, nm_ in zip(segments, scales, strict=True)
              if kinds[nm_] != "background")
    target = (top * rng.uniform(1.1, 3.0) if rng.random() < 0.5
              else max(60.0, top * rng.uniform(0.2, 0.95)))
    segments = [_thin(rng, sg, int(target / pieces)) if kinds[nm_] == "background" else sg
                for sg, nm_ in zip(segments, scales, strict=True)]
    order = rng.permutation(len(segments))
    segs = tuple(segments[i] for i in order)
    if companion:
        crng = np.random.default_rng([seed, 16, 1])
        sl = slice(int(0.15 * n), int(0.85 * n))
        path = cam.position[sl] * np.array([1.0, 1.0, 0.0])
        yaw = gaussian_filter1d(_yaw_of(path), max(1.0, 1.0 * hz))
        side = crng.uniform(1.0, 1.5) * crng.choice([-1.0, 1.0])
        beside = path + side * np.column_stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)])
        beside[:, 2] = 0.9
        body = BodyMotion("companion", "person", yaw_quat(yaw), beside, _person_points(crng),
                          np.ones(beside.shape[0], bool), heading=True, planar=True)
        s_c = float(np.exp(crng.uniform(lo, hi)))
        segs = (*segs, _segment(crng, cam, body, sl, noise=nm, scale=s_c))
        scales["companion"] = s_c
        kinds["companion"] = "person"
    main = max(spans, key=lambda s: s.end_ns - s.start_ns).segment
    desc = (f"{cam_kind} camera, {dur / 60:.1f} min at {hz:g} Hz, {n_obj} objects"
            + (f", background in {pieces} segments" if pieces > 1 else ""))
    truth = SceneTruth(
        background=main,
        relative_scale={k: scales[main] / s for k, s in scales.items() if k != main},
        kinds=kinds, description=desc, tier=nm.name, camera_kind=cam_kind,
    )
    prov = Provenance(path=f"synthetic:long-{cam_kind}", container="memory",
                      profile="synthetic", topics=(), start_ns=int(cam.stamps_ns[0]),
                      end_ns=int(cam.stamps_ns[-1]))
    scene = Scene(recording=Recording(provenance=prov, segments=segs), truth=truth, camera=cam)
    return LongScene(scene=scene, spans=tuple(spans), camera_kind=cam_kind, duration_s=dur,
                     rate_hz=hz, scales=scales,
                     still_objects=tuple(still))
