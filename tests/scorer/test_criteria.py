"""Each criterion on scenes where we know what it must say."""

from __future__ import annotations

import numpy as np
import pytest

from bgrerun.core.criteria import heading, independence, planarity, rank, rotation
from bgrerun.core.criteria.base import dips
from bgrerun.core.family import log_grid, pair_family, prepare_track
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.synth.generators import Recipe, make_scene

GRID = log_grid(161)


def _families(scene):  # type: ignore[no-untyped-def]
    tracks = {s.name: prepare_track(s) for s in scene.recording.segments}
    return {(h, k): pair_family(tracks[h], tracks[k]) for h in tracks for k in tracks if h != k}


def test_heading_recovers_the_scale_of_turning_bodies() -> None:
    errors = []
    for seed in range(4):
        scene = make_scene("street", rng=np.random.default_rng(seed), noise="clean")
        fams = _families(scene)
        bg = scene.truth.background
        for k, m_true in scene.truth.relative_scale.items():
            p = heading.score_pair(fams[(bg, k)], GRID, np.random.default_rng(0))
            assert p.informative
            assert p.histogram is not None
            assert p.histogram.samples > 20
            errors.append(abs(np.log(p.m / m_true)))
    assert np.median(errors) < 0.05, errors


def test_heading_is_asymmetric() -> None:
    """An object obeying heading complies seen from the background; the background seen
    from the object does not."""
    scene = make_scene("street", rng=np.random.default_rng(1), noise="clean")
    fams = _families(scene)
    bg = scene.truth.background
    rng = np.random.default_rng(0)
    for k in scene.truth.relative_scale:
        right = heading.score_pair(fams[(bg, k)], GRID, rng).value
        wrong = heading.score_pair(fams[(k, bg)], GRID, rng).value
        assert right < 0.2 * wrong, (k, right, wrong)


def _straight_scene():  # type: ignore[no-untyped-def]
    """A hand-held camera and a car driving dead straight (it never turns)."""
    from bgrerun.synth.generators import background_points, box_points, handheld_camera, yaw_quat
    from bgrerun.synth.scene import BodyMotion, reconstruct

    rng = np.random.default_rng(7)
    t = np.arange(300) / 15.0
    n = t.size
    pos = np.column_stack([-15 + 6.0 * t, np.full(n, 5.0), np.full(n, 0.75)])
    pts = box_points(rng, (4.5, 1.8, 1.5), 400)
    car = BodyMotion("car", "car", yaw_quat(np.zeros(n)), pos, pts, np.ones(n, bool),
                     heading=True, planar=True)
    cam = handheld_camera(rng, t, target=lambda: pos)
    bg = BodyMotion("background", "background", np.tile([0.0, 0, 0, 1], (n, 1)), np.zeros((n, 3)),
                    background_points(rng, 800), np.ones(n, bool))
    return reconstruct(cam, [bg, car], background="background", rng=rng)


def test_heading_says_when_nothing_turns() -> None:
    scene = _straight_scene()
    fams = _families(scene)
    for f in fams.values():
        p = heading.score_pair(f, GRID, np.random.default_rng(0))
        assert not p.informative
        assert any("turns by only" in r for r in p.reasons)
    res = analyze(scene.recording).criteria["heading"]
    assert not res.informative
    assert res.background is None


def test_planarity_recovers_the_stairs_plane() -> None:
    found = 0
    for seed in range(6):
        scene = make_scene("stairs", rng=np.random.default_rng(seed), noise="clean")
        fams = _families(scene)
        bg = scene.truth.background
        p = planarity.score_pair(fams[(bg, "stairs")], GRID)
        if p.informative:
            found += 1
            assert p.value < 1e-3
            assert abs(np.log(p.m / scene.truth.relative_scale["stairs"])) < 0.05
    assert found >= 4


def test_planarity_reports_its_degenerate_cases() -> None:
    two = make_scene(Recipe("one", "hand-held", ("car",), ""), rng=np.random.default_rng(0),
                     noise="clean")
    res = analyze(two.recording).criteria["planarity"]
    assert not res.informative
    assert any("one moving object" in r for r in res.reasons)
    ground = analyze(make_scene("driving", rng=np.random.default_rng(0), noise="clean").recording)
    pl = ground.criteria["planarity"]
    assert not pl.informative
    assert any("parallel planes" in r or "planar" in r for r in pl.reasons)
    table = planarity.table(pl, list(ground.hypotheses))
    assert len(table) == len(ground.hypotheses)
    assert all(table[i][i] is None for i in range(len(table)))


def test_independence_curves_and_paper_measure() -> None:
    scene = make_scene("playground", rng=np.random.default_rng(4), noise="clean")
    fams = _families(scene)
    bg = scene.truth.background
    for k in scene.truth.relative_scale:
        p = independence.score_pair(fams[(bg, k)], GRID)
        assert p.curve is not None
        assert p.curve.value.shape == GRID.shape
        assert 0.0 <= p.value <= 1.0
        d = independence.detail_of(p)
        assert d is not None
        assert 0.0 <= d.paper <= 3.0
        # m -> 0 gives the camera path itself: full correlation with the camera
        assert p.curve.value[0] > 0.95


