"""The scorer's shortcuts give what the plain computation gives.

- A family over all of its hypothesis' frames shares the hypothesis' side (velocities,
  angular velocities, the camera's heading, noise levels) with the other families of that
  hypothesis: the family and every criterion's score equal those computed with nothing
  shared.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bgrerun.core.criteria import registry
from bgrerun.core.criteria.base import PairContext, PairScore
from bgrerun.core.family import (
    OMEGA_LAG,
    PairFamily,
    angular_velocity,
    angular_velocity_q,
    derivative,
    log_grid,
    pair_family,
    prepare_track,
    quat_mul_conj,
)
from bgrerun.synth.generators import Recipe, make_scene


def _scene(seed: int, *, partial: bool = False, frames: int = 1500):  # type: ignore[no-untyped-def]
    recipe = Recipe("speed", "hand-held", ("car", "person", "ball"), "shortcut test scene")
    return make_scene(recipe, rng=np.random.default_rng(seed), noise="realistic",
                      frames=frames, rate_hz=20.0, partial=partial)


def _scores(fam: PairFamily, seed: int = 5) -> dict[str, PairScore]:
    ctx = PairContext(grid=log_grid(161), heading_grid=log_grid(61),
                      rng=np.random.default_rng(seed))
    return {c.name: c.score(fam, ctx) for c in registry()}


def _same_score(p: PairScore, q: PairScore) -> None:
    np.testing.assert_equal(p.value, q.value)
    assert p.m == q.m
    assert p.informative == q.informative
    assert p.reasons == q.reasons
    assert (p.detail is None) == (q.detail is None)
    if p.detail is not None and q.detail is not None:
        assert p.detail.to_json() == q.detail.to_json()
    if p.curve is not None and q.curve is not None:
        np.testing.assert_array_equal(p.curve.value, q.curve.value)


@pytest.mark.parametrize("seed", [71, 72])
def test_shared_hypothesis_side_changes_nothing(seed: int) -> None:
    segs = _scene(seed).recording.segments
    shared = {s.name: prepare_track(s, drop_outliers=False) for s in segs}
    h = segs[0].name
    for other in segs[1:]:
        # the families of one hypothesis share its side: score them one after the other
        fam = pair_family(shared[h], shared[other.name])
        assert fam.frames == shared[h].frames
        # the plain computation, on fresh tracks (nothing shared yet)
        fresh_h = prepare_track(segs[0], drop_outliers=False)
        fresh_k = prepare_track(other, drop_outliers=False)
        ref = pair_family(fresh_h, fresh_k)
        both = np.concatenate([ref.t, ref.u], axis=1)
        d, ok = derivative(both, ref.stamps_ns, window_s=ref.window_s)
        np.testing.assert_array_equal(fam.a, d[:, :3])
        np.testing.assert_array_equal(fam.b, d[:, 3:])
        np.testing.assert_array_equal(fam.vel_ok, ok)
        w_h, w_ok = angular_velocity_q(shared[h].quat_xyzw, ref.stamps_ns, OMEGA_LAG)
        w_o, _ = angular_velocity_q(
            quat_mul_conj(shared[h].quat_xyzw, shared[other.name].quat_xyzw),
            ref.stamps_ns, OMEGA_LAG)
        np.testing.assert_array_equal(fam.omega_h, w_h)
        np.testing.assert_array_equal(fam.omega_o, w_o)
        np.testing.assert_array_equal(fam.omega_ok, w_ok)
        got, want = _scores(fam), _scores(ref)
        for c in want:
            _same_score(got[c], want[c])


def test_a_replaced_family_shares_nothing() -> None:
    segs = _scene(73).recording.segments
    tracks = {s.name: prepare_track(s, drop_outliers=False) for s in segs}
    fam = pair_family(tracks[segs[0].name], tracks[segs[1].name])
    _scores(fam)  # fills the shared side
    n = fam.frames // 2
    part = dataclasses.replace(
        fam, stamps_ns=fam.stamps_ns[:n], t=fam.t[:n], u=fam.u[:n], q_o=fam.q_o[:n],
        q_h=fam.q_h[:n], a=fam.a[:n], b=fam.b[:n], vel_ok=fam.vel_ok[:n],
        omega_h=fam.omega_h[: n - OMEGA_LAG], omega_o=fam.omega_o[: n - OMEGA_LAG],
        omega_ok=fam.omega_ok[: n - OMEGA_LAG])
    # the same half built from copies (no memo at all)
    copy = PairFamily(**{f.name: (np.array(getattr(part, f.name))
                                  if isinstance(getattr(part, f.name), np.ndarray)
                                  else getattr(part, f.name))
                         for f in dataclasses.fields(PairFamily) if f.init})
    got, want = _scores(part), _scores(copy)
    for c in want:
        _same_score(got[c], want[c])


#: Detail keys compared more loosely: planarity's SVD starting point (from a near-degenerate
#: decomposition: running sums move it by up to a few 1e-9, seeds 400-411; the quick prefix
#: scores do not refine from it).
LOOSE = {"svd_init_m": 1e-7}


def _close(p: PairScore, q: PairScore) -> None:
    np.testing.assert_allclose(p.value, q.value, rtol=1e-9, atol=1e-12)
    assert p.informative == q.informative
    assert p.reasons == q.reasons
    if p.m is not None or q.m is not None:
        np.testing.assert_allclose(p.m, q.m, rtol=1e-9)
    if p.detail is not None and q.detail is not None:
        for key, v in q.detail.to_json().items():
            np.testing.assert_allclose(np.asarray(p.detail.to_json()[key], dtype=float),
                                       np.asarray(v, dtype=float),
                                       rtol=LOOSE.get(key, 1e-9), atol=1e-12, err_msg=key)
    if p.curve is not None and q.curve is not None:
        np.testing.assert_allclose(p.curve.value, q.curve.value, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(("seed", "partial"), [(74, False), (75, True)])
def test_prefix_scores_from_running_sums_equal_rescoring(seed: int, partial: bool) -> None:
    from bgrerun.core.criteria.base import PrefixScoring
    from bgrerun.core.scorer import _truncate

    segs = _scene(seed, partial=partial).recording.segments
    tracks = {s.name: prepare_track(s) for s in segs}
    ctx = PairContext(grid=log_grid(81), heading_grid=log_grid(31),
                      rng=np.random.default_rng(0), heading_samples=0, quick=True)
    running = [c for c in registry() if isinstance(c, PrefixScoring)]
    # every criterion: heading's by its own definition (_plain_heading_prefix), the others
    # exactly what scoring the truncated family gives
    assert {c.name for c in running} == {"independence", "planarity", "rank",
                                         "rotation_independence", "heading"}
    for k in (segs[1].name, segs[3].name):
        fam = pair_family(tracks[segs[0].name], tracks[k])
        ends = fam.stamps_ns[np.linspace(5, fam.frames - 1, 7).astype(int)]
        ns = tuple(int(n) for n in np.searchsorted(fam.stamps_ns, ends, side="right"))
        for c in running:
            got = c.score_prefixes(fam, ns, ctx)
            for end, n, g in zip(ends, ns, got, strict=True):
                if c.name == "heading":
                    _close(g, _plain_heading_prefix(fam, n))
                else:
                    _close(g, c.score(_truncate(fam, int(end)), ctx))


def _plain_prefix(fam: PairFamily, n: int, max_frames: int) -> PairFamily:
    """The first ``n`` frames of ``fam``, then a uniform subsample of at most
    ``max_frames`` of them (angular velocities as computed on all frames), built from
    copies: nothing shared with ``fam`` or any other family."""
    lag_n = max(n - OMEGA_LAG, 0)
    idx = np.arange(n)
    if n > max_frames:
        idx = np.unique(np.linspace(0, n - 1, max_frames).round().astype(np.int64))
    om = idx[idx < lag_n]
    return PairFamily(
        h=fam.h, k=fam.k, stamps_ns=fam.stamps_ns[idx].copy(), t=fam.t[idx].copy(),
        u=fam.u[idx].copy(), q_o=fam.q_o[idx].copy(), q_h=fam.q_h[idx].copy(),
        a=fam.a[idx].copy(), b=fam.b[idx].copy(), vel_ok=fam.vel_ok[idx].copy(),
        to_raw=fam.to_raw, omega_h=fam.omega_h[om].copy(), omega_o=fam.omega_o[om].copy(),
        omega_ok=fam.omega_ok[om].copy(), window_s=fam.window_s)


def _plain_heading_prefix(fam: PairFamily, n: int) -> PairScore:
    """Heading's quick score of the first ``n`` frames as its definition says, one prefix
    at a time: on heading's subsample of the whole pair before ``n``, the residual curve
    (:func:`heading.residual`), its minimum less the noise at the pair's noise level, the
    turn from the prefix's middle frame (rotation logarithms), the RMS spin over the
    prefix's angular velocities; the camera on a uniform subsample of the prefix."""
    from bgrerun.core.criteria import heading
    from bgrerun.core.family import prefix_part, rotation_log

    idx = heading._velocity_frames(fam)
    sub = idx[idx < n]
    if sub.size < 10:
        return PairScore(value=float("nan"), informative=False,
                         reasons=("too few frames with velocities",))
    rot = fam.rot_o(sub)
    a_body = np.einsum("nji,nj->ni", rot, fam.a[sub])
    b_body = np.einsum("nji,nj->ni", rot, fam.b[sub])
    grid = log_grid(31)
    curve = heading.residual(a_body, b_body, grid)
    i = int(np.argmin(curve))
    m_q = float(np.exp(grid[i]))
    var_a, var_b = heading.velocity_noise(fam)
    noise = heading.noise_residual(a_body - m_q * b_body, var_a + m_q * m_q * var_b)
    ref = rot[sub.size // 2]
    turn = float(np.rad2deg(np.linalg.norm(rotation_log(ref.T @ rot), axis=1).max()))
    ok = fam.omega_ok[: max(n - OMEGA_LAG, 0)]
    w = fam.omega_o[: max(n - OMEGA_LAG, 0)][ok]
    spin = float(np.rad2deg(np.sqrt(np.mean(np.sum(w * w, axis=1))))) if w.size else 0.0
    cam = heading.camera_side(prefix_part(fam, n, heading.PREFIX_CAMERA_FRAMES))
    assert cam is not None
    return PairScore(
        value=heading.beyond_noise(float(curve[i]), noise), m=m_q * fam.to_raw,
        informative=turn >= heading.MIN_TURN_DEG and spin <= heading.MAX_SPIN_DEG_S,
        detail=heading.HeadingCamera(camera_residual=cam[0], camera_turn_deg=cam[1],
                                     camera_forward=cam[2],
                                     spinning=spin > heading.MAX_SPIN_DEG_S))


@pytest.mark.parametrize(("seed", "partial", "outliers"),
                         [(76, False, False), (77, True, False), (78, False, True)])
def test_prefix_evidence_equals_rescoring_every_prefix(seed: int, partial: bool,
                                                       outliers: bool) -> None:
    """The scorer's evidence over time (``_prefix_evidence``) of every pair of a hypothesis,
    scored one after the other (sharing the hypothesis' side where the families cover all of
    its frames), against the plain computation: the running-sum criteria re-scoring each
    truncated family (within 1e-9), heading's the plain computation on its subsample's
    frames before each prefix's end (:func:`_plain_heading_prefix`, within 1e-9)."""
    from bgrerun.core.criteria.base import PrefixScoring
    from bgrerun.core.scorer import (
        EVIDENCE_FRAMES,
        ScoreOptions,
        _evidence_ends,
        _prefix_evidence,
        _truncate,
    )

    segs = _scene(seed, partial=partial, frames=2500).recording.segments
    tracks = {s.name: prepare_track(s, drop_outliers=outliers) for s in segs}
    opts = ScoreOptions(evidence=True)
    ends, _ = _evidence_ends(tracks, opts)
    assert ends.size == opts.evidence_steps
    ctx = PairContext(grid=log_grid(81), heading_grid=log_grid(31),
                      rng=np.random.default_rng(0), heading_samples=0, quick=True)
    h = segs[0].name
    whole = 0
    for other in segs[1:]:
        fam = pair_family(tracks[h], tracks[other.name])
        whole += fam.frames == tracks[h].frames
        got = _prefix_evidence(fam, ends, opts)
        ns = np.searchsorted(fam.stamps_ns, ends, side="right")
        assert len(got) == ends.size
        for end, n, g in zip(ends, ns, got, strict=True):
            if n < opts.min_common_frames:
                assert g is None
                continue
            assert g is not None
            assert set(g) == {c.name for c in registry()}
            for c in registry():
                if c.name == "heading":
                    _close(g[c.name], _plain_heading_prefix(fam, int(n)))
                elif isinstance(c, PrefixScoring):
                    _close(g[c.name], c.score(_truncate(fam, int(end)), ctx))
                else:
                    _same_score(g[c.name], c.score(_plain_prefix(fam, int(n),
                                                                 EVIDENCE_FRAMES), ctx))
    # the shared path is exercised unless outliers were dropped (then no family is whole)
    assert whole == (0 if outliers else len(segs) - 1) or partial


@pytest.mark.parametrize(("seed", "partial"), [(84, False), (85, True)])
def test_pairs_take_the_camera_from_their_hypothesis(seed: int, partial: bool) -> None:
    """Scoring a pair that holds nearly all of its hypothesis' frames (a segment's dropped
    outliers) takes heading's view of the camera alone (its own heading, turn, forwardness,
    and the jitter of its path) from the hypothesis' own frames, the same for every such
    pair; the rest of heading's score is scoring the pair with that camera. A pair that
    overlaps only part of the hypothesis keeps its own."""
    from bgrerun.core.criteria import heading
    from bgrerun.core.family import camera_jitter, hypothesis_family
    from bgrerun.core.scorer import CAMERA_COVER, ScoreOptions, _pair_rng, _work_pair

    segs = _scene(seed, partial=partial, frames=2000).recording.segments
    tracks = {s.name: prepare_track(s) for s in segs}  # outliers dropped: no pair whole
    opts = ScoreOptions()
    h = segs[0].name
    own = hypothesis_family(tracks[h], opts.velocity_window_s)
    camera = heading.camera_side(own)
    assert camera is not None
    taken = kept = 0
    for other in segs[1:]:
        res = _work_pair(h, other.name, tracks, opts, np.zeros(0, np.int64))
        assert res.scores is not None
        d = res.scores["heading"].detail
        got = (d.camera_residual, d.camera_turn_deg, d.camera_forward)
        fam = pair_family(tracks[h], tracks[other.name])
        assert fam.frames < tracks[h].frames
        mine = heading.camera_side(fam)  # on the pair's own frames
        if fam.frames >= CAMERA_COVER * tracks[h].frames:
            assert got == camera
            taken += 1
            # the rest: scoring the pair with the hypothesis' camera handed in
            fresh = pair_family(tracks[h], tracks[other.name])
            fresh._shared.update({"heading.camera": camera, "jitter.t": camera_jitter(own)})
            ctx = PairContext(grid=log_grid(opts.grid_points),
                              heading_grid=log_grid(opts.heading_grid_points),
                              rng=_pair_rng(opts.seed, h, other.name),
                              heading_samples=opts.heading_samples)
            # in the registry's order, as the scorer draws from the pair's generator
            again = {c.name: c.score(fresh, ctx) for c in registry()}
            _same_score(res.scores["heading"], again["heading"])
        else:
            assert got == mine
            kept += 1
    assert taken > 0
    assert (kept > 0) == partial


@pytest.mark.parametrize(("seed", "partial"), [(82, False), (83, True)])
def test_prefix_evidence_takes_the_camera_from_its_hypothesis(seed: int, partial: bool) -> None:
    """With the hypothesis' track (as the scorer calls it), heading's view of the camera on
    each prefix (its heading, turn, forwardness) is the hypothesis' own, computed once on a
    subsample of its own frames, wherever a pair holds nearly all of them (a segment's
    dropped outliers): every such pair then reports the same camera at each prefix, equal
    to the camera on a plain subsample of the hypothesis' own prefix; the rest of the
    prefix scores is as without the track. A pair that holds only part of the hypothesis'
    frames (partial overlap) keeps its own camera, as without the track."""
    from bgrerun.core.criteria import heading
    from bgrerun.core.family import hypothesis_family, prefix_part
    from bgrerun.core.scorer import CAMERA_COVER, ScoreOptions, _evidence_ends, _prefix_evidence

    segs = _scene(seed, partial=partial, frames=2500).recording.segments
    tracks = {s.name: prepare_track(s) for s in segs}  # outliers dropped: no pair whole
    opts = ScoreOptions(evidence=True)
    ends, _ = _evidence_ends(tracks, opts)
    h = segs[0].name
    th = tracks[h]
    own = hypothesis_family(th, opts.velocity_window_s)
    shared = own_kept = 0
    for other in segs[1:]:
        fam = pair_family(th, tracks[other.name])
        assert fam.frames < th.frames
        covers = fam.frames >= CAMERA_COVER * th.frames
        got = _prefix_evidence(fam, ends, opts, th)
        alone = _prefix_evidence(pair_family(th, tracks[other.name]), ends, opts)
        for end, g, a in zip(ends, got, alone, strict=True):
            if g is None:
                assert a is None
                continue
            assert a is not None
            d, e = g["heading"].detail, a["heading"].detail
            assert isinstance(d, heading.HeadingCamera)
            assert isinstance(e, heading.HeadingCamera)
            if covers:
                n_h = int(np.searchsorted(th.stamps_ns, end, side="right"))
                camera = heading.camera_side(prefix_part(own, n_h, heading.PREFIX_CAMERA_FRAMES))
                assert (d.camera_residual, d.camera_turn_deg, d.camera_forward) == camera
                shared += 1
            else:
                assert d == e
                own_kept += 1
            assert d.spinning == e.spinning
            for c in registry():
                if c.name != "heading":
                    _same_score(g[c.name], a[c.name])
            for key in ("value", "m", "informative", "reasons"):
                assert getattr(g["heading"], key) == getattr(a["heading"], key), key
    assert shared > 0
    assert (own_kept > 0) == partial


@pytest.mark.parametrize(("seed", "partial", "tolerance_ns"),
                         [(79, False, None), (80, True, None), (81, False, 20_000_000)])
def test_held_pairing_equals_pairing_again(seed: int, partial: bool,
                                           tolerance_ns: int | None) -> None:
    """With the evidence (a report wanted), the analysis keeps each pair's common frames and
    ``Families.pairing`` rebuilds the pairing from them; it equals pairing the two tracks
    again with the family's tolerance (what it did before), and so do the poses drawn."""
    from bgrerun.core.scorer import Families, ScoreOptions, analyze
    from readers.pairing import pair_tracks

    scene = _scene(seed, partial=partial, frames=1200)
    a = analyze(scene.recording, ScoreOptions(evidence=True, tolerance_ns=tolerance_ns,
                                              jobs=1))
    fams = a.families
    assert isinstance(fams, Families)
    plain = Families(list(fams), dict(a.tracks), ScoreOptions(tolerance_ns=tolerance_ns))
    assert len(fams) >= 6
    held = 0
    for key in fams:
        got, want = fams.pairing(key), plain.pairing(key)
        held += key in fams._common
        for field in ("stamps_ns", "index_a", "index_b", "quat_a", "pos_a", "quat_b", "pos_b"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), field)
        assert got.interpolated == want.interpolated
        h, k = key
        fam = pair_family(a.tracks[h], a.tracks[k], tolerance_ns=tolerance_ns)
        ref = pair_tracks(a.tracks[h].as_segment(), a.tracks[k].as_segment(),
                          tolerance_ns=tolerance_ns if tolerance_ns is not None else max(
                              1_000, min(a.tracks[h].period_ns, a.tracks[k].period_ns) // 4))
        np.testing.assert_array_equal(got.stamps_ns, fam.stamps_ns)
        np.testing.assert_array_equal(got.index_b, ref.index_b)
    assert held == len(fams)
    # without the evidence nothing is kept: the pairing is matched again
    b = analyze(scene.recording, ScoreOptions(tolerance_ns=tolerance_ns, jobs=1))
    assert isinstance(b.families, Families)
    assert not b.families._common


def test_a_family_over_part_of_its_hypothesis_equals_the_plain_computation() -> None:
    # outliers dropped and a partial overlap: the pair computes everything on its own
    # frames; what it computes equals the plain matrix formulas on the paired poses
    from bgrerun.core.family import quat_to_matrix
    from readers.pairing import pair_tracks

    segs = _scene(76, partial=True).recording.segments
    tracks = {s.name: prepare_track(s) for s in segs}
    th = tracks[segs[0].name]
    for other in segs[1:]:
        tk = tracks[other.name]
        fam = pair_family(th, tk)
        assert fam.frames < th.frames
        paired = pair_tracks(th.as_segment(), tk.as_segment())
        np.testing.assert_array_equal(fam.stamps_ns, paired.stamps_ns)
        r_h, r_k = quat_to_matrix(paired.quat_a), quat_to_matrix(paired.quat_b)
        r_o = r_h @ r_k.transpose(0, 2, 1)
        u = (r_o @ paired.pos_b[:, :, None])[:, :, 0]
        np.testing.assert_allclose(fam.rot_o(), r_o, atol=1e-12)
        np.testing.assert_allclose(fam.u, u, atol=1e-12)
        d, ok = derivative(np.concatenate([paired.pos_a, u], axis=1), paired.stamps_ns)
        np.testing.assert_array_equal(fam.vel_ok, ok)
        np.testing.assert_allclose(fam.a, d[:, :3], atol=1e-10)
        np.testing.assert_allclose(fam.b, d[:, 3:], atol=1e-10)
        w_h, w_ok = angular_velocity(r_h, paired.stamps_ns, OMEGA_LAG)
        w_o, _ = angular_velocity(r_o, paired.stamps_ns, OMEGA_LAG)
        np.testing.assert_array_equal(fam.omega_ok, w_ok)
        np.testing.assert_allclose(fam.omega_h, w_h, atol=1e-8)
        np.testing.assert_allclose(fam.omega_o, w_o, atol=1e-8)


def test_an_interpolated_family_equals_the_plain_computation() -> None:
    # another clock (offset by a third of a frame): k is resampled at h's stamps
    from bgrerun.core.family import quat_to_matrix
    from readers.pairing import pair_tracks

    segs = _scene(77).recording.segments
    moved = dataclasses.replace(segs[1], stamps_ns=segs[1].stamps_ns + 16_000_000)
    th, tk = prepare_track(segs[0]), prepare_track(moved)
    fam = pair_family(th, tk, interpolate=True)
    paired = pair_tracks(th.as_segment(), tk.as_segment(), interpolate=True)
    assert paired.interpolated
    assert fam.frames == paired.frames > 1000
    r_o = quat_to_matrix(paired.quat_a) @ quat_to_matrix(paired.quat_b).transpose(0, 2, 1)
    np.testing.assert_allclose(fam.rot_o(), r_o, atol=1e-12)
    np.testing.assert_allclose(fam.u, (r_o @ paired.pos_b[:, :, None])[:, :, 0], atol=1e-12)
    w_o, ok = angular_velocity(r_o, paired.stamps_ns, OMEGA_LAG)
    np.testing.assert_array_equal(fam.omega_ok, ok)
    np.testing.assert_allclose(fam.omega_o, w_o, atol=1e-8)
    # and the criteria score it
    assert np.isfinite(_scores(fam)["independence"].value)



class _CountedPool:
    """``ProcessPoolExecutor`` that counts how often a pool is made."""

    made = 0

    def __new__(cls, *args: object, **kwargs: object) -> object:
        from concurrent.futures import ProcessPoolExecutor

        _CountedPool.made += 1
        return ProcessPoolExecutor(*args, **kwargs)  # type: ignore[arg-type]


def _pools(monkeypatch: pytest.MonkeyPatch) -> type[_CountedPool]:
    import multiprocessing as mp

    from bgrerun.core import scorer

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork on this platform")
    _CountedPool.made = 0
    monkeypatch.setattr(scorer, "ProcessPoolExecutor", _CountedPool)
    return _CountedPool


def _untimed(doc: dict[str, object]) -> str:
    """The analysis JSON without the time it took."""
    import json

    doc = dict(doc)
    doc.pop("seconds", None)
    return json.dumps(doc, sort_keys=True)


@pytest.mark.parametrize("evidence", [False, True])
def test_pairs_in_worker_processes_equal_one_process(evidence: bool,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The pool gives the one-process analysis exactly: every pair draws from its own seed,
    whichever process scores it. Many short pairs reach the pool by their count (each pair
    costs about ``PAIR_WORK`` frames' worth whatever its length): 8 segments of 600 frames
    (56 pairs, 34,000 frames in all) do, 3 of them (6 pairs) without the evidence do not."""
    from bgrerun.core import scorer

    recipe = Recipe("pool", "hand-held", ("car", "person", "stairs", "ball", "drone", "car",
                                          "person"), "pool test scene")
    scene = make_scene(recipe, rng=np.random.default_rng(82), noise="realistic", frames=600,
                       rate_hz=20.0, partial=True)
    assert len(scene.recording.segments) == 8
    pools = _pools(monkeypatch)
    one = scorer.analyze(scene.recording, scorer.ScoreOptions(evidence=evidence, jobs=1))
    assert pools.made == 0
    pooled = scorer.analyze(scene.recording, scorer.ScoreOptions(evidence=evidence, jobs=2))
    assert pools.made == 1
    assert _untimed(pooled.to_json()) == _untimed(one.to_json())
    if not evidence:  # (the evidence's prefixes multiply the work)
        few = dataclasses.replace(scene.recording, segments=scene.recording.segments[:3])
        scorer.analyze(few, scorer.ScoreOptions(jobs=2))
        assert pools.made == 1


@pytest.mark.parametrize("interpolate", [False, True])
def test_camera_angular_velocities_gathered_from_the_hypothesis_equal_the_pairs_own(
        interpolate: bool) -> None:
    # each segment drops its own outliers (and a partial overlap): a pair misses some of its
    # hypothesis' frames, and takes the camera's angular velocities from the hypothesis'
    # over all its frames where the lag spans consecutive frames of it, computing the rest:
    # bit for bit what the pair computes on its own frames
    from bgrerun.core.family import _angular_velocity_q, _lag_steps

    segs = _scene(78, partial=True).recording.segments
    tracks = {s.name: prepare_track(s) for s in segs}
    th = tracks[segs[0].name]
    gaps = 0
    for other in segs[1:]:
        tk = tracks[other.name]
        if interpolate:
            tk = dataclasses.replace(tk, stamps_ns=tk.stamps_ns + 16_000_000)
        fam = pair_family(th, tk, interpolate=interpolate)
        if fam.frames == th.frames:
            continue  # all of the hypothesis' frames: its side is shared as a whole
        ia = np.searchsorted(th.stamps_ns, fam.stamps_ns)
        gaps += int(np.count_nonzero(ia[OMEGA_LAG:] - ia[:-OMEGA_LAG] != OMEGA_LAG))
        q_h = th.quat_xyzw[ia]
        w, ok = _angular_velocity_q(q_h, OMEGA_LAG, _lag_steps(fam.stamps_ns, OMEGA_LAG))
        np.testing.assert_array_equal(fam.omega_h, w)
        np.testing.assert_array_equal(fam.omega_ok, ok)
    assert gaps > 0  # some lags span frames the pair misses: those were computed


def test_path_jitter_is_the_mean_jitter_of_both_paths() -> None:
    from bgrerun.core.family import jitter_var, path_jitter

    segs = _scene(79, partial=True).recording.segments
    th, tk = prepare_track(segs[0]), prepare_track(segs[1])
    fam = pair_family(th, tk)
    jt, ju = path_jitter(fam)
    assert jt == float(np.mean(jitter_var(fam.t))) > 0
    assert ju == float(np.mean(jitter_var(fam.u))) > 0
    assert path_jitter(fam) == (jt, ju)


def test_moments_centred_in_place_equal_the_copying_ones() -> None:
    from bgrerun.core.family import centred_moments

    rng = np.random.default_rng(80)
    z = rng.normal(size=(3000, 6)) * [1.0, 2.0, 3.0, 1e-3, 1e3, 5.0] + 7.0
    mask = rng.random(3000) > 0.1
    keep = z.copy()
    plain = centred_moments(z, None)
    masked = centred_moments(z, mask)
    np.testing.assert_array_equal(z, keep)  # neither overwrote the caller's rows
    scratch = centred_moments(z.copy(), None, scratch=True)
    np.testing.assert_array_equal(scratch.s2, plain.s2)
    np.testing.assert_array_equal(scratch.ref, plain.ref)
    ref = centred_moments(np.ascontiguousarray(z[mask]), None)
    np.testing.assert_array_equal(masked.s2, ref.s2)
