"""Real-motion scenes from Argoverse 2 (``benchmarks/av2_scenes.py``).

The geometry checks recompute the truth from the raw feather files with their own few
lines (not through the module), then check the reconstructions with the method's family
``x(m) = t_h - m u`` (``docs/method.md``).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from av2_scenes import (
    DEFAULT_CAMERA_POSITION,
    DEFAULT_CAMERA_QUAT_XYZW,
    Av2Log,
    all_av2_scenes,
    av2_scenes,
    body_kind,
    default_av2_root,
    load_av2_log,
    sample_cuboid_surface,
)
from numpy.typing import NDArray
from pyarrow import feather
from scipy.spatial.transform import Rotation

from bgrerun.synth.scene import NOISE_TIERS, Scene

F64 = NDArray[np.float64]

ROOT = default_av2_root()
needs_data = pytest.mark.skipif(
    ROOT is None,
    reason="Argoverse 2 logs absent: no $BGRERUN_REAL_DATA/av2 nor ../shared/data/real/av2",
)
LOGS = {
    "3b3570b4-7b0b-3268-a571-b0889dbf40b6": 0,  # log id: lidar sweeps
    "3bffdcff-c3a7-38b6-a0f2-64196d130958": 0,
    "7fab2350-7eaf-3b7e-a39d-6937a4c1bede": 2,
    "adcf7d18-0510-35b0-a2fa-b4cea13a6d76": 1,
}
FIXED_CATEGORIES = {"BOLLARD", "CONSTRUCTION_CONE", "CONSTRUCTION_BARREL", "SIGN", "STOP_SIGN"}
SEED = 11


# ------------------------------------------------------------------ raw, independent reading


@functools.cache
def _raw_ego(log_dir: Path) -> dict[int, tuple[Rotation, F64]]:
    """ego -> city per stamp, straight from the feather file."""
    t = feather.read_table(log_dir / "city_SE3_egovehicle.feather")
    q = np.stack([np.array(t[c].to_numpy()) for c in ("qw", "qx", "qy", "qz")], axis=1)
    p = np.stack([np.array(t[c].to_numpy()) for c in ("tx_m", "ty_m", "tz_m")], axis=1)
    rot = Rotation.from_quat(q, scalar_first=True)
    return {int(s): (rot[i], p[i]) for i, s in enumerate(t["timestamp_ns"].to_numpy())}


@functools.cache
def _raw_track(log_dir: Path, uuid_prefix: str) -> tuple[np.ndarray, Rotation, F64]:
    """One track's stamps and cuboid -> city poses, from the raw annotations."""
    name = next(p for p in log_dir.glob("annotations*.feather"))
    t = feather.read_table(name)
    col = {c: np.array(t[c].to_numpy(zero_copy_only=False)) for c in t.column_names}
    rows = np.flatnonzero(np.char.startswith(col["track_uuid"].astype(str), uuid_prefix))
    assert np.unique(col["track_uuid"][rows]).shape[0] == 1
    rows = rows[np.argsort(col["timestamp_ns"][rows])]
    ego = _raw_ego(log_dir)
    stamps = col["timestamp_ns"][rows]
    r_e = Rotation.concatenate([ego[int(s)][0] for s in stamps])
    p_e = np.stack([ego[int(s)][1] for s in stamps])
    quat = np.stack([col[c][rows] for c in ("qw", "qx", "qy", "qz")], axis=1)
    r_o = Rotation.from_quat(quat, scalar_first=True)
    p_o = np.stack([col[c][rows] for c in ("tx_m", "ty_m", "tz_m")], axis=1)
    return stamps, r_e * r_o, r_e.apply(p_o) + p_e


def _similarity(
    cam_rot: Rotation, cam_pos: F64, seg_rot: Rotation, seg_pos: F64
) -> tuple[float, Rotation, F64]:
    """``(s, Q, d)`` with ``seg_rot ~ Q cam_rot`` and ``seg_pos ~ s Q cam_pos + d``.

    ``Q`` comes from the rotations (a straight drive leaves it undetermined by positions
    alone), then ``s, d`` by least squares on the positions.
    """
    q = (seg_rot * cam_rot.inv()).mean()
    a = q.apply(cam_pos - cam_pos.mean(0))
    b = seg_pos - seg_pos.mean(0)
    s = float((a * b).sum() / (a * a).sum())
    return s, q, seg_pos.mean(0) - s * q.apply(cam_pos.mean(0))