def test_rotation_needs_no_scale_and_prefers_the_background() -> None:
    wins = 0
    for seed in range(6):
        scene = make_scene("playground", rng=np.random.default_rng(seed), noise="clean")
        fams = _families(scene)
        pairs = {key: rotation.score_pair(f) for key, f in fams.items()}
        res = rotation.aggregate(pairs, sorted({h for h, _ in fams}))
        assert all(p.m is None for p in pairs.values())
        assert isinstance(res.extra, rotation.RotationExtra)
        energy = res.extra.energy
        wins += min(energy, key=energy.__getitem__) == scene.truth.background
    assert wins >= 5


def test_rank_is_between_one_and_three() -> None:
    scene = make_scene("street", rng=np.random.default_rng(0), noise="realistic")
    for f in _families(scene).values():
        p = rank.score_pair(f, GRID)
        assert 1.0 <= p.value <= 6.0
        assert isinstance(p.detail, rank.RankDetail)
        assert 1.0 <= p.detail.path_rank <= 3.0
        assert p.detail.rotation_rank == 0.0 or 1.0 <= p.detail.rotation_rank <= 3.0


def test_dips_ignore_asymptotes() -> None:
    x = np.linspace(-6, 6, 121)
    asymptote = 1.0 / (1.0 + np.exp(-x))  # monotone: no dip
    assert dips(asymptote, floor=1e-3) == []
    bowl = asymptote + 2.0 * np.exp(-((x - 1.0) ** 2)) - 2.0 * np.exp(-((x - 1.0) ** 2) * 4)
    found = dips(bowl, floor=1e-3)
    assert found
    assert abs(x[found[0][0]] - 1.0) < 0.3


def test_score_options_are_deterministic() -> None:
    scene = make_scene("demo", rng=np.random.default_rng(1), noise="realistic")
    a = analyze(scene.recording, ScoreOptions(seed=3)).to_json()
    b = analyze(scene.recording, ScoreOptions(seed=3)).to_json()
    a.pop("seconds")
    b.pop("seconds")
    assert a == b


def test_heading_noise_residual_predicts_what_noise_alone_gives() -> None:
    # A camera driving straight: its heading residual is pose noise only, and grows as it
    # slows down (direction noise ~ velocity noise / speed). The prediction must follow.
    from bgrerun.core.criteria.heading import noise_residual, residual
    from bgrerun.core.family import derivative, derivative_noise_gain, jitter_var

    rng = np.random.default_rng(5)
    stamps = (np.arange(400) * 1e8).astype(np.int64)  # 10 Hz
    seconds = stamps * 1e-9
    for speed in (0.05, 0.2):
        pos = np.column_stack([speed * seconds, np.zeros(400), np.zeros(400)])
        pos = pos + rng.normal(0.0, 0.002, pos.shape)
        vel, ok = derivative(pos, stamps, window_s=2.0)
        w = vel[ok]
        raw = float(residual(w, np.zeros_like(w), np.zeros(1))[0])
        velocity_var = derivative_noise_gain(stamps, window_s=2.0) * float(np.mean(jitter_var(pos)))
        predicted = noise_residual(w, velocity_var)
        assert 0.6 < raw / predicted < 1.6, (speed, raw, predicted)


def test_heading_measures_how_far_the_camera_turns_in_each_frame() -> None:
    from scipy.spatial.transform import Rotation

    scene = make_scene("road", rng=np.random.default_rng(3), noise="clean")
    res = analyze(scene.recording).criteria["heading"]
    extra = heading.extra_of(res)
    assert extra is not None
    turn = extra.camera_turn
    bg = scene.truth.background
    seg = next(s for s in scene.recording.segments if s.name == bg)
    rot = Rotation.from_quat(seg.quat_xyzw)
    # the largest angle between any two of the camera's rotations in the background's frame
    whole = max(float(np.rad2deg((rot[i].inv() * rot).magnitude().max()))
                for i in range(len(rot)))
    assert whole > 20.0, "the road scene should turn"
    # measured over the pairs' common frames with valid velocities: at most the whole range
    assert 0.6 * whole < turn[bg] <= whole + 0.5
    assert set(turn) == set(res.scores)


def test_a_residual_that_noise_explains_shows_no_compliance() -> None:
    from bgrerun.core.criteria.heading import NOISE_RESOLUTION, beyond_noise

    # what is left beyond the noise counts as it is...
    assert beyond_noise(0.0062, 0.0040) == pytest.approx(0.0022)
    # ... but a residual the noise explains entirely is not "obeys heading exactly"
    assert beyond_noise(0.033, 0.034) == pytest.approx(NOISE_RESOLUTION * 0.034)
    assert beyond_noise(0.0, 0.0) == 0.0


def test_heading_residual_equals_the_plain_scatter() -> None:
    from bgrerun.core.criteria.heading import residual

    rng = np.random.default_rng(21)
    a = rng.normal(size=(300, 3)) + np.array([2.0, 0.0, 0.0])
    b = rng.normal(size=(300, 3))
    grid = np.linspace(-3.0, 3.0, 13)
    want = []
    for lm in grid:
        w = a - np.exp(lm) * b
        speed = np.linalg.norm(w, axis=1)
        s = (w / speed[:, None]).T @ w / speed.sum()
        want.append(1.0 - np.linalg.eigvalsh(s)[-1])
    np.testing.assert_allclose(residual(a, b, grid), want, rtol=1e-12, atol=1e-14)
    for lm, v in zip(grid, want, strict=True):  # one scale at a time (the refinement's path)
        np.testing.assert_allclose(residual(a, b, np.array([lm])), [v], rtol=1e-12, atol=1e-14)
    # one velocity alone has one direction: no residual
    np.testing.assert_allclose(residual(a[:1], b[:1], grid), 0.0, atol=1e-14)
