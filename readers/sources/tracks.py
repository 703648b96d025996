"""Pose arrays read from a file (trajectory, COLMAP model) into a validated
:class:`~readers.records.SegmentTrack`, with the same rules as the recording readers
(:func:`readers.assemble.clean_poses`): non-finite values, magnitudes the scorer cannot
compute with and zero quaternions are errors naming the line; quaternions are normalised
(with a warning when far from unit); ``segment-in-camera`` poses are inverted; unsorted
stamps are sorted and duplicates dropped, with warnings.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from readers.assemble import clean_poses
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
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    stamps, quat, pos = clean_poses(
        path, name=name, pose_source=pose_source, points_source=points_source,
        stamps=stamps, quat=quat, pos=pos, pts=pts, direction=direction, warnings=warnings,
        where=lambda i: (None, where(i)),
    )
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