def _angle_deg(a: Rotation, b: Rotation) -> F64:
    return np.asarray(np.rad2deg((a.inv() * b).magnitude()), dtype=np.float64)


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def logs() -> dict[str, Av2Log]:
    assert ROOT is not None
    return {k: load_av2_log(ROOT / k) for k in LOGS}


@pytest.fixture(scope="module")
def scenes_by_tier() -> dict[str, list[Scene]]:
    return {
        tier: all_av2_scenes(ROOT, seed=SEED, noise=NOISE_TIERS[tier])
        for tier in ("clean", "realistic")
    }


def _log_of(scene: Scene) -> str:
    src = scene.recording.provenance.path
    assert src.startswith("av2:")
    return src[4:]


# ------------------------------------------------------------------ loading and conventions


@needs_data
@pytest.mark.parametrize("log_id", list(LOGS))
def test_each_log_loads(logs: dict[str, Av2Log], log_id: str) -> None:
    log = logs[log_id]
    assert log.log_id == log_id
    assert (np.diff(log.ego_stamps_ns) > 0).all()
    assert 150 <= log.annotation_stamps_ns.shape[0] <= 160  # ~15.5 s at 10 Hz
    assert len(log.tracks) > 100
    assert all(t.category != "EGO_VEHICLE" for t in log.tracks)
    assert len(log.sweeps) == LOGS[log_id]
    assert (log.sensor("ring_front_center") is not None) == (log_id.startswith("7fab"))
    for t in log.tracks:
        assert np.allclose(np.linalg.norm(t.quat_xyzw, axis=1), 1.0)
        assert np.isin(t.stamps_ns, log.annotation_stamps_ns).all()


@needs_data
@pytest.mark.parametrize("log_id", list(LOGS))
def test_fixed_objects_keep_their_city_position(logs: dict[str, Av2Log], log_id: str) -> None:
    """Bollards, cones and signs stand still in the city frame while the ego drives past:
    checks ``city_SE3_egovehicle`` = ego -> city and annotations = cuboid -> ego."""
    log = logs[log_id]
    ego_travel = np.linalg.norm(log.ego_position[-1] - log.ego_position[0])
    assert ego_travel > 30.0
    fixed = [t for t in log.tracks if t.category in FIXED_CATEGORIES and t.frames >= 20]
    assert len(fixed) >= 4
    for t in fixed:
        dev = np.linalg.norm(t.position - np.median(t.position, axis=0), axis=1)
        assert np.median(dev) < 0.2, (t.uuid, t.category)
    # the same tracks in the raw ego frame move with the ego: the check has power
    stamps, _, _ = _raw_track(log.path, fixed[0].uuid)
    ego = _raw_ego(log.path)
    in_ego = [
        ego[int(s)][0].inv().apply(p - ego[int(s)][1])
        for s, p in zip(stamps, fixed[0].position, strict=True)
    ]
    assert np.ptp(np.array(in_ego), axis=0).max() > 5.0


@needs_data
@pytest.mark.parametrize("log_id", [k for k, n in LOGS.items() if n])
def test_lidar_points_fall_inside_the_cuboids(logs: dict[str, Av2Log], log_id: str) -> None:
    """Counting sweep points inside each cuboid, both moved to the city frame, gives back the
    annotation's ``num_interior_pts``: checks the lidar frame and the quaternion order."""
    log = logs[log_id]
    for sw in log.sweeps:
        n_ok = n_all = 0
        for t in log.tracks:
            hit = np.flatnonzero(t.stamps_ns == sw.stamp_ns)
            if not hit.size:
                continue
            j = int(hit[0])
            local = Rotation.from_quat(t.quat_xyzw[j]).inv().apply(sw.points_city - t.position[j])
            inside = int((np.abs(local) <= t.size_lwh / 2).all(axis=1).sum())
            n_ok += abs(inside - int(t.num_interior_pts[j])) <= max(2, 0.02 * inside)
            n_all += 1
        assert n_all > 30
        assert n_ok >= 0.95 * n_all


