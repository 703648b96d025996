"""Simulated multi-body scenes with ground truth.

A scene is built from true world motion (a camera and rigid bodies, one of them the
static background) and turned into what a multi-body SfM pipeline would write: per body,
the camera's pose in that body's own reconstruction, known only up to a similarity
(scale, rotation, offset) of its own, with noise, outliers and partial visibility.

:func:`reconstruct` is that step; every scene generator (hand-held, orbiting, driving,
the Argoverse 2 derived scenes) describes world motion and calls it.

The ground truth relative scale of object ``k`` is ``m_k = s_bg / s_k``: the factor that
brings ``k``'s reconstruction, in the units the recording gives, into the background's
units (``docs/method.md``: ``x(m) = t_h - m u``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from readers.records import Provenance, Recording, SegmentTrack

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class CameraMotion:
    """The true camera path in the world.

    Attributes
    ----------
    stamps_ns:
        ``(N,)`` int64 strictly increasing.
    quat_xyzw:
        ``(N, 4)`` camera orientation in the world (camera -> world).
    position:
        ``(N, 3)`` camera centre in the world, metres.
    kind:
        Label of the path family (``hand-held``, ``orbit``, ``follow``, ``vehicle``, ...).
    """

    stamps_ns: I64
    quat_xyzw: F64
    position: F64
    kind: str = "camera"


@dataclass(frozen=True, eq=False)
class BodyMotion:
    """One rigid body's true motion in the world (the background has identity motion).

    Attributes
    ----------
    name:
        Segment name for the body.
    kind:
        ``background``, ``car``, ``person``, ``stairs``, ``ball``, ``drone``, ...
    quat_xyzw:
        ``(N, 4)`` body orientation in the world (body -> world), one row per camera frame.
    position:
        ``(N, 3)`` body origin in the world.
    points_body:
        ``(P, 3)`` the body's 3D points in its own frame.
    visible:
        ``(N,)`` whether the body is tracked at each camera frame.
    heading:
        Whether the body obeys the heading constraint (moves along its own frontal axis).
    planar:
        Whether the body's motion is planar (ground, stairs plane).
    """

    name: str
    kind: str
    quat_xyzw: F64
    position: F64
    points_body: F64
    visible: Bool
    heading: bool = False
    planar: bool = False


@dataclass(frozen=True, slots=True)
class NoiseModel:
    """Noise added to each reconstruction, relative to the body's viewing depth.

    Attributes
    ----------
    position_rel:
        Std of camera-centre noise as a fraction of the median camera-to-body distance.
    rotation_deg:
        Std of rotation noise per axis, degrees.
    points_rel:
        Std of 3D point noise as a fraction of the median camera-to-body distance.
    outlier_rate:
        Fraction of frames with a gross pose error.
    outlier_rel:
        Size of a gross position error, as a fraction of the median distance.
    drift_rel:
        Scale drift of each reconstruction over the whole sequence (0.02 = 2 %).
    name:
        Tier name (``clean``, ``realistic``, ``hard``).
    """

    position_rel: float = 0.0
    rotation_deg: float = 0.0
    points_rel: float = 0.0
    outlier_rate: float = 0.0
    outlier_rel: float = 0.5
    drift_rel: float = 0.0
    name: str = "clean"


NOISE_TIERS: dict[str, NoiseModel] = {
    "clean": NoiseModel(name="clean"),
    "realistic": NoiseModel(
        position_rel=0.004,
        rotation_deg=0.15,
        points_rel=0.005,
        outlier_rate=0.01,
        outlier_rel=0.3,
        drift_rel=0.01,
        name="realistic",
    ),
    "hard": NoiseModel(
        position_rel=0.012,
        rotation_deg=0.5,
        points_rel=0.01,
        outlier_rate=0.03,
        outlier_rel=0.5,
        drift_rel=0.03,
        name="hard",
    ),
}


@dataclass(frozen=True, eq=False)
class SceneTruth:
    """What a perfect analysis would report for a scene.

    Attributes
    ----------
    background:
        Name of the background segment (for a split background: one of its parts).
    relative_scale:
        Per non-background segment, the true ``m`` in the recording's units.
    kinds:
        Per segment, the body kind.
    co_moving:
        Groups of segment names that move rigidly together (each of size >= 2).
    description:
        One-line human description of the scene.
    tier:
        Noise tier name.
    camera_kind:
        Camera path family.
    """

    background: str
    relative_scale: dict[str, float]
    kinds: dict[str, str]
    co_moving: tuple[tuple[str, ...], ...] = ()
    description: str = ""
    tier: str = "clean"
    camera_kind: str = "camera"


@dataclass(frozen=True, eq=False)
class Scene:
    """A simulated recording and its ground truth."""

    recording: Recording
    truth: SceneTruth
    camera: CameraMotion
    bodies: tuple[BodyMotion, ...] = field(default=())
    #: Per body, which of its ``points_body`` its reconstruction kept (in the segment's
    #: order), when it kept a subset; the rendered images draw exactly those.
    kept_points: dict[str, NDArray[np.int64]] = field(default_factory=dict)


def random_rotation(rng: np.random.Generator) -> Rotation:
    """A uniformly random rotation."""
    return Rotation.random(random_state=rng)


def reconstruct(
    camera: CameraMotion,
    bodies: tuple[BodyMotion, ...] | list[BodyMotion],
    *,
    background: str,
    rng: np.random.Generator,
    noise: NoiseModel | str | None = None,
    point_counts: dict[str, int] | None = None,
    co_moving: tuple[tuple[str, ...], ...] = (),
    scale_range: tuple[float, float] = (0.05, 20.0),
    description: str = "",
    source: str = "synthetic",
) -> Scene:
    """Turn true world motion into per-segment reconstructions with unknown similarities.

    For every body ``k`` the camera's pose in the body frame is
    ``R = R_b^T R_c``, ``t = R_b^T (C - p_b)``; a random similarity
    ``(s_k, Q_k, d_k)`` is applied (``t' = s_k Q_k t + d_k``, ``R' = Q_k R``), then noise.

    Parameters
    ----------
    camera:
        The true camera path (``N`` frames).
    bodies:
        All bodies, the background included (identity motion).
    background:
        Name of the background body.
    rng:
        Seeded generator; the only source of randomness.
    noise:
        Noise model or a tier name of :data:`NOISE_TIERS` (default: none).
    point_counts:
        Per body, how many points its reconstruction keeps (default: all of ``points_body``).
    co_moving:
        Groups of bodies that move rigidly together, recorded in the truth.
    scale_range:
        Range of the log-uniform random reconstruction scales ``s_k``.
    description, source:
        Free text for the truth and the provenance.

    Returns
    -------
    Scene
    """
    nm = NOISE_TIERS[noise] if isinstance(noise, str) else (noise or NoiseModel())
    stamps = camera.stamps_ns
    n = stamps.shape[0]
    r_cam = Rotation.from_quat(camera.quat_xyzw)
    segments: list[SegmentTrack] = []
    scales: dict[str, float] = {}
    lo, hi = np.log(scale_range[0]), np.log(scale_range[1])
    kept: dict[str, NDArray[np.int64]] = {}
    for body in bodies:
        if body.quat_xyzw.shape != (n, 4) or body.position.shape != (n, 3):
            msg = f"body {body.name!r}: motion must have {n} frames"
            raise ValueError(msg)
        r_body = Rotation.from_quat(body.quat_xyzw)
        r_rel = r_body.inv() * r_cam
        t_rel = r_body.inv().apply(camera.position - body.position)
        # the body's scene points as seen: depth scale for the noise
        centroid_body = body.points_body.mean(axis=0) if body.points_body.shape[0] else np.zeros(3)
        vis = np.asarray(body.visible, dtype=bool)
        depth = (float(np.median(np.linalg.norm(t_rel[vis] - centroid_body, axis=1)))
                 if vis.any() else 1.0)
        depth = max(depth, 1e-6)
        s_k = float(np.exp(rng.uniform(lo, hi)))
        q_k = random_rotation(rng)
        d_k = rng.normal(0.0, 3.0, size=3) * s_k
        scales[body.name] = s_k
        idx = np.flatnonzero(vis)
        t_seg = t_rel[idx]
        r_seg = r_rel[idx]
        if nm.drift_rel > 0:
            sign = rng.choice([-1.0, 1.0])
            ramp = 1.0 + nm.drift_rel * sign * np.linspace(0.0, 1.0, idx.shape[0])
            t_seg = centroid_body + (t_seg - centroid_body) * ramp[:, None]
        if nm.position_rel > 0:
            t_seg = t_seg + rng.normal(0.0, nm.position_rel * depth, size=t_seg.shape)
        if nm.rotation_deg > 0:
            rv = np.deg2rad(rng.normal(0.0, nm.rotation_deg, size=(idx.shape[0], 3)))
            r_seg = Rotation.from_rotvec(rv) * r_seg
        if nm.outlier_rate > 0 and idx.shape[0] > 0:
            bad = rng.random(idx.shape[0]) < nm.outlier_rate
            kick = rng.normal(0.0, nm.outlier_rel * depth, size=(int(bad.sum()), 3))
            t_seg = t_seg.copy()
            t_seg[bad] += kick
        pts = body.points_body
        count = None if point_counts is None else point_counts.get(body.name)
        if count is not None and pts.shape[0] > 0:
            pick = rng.choice(pts.shape[0], size=count, replace=count > pts.shape[0])
            pts = pts[pick]
            kept[body.name] = np.asarray(pick, dtype=np.int64)
        if nm.points_rel > 0 and pts.shape[0] > 0:
            pts = pts + rng.normal(0.0, nm.points_rel * depth, size=pts.shape)
        position = s_k * q_k.apply(t_seg) + d_k
        quat = (q_k * r_seg).as_quat()
        points = s_k * q_k.apply(pts) + d_k if pts.shape[0] else np.zeros((0, 3))
        segments.append(
            SegmentTrack(
                name=body.name,
                pose_topic=f"/sfm/{body.name}/camera_pose",
                points_topic=f"/sfm/{body.name}/points",
                frame_id=body.name,
                stamps_ns=stamps[idx].astype(np.int64),
                quat_xyzw=np.ascontiguousarray(quat, dtype=np.float64),
                position=np.ascontiguousarray(position, dtype=np.float64),
                points=np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3),
            )
        )
    s_bg = scales[background]
    truth = SceneTruth(
        background=background,
        relative_scale={k: s_bg / s for k, s in scales.items() if k != background},
        kinds={b.name: b.kind for b in bodies},
        co_moving=co_moving,
        description=description,
        tier=nm.name,
        camera_kind=camera.kind,
    )
    prov = Provenance(
        path=source,
        container="memory",
        profile="synthetic",
        topics=(),
        start_ns=int(stamps[0]) if n else None,
        end_ns=int(stamps[-1]) if n else None,
    )
    return Scene(
        recording=Recording(provenance=prov, segments=tuple(segments)),
        truth=truth,
        camera=camera,
        bodies=tuple(bodies),
        kept_points=kept,
    )


def write_scene(scene: Scene, path: str | Path, *, layout: str = "mcap-ros2",
                **options: Any) -> Path:
    """Write a scene's segments as a recording in any reader layout.

    A thin wrapper over :func:`bgrerun.synth.writers.write_recording` (``layout``: ``mcap-ros2``,
    ``mcap-ros1``, ``mcap-json``, ``mcap-protobuf``, ``ros1bag``, ``ros2bag-sqlite3``,
    ``ros2bag-mcap``; further ``options`` such as ``pose_type`` or ``points_type`` are passed
    on). Returns the path written.
    """
    from bgrerun.synth.writers import write_recording

    return write_recording(path, scene.recording.segments, layout=layout, **options)
