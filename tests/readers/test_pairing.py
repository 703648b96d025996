"""Pairing two segments on common stamps: matching with a tolerance, or SLERP."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from readers.pairing import default_tolerance_ns, match_stamps, pair_tracks, slerp
from readers.records import SegmentTrack


def _track(name: str, stamps: np.ndarray, rng: np.random.Generator) -> SegmentTrack:
    n = stamps.shape[0]
    rot = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0))
    return SegmentTrack(name, f"/{name}", None, name, stamps.astype(np.int64), rot.as_quat(),
                        np.cumsum(rng.normal(0, 1, (n, 3)), axis=0))


def test_matching_is_one_to_one_and_nearest() -> None:
    a = np.array([0, 100, 200, 300, 400], dtype=np.int64)
    b = np.array([5, 98, 102, 260, 1000], dtype=np.int64)
    ia, ib = match_stamps(a, b, tolerance_ns=10)
    assert ia.tolist() == [0, 1]
    assert ib.tolist() == [0, 1]  # 100 takes 98 (closer than 102); 102 is then left alone
    ia, ib = match_stamps(a, b, tolerance_ns=50)
    # 200 is 60 from 260 and 98 from 102: nothing within 50; 300 takes 260
    assert list(zip(ia.tolist(), ib.tolist(), strict=True)) == [(0, 0), (1, 1), (3, 3)]
    empty = np.zeros(0, dtype=np.int64)
    assert match_stamps(a, empty, 10)[0].size == 0


def test_pairing_different_rates_with_the_default_tolerance() -> None:
    rng = np.random.default_rng(0)
    a = _track("a", np.arange(0, 10_000_000_000, 100_000_000), rng)          # 10 Hz
    b = _track("b", np.arange(0, 10_000_000_000, 50_000_000) + 3_000_000, rng)  # 20 Hz, 3 ms off
    assert default_tolerance_ns(a.stamps_ns, b.stamps_ns) == 12_500_000
    p = pair_tracks(a, b)
    assert p.frames == a.frames
    np.testing.assert_array_equal(p.stamps_ns, a.stamps_ns)
    np.testing.assert_array_equal(p.pos_b, b.position[p.index_b])
    assert np.all(np.abs(b.stamps_ns[p.index_b] - p.stamps_ns) == 3_000_000)
    assert not p.interpolated


def test_interpolation_is_linear_and_slerp() -> None:
    rng = np.random.default_rng(1)
    b = _track("b", np.arange(0, 5_000_000_000, 100_000_000), rng)
    a = _track("a", np.arange(-200_000_000, 5_300_000_000, 70_000_000), rng)
    p = pair_tracks(a, b, interpolate=True)
    assert p.interpolated
    inside = (a.stamps_ns >= b.stamps_ns[0]) & (a.stamps_ns <= b.stamps_ns[-1])
    assert p.frames == int(inside.sum())
    t = b.stamps_ns.astype(float)
    want_pos = np.column_stack([np.interp(p.stamps_ns, t, b.position[:, j]) for j in range(3)])
    np.testing.assert_allclose(p.pos_b, want_pos, atol=1e-9)
    want_rot = Slerp(t, Rotation.from_quat(b.quat_xyzw))(p.stamps_ns.astype(float))
    err = (Rotation.from_quat(p.quat_b) * want_rot.inv()).magnitude()
    assert err.max() < 1e-9


def test_interpolation_does_not_bridge_long_gaps() -> None:
    rng = np.random.default_rng(2)
    stamps = np.r_[np.arange(0, 10) * 100_000_000, np.arange(30, 40) * 100_000_000]
    b = _track("b", stamps, rng)
    a = _track("a", np.arange(0, 40) * 100_000_000 + 50_000_000, rng)
    p = pair_tracks(a, b, interpolate=True)
    assert not np.any((p.stamps_ns > 1_000_000_000) & (p.stamps_ns < 3_000_000_000))
    assert p.frames == 18


def test_slerp_takes_the_short_way_round() -> None:
    q0 = np.array([[0.0, 0.0, 0.0, 1.0]])
    q1 = -Rotation.from_rotvec([[0.0, 0.0, 0.2]]).as_quat()  # the same rotation, other sign
    mid = slerp(q0, q1, np.array([0.5]))
    assert abs(Rotation.from_quat(mid).magnitude()[0] - 0.1) < 1e-12


def _general_match(a: np.ndarray, b: np.ndarray, tol: int) -> tuple[np.ndarray, np.ndarray]:
    """The matching with no shortcut: nearest within ``tol``, then one-to-one by sorting."""
    j = np.searchsorted(b, a)
    lo = np.clip(j - 1, 0, b.shape[0] - 1)
    hi = np.clip(j, 0, b.shape[0] - 1)
    d_lo, d_hi = np.abs(a - b[lo]), np.abs(b[hi] - a)
    pick = np.where(d_hi < d_lo, hi, lo)
    dist = np.minimum(d_lo, d_hi)
    ok = dist <= tol
    ia, ib, dist = np.flatnonzero(ok), pick[ok], dist[ok]
    order = np.lexsort((dist, ib))
    first = np.ones(order.shape[0], dtype=bool)
    first[1:] = ib[order][1:] != ib[order][:-1]
    keep = np.sort(order[first])
    return ia[keep], ib[keep]


def test_fast_matching_paths_equal_the_general_matching() -> None:
    rng = np.random.default_rng(3)
    base = np.arange(0, 20_000) * 50_000_000 + rng.integers(-2_000_000, 2_000_000, 20_000)
    base = np.unique(base).astype(np.int64)
    drop_a = rng.random(base.shape[0]) < 0.01
    drop_b = rng.random(base.shape[0]) < 0.02
    cases = {
        "same stamps": (base, base.copy()),
        "a a subset of b": (base[~drop_a], base),
        "b a subset of a": (base, base[~drop_b]),
        "each drops its own": (base[~drop_a], base[~drop_b]),
        "another clock, 3 ms off": (base, base[::2] + 3_000_000),
        "a starts late": (base[5000:], base[:-300]),
    }
    for name, (a, b) in cases.items():
        for tol in (1_000, 12_500_000, 60_000_000):
            got = match_stamps(a, b, tol)
            want = _general_match(a, b, tol)
            np.testing.assert_array_equal(got[0], want[0], err_msg=f"{name}, {tol}")
            np.testing.assert_array_equal(got[1], want[1], err_msg=f"{name}, {tol}")
    # the shortcut of one clock is taken where it applies and gives every frame of a
    ia, ib = match_stamps(base[~drop_a], base, 12_500_000)
    np.testing.assert_array_equal(base[ib], base[~drop_a][ia])
    assert ia.shape[0] == int((~drop_a).sum())


def test_median_of_equals_numpy_median() -> None:
    from readers.pairing import median_of

    rng = np.random.default_rng(4)
    cases = [np.full(7, 5), np.full(8, 5), np.array([1, 2]), np.array([3]),
             np.array([5, 5, 5, 9, 9, 9]), np.array([5, 5, 9, 9, 9, 9, 1]),
             np.array([1, 5, 5, 9]), np.array([1, 1, 5, 9])]
    for n in (1, 2, 3, 10, 11, 1000, 1001):
        steps = rng.choice([50, 50, 50, 49, 51, 100], size=n)
        cases += [steps, steps * 1e-9, rng.normal(size=n), np.sort(steps)[::-1].copy()]
    for x in cases:
        assert median_of(x) == float(np.median(x)), x
