"""The family x(m) = t_h - m u against ground truth, and the track preparation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bgrerun.core.family import (
    angular_velocity,
    angular_velocity_q,
    derivative,
    pair_family,
    prepare_track,
    quat_conj,
    quat_log,
    quat_mul,
    quat_mul_conj,
    quat_to_matrix,
    rotate,
    rotation_log,
)
from bgrerun.synth.generators import RECIPES, make_scene


def _true_centroid(scene, name, stamps):  # type: ignore[no-untyped-def]
    body = next(b for b in scene.bodies if b.name == name)
    idx = np.searchsorted(scene.camera.stamps_ns, stamps)
    rot = Rotation.from_quat(body.quat_xyzw[idx])
    return body.position[idx] + rot.apply(body.points_body.mean(axis=0))


@pytest.mark.parametrize("recipe", sorted(set(RECIPES) - {"tripod"}))
def test_true_scale_gives_the_true_path(recipe: str) -> None:
    scene = make_scene(recipe, rng=np.random.default_rng(3), noise="clean")
    tracks = {s.name: prepare_track(s) for s in scene.recording.segments}
    h = scene.truth.background
    for k, m_raw in scene.truth.relative_scale.items():
        fam = pair_family(tracks[h], tracks[k])
        true = _true_centroid(scene, k, fam.stamps_ns)
        design = np.column_stack([true, np.ones(len(true))])
        for factor, expect_exact in ((1.0, True), (1.5, False)):
            x = fam.x(factor * m_raw / fam.to_raw)
            coef, *_ = np.linalg.lstsq(design, x, rcond=None)
            err = np.abs(design @ coef - x).max() / np.ptp(x)
            # the world path maps into h's frame by one similarity: exact at the true m only
            assert (err < 1e-9) == expect_exact, (recipe, k, factor, err)


def test_quaternions_and_logs_round_trip() -> None:
    rng = np.random.default_rng(0)
    rot = Rotation.random(500, random_state=rng)
    mats = quat_to_matrix(rot.as_quat())
    np.testing.assert_allclose(mats, rot.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rotation_log(mats), rot.as_rotvec(), atol=1e-7)
    near_pi = Rotation.from_rotvec(np.array([[0.0, 0.0, np.pi - 1e-6], [np.pi - 1e-5, 0, 0]]))
    np.testing.assert_allclose(np.abs(rotation_log(near_pi.as_matrix())),
                               np.abs(near_pi.as_rotvec()), atol=1e-4)


def test_derivative_of_a_sine_and_gaps() -> None:
    t = np.arange(600) / 20.0
    stamps = np.round(t * 1e9).astype(np.int64)
    x = np.column_stack([np.sin(t), np.cos(0.5 * t)])
    d, ok = derivative(x, stamps, window_s=1.0)
    want = np.column_stack([np.cos(t), -0.5 * np.sin(0.5 * t)])
    assert ok.sum() >= 600 - 21
    np.testing.assert_allclose(d[ok], want[ok], atol=0.05)
    # a long gap splits the runs: no velocity across it
    keep = np.r_[0:200, 400:600]
    d2, ok2 = derivative(x[keep], stamps[keep], window_s=1.0)
    assert not ok2[195:205].any()
    np.testing.assert_allclose(d2[ok2], want[keep][ok2], atol=0.05)


def test_angular_velocity_of_a_steady_turn() -> None:
    t = np.arange(100) / 10.0
    rot = Rotation.from_euler("z", 0.3 * t[:, None]).as_matrix()
    stamps = np.round(t * 1e9).astype(np.int64)
    w, ok = angular_velocity(rot, stamps, 3)
    assert ok.all()
    np.testing.assert_allclose(w, np.tile([0, 0, 0.3], (97, 1)), atol=1e-9)


def test_angular_velocity_from_quaternions_equals_the_matrix_one() -> None:
    # a rough hand-held rotation track with a gap, angles up to near pi per lag
    rng = np.random.default_rng(11)
    n = 2000
    rot = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.08, (n, 3)), axis=0))
    steps = rng.choice([50_000_000, 50_000_000, 50_000_000, 400_000_000], size=n)
    stamps = np.cumsum(steps).astype(np.int64)
    q = rot.as_quat()
    q[::3] *= -1.0  # q and -q are one rotation
    for lag in (1, 3):
        w_m, ok_m = angular_velocity(quat_to_matrix(q), stamps, lag)
        w_q, ok_q = angular_velocity_q(q, stamps, lag)
        np.testing.assert_array_equal(ok_q, ok_m)
        np.testing.assert_allclose(w_q, w_m, rtol=1e-9, atol=1e-9)
    # near a half turn per lag the matrix log falls back to its diagonal: still the same
    big = Rotation.from_euler("z", np.arange(50)[:, None] * (np.pi - 1e-3)).as_quat()
    st = np.arange(50, dtype=np.int64) * 50_000_000
    np.testing.assert_allclose(np.abs(angular_velocity_q(big, st, 1)[0]),
                               np.abs(angular_velocity(quat_to_matrix(big), st, 1)[0]),
                               atol=1e-6)


def test_quaternion_products_are_rotation_products() -> None:
    rng = np.random.default_rng(12)
    a, b = Rotation.random(500, random_state=rng), Rotation.random(500, random_state=rng)
    qa, qb = a.as_quat(), b.as_quat()
    np.testing.assert_allclose(quat_to_matrix(quat_mul(qa, quat_conj(qb))),
                               a.as_matrix() @ b.as_matrix().transpose(0, 2, 1), atol=1e-12)
    np.testing.assert_allclose(quat_mul_conj(qa, qb), quat_mul(qa, quat_conj(qb)), atol=1e-15)
    np.testing.assert_allclose(quat_log(qa), a.as_rotvec(), atol=1e-10)
    x = rng.normal(size=(500, 3))
    np.testing.assert_allclose(rotate(a.as_matrix(), x), a.apply(x), atol=1e-12)


def test_prepare_track_normalises_and_drops_outliers() -> None:
    scene = make_scene("street", rng=np.random.default_rng(5), noise="realistic")
    seg = scene.recording.segments[0]
    tr = prepare_track(seg)
    dist = np.linalg.norm(tr.pos, axis=1)
    assert 0.8 < np.median(dist) < 1.2
    assert 0 < tr.outliers < 0.05 * seg.frames
    assert tr.frames == seg.frames - tr.outliers
    clean = make_scene("street", rng=np.random.default_rng(5), noise="clean").recording.segments[0]
    assert prepare_track(clean).outliers == 0


def test_scenes_write_in_every_layout(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from bgrerun.synth import write_scene
    from bgrerun.synth.writers import LAYOUTS
    from readers import open_recording

    scene = make_scene("street", rng=np.random.default_rng(0), noise="realistic", frames=60)
    for layout in LAYOUTS:
        kwargs = {}
        if layout in ("mcap-json", "mcap-protobuf"):
            kwargs = {"pose_type": "PoseInFrame", "points_type": "PointCloud"}
        path = write_scene(scene, tmp_path / f"s-{layout}", layout=layout, **kwargs)
        rec = open_recording(path)
        assert {s.name for s in rec.segments} == {s.name for s in scene.recording.segments}
        for seg in scene.recording.segments:
            got = rec.segment(seg.name)
            np.testing.assert_array_equal(got.stamps_ns, seg.stamps_ns)
            np.testing.assert_allclose(got.position, seg.position, atol=1e-9)


def test_jitter_var_equals_the_plain_medians() -> None:
    from bgrerun.core.family import jitter_var

    rng = np.random.default_rng(13)
    for n in (5, 6, 1001, 1002):
        x = np.cumsum(rng.normal(size=(n, 3)), axis=0) + rng.normal(0, 0.01, (n, 3))
        d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
        mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) * (1.4826 / np.sqrt(6.0))
        np.testing.assert_array_equal(jitter_var(x), mad * mad)
        np.testing.assert_array_equal(jitter_var(x[::2]), jitter_var(np.array(x[::2])))


def test_the_selecting_median_equals_numpy_median() -> None:
    from bgrerun.core.family import _median_1d

    rng = np.random.default_rng(14)
    for n in (1, 2, 3, 4095, 4096, 4097, 25_000, 25_001):
        for x in (rng.normal(size=n), rng.standard_cauchy(size=n),
                  np.round(rng.normal(size=n), 1), np.sort(rng.normal(size=n)),
                  np.full(n, 0.25), np.r_[np.zeros(n // 2), np.ones(n - n // 2)]):
            assert _median_1d(x.copy()) == float(np.median(x)), (n, x[:5])


def test_tracks_keep_quaternions_and_give_the_same_matrices() -> None:
    """A track keeps its orientations as quaternions only (the matrices are 72 bytes a
    frame, more than the decoded poses: issue 12's memory); its matrices, whole or at some
    rows, equal bit for bit what storing them gave, and the scorer's results do not move."""
    from dataclasses import fields

    scene = make_scene("street", rng=np.random.default_rng(3), noise="realistic")
    seg = scene.recording.segments[0]
    tr = prepare_track(seg)
    assert "rot" not in {f.name for f in fields(tr)}
    assert tr.outliers > 0  # rows dropped: the kept quaternions are a selection
    q = seg.quat_xyzw / np.linalg.norm(seg.quat_xyzw, axis=1)[:, None]
    keep = np.isin(seg.stamps_ns, tr.stamps_ns)
    stored = quat_to_matrix(q[keep])
    assert np.array_equal(tr.rot, stored)
    rows = np.array([0, 5, 7, tr.frames - 1])
    assert np.array_equal(tr.rot_at(rows), stored[rows])
    ref = Rotation.from_quat(tr.quat_xyzw).as_matrix()
    assert np.allclose(tr.rot, ref, atol=1e-12)


def test_families_keep_quaternions_and_give_the_same_matrices() -> None:
    """A pair's family keeps its rotations as quaternions only (9 floats a frame fewer each,
    issue 12's memory); what the criteria made of the matrices before comes out bit for bit:
    the rotated path ``u`` (made a chunk of rows at a time), the matrices at any rows and the
    body rates at the bootstrap's subsample (from the neighbouring rotations alone)."""
    from dataclasses import fields

    from bgrerun.core import family
    from bgrerun.core.criteria.heading import body_rates, body_rates_at
    from bgrerun.core.family import rotate_by_quat

    scene = make_scene("street", rng=np.random.default_rng(5), noise="realistic")
    a, b = (prepare_track(s) for s in scene.recording.segments[:2])
    fam = pair_family(a, b)
    names = {f.name for f in fields(fam)}
    assert {"q_o", "q_h"} <= names
    assert not {"r_o", "r_h"} & names
    r_o = quat_to_matrix(fam.q_o)
    rows = np.array([0, 1, 2, 9, fam.frames // 2, fam.frames - 2, fam.frames - 1])
    assert np.array_equal(fam.rot_o(), r_o)
    assert np.array_equal(fam.rot_o(rows), r_o[rows])
    assert np.array_equal(fam.rot_h(rows), quat_to_matrix(fam.q_h)[rows])
    # R_o = R_h R_k^T, and u made from the matrices of all rows at once
    assert np.allclose(r_o, fam.rot_h() @ quat_to_matrix(b.quat_xyzw[np.searchsorted(
        b.stamps_ns, fam.stamps_ns)]).transpose(0, 2, 1), atol=1e-12)
    t_k = np.random.default_rng(0).normal(size=(fam.frames, 3))
    old = family.ROTATE_CHUNK
    try:
        family.ROTATE_CHUNK = 7  # many chunks, one short
        assert np.array_equal(rotate_by_quat(fam.q_o, t_k), rotate(r_o, t_k))
    finally:
        family.ROTATE_CHUNK = old
    stamps = fam.stamps_ns
    every = body_rates(r_o, stamps.astype(np.float64))
    assert np.array_equal(body_rates_at(fam.q_o, stamps, rows), every[rows])
    assert np.abs(every).max() > 0.01  # the body turns: the rates are not all zero
    few = np.arange(4)
    assert np.array_equal(body_rates_at(fam.q_o[:4], stamps[:4], few), np.zeros((4, 3)))
