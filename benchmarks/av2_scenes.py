"""Simulated multi-body recordings built from REAL Argoverse 2 motion.

The ego vehicle's poses and the 3D cuboid tracks of other road users come unchanged from
Argoverse 2 sensor logs; only each segment's unknown similarity and the noise are simulated
(by :func:`bgrerun.synth.scene.reconstruct`).

Argoverse 2 conventions (``argoverse/av2-api``; checked numerically by the tests: parked
cars keep their city position to well under a metre while they sweep tens of metres
through the ego frame, and lidar points fall inside the cuboids as ``num_interior_pts`` says):

- ``city_SE3_egovehicle.feather`` maps the ego frame to the city frame:
  ``p_city = R(q) p_ego + t`` with the quaternion stored scalar first (``qw, qx, qy, qz``);
- ``annotations*.feather`` rows are ``ego_SE3_object`` at the row's timestamp (cuboid frame
  -> ego frame; the cuboid origin is its centre, ``x`` along the length, i.e. forward);
- ``sensors/lidar/<timestamp_ns>.feather`` holds ``x, y, z`` in the ego frame at that stamp;
- ``calibration/egovehicle_SE3_sensor.feather`` maps each sensor frame to the ego frame;
  camera frames are ``x`` right, ``y`` down, ``z`` forward (optical axis).

Everything this module returns uses ``x, y, z, w`` quaternions and ``int`` nanoseconds.
Nothing happens at import.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray
from pyarrow import feather
from scipy.spatial.transform import Rotation, Slerp

from bgrerun.synth.scene import BodyMotion, CameraMotion, NoiseModel, Scene, reconstruct

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]

__all__ = [
    "DEFAULT_CAMERA_POSITION",
    "DEFAULT_CAMERA_QUAT_XYZW",
    "Av2Log",
    "Av2Sensor",
    "Av2Sweep",
    "Av2Track",
    "all_av2_scenes",
    "av2_scenes",
    "body_kind",
    "default_av2_root",
    "load_av2_log",
    "sample_cuboid_surface",
]

#: Ground height in the ego frame (the ego origin is the rear axle centre), metres; measured
#: as the mode of near lidar returns and the median bottom of near cuboids in these logs.
GROUND_Z_EGO_M = -0.35

#: Fallback camera mount (camera -> ego), used where the log has no calibration: optical
#: axis along the ego's forward ``x``, camera ``x`` right (ego ``-y``), ``y`` down (ego ``-z``).
DEFAULT_CAMERA_QUAT_XYZW: F64 = Rotation.from_matrix(
    np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
).as_quat()
#: Fallback camera centre in the ego frame: 1.6 m ahead of the rear axle, 1.6 m above it.
DEFAULT_CAMERA_POSITION: F64 = np.array([1.6, 0.0, 1.6])

_KIND_OF_CATEGORY: dict[str, str] = {
    "REGULAR_VEHICLE": "car",
    "LARGE_VEHICLE": "truck",
    "BOX_TRUCK": "truck",
    "TRUCK": "truck",
    "TRUCK_CAB": "truck",
    "BUS": "bus",
    "ARTICULATED_BUS": "bus",
    "SCHOOL_BUS": "bus",
    "PEDESTRIAN": "person",
    "OFFICIAL_SIGNALER": "person",
    "BICYCLE": "bike",
    "BICYCLIST": "bike",
    "MOTORCYCLE": "bike",
    "MOTORCYCLIST": "bike",
    "WHEELED_DEVICE": "bike",
    "WHEELED_RIDER": "bike",
    "WHEELCHAIR": "bike",
    "STROLLER": "bike",
    "DOG": "dog",
}
_VEHICLE_KINDS = frozenset({"car", "truck", "bus"})
_EGO_CATEGORY = "EGO_VEHICLE"
_POSE_COLUMNS = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")
_ANNOTATION_COLUMNS = (
    "timestamp_ns",
    "track_uuid",
    "category",
    "length_m",
    "width_m",
    "height_m",
    *_POSE_COLUMNS,
    "num_interior_pts",
)


def body_kind(category: str) -> str | None:
    """The :class:`BodyMotion` kind for an Argoverse 2 category, ``None`` if it cannot move.

    Trailers are left out on purpose: they move only with (and rigidly near) a truck cab.
    """
    return _KIND_OF_CATEGORY.get(category)


# --------------------------------------------------------------------------------------
# records
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Av2Track:
    """One annotated object track, in the city frame.

    Attributes
    ----------
    uuid:
        ``track_uuid`` as written in the annotations.
    category:
        Argoverse 2 category (``REGULAR_VEHICLE``, ``PEDESTRIAN``, ...).
    size_lwh:
        ``(3,)`` cuboid length, width, height in metres (along the cuboid's ``x, y, z``).
    stamps_ns:
        ``(K,)`` int64, strictly increasing annotation stamps (10 Hz, gaps possible).
    quat_xyzw:
        ``(K, 4)`` cuboid orientation in the city frame (cuboid -> city).
    position:
        ``(K, 3)`` cuboid centre in the city frame, metres.
    num_interior_pts:
        ``(K,)`` int64, lidar returns inside the cuboid at each stamp.
    """

    uuid: str
    category: str
    size_lwh: F64
    stamps_ns: I64
    quat_xyzw: F64
    position: F64
    num_interior_pts: I64

    @property
    def frames(self) -> int:
        """Number of annotated stamps."""
        return int(self.stamps_ns.shape[0])

    @property
    def displacement_m(self) -> float:
        """Extent of the city-frame centre path: diagonal of its bounding box, metres."""
        return float(np.linalg.norm(np.ptp(self.position, axis=0)))

    @property
    def speed_mps(self) -> float:
        """Typical speed: median over 1 s windows of the city displacement per second."""
        k = 10 if self.frames > 10 else self.frames - 1
        if k <= 0:
            return 0.0
        dp = np.linalg.norm(self.position[k:] - self.position[:-k], axis=1)
        dt = (self.stamps_ns[k:] - self.stamps_ns[:-k]).astype(np.float64) * 1e-9
        return float(np.median(dp / dt))


@dataclass(frozen=True, eq=False)
class Av2Sweep:
    """One lidar sweep moved into the city frame.

    Attributes
    ----------
    stamp_ns:
        Sweep timestamp (the file name).
    points_city:
        ``(P, 3)`` returns in the city frame, metres.
    points_ego:
        ``(P, 3)`` the same returns in the ego frame at ``stamp_ns``, as stored.
    """

    stamp_ns: int
    points_city: F64
    points_ego: F64


@dataclass(frozen=True, eq=False)
class Av2Sensor:
    """A calibrated sensor: its pose in the ego frame (sensor -> ego).

    Attributes
    ----------
    name:
        ``sensor_name`` (``ring_front_center``, ``up_lidar``, ...).
    quat_xyzw:
        ``(4,)`` orientation, sensor -> ego.
    position:
        ``(3,)`` sensor origin in the ego frame, metres.
    """

    name: str
    quat_xyzw: F64
    position: F64


@dataclass(frozen=True, eq=False)
class Av2Log:
    """An Argoverse 2 log: ego poses, object tracks and lidar sweeps, all in the city frame.

    Attributes
    ----------
    log_id:
        The log directory's name.
    path:
        The log directory.
    ego_stamps_ns:
        ``(N,)`` int64, strictly increasing ego pose stamps (about 170 Hz).
    ego_quat_xyzw:
        ``(N, 4)`` ego orientation in the city (ego -> city).
    ego_position:
        ``(N, 3)`` ego origin (rear axle centre) in the city, metres.
    annotation_stamps_ns:
        ``(M,)`` int64, the distinct annotation stamps (the 10 Hz lidar frames).
    tracks:
        Object tracks, sorted by uuid; the ego vehicle's own track (``EGO_VEHICLE``, in
        ``annotations_with_ego.feather``) is left out.
    sweeps:
        Lidar sweeps, by stamp (may be empty).
    sensors:
        Calibrated sensors (empty without ``calibration/``).
    ego_size_lwh:
        ``(3,)`` the ego vehicle's cuboid where annotated, else a typical car's.
    """

    log_id: str
    path: Path
    ego_stamps_ns: I64
    ego_quat_xyzw: F64
    ego_position: F64
    annotation_stamps_ns: I64
    tracks: tuple[Av2Track, ...]
    sweeps: tuple[Av2Sweep, ...]
    sensors: tuple[Av2Sensor, ...]
    ego_size_lwh: F64

    def ego_pose_at(self, stamps_ns: I64) -> tuple[F64, F64]:
        """Ego pose at arbitrary stamps: linear positions, SLERP rotations.

        Parameters
        ----------
        stamps_ns:
            ``(K,)`` int64 stamps inside ``[ego_stamps_ns[0], ego_stamps_ns[-1]]``.

        Returns
        -------
        quat_xyzw, position:
            ``(K, 4)`` ego -> city orientation, ``(K, 3)`` ego origin in the city.
        """
        return _interpolate_poses(
            self.ego_stamps_ns,
            self.ego_quat_xyzw,
            self.ego_position,
            np.asarray(stamps_ns, dtype=np.int64),
            what=f"{self.path}: ego poses",
        )

    def sensor(self, name: str) -> Av2Sensor | None:
        """The calibrated sensor called ``name``, or ``None``."""
        for s in self.sensors:
            if s.name == name:
                return s
        return None

    def track(self, uuid_prefix: str) -> Av2Track:
        """The one track whose uuid starts with ``uuid_prefix`` (``KeyError`` otherwise)."""
        hits = [t for t in self.tracks if t.uuid.startswith(uuid_prefix)]
        if len(hits) != 1:
            raise KeyError(f"{uuid_prefix!r}: {len(hits)} tracks match")
        return hits[0]


# --------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------


def default_av2_root() -> Path | None:
    """Where the Argoverse 2 logs are: ``$BGRERUN_REAL_DATA/av2``, else ``../shared/data/real/av2``.

    The second path is relative to the project root (the directory holding ``bgrerun/``).
    Returns ``None`` if the folder does not exist.
    """
    env = os.environ.get("BGRERUN_REAL_DATA")
    if env:
        root = Path(env) / "av2"
    else:
        root = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real" / "av2"
    return root if root.is_dir() else None


def _read_table(path: Path, columns: Sequence[str]) -> dict[str, NDArray[np.generic]]:
    """Read ``columns`` of a feather file into numpy arrays (``ValueError`` when malformed)."""
    try:
        table = feather.read_table(path)
    except (OSError, pa.ArrowException) as err:
        msg = f"{path}: not a readable feather file ({err})"
        raise ValueError(msg) from err
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        msg = f"{path}: missing column(s) {missing}; has {table.column_names}"
        raise ValueError(msg)
    if table.num_rows == 0:
        msg = f"{path}: no rows"
        raise ValueError(msg)
    out: dict[str, NDArray[np.generic]] = {}
    for c in columns:
        col = table.column(c)
        if col.null_count:
            msg = f"{path}: column {c!r} has {col.null_count} null value(s)"
            raise ValueError(msg)
        out[c] = np.array(col.to_numpy(zero_copy_only=False))
    return out


def _float_columns(path: Path, cols: dict[str, NDArray[np.generic]], names: Sequence[str]) -> F64:
    """Stack numeric columns into a float64 ``(N, len(names))`` array, all finite."""
    try:
        arr = np.stack([np.asarray(cols[n], dtype=np.float64) for n in names], axis=1)
    except (TypeError, ValueError) as err:
        msg = f"{path}: columns {list(names)} are not numeric ({err})"
        raise ValueError(msg) from err
    if not np.isfinite(arr).all():
        bad = [n for i, n in enumerate(names) if not np.isfinite(arr[:, i]).all()]
        msg = f"{path}: non-finite values in column(s) {bad}"
        raise ValueError(msg)
    return arr


def _int_column(path: Path, cols: dict[str, NDArray[np.generic]], name: str) -> I64:
    values = cols[name]
    if not np.issubdtype(values.dtype, np.integer):
        msg = f"{path}: column {name!r} must be integer, got {values.dtype}"
        raise ValueError(msg)
    return np.asarray(values, dtype=np.int64)


def _quat_xyzw(path: Path, wxyz: F64) -> F64:
    """``(N, 4)`` scalar-first quaternions -> unit ``x, y, z, w`` (``ValueError`` if not unit)."""
    norm = np.linalg.norm(wxyz, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-3)
    if bad.size:
        msg = f"{path}: quaternion of row {int(bad[0])} has norm {norm[bad[0]]:.6f}, expected 1"
        raise ValueError(msg)
    q = wxyz[:, [1, 2, 3, 0]] / norm[:, None]
    return np.ascontiguousarray(q, dtype=np.float64)


def _interpolate_poses(
    stamps_ns: I64, quat_xyzw: F64, position: F64, at_ns: I64, *, what: str
) -> tuple[F64, F64]:
    """Poses at ``at_ns``: linear positions and SLERP rotations between the stamped poses."""
    if at_ns.size and (at_ns.min() < stamps_ns[0] or at_ns.max() > stamps_ns[-1]):
        msg = (
            f"{what}: stamps [{int(at_ns.min())}, {int(at_ns.max())}] outside the pose range "
            f"[{int(stamps_ns[0])}, {int(stamps_ns[-1])}]"
        )
        raise ValueError(msg)
    t0 = stamps_ns[0]
    times = (stamps_ns - t0).astype(np.float64)
    query = (at_ns - t0).astype(np.float64)
    if stamps_ns.shape[0] == 1:
        n = at_ns.shape[0]
        return np.repeat(quat_xyzw, n, axis=0), np.repeat(position, n, axis=0)
    pos = np.stack([np.interp(query, times, position[:, a]) for a in range(3)], axis=1)
    quat = Slerp(times, Rotation.from_quat(quat_xyzw))(query).as_quat()
    # exact stamps keep the stored pose bit for bit
    j = np.searchsorted(stamps_ns, at_ns)
    j = np.minimum(j, stamps_ns.shape[0] - 1)
    hit = stamps_ns[j] == at_ns
    pos[hit] = position[j[hit]]
    quat[hit] = quat_xyzw[j[hit]]
    return np.ascontiguousarray(quat, dtype=np.float64), np.ascontiguousarray(pos)


def _load_ego(path: Path) -> tuple[I64, F64, F64]:
    cols = _read_table(path, ("timestamp_ns", *_POSE_COLUMNS))
    stamps = _int_column(path, cols, "timestamp_ns")
    vals = _float_columns(path, cols, _POSE_COLUMNS)
    order = np.argsort(stamps, kind="stable")
    stamps, vals = stamps[order], vals[order]
    dup = np.flatnonzero(np.diff(stamps) == 0)
    if dup.size:
        msg = f"{path}: duplicate ego pose stamp {int(stamps[dup[0]])}"
        raise ValueError(msg)
    return stamps, _quat_xyzw(path, vals[:, :4]), np.ascontiguousarray(vals[:, 4:])


def _load_sensors(path: Path) -> tuple[Av2Sensor, ...]:
    cols = _read_table(path, ("sensor_name", *_POSE_COLUMNS))
    vals = _float_columns(path, cols, _POSE_COLUMNS)
    quats = _quat_xyzw(path, vals[:, :4])
    names = [str(n) for n in cols["sensor_name"]]
    return tuple(
        Av2Sensor(name=n, quat_xyzw=quats[i], position=vals[i, 4:].copy())
        for i, n in enumerate(names)
    )


@dataclass(frozen=True, eq=False)
class _EgoPoses:
    stamps: I64
    quat: F64
    pos: F64


def _load_sweep(path: Path, log: _EgoPoses) -> Av2Sweep:
    try:
        stamp = int(path.stem)
    except ValueError as err:
        msg = f"{path}: lidar file name must be the sweep's timestamp in ns"
        raise ValueError(msg) from err
    cols = _read_table(path, ("x", "y", "z"))
    xyz = _float_columns(path, cols, ("x", "y", "z"))
    q, t = _interpolate_poses(
        log.stamps, log.quat, log.pos, np.array([stamp], dtype=np.int64), what=str(path)
    )
    city = Rotation.from_quat(q[0]).apply(xyz) + t[0]
    return Av2Sweep(stamp_ns=stamp, points_city=np.asarray(city, dtype=np.float64), points_ego=xyz)


def load_av2_log(log_dir: str | Path) -> Av2Log:
    """Read one Argoverse 2 log directory.

    Reads ``city_SE3_egovehicle.feather``, ``annotations.feather`` (or
    ``annotations_with_ego.feather``), and where present ``sensors/lidar/*.feather`` and
    ``calibration/egovehicle_SE3_sensor.feather``. Cuboid poses and lidar points are moved
    from the ego frame at their stamp into the city frame (ego pose interpolated: linear +
    SLERP; the annotation stamps coincide with ego pose stamps in these logs).

    Parameters
    ----------
    log_dir:
        The log directory (its name is the log id).

    Returns
    -------
    Av2Log

    Raises
    ------
    FileNotFoundError
        The directory, the ego poses or the annotations are missing.
    ValueError
        A file is malformed: unreadable, missing columns, nulls, non-finite values,
        non-unit quaternions, duplicate stamps, stamps outside the ego pose range,
        or a track whose size or category changes.
    """
    d = Path(log_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: not an Argoverse 2 log directory")
    ego_path = d / "city_SE3_egovehicle.feather"
    if not ego_path.is_file():
        raise FileNotFoundError(f"{ego_path}: missing")
    ann_path = next(
        (p for p in (d / "annotations.feather", d / "annotations_with_ego.feather") if p.is_file()),
        None,
    )
    if ann_path is None:
        raise FileNotFoundError(f"{d}: no annotations.feather or annotations_with_ego.feather")
    ego_stamps, ego_quat, ego_pos = _load_ego(ego_path)
    ego = _EgoPoses(ego_stamps, ego_quat, ego_pos)

    cols = _read_table(ann_path, _ANNOTATION_COLUMNS)
    stamps = _int_column(ann_path, cols, "timestamp_ns")
    interior = _int_column(ann_path, cols, "num_interior_pts")
    size = _float_columns(ann_path, cols, ("length_m", "width_m", "height_m"))
    pose = _float_columns(ann_path, cols, _POSE_COLUMNS)
    q_obj = _quat_xyzw(ann_path, pose[:, :4])
    uuids = np.asarray(cols["track_uuid"]).astype(str)
    cats = np.asarray(cols["category"]).astype(str)
    if (size <= 0).any():
        msg = f"{ann_path}: cuboid sizes must be positive"
        raise ValueError(msg)
    q_ego, t_ego = _interpolate_poses(
        ego_stamps, ego_quat, ego_pos, stamps, what=f"{ann_path}: annotation stamps vs ego poses"
    )
    r_ego = Rotation.from_quat(q_ego)
    q_city = (r_ego * Rotation.from_quat(q_obj)).as_quat()
    p_city = r_ego.apply(pose[:, 4:]) + t_ego

    tracks: list[Av2Track] = []
    ego_size = np.array([4.877, 2.0, 1.473])
    order = np.lexsort((stamps, uuids))
    uuids_sorted = uuids[order]
    bounds = np.flatnonzero(np.r_[True, uuids_sorted[1:] != uuids_sorted[:-1], True])
    for a, b in itertools.pairwise(bounds):
        rows = order[a:b]
        uid = str(uuids[rows[0]])
        if np.unique(cats[rows]).shape[0] != 1:
            msg = f"{ann_path}: track {uid} changes category"
            raise ValueError(msg)
        if np.ptp(size[rows], axis=0).max() > 1e-6:
            msg = f"{ann_path}: track {uid} changes size"
            raise ValueError(msg)
        st = stamps[rows]
        if (np.diff(st) == 0).any():
            msg = f"{ann_path}: track {uid} has two rows at one stamp"
            raise ValueError(msg)
        if cats[rows[0]] == _EGO_CATEGORY:
            ego_size = size[rows[0]].copy()
            continue
        tracks.append(
            Av2Track(
                uuid=uid,
                category=str(cats[rows[0]]),
                size_lwh=size[rows[0]].copy(),
                stamps_ns=st.copy(),
                quat_xyzw=np.ascontiguousarray(q_city[rows]),
                position=np.ascontiguousarray(p_city[rows]),
                num_interior_pts=interior[rows].copy(),
            )
        )

    sensors: tuple[Av2Sensor, ...] = ()
    calib = d / "calibration" / "egovehicle_SE3_sensor.feather"
    if calib.is_file():
        sensors = _load_sensors(calib)
    lidar_dir = d / "sensors" / "lidar"
    sweeps = (
        tuple(_load_sweep(p, ego) for p in sorted(lidar_dir.glob("*.feather")))
        if lidar_dir.is_dir()
        else ()
    )
    return Av2Log(
        log_id=d.name,
        path=d,
        ego_stamps_ns=ego_stamps,
        ego_quat_xyzw=ego_quat,
        ego_position=ego_pos,
        annotation_stamps_ns=np.unique(stamps),
        tracks=tuple(tracks),
        sweeps=sweeps,
        sensors=sensors,
        ego_size_lwh=ego_size,
    )


# --------------------------------------------------------------------------------------
# scene building
# --------------------------------------------------------------------------------------


def sample_cuboid_surface(
    size_lwh: F64, count: int, rng: np.random.Generator, *, bottom: bool = False
) -> F64:
    """Points uniformly spread (by area) on a cuboid's faces, in the cuboid frame.

    Parameters
    ----------
    size_lwh:
        ``(3,)`` extents along ``x, y, z``; the cuboid is centred on the origin.
    count:
        Number of points.
    rng:
        Seeded generator.
    bottom:
        Whether the bottom face (``z = -h/2``, unseen from a camera) gets points too.

    Returns
    -------
    ``(count, 3)`` float64.
    """
    size = np.asarray(size_lwh, dtype=np.float64)
    l, w, h = size  # noqa: E741
    # faces: -x, +x, -y, +y, -z, +z
    areas = np.array([w * h, w * h, l * h, l * h, l * w if bottom else 0.0, l * w])
    face = rng.choice(6, size=count, p=areas / areas.sum())
    pts = rng.uniform(-0.5, 0.5, size=(count, 3)) * size
    axis = face // 2
    sign = np.where(face % 2 == 1, 0.5, -0.5)
    pts[np.arange(count), axis] = sign * size[axis]
    return pts


def _inside_cuboids(
    points: F64, quats_xyzw: F64, centres: F64, sizes: F64, *, margin: float
) -> Bool:
    """Whether each point lies in any of the cuboids (enlarged by ``margin`` on each side)."""
    inside = np.zeros(points.shape[0], dtype=bool)
    for q, c, s in zip(quats_xyzw, centres, sizes, strict=True):
        local = Rotation.from_quat(q).inv().apply(points - c)
        inside |= (np.abs(local) <= s / 2.0 + margin).all(axis=1)
    return inside


@dataclass(frozen=True, eq=False)
class _Candidate:
    track: Av2Track
    kind: str
    visible: Bool  # over the scene frames
    depth_m: float  # median camera distance while visible
    interior: float  # median num_interior_pts

    @property
    def common(self) -> int:
        return int(self.visible.sum())

    @property
    def vehicle(self) -> bool:
        return self.kind in _VEHICLE_KINDS


@dataclass(frozen=True, eq=False)
class _Frames:
    stamps: I64
    cam_quat: F64  # camera -> city
    cam_pos: F64  # camera centre, city
    ego_quat: F64
    ego_pos: F64
    mount: str


def _camera_frames(log: Av2Log, frame_stride: int, camera_sensor: str) -> _Frames:
    stamps = log.annotation_stamps_ns[::frame_stride].copy()
    ego_q, ego_p = log.ego_pose_at(stamps)
    sensor = log.sensor(camera_sensor)
    if sensor is not None:
        mount_q, mount_p, mount = sensor.quat_xyzw, sensor.position, camera_sensor
    else:
        mount_q, mount_p, mount = DEFAULT_CAMERA_QUAT_XYZW, DEFAULT_CAMERA_POSITION, "default"
    r_ego = Rotation.from_quat(ego_q)
    cam_q = (r_ego * Rotation.from_quat(mount_q)).as_quat()
    cam_p = r_ego.apply(mount_p) + ego_p
    return _Frames(stamps, cam_q, np.asarray(cam_p), ego_q, ego_p, mount)


def _track_on_frames(track: Av2Track, stamps: I64) -> tuple[F64, F64, Bool]:
    """A track's pose on every scene frame (interpolated in gaps, held at the ends)."""
    visible = np.isin(stamps, track.stamps_ns)
    clipped = np.clip(stamps, track.stamps_ns[0], track.stamps_ns[-1])
    q, p = _interpolate_poses(
        track.stamps_ns, track.quat_xyzw, track.position, clipped, what=f"track {track.uuid}"
    )
    return q, p, visible


def _candidates(
    log: Av2Log,
    frames: _Frames,
    *,
    min_displacement_m: float,
    min_common_frames: int,
    max_range_m: float,
    min_interior_pts: float,
) -> list[_Candidate]:
    out: list[_Candidate] = []
    for tr in log.tracks:
        kind = body_kind(tr.category)
        if kind is None or tr.displacement_m < min_displacement_m:
            continue
        _, p, vis = _track_on_frames(tr, frames.stamps)
        if vis.sum() < min_common_frames:
            continue
        depth = float(np.median(np.linalg.norm(p[vis] - frames.cam_pos[vis], axis=1)))
        interior = float(np.median(tr.num_interior_pts))
        if depth > max_range_m or interior < min_interior_pts:
            continue
        out.append(_Candidate(tr, kind, vis, depth, interior))
    # prefer long-tracked, then well-observed objects
    out.sort(key=lambda c: (-c.common, -c.interior, c.track.uuid))
    return out


def _co_moving(a: _Candidate, b: _Candidate, stamps: I64, *, within_m: float = 2.5) -> bool:
    """Whether two tracks stay within ``within_m`` of each other (a rider and a bike)."""
    both = a.visible & b.visible
    if both.sum() < 2:
        return False
    _, pa_, _ = _track_on_frames(a.track, stamps)
    _, pb_, _ = _track_on_frames(b.track, stamps)
    return bool(np.linalg.norm(pa_[both] - pb_[both], axis=1).max() < within_m)


def _plan_subsets(
    cands: list[_Candidate],
    stamps: I64,
    *,
    rng: np.random.Generator,
    max_objects: int,
    scenes: int,
) -> list[tuple[_Candidate, ...]]:
    """Object subsets for a log's scenes: the preferred mix first, then seeded variations."""
    if not cands or scenes <= 0 or max_objects <= 0:
        return []

    def compatible(pick: list[_Candidate], c: _Candidate) -> bool:
        return all(c is not p and not _co_moving(c, p, stamps) for p in pick)

    vehicles = [c for c in cands if c.vehicle]
    others = [c for c in cands if not c.vehicle]
    # the preferred subset: the best of each group, then the best remaining
    pick: list[_Candidate] = []
    for group in (vehicles, others):
        if group and len(pick) < max_objects:
            pick.append(group[0])
    for c in cands:
        if len(pick) >= max_objects:
            break
        if compatible(pick, c):
            pick.append(c)
    subsets: list[tuple[_Candidate, ...]] = [tuple(pick)]
    seen = {frozenset(id(c) for c in pick)}
    weights = np.array([float(c.common) for c in cands])
    for _ in range(50 * scenes):
        if len(subsets) >= scenes:
            break
        n_max = min(max_objects, len(cands))
        size = int(rng.integers(min(2, n_max), n_max + 1))
        pick = []
        if vehicles and others and size >= 2:
            pick.append(vehicles[int(rng.integers(len(vehicles)))])
            o = others[int(rng.integers(len(others)))]
            if compatible(pick, o):
                pick.append(o)
        order = rng.choice(len(cands), size=len(cands), replace=False, p=weights / weights.sum())
        for i in order:
            if len(pick) >= size:
                break
            if compatible(pick, cands[int(i)]):
                pick.append(cands[int(i)])
        key = frozenset(id(c) for c in pick)
        if key in seen:
            continue
        seen.add(key)
        subsets.append(tuple(pick))
    return subsets


def _background_points(
    log: Av2Log,
    frames: _Frames,
    count: int,
    rng: np.random.Generator,
    *,
    static_max_m: float,
    max_range_m: float,
) -> tuple[F64, str]:
    """Static-world points in the city frame: lidar returns, or static cuboids and ground."""
    static = [t for t in log.tracks if t.displacement_m < static_max_m and t.frames >= 5]
    if log.sweeps:
        pools: list[F64] = []
        for sw in log.sweeps:
            ego = sw.points_ego
            keep = (ego[:, 0] > 1.0) & (np.linalg.norm(ego, axis=1) < max_range_m)
            # drop returns on anything that moves, and on the ego vehicle itself
            movers = [t for t in log.tracks if t.displacement_m >= static_max_m]
            rows = [
                (t, int(np.searchsorted(t.stamps_ns, sw.stamp_ns)))
                for t in movers
                if sw.stamp_ns in t.stamps_ns
            ]
            if rows:
                keep &= ~_inside_cuboids(
                    sw.points_city,
                    np.array([t.quat_xyzw[j] for t, j in rows]),
                    np.array([t.position[j] for t, j in rows]),
                    np.array([t.size_lwh for t, _ in rows]),
                    margin=0.3,
                )
            ego_box = (np.abs(ego[:, 1]) < log.ego_size_lwh[1] / 2 + 0.3) & (
                ego[:, 0] < log.ego_size_lwh[0] + 0.3
            )
            keep &= ~ego_box
            pools.append(sw.points_city[keep])
        pool = np.concatenate(pools, axis=0)
        pick = rng.choice(pool.shape[0], size=count, replace=count > pool.shape[0])
        n_sw = len(log.sweeps)
        return pool[pick], f"lidar background ({n_sw} sweep{'s' if n_sw > 1 else ''})"
    # no sweep: parked cars, poles, signs ... near the route, and a ground patch ahead
    near = []
    for t in static:
        j = t.frames // 2
        dist = np.linalg.norm(frames.ego_pos - t.position[j], axis=1).min()
        if dist < max_range_m:
            near.append((t, j))
    n_cub = count // 2 if near else 0
    parts: list[F64] = []
    if n_cub:
        areas = np.array([_surface_area(t.size_lwh) for t, _ in near])
        which = rng.choice(len(near), size=n_cub, p=areas / areas.sum())
        for k in np.unique(which):
            t, j = near[int(k)]
            local = sample_cuboid_surface(t.size_lwh, int((which == k).sum()), rng)
            parts.append(Rotation.from_quat(t.quat_xyzw[j]).apply(local) + t.position[j])
    n_ground = count - n_cub
    f = rng.integers(frames.stamps.shape[0], size=n_ground)
    local = np.stack(
        [
            rng.uniform(3.0, 40.0, n_ground),
            rng.uniform(-12.0, 12.0, n_ground),
            np.full(n_ground, GROUND_Z_EGO_M),
        ],
        axis=1,
    )
    parts.append(Rotation.from_quat(frames.ego_quat[f]).apply(local) + frames.ego_pos[f])
    pts = np.concatenate(parts, axis=0)
    return pts[rng.permutation(pts.shape[0])], f"{len(near)} static cuboids + ground background"


def _surface_area(size: F64) -> float:
    l, w, h = (float(v) for v in size)  # noqa: E741
    return 2.0 * (l * w + l * h + w * h)


def _hex(rng: np.random.Generator, n: int = 8) -> str:
    return "".join("0123456789abcdef"[int(i)] for i in rng.integers(16, size=n))


def _balanced_flags(n: int, fraction: float, rng: np.random.Generator) -> list[bool]:
    """``n`` flags, about ``fraction`` of them true (exact up to one), in seeded order."""
    exact = n * fraction
    k = math.floor(exact) + int(rng.random() < exact - math.floor(exact))
    flags = np.zeros(n, dtype=bool)
    flags[:k] = True
    return [bool(v) for v in rng.permutation(flags)]


def _build_scene(
    log: Av2Log,
    frames: _Frames,
    subset: tuple[_Candidate, ...],
    *,
    most_points_wrong: bool,
    rng: np.random.Generator,
    noise: NoiseModel,
    static_max_m: float,
    max_range_m: float,
    background_points: tuple[int, int],
) -> Scene:
    origin = frames.ego_pos[0].copy()  # world = city frame shifted to the first ego position
    n = frames.stamps.shape[0]
    # point counts: objects in proportion to their lidar returns, the background by the flag
    obj_counts = [int(np.clip(round(4.0 * c.interior), 30, 600)) for c in subset]
    bg_count = int(rng.integers(background_points[0], background_points[1] + 1))
    if most_points_wrong:
        j = int(np.argmax(obj_counts))
        obj_counts[j] = max(obj_counts[j], int(bg_count * rng.uniform(1.15, 2.5)))
    else:
        bg_count = max(bg_count, int(max(obj_counts) * rng.uniform(1.15, 2.5)))
    bg_pts, bg_what = _background_points(
        log, frames, bg_count, rng, static_max_m=static_max_m, max_range_m=max_range_m
    )
    bg_name = f"seg-{_hex(rng)}"
    bodies = [
        BodyMotion(
            name=bg_name,
            kind="background",
            quat_xyzw=np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (n, 1)),
            position=np.zeros((n, 3)),
            points_body=bg_pts - origin,
            visible=np.ones(n, dtype=bool),
            heading=False,
            planar=False,
        )
    ]
    parts: list[str] = []
    for c, cnt in zip(subset, obj_counts, strict=True):
        q, p, vis = _track_on_frames(c.track, frames.stamps)
        name = f"seg-{_unique_prefix(log, c.track.uuid)}"
        bodies.append(
            BodyMotion(
                name=name,
                kind=c.kind,
                quat_xyzw=q,
                position=p - origin,
                points_body=sample_cuboid_surface(c.track.size_lwh, cnt, rng),
                visible=vis,
                heading=True,
                planar=True,
            )
        )
        parts.append(
            f"{c.track.category.lower()} {name} moved {c.track.displacement_m:.0f} m "
            f"at {c.track.speed_mps:.1f} m/s, {c.common} frames at {c.depth_m:.0f} m"
        )
    order = rng.permutation(len(bodies))
    bodies = [bodies[int(i)] for i in order]
    yaw = Rotation.from_quat(frames.ego_quat[-1]) * Rotation.from_quat(frames.ego_quat[0]).inv()
    travel = float(np.linalg.norm(frames.ego_pos[-1] - frames.ego_pos[0]))
    description = (
        f"av2 {log.log_id}: ego drove {travel:.0f} m and turned "
        f"{np.rad2deg(yaw.magnitude()):.0f} deg, camera {frames.mount}, {n} frames; "
        f"{'; '.join(parts)}; {bg_what} {bg_name}; "
        f"most points {'NOT ' if most_points_wrong else ''}on the background"
    )
    camera = CameraMotion(
        stamps_ns=frames.stamps.copy(),
        quat_xyzw=frames.cam_quat.copy(),
        position=frames.cam_pos - origin,
        kind="vehicle",
    )
    return reconstruct(
        camera,
        bodies,
        background=bg_name,
        rng=rng,
        noise=noise,
        description=description,
        source=f"av2:{log.log_id}",
    )


def _unique_prefix(log: Av2Log, uuid: str, start: int = 8) -> str:
    """The shortest prefix (at least ``start`` characters) naming one track of the log."""
    for k in range(start, len(uuid) + 1):
        pre = uuid[:k]
        if sum(t.uuid.startswith(pre) for t in log.tracks) == 1:
            return pre.replace("_", "-")
    return uuid


@dataclass(frozen=True, eq=False)
class _Plan:
    log: Av2Log
    frames: _Frames
    subsets: list[tuple[_Candidate, ...]]


def _plan(
    log: Av2Log,
    *,
    rng: np.random.Generator,
    max_objects: int,
    scenes: int,
    min_displacement_m: float,
    min_common_frames: int,
    frame_stride: int,
    max_range_m: float,
    min_interior_pts: float,
    camera_sensor: str,
) -> _Plan:
    if frame_stride < 1:
        msg = f"frame_stride must be >= 1, got {frame_stride}"
        raise ValueError(msg)
    frames = _camera_frames(log, frame_stride, camera_sensor)
    cands = _candidates(
        log,
        frames,
        min_displacement_m=min_displacement_m,
        min_common_frames=min_common_frames,
        max_range_m=max_range_m,
        min_interior_pts=min_interior_pts,
    )
    subsets = _plan_subsets(cands, frames.stamps, rng=rng, max_objects=max_objects, scenes=scenes)
    return _Plan(log, frames, subsets)


def av2_scenes(
    log_dir: str | Path | Av2Log,
    *,
    rng: np.random.Generator,
    noise: NoiseModel,
    max_objects: int = 3,
    scenes: int = 4,
    min_displacement_m: float = 5.0,
    min_common_frames: int = 30,
    frame_stride: int = 1,
    max_range_m: float = 60.0,
    min_interior_pts: float = 5.0,
    static_max_m: float = 1.0,
    most_points_wrong_fraction: float = 0.5,
    background_points: tuple[int, int] = (300, 1500),
    camera_sensor: str = "ring_front_center",
) -> list[Scene]:
    """Multi-body scenes from one Argoverse 2 log (real motion, simulated reconstructions).

    Frames are the annotation stamps (every ``frame_stride``-th). The camera is rigidly
    mounted on the ego vehicle (``camera_sensor``'s calibration, else
    :data:`DEFAULT_CAMERA_QUAT_XYZW` / :data:`DEFAULT_CAMERA_POSITION`). The world is the
    city frame shifted so the first ego position is its origin. Bodies:

    - the background: identity motion, with lidar returns (front half, within
      ``max_range_m``, returns on moving objects and the ego removed) or, without a sweep,
      points on static cuboids (city extent < ``static_max_m``) and on the ground ahead;
    - up to ``max_objects`` tracks that really move (city path extent >=
      ``min_displacement_m``), of a category that can move, annotated on at least
      ``min_common_frames`` frames, at a median camera distance <= ``max_range_m`` and
      with a median ``num_interior_pts`` >= ``min_interior_pts``. Body frame = cuboid
      frame; points on the cuboid surface, ``4 num_interior_pts`` of them (30 to 600,
      more for the object that outnumbers the background, see below);
      ``visible`` = annotated; ``heading`` and ``planar`` set. No two of them co-move.

    The first scene takes the longest-tracked vehicle and non-vehicle (pedestrian, bike)
    and fills up with the longest-tracked rest; the others are seeded variations (2 to
    ``max_objects`` objects, a vehicle and a non-vehicle where both exist). In about
    ``most_points_wrong_fraction`` of the scenes an object gets more points than the
    background (the "most points" baseline is then wrong).

    Parameters
    ----------
    log_dir:
        A log directory, or an already loaded :class:`Av2Log`.
    rng:
        Seeded generator; the only source of randomness.
    noise:
        Reconstruction noise (``NOISE_TIERS[...]``).
    max_objects, scenes:
        Objects per scene (at most) and scenes per log (at most; fewer when the log has
        too few distinct subsets, none without a moving track).
    min_displacement_m, min_common_frames, frame_stride, max_range_m, min_interior_pts:
        Object selection and frame subsampling, see above.
    static_max_m:
        City path extent below which a track is static (background, not removed from lidar).
    most_points_wrong_fraction:
        Fraction of scenes where the background does not hold the most points.
    background_points:
        Range of the background's point count.
    camera_sensor:
        Calibrated sensor the camera sits at, where the log has calibration.

    Returns
    -------
    list[Scene]
        ``truth.description`` names the log, objects (category, displacement, speed,
        frames, depth) and background; the provenance path is ``av2:<log-id>``.
    """
    log = log_dir if isinstance(log_dir, Av2Log) else load_av2_log(log_dir)
    plan = _plan(
        log,
        rng=rng,
        max_objects=max_objects,
        scenes=scenes,
        min_displacement_m=min_displacement_m,
        min_common_frames=min_common_frames,
        frame_stride=frame_stride,
        max_range_m=max_range_m,
        min_interior_pts=min_interior_pts,
        camera_sensor=camera_sensor,
    )
    flags = _balanced_flags(len(plan.subsets), most_points_wrong_fraction, rng)
    return [
        _build_scene(
            log,
            plan.frames,
            subset,
            most_points_wrong=flag,
            rng=rng,
            noise=noise,
            static_max_m=static_max_m,
            max_range_m=max_range_m,
            background_points=background_points,
        )
        for subset, flag in zip(plan.subsets, flags, strict=True)
    ]


def all_av2_scenes(
    root: str | Path | None = None,
    *,
    seed: int,
    noise: NoiseModel,
    scenes_per_log: int = 4,
    max_objects: int = 3,
    min_displacement_m: float = 5.0,
    min_common_frames: int = 30,
    frame_stride: int = 1,
    max_range_m: float = 60.0,
    min_interior_pts: float = 5.0,
    static_max_m: float = 1.0,
    most_points_wrong_fraction: float = 0.5,
    background_points: tuple[int, int] = (300, 1500),
    camera_sensor: str = "ring_front_center",
) -> list[Scene]:
    """Scenes from every log under ``root`` (sorted by log id), deterministic for ``seed``.

    Each log gets its own generator (``default_rng([seed, index])``), so a log's scenes do
    not depend on the other logs; the "most points" flags are balanced over all scenes
    together (exact up to one).

    Parameters
    ----------
    root:
        Folder of log directories; default :func:`default_av2_root`.
    seed:
        Seed of everything random (non-negative).
    noise:
        Reconstruction noise.
    scenes_per_log:
        ``scenes`` of :func:`av2_scenes`.
    max_objects, min_displacement_m, min_common_frames, frame_stride, max_range_m, \
min_interior_pts, static_max_m, most_points_wrong_fraction, background_points, camera_sensor:
        As in :func:`av2_scenes`.

    Returns
    -------
    list[Scene]

    Raises
    ------
    FileNotFoundError
        No root given and no default data folder, or ``root`` holds no log.
    """
    base = Path(root) if root is not None else default_av2_root()
    if base is None:
        msg = "no Argoverse 2 data: set BGRERUN_REAL_DATA or provide ../shared/data/real/av2"
        raise FileNotFoundError(msg)
    logs = sorted(p for p in base.iterdir() if (p / "city_SE3_egovehicle.feather").is_file())
    if not logs:
        raise FileNotFoundError(f"{base}: no Argoverse 2 log directories")
    rngs = [np.random.default_rng([seed, i]) for i in range(len(logs))]
    plans = [
        _plan(
            load_av2_log(p),
            rng=r,
            max_objects=max_objects,
            scenes=scenes_per_log,
            min_displacement_m=min_displacement_m,
            min_common_frames=min_common_frames,
            frame_stride=frame_stride,
            max_range_m=max_range_m,
            min_interior_pts=min_interior_pts,
            camera_sensor=camera_sensor,
        )
        for p, r in zip(logs, rngs, strict=True)
    ]
    total = sum(len(p.subsets) for p in plans)
    flag_rng = np.random.default_rng([seed, len(logs), 0xF1A6])
    flags = iter(_balanced_flags(total, most_points_wrong_fraction, flag_rng))
    return [
        _build_scene(
            plan.log,
            plan.frames,
            subset,
            most_points_wrong=next(flags),
            rng=r,
            noise=noise,
            static_max_m=static_max_m,
            max_range_m=max_range_m,
            background_points=background_points,
        )
        for plan, r in zip(plans, rngs, strict=True)
        for subset in plan.subsets
    ]