@needs_data
@pytest.mark.parametrize("log_id", list(LOGS))
def test_moving_tracks_are_detected(logs: dict[str, Av2Log], log_id: str) -> None:
    log = logs[log_id]
    moving = [t for t in log.tracks if body_kind(t.category) and t.displacement_m >= 5.0]
    static = [t for t in log.tracks if t.displacement_m < 1.0]
    assert len(moving) >= 10
    assert len(static) >= 20
    assert any(body_kind(t.category) == "car" for t in moving)
    assert all(body_kind(t.category) is None for t in log.tracks if t.category in FIXED_CATEGORIES)
    # vehicles drive along their cuboid x axis (what heading=True claims)
    angles = []
    for t in moving:
        if body_kind(t.category) not in {"car", "truck", "bus"}:
            continue
        v = t.position[5:] - t.position[:-5]
        fast = np.linalg.norm(v, axis=1) > 1.0  # > 2 m/s
        if fast.sum() < 10:
            continue
        fwd = Rotation.from_quat(t.quat_xyzw[:-5][fast]).apply([1.0, 0.0, 0.0])
        cos = np.abs((fwd * v[fast]).sum(1)) / np.linalg.norm(v[fast], axis=1)
        angles.append(np.rad2deg(np.arccos(np.clip(np.median(cos), 0.0, 1.0))))
    assert angles
    assert np.median(angles) < 5.0
    if log_id.startswith("adcf"):
        walkers = [t for t in moving if t.category == "PEDESTRIAN" and 0.8 < t.speed_mps < 2.5]
        assert len(walkers) >= 5


# ------------------------------------------------------------------ scenes: geometry


def _tolerances(tier: str) -> tuple[float, float, float]:
    """Median errors allowed: camera path (fraction of its span), rotations (degrees),
    object centroid path (fraction of its depth). ``realistic`` measured at about half."""
    return (1e-9, 1e-8, 1e-9) if tier == "clean" else (0.04, 1.5, 0.04)


@needs_data
@pytest.mark.parametrize("tier", ["clean", "realistic"])
def test_scene_geometry_matches_the_real_motion(
    logs: dict[str, Av2Log], scenes_by_tier: dict[str, list[Scene]], tier: str
) -> None:
    tol_path, tol_rot, tol_obj = _tolerances(tier)
    for scene in scenes_by_tier[tier]:
        log = logs[_log_of(scene)]
        ego = _raw_ego(log.path)
        bg = scene.recording.segment(scene.truth.background)
        stamps = bg.stamps_ns
        assert np.array_equal(stamps, scene.camera.stamps_ns)
        # the ego-mounted camera, from the raw ego poses (annotation stamps are ego stamps)
        sensor = log.sensor("ring_front_center")
        mq, mp = (
            (sensor.quat_xyzw, sensor.position)
            if sensor
            else (DEFAULT_CAMERA_QUAT_XYZW, DEFAULT_CAMERA_POSITION)
        )
        r_e = Rotation.concatenate([ego[int(s)][0] for s in stamps])
        p_e = np.stack([ego[int(s)][1] for s in stamps])
        r_cam = r_e * Rotation.from_quat(mq)
        c_cam = r_e.apply(mp) + p_e
        # background camera path = the real camera path up to a similarity (s, Q, d)
        r_h = Rotation.from_quat(bg.quat_xyzw)
        s, q, d = _similarity(r_cam, c_cam, r_h, bg.position)
        span = s * np.linalg.norm(c_cam - c_cam.mean(0), axis=1).mean()
        err_cam = np.linalg.norm(s * q.apply(c_cam) + d - bg.position, axis=1)
        assert np.median(err_cam) < tol_path * span, (scene.truth.description, err_cam / span)
        assert np.median(_angle_deg(q * r_cam, r_h)) < tol_rot
        for seg in scene.recording.segments:
            if seg.name == bg.name:
                continue
            body = next(b for b in scene.bodies if b.name == seg.name)
            t_stamps, r_obj, p_obj = _raw_track(log.path, seg.name.removeprefix("seg-"))
            common, i_h, i_k = np.intersect1d(stamps, seg.stamps_ns, return_indices=True)
            assert common.shape[0] >= 30
            assert np.array_equal(seg.stamps_ns, np.intersect1d(stamps, t_stamps))
            j = np.searchsorted(t_stamps, common)
            # the method's family, at the true relative scale
            r_k = Rotation.from_quat(seg.quat_xyzw[i_k])
            r_o = r_h[i_h] * r_k.inv()
            c_k = seg.points.mean(axis=0)
            u = r_o.apply(seg.position[i_k] - c_k)
            m = scene.truth.relative_scale[seg.name]
            x = bg.position[i_h] - m * u
            c_body = body.points_body.mean(axis=0)
            truth = s * q.apply(r_obj[j].apply(c_body) + p_obj[j]) + d
            depth = s * np.median(
                np.linalg.norm(r_obj[j].apply(c_body) + p_obj[j] - c_cam[i_h], axis=1)
            )
            err = np.linalg.norm(x - truth, axis=1)
            assert np.median(err) < tol_obj * depth, (seg.name, np.median(err) / depth)
            # power: a wrong scale gives a visibly wrong path
            err_wrong = np.linalg.norm(bg.position[i_h] - 1.5 * m * u - truth, axis=1)
            assert np.median(err_wrong) > 0.1 * depth
            # R_o = Q R_obj Q_k^T: Q_k^T = R_obj^T Q^T R_o is the same on every frame
            qk_t = r_obj[j].inv() * q.inv() * r_o
            spread = _angle_deg(qk_t[0], qk_t)
            assert np.median(spread) < tol_rot, (seg.name, np.median(spread))


