"""Which segments are one rigid body: similarity fits of camera paths against the noise the
paths themselves show."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bgrerun.core.bodies import find_bodies, fit_similarity, jitter
from bgrerun.core.family import prepare_track
from readers.records import SegmentTrack

RATE_HZ = 10.0
FRAMES = 150


def _segment(name: str, cam_rot: Rotation, cam_pos: np.ndarray, body_rot: Rotation,
             body_pos: np.ndarray, *, scale: float, frame: Rotation, rng: np.random.Generator,
             noise_rel: float = 0.004) -> SegmentTrack:
    """The camera's pose in a body's reconstruction (its own frame, scale and origin), with
    position noise of ``noise_rel`` of the camera's distance to the body."""
    rel_rot = body_rot.inv() * cam_rot
    rel_pos = body_rot.inv().apply(cam_pos - body_pos)
    dist = np.linalg.norm(rel_pos, axis=1, keepdims=True)
    rel_pos = rel_pos + rng.normal(0.0, 1.0, rel_pos.shape) * noise_rel * dist
    pos = scale * frame.apply(rel_pos) + np.array([3.0, -2.0, 1.0])
    quat = (frame * rel_rot).as_quat()
    stamps = (np.arange(FRAMES) * (1e9 / RATE_HZ)).astype(np.int64)
    pts = scale * frame.apply(rng.normal(0.0, 1.0, (200, 3))) + np.array([3.0, -2.0, 1.0])
    return SegmentTrack(name, f"/{name}/pose", None, name, stamps, quat, pos, pts)


def _drive(rng: np.random.Generator) -> tuple[Rotation, np.ndarray]:
    """A car turning 30 degrees while it drives 75 m."""
    t = np.arange(FRAMES) / RATE_HZ
    yaw = np.deg2rad(30.0) * t / t[-1]
    pos = np.column_stack([5.0 * t, 0.3 * t**2, np.full(FRAMES, 1.6)])
    return Rotation.from_euler("z", yaw[:, None]), pos


def _still(n: int = FRAMES) -> tuple[Rotation, np.ndarray]:
    return Rotation.identity(n), np.zeros((n, 3))


def _groups(*segs: SegmentTrack) -> tuple[set[frozenset[str]], int]:
    tracks = {s.name: prepare_track(s, drop_outliers=True) for s in segs}
    bodies = find_bodies(tracks, min_frames=20)
    return {frozenset(g) for g in bodies.groups}, len(bodies.near)


def test_jitter_measures_white_noise_on_a_smooth_path() -> None:
    rng = np.random.default_rng(1)
    cam_rot, cam_pos = _drive(rng)
    seg = _segment("a", cam_rot, cam_pos, *_still(), scale=1.0, frame=Rotation.identity(),
                   rng=rng, noise_rel=0.0)
    track = prepare_track(seg, drop_outliers=False)
    assert jitter(track) < 1e-4  # smooth motion alone is not noise
    sigma = 0.002
    noisy = SegmentTrack("b", "/b", None, "b", seg.stamps_ns, seg.quat_xyzw,
                         seg.position + rng.normal(0.0, sigma, seg.position.shape), seg.points)
    got = jitter(prepare_track(noisy, drop_outliers=False))
    want = sigma * np.sqrt(3.0) / track.scale
    assert abs(got / want - 1.0) < 0.2


def test_a_distant_object_translating_without_turning_is_its_own_body() -> None:
    # As on Argoverse 2: a pedestrian 50 m away walks 10 m in a straight line while the
    # car turns; with a residual of about 5 % of the distance it used to be merged with the
    # background and made the background a hypothesis no more.
    rng = np.random.default_rng(2)
    cam_rot, cam_pos = _drive(rng)
    t = np.arange(FRAMES) / RATE_HZ
    walker = np.column_stack([45.0 + 0.0 * t, 30.0 - 0.7 * t, np.full(FRAMES, 0.9)])
    bg = _segment("background", cam_rot, cam_pos, *_still(), scale=0.3,
                  frame=Rotation.from_euler("x", 40, degrees=True), rng=rng)
    ped = _segment("pedestrian", cam_rot, cam_pos, Rotation.identity(FRAMES), walker,
                   scale=4.0, frame=Rotation.from_euler("y", -70, degrees=True), rng=rng)
    groups, near = _groups(bg, ped)
    assert groups == {frozenset({"background"}), frozenset({"pedestrian"})}
    assert near == 0  # it turns with the background: two bodies, not a drifting estimate


