"""Relative scales with their 90 % interval, and "unobservable" when the data cannot fix it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bgrerun.core.analysis import ScaleChoice, format_scale, scale_json
from bgrerun.core.criteria.base import PairScore, ScaleEvidence
from bgrerun.core.criteria.heading import HeadingDetail
from bgrerun.core.scale import (
    MIN_HALF_WIDTH,
    Interval,
    block_weights,
    choose_scale,
    sym3_eigvalsh,
)
from bgrerun.core.scorer import analyze
from bgrerun.synth.generators import background_points, box_points, look_at, random_scene
from bgrerun.synth.scene import BodyMotion, CameraMotion, Scene, reconstruct


def test_block_weights_draw_whole_blocks() -> None:
    rng = np.random.default_rng(0)
    w = block_weights(100, 10, 50, rng)
    assert w.shape == (50, 100)
    assert np.all(w.sum(axis=1) == 100)
    # a frame is drawn only together with its block's neighbours: weights change rarely
    # from one frame to the next (at most at the block boundaries)
    changes = np.count_nonzero(np.diff(w, axis=1), axis=1)
    assert changes.max() <= 2 * 10 + 2
    assert w.min() >= 0


def test_closed_form_eigenvalues_match_lapack() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(500, 3, 3))
    s = a @ a.transpose(0, 2, 1)
    s[:5] = np.eye(3)
    s[5:10] = np.diag([1.0, 1.0, 3.0])
    assert np.allclose(sym3_eigvalsh(s), np.linalg.eigvalsh(s), atol=1e-10)


def test_interval_sides_combine_the_bootstrap_spread_and_the_minimum_width() -> None:
    iv = Interval(log_m=0.5, q_lo=0.1, q_hi=0.2, misfit=0.3, flat=0.0, blocks=8)
    lo, hi = iv.bounds((2.0, 1.0))
    assert lo == pytest.approx(0.5 - np.hypot(0.2, 0.3))
    assert hi == pytest.approx(0.5 + np.hypot(0.4, 0.3))
    # never narrower than the floor; an unbounded side stays unbounded
    sharp = Interval(log_m=0.0, q_lo=0.0, q_hi=np.inf, misfit=0.0, flat=0.5, blocks=8)
    lo, hi = sharp.bounds((1.5, 0.0))
    assert lo == pytest.approx(-MIN_HALF_WIDTH)
    assert hi == np.inf


def _pair(m: float, lo: float, hi: float, *, value: float = 0.001, informative: bool = True,
          blocks: int = 8, turn_deg: float = 90.0, camera_turn_deg: float = 90.0) -> PairScore:
    detail = HeadingDetail(
        residual=value, peak_mass=1.0, spread=0.01, peak_m=m, samples=400, turn_deg=turn_deg,
        spin_deg_s=0.0, spinning=False, camera_residual=0.001,
        camera_turn_deg=camera_turn_deg, camera_forward=1.0, lever_arm=0.0, m_no_lever_arm=m)
    return PairScore(value=value, m=m, informative=informative, detail=detail,
                     scale=ScaleEvidence(scale_m=m, m_interval=(lo, hi), flat=0.0,
                                         blocks=blocks))


def test_agreeing_criteria_are_combined_and_narrow_the_interval() -> None:
    hd = _pair(2.0, 1.8, 2.2)
    pl = _pair(2.1, 1.9, 2.3)
    ch = choose_scale({"heading": hd, "planarity": pl})
    assert ch.m is not None
    assert ch.interval is not None
    assert ch.source in ("heading + planarity", "planarity + heading")
    assert 2.0 < ch.m < 2.1
    assert ch.interval[0] <= ch.m <= ch.interval[1]
    assert np.log(ch.interval[1] / ch.interval[0]) < np.log(2.2 / 1.8)


def test_disagreeing_criteria_make_the_scale_unobservable() -> None:
    ch = choose_scale({"heading": _pair(2.0, 1.9, 2.1), "planarity": _pair(4.0, 3.8, 4.2)})
    assert ch.m is None
    assert ch.reason == "criteria disagree"
    assert ch.interval is not None
    assert ch.interval[0] <= 2.0
    assert ch.interval[1] >= 4.0


def test_a_flat_minimum_is_unobservable_and_independence_is_only_a_fallback() -> None:
    wide = _pair(2.0, 0.2, 20.0)
    ch = choose_scale({"heading": wide})
    assert ch.m is None
    assert ch.reason == "flat minimum"
    ind = _pair(3.0, 2.5, 3.5, value=0.2)
    assert choose_scale({"heading": _pair(2.0, 1.9, 2.1), "independence": ind}).source == \
        "heading"
    assert choose_scale({"heading": wide, "independence": ind}).source == "independence"
    # independence does not join (nor contradict) a physical criterion even when it agrees
    # and is sharper: its premise holds only statistically
    close = _pair(2.05, 2.0, 2.1, value=0.2)
    assert choose_scale({"heading": _pair(2.0, 1.8, 2.2), "independence": close}).source == \
        "heading"
    # two physical criteria that each leave the scale open do not add up to a scale
    assert choose_scale({"heading": wide, "planarity": _pair(2.0, 0.3, 15.0)}).m is None


def test_reasons_when_nothing_fixes_the_scale() -> None:
    straight = _pair(2.0, 0.2, 20.0, turn_deg=3.0, camera_turn_deg=2.0)
    assert choose_scale({"heading": straight}).reason == "straight co-driving"
    no_turn = _pair(2.0, 0.2, 20.0, turn_deg=3.0, camera_turn_deg=40.0)
    assert choose_scale({"heading": no_turn}).reason == "no turn"
    few = _pair(2.0, 1.9, 2.1, blocks=1)
    assert choose_scale({"heading": few}).reason == "too few frames"
    # a sharp heading minimum where neither the object nor the camera turns rests on the
    # two speed profiles alone: not heading's scale (independence may still give one)
    sharp_straight = _pair(2.0, 1.9, 2.1, turn_deg=3.0, camera_turn_deg=2.0)
    assert choose_scale({"heading": sharp_straight}).reason == "straight co-driving"
    ind = _pair(3.0, 2.5, 3.5, value=0.2)
    assert choose_scale({"heading": sharp_straight, "independence": ind}).source == \
        "independence"
    # either turning is enough: the camera's turn (an object that keeps its course while
    # the ego vehicle turns) or the object's own
    for turn, camera in ((3.0, 40.0), (40.0, 2.0)):
        ch = choose_scale({"heading": _pair(2.0, 1.9, 2.1, turn_deg=turn,
                                            camera_turn_deg=camera)})
        assert ch.source == "heading"
    # a body that does not obey heading says nothing about its scale through heading
    assert choose_scale({"heading": _pair(2.0, 1.9, 2.1, value=0.3)}).m is None


def test_format_and_json() -> None:
    ok = ScaleChoice(m=2.3456, source="heading", interval=(2.1, 2.61))
    assert format_scale(ok) == "2.35 [2.1, 2.61]"
    assert scale_json(ok) == {"relative_scale_interval": [2.1, 2.61], "scale_observable": True,
                              "scale_unobservable_reason": None}
    no = ScaleChoice(m=None, source="unobservable (no turn)", reason="no turn")
    assert format_scale(no) == "unobservable (no turn)"
    assert scale_json(no)["scale_unobservable_reason"] == "no turn"
    assert scale_json(no)["scale_observable"] is False


def _straight_drive(rng: np.random.Generator, n: int
                    ) -> tuple[np.ndarray, CameraMotion, BodyMotion, np.ndarray]:
    """A vehicle's camera driving straight at 12 m/s for ``n`` frames at 10 Hz and the
    static scene: the stamps in seconds, the camera, the background, ``n`` identity
    quaternions."""
    t = np.arange(n) / 10.0
    cam_pos = np.column_stack([12.0 * t, np.zeros(n), np.full(n, 1.5)])
    cam_q = look_at(cam_pos, cam_pos + np.array([20.0, 0.0, -1.0]))
    camera = CameraMotion(stamps_ns=(t * 1e9).astype(np.int64), quat_xyzw=cam_q,
                          position=cam_pos, kind="vehicle")
    ident = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    bg = BodyMotion(name="background", kind="background", quat_xyzw=ident,
                    position=np.zeros((n, 3)), points_body=background_points(rng, 800, 60.0),
                    visible=np.ones(n, bool))
    return t, camera, bg, ident


def _straight_co_driving(seed: int) -> Scene:
    """A vehicle's camera driving straight, a car driving straight beside it at another
    speed: no turn anywhere, so heading cannot fix the car's scale (the issue's 500x case)."""
    rng = np.random.default_rng(seed)
    n = 120
    t, camera, bg, ident = _straight_drive(rng, n)
    # the car speeds up and slows down (so that its path seen from the camera is not the
    # camera's own path at another scale: the two are not one body)
    car_pos = np.column_stack([10.0 + 9.0 * t + 6.0 * np.sin(0.6 * t), np.full(n, 3.5),
                               np.full(n, 0.75)])
    car = BodyMotion(name="car", kind="car", quat_xyzw=ident, position=car_pos,
                     points_body=box_points(rng, (4.5, 1.8, 1.5), 300),
                     visible=np.ones(n, bool), heading=True, planar=True)
    return reconstruct(camera, (bg, car), background="background", rng=rng,
                       noise="realistic", source="straight co-driving")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_straight_co_driving_is_unobservable_or_covered(seed: int) -> None:
    scene = _straight_co_driving(seed)
    a = analyze(scene.recording)
    ch = a.scales["background"]["car"]
    entry = a.to_json()["hypotheses"]["background"]["objects"]["car"]
    if ch.m is None:
        assert ch.reason in ("straight co-driving", "no turn")
        assert entry["relative_scale"] is None
        assert entry["scale_observable"] is False
        return
    # only independence can say anything here (the car's speed changes, the camera's do
    # not), and then with an interval that covers the truth
    assert ch.source == "independence"
    assert ch.interval is not None
    assert ch.interval[0] <= scene.truth.relative_scale["car"] <= ch.interval[1]
    assert entry["scale_observable"] is True


def test_intervals_cover_the_truth_on_simulated_scenes() -> None:
    """On scenes none of the constants were set on (seeds 500000+), the 90 % intervals
    cover the true scale for most objects marked observable, those are accurate, and
    every number comes with its interval."""
    covered, errors, total = [], [], 0
    for seed in range(500000, 500010):
        scene = random_scene(seed, noise="realistic")
        a = analyze(scene.recording)
        bg = scene.truth.background
        if bg not in a.scales:
            continue
        for k, ch in a.scales[bg].items():
            if k not in scene.truth.relative_scale:
                continue
            total += 1
            if ch.m is None:
                continue
            assert ch.interval is not None
            want = scene.truth.relative_scale[k]
            covered.append(ch.interval[0] <= want <= ch.interval[1])
            errors.append(abs(np.log(ch.m / want)))
    assert total >= 15
    assert len(covered) >= 0.5 * total
    assert np.mean(covered) >= 0.75, (np.mean(covered), len(covered))
    assert np.median(errors) < 0.05, errors


def test_intervals_cover_the_truth_at_hard_noise() -> None:
    """Heavy pose noise (the hard tier, seeds 510000+ that none of the constants were set
    on): the intervals still cover the truth for most observable objects, and they widen
    rather than the estimates going wrong with narrow intervals."""
    covered, errors, widths = [], [], []
    for seed in range(510000, 510010):
        scene = random_scene(seed, noise="hard")
        a = analyze(scene.recording)
        bg = scene.truth.background
        for k, ch in a.scales.get(bg, {}).items():
            if k not in scene.truth.relative_scale or ch.m is None:
                continue
            assert ch.interval is not None
            want = scene.truth.relative_scale[k]
            covered.append(ch.interval[0] <= want <= ch.interval[1])
            errors.append(abs(np.log(ch.m / want)))
            widths.append(np.log(ch.interval[1] / ch.interval[0]))
    assert len(covered) >= 10
    assert np.mean(covered) >= 0.75, (np.mean(covered), len(covered))
    assert np.median(errors) < 0.08, errors
    # an estimate far off has a wide interval: errors beyond the interval's whole width
    # are rare
    assert np.mean(np.array(errors) > np.array(widths)) <= 0.15


def test_independence_gives_no_scale_for_an_object_as_fast_as_the_camera() -> None:
    ind = _pair(3.0, 2.5, 3.5, value=0.2)
    wide = _pair(2.0, 0.2, 20.0)
    slow = replace(ind, scale=replace(ind.scale, speed_ratio=0.4))
    assert choose_scale({"heading": wide, "independence": slow}).source == "independence"
    fast = replace(ind, scale=replace(ind.scale, speed_ratio=1.3))
    ch = choose_scale({"heading": wide, "independence": fast})
    assert ch.m is None
    assert ch.reason == "as fast as the camera"
    # a sharp physical criterion still gives the scale
    assert choose_scale({"heading": _pair(2.0, 1.9, 2.1), "independence": fast}).source == \
        "heading"
    assert fast.scale is not None
    assert fast.scale.to_json()["scale_speed_ratio"] == 1.3
    assert "scale_speed_ratio" not in wide.scale.to_json()  # type: ignore[union-attr]



@pytest.mark.parametrize("noise", ["clean", "realistic"])
def test_independence_gives_no_scale_for_a_ball_faster_than_the_camera(
        noise: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A thrown ball that moves faster than the hand-held camera filming it (a development
    scene, seed 300026): independence's minimum is set by the ball's own motion, its
    estimate misses the truth by a factor of 2 with an interval that says otherwise; the
    scale is unobservable, and says why."""
    scene = random_scene(300026, noise=noise)
    bg = scene.truth.background
    truth = scene.truth.relative_scale["ball"]
    ch = analyze(scene.recording).scales[bg]["ball"]
    assert ch.m is None, ch
    assert ch.reason == "as fast as the camera"
    # without the premise check: a wrong scale with a confident interval
    monkeypatch.setattr("bgrerun.core.scale.MAX_SPEED_RATIO", np.inf)
    wrong = analyze(scene.recording).scales[bg]["ball"]
    assert wrong.m is not None, wrong
    assert wrong.interval is not None
    assert wrong.source == "independence"
    assert abs(np.log(wrong.m / truth)) > 0.4
    assert not wrong.interval[0] <= truth <= wrong.interval[1]