# ------------------------------------------------------------------ scenes: contents


@needs_data
def test_scene_contents(scenes_by_tier: dict[str, list[Scene]]) -> None:
    scenes = scenes_by_tier["clean"]
    assert 8 <= len(scenes) <= 20
    assert {_log_of(s) for s in scenes} == set(LOGS)
    for sc in scenes:
        names = sc.recording.names
        assert 2 <= len(names) <= 4
        assert all(n.startswith("seg-") for n in names)
        assert sc.truth.kinds[sc.truth.background] == "background"
        assert sc.truth.camera_kind == "vehicle"
        assert _log_of(sc) in sc.truth.description
        for b in sc.bodies:
            if b.kind == "background":
                assert b.visible.all()
                assert np.allclose(b.position, 0.0)
            else:
                assert b.heading
                assert b.planar
                assert b.kind in {"car", "truck", "bus", "person", "bike", "dog"}
    # a mix: some scenes hold pedestrians, and some hold partially visible objects
    kinds = [set(sc.truth.kinds.values()) for sc in scenes]
    assert sum("person" in k for k in kinds) >= 4
    assert any(not b.visible.all() for sc in scenes for b in sc.bodies)


@needs_data
def test_most_points_baseline_is_wrong_about_half_the_time(
    scenes_by_tier: dict[str, list[Scene]],
) -> None:
    scenes = scenes_by_tier["realistic"]
    wrong = []
    for sc in scenes:
        most = max(sc.recording.segments, key=lambda g: g.points.shape[0]).name
        wrong.append(most != sc.truth.background)
        assert ("NOT on the background" in sc.truth.description) == wrong[-1]
    assert 0.35 <= np.mean(wrong) <= 0.65


@needs_data
def test_deterministic_for_a_seed(logs: dict[str, Av2Log]) -> None:
    log = logs["adcf7d18-0510-35b0-a2fa-b4cea13a6d76"]
    noise = NOISE_TIERS["hard"]
    a = av2_scenes(log, rng=np.random.default_rng(5), noise=noise)
    b = av2_scenes(log, rng=np.random.default_rng(5), noise=noise)
    c = av2_scenes(log, rng=np.random.default_rng(6), noise=noise)
    assert len(a) == len(b) >= 2
    for sa, sb in zip(a, b, strict=True):
        assert sa.truth.description == sb.truth.description
        assert sa.truth.relative_scale == sb.truth.relative_scale
        for ga, gb in zip(sa.recording.segments, sb.recording.segments, strict=True):
            assert ga.name == gb.name
            assert np.array_equal(ga.stamps_ns, gb.stamps_ns)
            assert np.array_equal(ga.position, gb.position)
            assert np.array_equal(ga.quat_xyzw, gb.quat_xyzw)
            assert np.array_equal(ga.points, gb.points)
    assert [s.truth.description for s in a] != [s.truth.description for s in c]


@needs_data
def test_frame_stride_and_limits(logs: dict[str, Av2Log]) -> None:
    log = logs["7fab2350-7eaf-3b7e-a39d-6937a4c1bede"]
    rng = np.random.default_rng(0)
    scenes = av2_scenes(
        log, rng=rng, noise=NOISE_TIERS["clean"], frame_stride=2, max_objects=1, scenes=2
    )
    assert 1 <= len(scenes) <= 2
    for sc in scenes:
        assert len(sc.recording.segments) == 2
        assert np.array_equal(sc.camera.stamps_ns, log.annotation_stamps_ns[::2])
    with pytest.raises(ValueError, match="frame_stride"):
        av2_scenes(log, rng=rng, noise=NOISE_TIERS["clean"], frame_stride=0)
    assert av2_scenes(log, rng=rng, noise=NOISE_TIERS["clean"], min_displacement_m=1e4) == []


