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