def test_closed_form_eigenvalues_equal_lapacks() -> None:
    # the bootstrap's closed-form eigenvalues (p^3 as two products, not pow) against LAPACK
    # on scatter matrices of every shape: well spread, nearly degenerate, rank one, zero
    from bgrerun.core.scale import _sym_top_eig, sym3_eigvalsh

    rng = np.random.default_rng(3)
    x = rng.normal(size=(4000, 3, 3)) * rng.uniform(0.0, 2.0, size=(4000, 1, 3))
    s = x @ x.transpose(0, 2, 1)
    s[:10] = np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    s[10:20] = np.eye(3) * 2.5 + 1e-9 * s[10:20]
    s[20:30] = 0.0
    ref = np.linalg.eigvalsh(s)
    scale = np.maximum(ref[:, -1:], 1e-300)
    np.testing.assert_allclose(sym3_eigvalsh(s) / scale, ref / scale, atol=1e-7)
    six = np.stack([s[:, 0, 0], s[:, 0, 1], s[:, 0, 2], s[:, 1, 1], s[:, 1, 2], s[:, 2, 2]])
    top = _sym_top_eig(six)
    np.testing.assert_allclose(top / scale[:, 0], ref[:, -1] / scale[:, 0], atol=1e-12)
    assert np.all(top[20:30] == 0.0)


