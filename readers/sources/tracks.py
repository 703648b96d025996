"""Pose arrays read from a file (trajectory, COLMAP model) into a validated
:class:`~readers.records.SegmentTrack`, with the same rules as the recording readers
(:mod:`readers.assemble`): non-finite values and zero quaternions are errors naming the
line; quaternions are normalised (with a warning when far from unit); ``segment-in-camera``
poses are inverted; unsorted stamps are sorted and duplicates dropped, with warnings.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from readers.assemble import NEAR_UNIT, ZERO_NORM, invert
from readers.errors import ReaderError
from readers.records import F64, I64, PoseDirection, SegmentTrack


def finish_track(
    path: Path,
    *,
    name: str,
    pose_source: str,
    points_source: str | None,
    stamps: I64,
    quat_xyzw: F64,
    position: F64,
    points: F64,
    direction: PoseDirection,
    warnings: list[str],
    where: Callable[[int], str],
) -> SegmentTrack:
    """The segment; ``where(i)`` names sample ``i`` in the file (``line 12``)."""
    quat = np.asarray(quat_xyzw, dtype=np.float64).reshape(-1, 4)
    pos = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    stamps = np.asarray(stamps, dtype=np.int64)
    finite = np.isfinite(pos).all(axis=1) & np.isfinite(quat).all(axis=1)
    if not bool(finite.all()):
        i = int(np.argmax(~finite))
        raise ReaderError(path, f"segment {name!r}: non-finite pose at {where(i)}")
    norms = np.sqrt(np.einsum("ij,ij->i", quat, quat))
    zero = norms < ZERO_NORM
    if bool(zero.any()):
        i = int(np.argmax(zero))
        raise ReaderError(path, f"segment {name!r}: zero quaternion at {where(i)}")
    far = np.abs(norms - 1.0) > NEAR_UNIT
    if bool(far.any()):
        worst = float(np.max(np.abs(norms - 1.0)))
        warnings.append(
            f"{pose_source}: {int(far.sum())} of {norms.shape[0]} quaternions far from unit "
            f"norm (up to |norm - 1| = {worst:.3g}); normalised"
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
            keep = ~dup
            stamps, quat, pos = stamps[keep], quat[keep], pos[keep]
            warnings.append(
                f"{pose_source}: {int(dup.sum())} samples with duplicate stamps dropped "
                f"(segment {name!r}, {int(keep.sum())} kept)"
            )
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return SegmentTrack(
        name=name,
        pose_topic=pose_source,
        points_topic=points_source,
        frame_id=name,
        stamps_ns=np.ascontiguousarray(stamps, dtype=np.int64),
        quat_xyzw=np.ascontiguousarray(quat, dtype=np.float64),
        position=np.ascontiguousarray(pos, dtype=np.float64),
        points=np.ascontiguousarray(pts, dtype=np.float64),
    )