# ------------------------------------------------------------------ no data needed


def test_default_root_follows_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("BGRERUN_REAL_DATA", str(tmp_path))
    assert default_av2_root() is None
    (tmp_path / "av2").mkdir()
    assert default_av2_root() == tmp_path / "av2"


def test_cuboid_surface_points() -> None:
    size = np.array([4.0, 2.0, 1.5])
    pts = sample_cuboid_surface(size, 2000, np.random.default_rng(1))
    assert pts.shape == (2000, 3)
    on_face = np.isclose(np.abs(pts), size / 2).any(axis=1)
    assert on_face.all()
    assert (np.abs(pts) <= size / 2 + 1e-12).all()
    assert (pts[:, 2] > -size[2] / 2 + 1e-9).all()  # no bottom face by default


def _write_log(
    d: Path, *, ego: dict[str, object] | None = None, ann: dict[str, object] | None = None
) -> Path:
    d.mkdir()
    stamps = np.arange(5, dtype=np.int64) * 100_000_000
    ego_cols: dict[str, object] = {
        "timestamp_ns": stamps,
        "qw": np.ones(5),
        "qx": np.zeros(5),
        "qy": np.zeros(5),
        "qz": np.zeros(5),
        "tx_m": np.arange(5.0),
        "ty_m": np.zeros(5),
        "tz_m": np.zeros(5),
    }
    ann_cols: dict[str, object] = {
        "timestamp_ns": stamps,
        "track_uuid": ["a"] * 5,
        "category": ["REGULAR_VEHICLE"] * 5,
        "length_m": np.full(5, 4.0),
        "width_m": np.full(5, 2.0),
        "height_m": np.full(5, 1.5),
        "qw": np.ones(5),
        "qx": np.zeros(5),
        "qy": np.zeros(5),
        "qz": np.zeros(5),
        "tx_m": np.full(5, 10.0),
        "ty_m": np.zeros(5),
        "tz_m": np.zeros(5),
        "num_interior_pts": np.full(5, 50, dtype=np.int64),
    }
    ego_cols.update(ego or {})
    ann_cols.update(ann or {})
    feather.write_feather(pa.table(ego_cols), d / "city_SE3_egovehicle.feather")
    feather.write_feather(pa.table(ann_cols), d / "annotations.feather")
    return d


def test_load_a_written_log(tmp_path: Path) -> None:
    log = load_av2_log(_write_log(tmp_path / "log"))
    (t,) = log.tracks
    assert np.allclose(t.position[:, 0], 10.0 + np.arange(5.0))  # ego x + cuboid x
    assert t.displacement_m == pytest.approx(4.0)
    assert log.sweeps == ()


@pytest.mark.parametrize(
    ("ego", "ann", "match"),
    [
        (None, {"qw": np.full(5, 2.0)}, "norm"),
        ({"tx_m": np.array([0.0, np.nan, 0.0, 0.0, 0.0])}, None, "non-finite"),
        (None, {"timestamp_ns": np.arange(5, dtype=np.int64) * 10**9}, "outside"),
        ({"timestamp_ns": np.zeros(5, dtype=np.int64)}, None, "duplicate"),
        (None, {"length_m": np.array([4.0, 4.0, 5.0, 4.0, 4.0])}, "size"),
        (None, {"timestamp_ns": np.zeros(5, dtype=np.int64)}, "two rows"),
        (None, {"timestamp_ns": np.arange(5.0)}, "integer"),
    ],
)
def test_malformed_files_raise_value_error(
    tmp_path: Path, ego: dict[str, object] | None, ann: dict[str, object] | None, match: str
) -> None:
    d = _write_log(tmp_path / "log", ego=ego, ann=ann)
    with pytest.raises(ValueError, match=match):
        load_av2_log(d)


def test_missing_and_garbage_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        load_av2_log(tmp_path / "nope")
    d = _write_log(tmp_path / "log")
    (d / "annotations.feather").write_bytes(b"not arrow at all")
    with pytest.raises(ValueError, match="not a readable feather"):
        load_av2_log(d)
    table = feather.read_table(d / "city_SE3_egovehicle.feather").drop_columns(["qw"])
    feather.write_feather(table, d / "city_SE3_egovehicle.feather")
    with pytest.raises(ValueError, match="missing column"):
        load_av2_log(d)
    (d / "annotations.feather").unlink()
    with pytest.raises(FileNotFoundError, match="annotations"):
        load_av2_log(d)