def _person_beside_a_straight_drive(seed: int) -> Scene:
    """A vehicle's camera driving straight at 12 m/s, a person walking the same way at a
    steady 1.5 m/s on the pavement: seen from the camera, the person's reconstruction is the
    background's at a scale off by ``12 / 10.5``, and no turn tells the two apart."""
    rng = np.random.default_rng(seed)
    n = 150
    t, camera, bg, ident = _straight_drive(rng, n)
    person_pos = np.column_stack([15.0 + 1.5 * t, np.full(n, 4.0), np.full(n, 0.9)])
    person = BodyMotion(name="person", kind="person", quat_xyzw=ident, position=person_pos,
                        points_body=box_points(rng, (0.5, 0.4, 1.8), 200),
                        visible=np.ones(n, bool), heading=True)
    # and a car turning across the road ahead, a body of its own
    ang = 0.12 * t
    car_pos = np.column_stack([60.0 + 25.0 * np.sin(ang), 25.0 * (1.0 - np.cos(ang)) - 8.0,
                               np.full(n, 0.75)])
    car_q = np.column_stack([np.zeros(n), np.zeros(n), np.sin(ang / 2), np.cos(ang / 2)])
    car = BodyMotion(name="car", kind="car", quat_xyzw=car_q, position=car_pos,
                     points_body=box_points(rng, (4.5, 1.8, 1.5), 300),
                     visible=np.ones(n, bool), heading=True, planar=True)
    return reconstruct(camera, (bg, person, car), background="background", rng=rng,
                       noise="realistic", source="person beside a straight drive")


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_a_body_moving_along_a_straight_drive_gives_no_co_moving_scale(seed: int) -> None:
    """The one-body test cannot tell a body translating along a straight camera path from a
    piece of the background: the similarity fits, at the wrong scale. That scale is then
    unobservable, not a point with an interval of zero width."""
    scene = _person_beside_a_straight_drive(seed)
    a = analyze(scene.recording)
    # one body with the background, named by it (the widest view of the two, both tracked
    # throughout: seed 3's person keeps more of its frames than the background does)
    assert a.bodies.group_of("background") == ("background", "person")
    assert a.verdict.background == "background"
    rep, member = "background", "person"
    sim = a.bodies.similarities[member]
    want = scene.truth.relative_scale["person"]
    # the fit is good and wrong, by about log(12 / 10.5)
    assert sim.residual < 0.05
    assert abs(np.log(sim.scale_raw / want)) > 0.08
    assert not np.isfinite(sim.scale_log_bound) or sim.scale_log_bound > 0.7
    ch = a.scales[rep][member]
    assert ch.m is None
    assert ch.interval is None
    assert ch.reason == "co-moving along a straight path"
    entry = a.to_json()["hypotheses"][rep]["objects"][member]
    assert entry["relative_scale"] is None
    assert entry["scale_observable"] is False
    assert entry["scale_unobservable_reason"] == "co-moving along a straight path"


