"""Decoded samples to a validated :class:`~readers.records.SegmentTrack`.

- stamps: ``header.stamp`` (foxglove ``timestamp``); the log time where a message has no
  stamp, and for a whole topic whose stamps are all zero;
- non-finite positions or quaternions and zero quaternions: :class:`ReaderError` naming the
  file, topic and sample;
- magnitudes outside what the scorer computes with (:data:`MAX_MAGNITUDE`,
  :data:`MIN_MAGNITUDE`): :class:`ReaderError` naming the topic and message, found here at
  the edge rather than as a failed SVD (and LAPACK text) deep in the scorer;
- quaternions normalised (silently when near unit, with a warning otherwise);
- ``segment-in-camera`` poses inverted;
- stamps sorted (stable) and exact duplicates dropped (first kept), with counts in warnings.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from readers.discover import Take
from readers.errors import ReaderError
from readers.records import F64, I64, PoseDirection, SegmentTrack

NEAR_UNIT = 1e-3
"""Quaternions whose norm differs from 1 by more than this are reported."""
ZERO_NORM = 1e-12
MAX_MAGNITUDE = 1e100
"""Largest coordinate a position or point may have. The scorer squares and sums
coordinates (scatter matrices, SVDs); it was measured exact up to 1e150 on a street scene,
and fails near 1e154 (squares overflow); 1e100 leaves room for long recordings."""
MIN_MAGNITUDE = 1e-8
"""A segment whose largest coordinate (positions and points) is below this, and not zero,
is refused: the scorer's tolerances are absolute near 1e-12 (measured: results change for a
scene scaled by 1e-14), so a reconstruction in such units cannot be scored faithfully."""


def invert(quat_xyzw: F64, position: F64) -> tuple[F64, F64]:
    """Inverse poses: ``q^-1`` and ``-R(q)^T t`` for ``(N, 4)`` unit quaternions, ``(N, 3)``."""
    q = quat_xyzw * np.array([-1.0, -1.0, -1.0, 1.0])
    u = q[:, :3]
    w = q[:, 3:4]
    # rotate -t by q (the conjugate): v' = v + 2 w (u x v) + 2 u x (u x v)
    v = -position
    uv = np.cross(u, v)
    rotated = v + 2.0 * w * uv + 2.0 * np.cross(u, uv)
    return np.ascontiguousarray(q), np.ascontiguousarray(rotated)


Where = Callable[[int], tuple[str | None, str]]
"""Names sample ``i`` for an error: ``(topic or None, "sample 3 (message 7)")``."""


def _check_range(path: Path, *, name: str, points_source: str | None, pos: F64, pts: F64,
                 where: Where) -> None:
    """Refuse magnitudes the scorer cannot compute with (module docstring)."""
    mag = np.abs(pos).max(axis=1) if pos.shape[0] else np.zeros(0)
    pmag = np.abs(pts[np.isfinite(pts).all(axis=1)]).max(axis=1) if pts.shape[0] else mag[:0]
    hint = "rescale the reconstruction (any scale will do: each segment's is unknown anyway)"
    if mag.shape[0] and float(mag.max()) > MAX_MAGNITUDE:
        i = int(np.argmax(mag))
        topic, at = where(i)
        raise ReaderError(path, f"segment {name!r}: position {pos[i].tolist()} at {at} "
                          f"is out of range (|x| above {MAX_MAGNITUDE:g} overflows the "
                          f"scorer's arithmetic); {hint}", topic=topic)
    if pmag.shape[0] and float(pmag.max()) > MAX_MAGNITUDE:
        j = int(np.argmax(pmag))
        raise ReaderError(path, f"segment {name!r}: point {j} of the cloud is out of range "
                          f"(|x| = {float(pmag[j]):.3g}, above {MAX_MAGNITUDE:g}, overflows "
                          f"the scorer's arithmetic); {hint}", topic=points_source)
    largest = max(float(mag.max()) if mag.shape[0] else 0.0,
                  float(pmag.max()) if pmag.shape[0] else 0.0)
    if 0.0 < largest < MIN_MAGNITUDE:
        i = int(np.argmax(mag)) if mag.shape[0] else 0
        topic, at = where(i)
        raise ReaderError(path, f"segment {name!r}: every position and point is within "
                          f"{largest:.3g} of the origin (largest at {at}), below the "
                          f"{MIN_MAGNITUDE:g} the scorer resolves; {hint}", topic=topic)


def clean_poses(
    path: Path,
    *,
    name: str,
    pose_source: str,
    points_source: str | None,
    stamps: I64,
    quat: F64,
    pos: F64,
    pts: F64,
    direction: PoseDirection,
    warnings: list[str],
    where: Where,
) -> tuple[I64, F64, F64]:
    """The rules of the module docstring on one segment's samples, whatever they were read
    from (a recording's topics here; a trajectory file or COLMAP model in
    :mod:`readers.sources.tracks`): problems raise, oddities go to ``warnings``. Returns the
    stamps, unit quaternions and positions (camera in segment), sorted and unique."""
    finite = np.isfinite(pos).all(axis=1) & np.isfinite(quat).all(axis=1)
    if not bool(finite.all()):
        i = int(np.argmax(~finite))
        topic, at = where(i)
        raise ReaderError(
            path,
            f"segment {name!r}: non-finite pose at {at}: position {pos[i].tolist()}, "
            f"quaternion {quat[i].tolist()}",
            topic=topic,
        )
    _check_range(path, name=name, points_source=points_source, pos=pos, pts=pts, where=where)
    norms = np.sqrt(np.einsum("ij,ij->i", quat, quat))
    zero = norms < ZERO_NORM
    if bool(zero.any()):
        i = int(np.argmax(zero))
        topic, at = where(i)
        raise ReaderError(path, f"segment {name!r}: zero quaternion at {at}", topic=topic)
    far = np.abs(norms - 1.0) > NEAR_UNIT
    if bool(far.any()):
        worst = float(np.max(np.abs(norms - 1.0)))
        warnings.append(
            f"{pose_source}: {int(far.sum())} of {norms.shape[0]} quaternions far from "
            f"unit norm (up to |norm - 1| = {worst:.3g}); normalised"
        )
    quat = quat / norms[:, None]
    if direction == "segment-in-camera":
        quat, pos = invert(quat, pos)

    n = stamps.shape[0]
    if n > 1:
        unsorted = int((np.diff(stamps) < 0).sum())
        if unsorted:
            order = np.argsort(stamps, kind="stable")
            stamps, quat, pos = stamps[order], quat[order], pos[order]
            warnings.append(f"{pose_source}: stamps out of order at {unsorted} places; sorted")
        dup = np.zeros(n, dtype=bool)
        dup[1:] = stamps[1:] == stamps[:-1]
        if bool(dup.any()):
            ndup = int(dup.sum())
            keep = ~dup
            stamps, quat, pos = stamps[keep], quat[keep], pos[keep]
            warnings.append(
                f"{pose_source}: {ndup} samples with duplicate stamps dropped "
                f"(segment {name!r}, {int(keep.sum())} kept)"
            )
    return stamps, quat, pos


def _all_rows(rows: I64, size: int) -> bool:
    """Whether ``rows`` is ``0, 1, ..., size - 1``."""
    n = int(rows.shape[0])
    if n != size:
        return False
    if n == 0:
        return True
    return int(rows[0]) == 0 and int(rows[-1]) == n - 1 and bool((np.diff(rows) == 1).all())


def build_track(
    path: Path,
    take: Take,
    *,
    direction: PoseDirection,
    warnings: list[str],
) -> SegmentTrack:
    """The segment of ``take``; problems raise, oddities go to ``warnings``."""
    stamps_l, quat_l, pos_l, msg_l, idx_l, topic_l = [], [], [], [], [], []
    for k, part in enumerate(take.parts):
        t = part.topic
        rows = part.rows
        # every sample of the topic, in order (the usual case): its arrays, not copies
        whole = _all_rows(rows, t.size)

        def pick(a: np.ndarray, rows: I64 = rows, whole: bool = whole) -> np.ndarray:
            return a if whole else a[rows]

        stamp = pick(t.stamp)
        stamped = pick(t.stamped)
        if not bool(stamped.all()):
            stamp = np.where(stamped, stamp, pick(t.log_time))
        elif stamp.shape[0] > 1 and not bool(stamp.any()):
            stamp = pick(t.log_time)
            warnings.append(
                f"{t.topic}: all {stamp.shape[0]} stamps are zero; the log times are used"
            )
        stamps_l.append(stamp)
        quat_l.append(pick(t.quat))
        pos_l.append(pick(t.pos))
        msg_l.append(pick(t.msg))
        idx_l.append(pick(t.index))
        topic_l.append(np.broadcast_to(np.full(1, k, dtype=np.int64), (rows.shape[0],)))

    def join(parts: list[np.ndarray]) -> np.ndarray:
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    stamps = join(stamps_l).astype(np.int64, copy=False)
    quat = join(quat_l)
    pos = join(pos_l)
    msg = join(msg_l)
    idx = join(idx_l)
    src = join(topic_l)
    del stamps_l, quat_l, pos_l, msg_l, idx_l, topic_l
    if take.composed is not None:
        # a TF chain, already composed at the camera's stamps (readers.tf)
        stamps, quat, pos = take.composed.stamps, take.composed.quat, take.composed.pos
        warnings.extend(take.composed.warnings)

    def where(i: int) -> tuple[str, str]:
        if take.composed is not None:
            return take.pose_topic, f"composed TF sample {i} (stamp {int(stamps[i])})"
        part = take.parts[int(src[i])]
        kind = part.topic.kind
        detail = f"message {int(msg[i])}"
        if kind in ("tf", "path"):
            detail += f", item {int(idx[i])}"
        return part.topic.topic, f"sample {i} ({detail})"

    pts = take.points.points if take.points is not None else np.zeros((0, 3))
    stamps, quat, pos = clean_poses(
        path, name=take.name, pose_source=take.pose_topic,
        points_source=take.points.topic if take.points is not None else None,
        stamps=stamps, quat=quat, pos=pos, pts=pts, direction=direction, warnings=warnings,
        where=where,
    )
    return SegmentTrack(
        name=take.name,
        pose_topic=take.pose_topic,
        points_topic=take.points.topic if take.points is not None else None,
        frame_id=take.frame_id,
        stamps_ns=np.ascontiguousarray(stamps, dtype=np.int64),
        quat_xyzw=np.ascontiguousarray(quat, dtype=np.float64),
        position=np.ascontiguousarray(pos, dtype=np.float64),
        points=np.ascontiguousarray(pts, dtype=np.float64),
    )