def test_two_reconstructions_of_one_body_are_merged_under_noise() -> None:
    rng = np.random.default_rng(3)
    cam_rot, cam_pos = _drive(rng)
    a = _segment("a", cam_rot, cam_pos, *_still(), scale=0.3,
                 frame=Rotation.from_euler("x", 40, degrees=True), rng=rng, noise_rel=0.004)
    b = _segment("b", cam_rot, cam_pos, *_still(), scale=7.0,
                 frame=Rotation.from_euler("zy", [120, 10], degrees=True), rng=rng,
                 noise_rel=0.004)
    groups, _ = _groups(a, b)
    assert groups == {frozenset({"a", "b"})}


def test_an_estimate_that_drifts_in_rotation_is_near_not_merged() -> None:
    rng = np.random.default_rng(4)
    cam_rot, cam_pos = _drive(rng)
    t = np.arange(FRAMES) / RATE_HZ
    drift_rot = Rotation.from_euler("z", (np.deg2rad(12.0) * (t / t[-1]) ** 2)[:, None])
    a = _segment("truth", cam_rot, cam_pos, *_still(), scale=1.0,
                 frame=Rotation.identity(), rng=rng)
    b = _segment("slam", drift_rot * cam_rot, drift_rot.apply(cam_pos), *_still(), scale=2.0,
                 frame=Rotation.from_euler("x", 90, degrees=True), rng=rng)
    groups, near = _groups(a, b)
    assert groups == {frozenset({"truth"}), frozenset({"slam"})}
    assert near == 1


def test_the_one_body_tests_do_not_depend_on_which_segment_comes_first() -> None:
    # A fit of one path onto another leaves a residual in the first one's units: a camera
    # path that barely moves (seen from a car driving alongside) is "explained" by any
    # other one way and not the other. The tests take the larger of the two, so a
    # recording listing its topics in another order gets the same bodies.
    rng = np.random.default_rng(5)
    cam_rot, cam_pos = _drive(rng)
    t = np.arange(FRAMES) / RATE_HZ
    alongside = cam_pos + np.column_stack([0.5 * t, 4.0 + 0.02 * t**2, np.zeros(FRAMES)])
    drift_rot = Rotation.from_euler("z", (np.deg2rad(10.0) * (t / t[-1]) ** 2)[:, None])
    bg = _segment("background", cam_rot, cam_pos, *_still(), scale=1.0,
                  frame=Rotation.identity(), rng=rng)
    car = _segment("car", cam_rot, cam_pos, drift_rot * Rotation.identity(FRAMES), alongside,
                   scale=3.0, frame=Rotation.from_euler("x", 30, degrees=True), rng=rng)
    tracks = {s.name: prepare_track(s, drop_outliers=True) for s in (bg, car)}
    forward = fit_similarity(tracks["background"], tracks["car"], min_frames=20)
    backward = fit_similarity(tracks["car"], tracks["background"], min_frames=20)
    assert forward is not None
    assert backward is not None
    one_way = np.sqrt(np.mean(np.sum(np.square(
        tracks["car"].pos - tracks["car"].pos.mean(axis=0)), axis=1)))
    assert forward.residual_abs == pytest.approx(backward.residual_abs, rel=1e-9)
    assert forward.residual_abs >= 0.5 * one_way  # the car's own path is not explained
    assert _groups(bg, car) == _groups(car, bg)