def test_a_background_in_two_pieces_keeps_a_covering_co_moving_scale() -> None:
    """Where the camera's path turns, the similarity fixes the second piece's scale: its
    interval covers the truth and stays narrow (development scene 300044, realistic)."""
    scene = random_scene(300044, noise="realistic")
    a = analyze(scene.recording)
    assert ("background", "background_b") in a.bodies.co_moving
    ch = a.scales["background"]["background_b"]
    want = scene.truth.relative_scale["background_b"]
    assert ch.m is not None
    assert ch.interval is not None
    assert ch.interval[0] <= want <= ch.interval[1]
    assert ch.interval[0] < ch.m < ch.interval[1]
    assert np.log(ch.interval[1] / ch.interval[0]) < 0.2


def test_noise_parts_switch_off_with_every_other_draw_kept() -> None:
    """``fit_scale_intervals.py --noise-off``: a scene with one part of its noise switched
    off is the shipped scene with that part alone taken out (paired draws), which is what
    lets the errors be taken apart by their source object by object."""
    from fit_scale_intervals import noise_model

    seed = 300007
    shipped = random_scene(seed, noise="hard")
    same = random_scene(seed, noise=noise_model("hard"))
    no_drift = random_scene(seed, noise=noise_model("hard", ("drift",)))
    no_rot = random_scene(seed, noise=noise_model("hard", ("rotation",)))
    assert noise_model("hard", ("drift",)).drift_rel < 1e-9
    for a, b, c, d in zip(shipped.recording.segments, same.recording.segments,
                          no_drift.recording.segments, no_rot.recording.segments, strict=True):
        assert np.array_equal(a.position, b.position)
        # drift scales the camera centres about the body only: the rotations (drawn after
        # the drift's sign) are the same draws, the positions differ by the ramp alone
        assert np.array_equal(a.quat_xyzw, c.quat_xyzw)
        assert not np.array_equal(a.position, c.position)
        # (by about the tier's 3 % of the distance to the body's centroid at most; that
        # distance measured on the noisy centres and points)
        shift = np.linalg.norm(a.position - c.position, axis=1)
        reach = np.linalg.norm(c.position - c.points.mean(axis=0), axis=1)
        assert np.all(shift <= 1.5 * 0.03 * reach)
        assert np.quantile(shift / reach, 0.9) > 0.02
        # rotation noise off: the same positions, other rotations
        assert np.array_equal(a.position, d.position)
        assert not np.allclose(a.quat_xyzw, d.quat_xyzw)
