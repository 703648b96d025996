"""Point clouds: the ``x, y, z`` of PointCloud2 and foxglove PointCloud data, as float64.

Any field layout works (padding, extra fields, float32 or float64 or integer coordinates,
either byte order); organised clouds (``height > 1``, rows possibly padded to ``row_step``)
are flattened; points with a NaN or infinite coordinate are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from readers.decode.vector import Buffer, DecodeError
from readers.records import F64

ROS_DATATYPES: dict[int, str] = {
    1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8",
}
"""``sensor_msgs/PointField`` datatype codes."""

FOXGLOVE_DATATYPES: dict[int, str] = {
    1: "u1", 2: "i1", 3: "u2", 4: "i2", 5: "u4", 6: "i4", 7: "f4", 8: "f8",
}
"""``foxglove.PackedElementField.NumericType`` codes."""


@dataclass(frozen=True, eq=False)
class Cloud:
    """One decoded cloud.

    Attributes
    ----------
    stamp:
        Stamp in ns.
    frame_id:
        Frame of the points.
    points:
        ``(P, 3)`` float64 finite points.
    total:
        Number of cells in the message (``height * width``), finite or not.
    """

    stamp: int
    frame_id: str
    points: F64
    total: int


def _xyz(
    data: Buffer,
    *,
    rows: int,
    cols: int,
    row_step: int,
    point_step: int,
    fields: dict[str, tuple[int, str]],
    order: str,
) -> tuple[F64, int]:
    """Finite ``(P, 3)`` points from a strided buffer, and the number of cells."""
    total = rows * cols
    if total == 0:
        return np.zeros((0, 3)), 0
    missing = [c for c in ("x", "y", "z") if c not in fields]
    if missing:
        raise DecodeError(f"cloud has no {'/'.join(missing)} field")
    if point_step <= 0:
        raise DecodeError(f"point step {point_step} is not positive")
    out = np.empty((total, 3), dtype=np.float64)
    size = len(data)
    for k, name in enumerate(("x", "y", "z")):
        off, code = fields[name]
        dtype = np.dtype(order + code)
        if off + dtype.itemsize > point_step:
            raise DecodeError(
                f"field {name!r} at offset {off} does not fit the point step {point_step}"
            )
        last = (rows - 1) * row_step + (cols - 1) * point_step + off + dtype.itemsize
        if last > size:
            raise DecodeError(
                f"cloud data holds {size} bytes, its layout needs {last} "
                f"({rows}x{cols} points, step {point_step}, row step {row_step})"
            )
        view = np.ndarray(
            shape=(rows, cols),
            dtype=dtype,
            buffer=data,
            offset=off,
            strides=(row_step, point_step),
        )
        out[:, k] = view.reshape(-1)
    keep = np.isfinite(out).all(axis=1)
    if not bool(keep.all()):
        out = out[keep]
    return out, total


def ros_cloud_points(
    data: Buffer,
    *,
    stamp: int,
    frame_id: str,
    height: int,
    width: int,
    fields: dict[str, tuple[int, int, int]],
    big_endian: bool,
    point_step: int,
    row_step: int,
) -> Cloud:
    """Points of a ``sensor_msgs/PointCloud2`` from its parsed fields."""
    typed: dict[str, tuple[int, str]] = {}
    for name, (off, datatype, _count) in fields.items():
        code = ROS_DATATYPES.get(datatype)
        if code is None:
            if name in ("x", "y", "z"):
                raise DecodeError(f"field {name!r} has unknown datatype {datatype}")
            continue
        typed[name] = (off, code)
    if height > 1 and row_step < width * point_step:
        raise DecodeError(f"row step {row_step} is shorter than {width} points of {point_step}")
    if height <= 1:
        row_step = max(row_step, width * point_step)
    pts, total = _xyz(
        data,
        rows=height,
        cols=width,
        row_step=row_step,
        point_step=point_step,
        fields=typed,
        order=">" if big_endian else "<",
    )
    return Cloud(stamp=stamp, frame_id=frame_id, points=pts, total=total)


def foxglove_cloud_points(
    data: Buffer,
    *,
    stamp: int,
    frame_id: str,
    point_stride: int,
    fields: dict[str, tuple[int, int]],
    position: tuple[float, float, float],
    quat_xyzw: tuple[float, float, float, float],
) -> Cloud:
    """Points of a ``foxglove.PointCloud`` (little-endian), moved by its ``pose``."""
    typed: dict[str, tuple[int, str]] = {}
    for name, (off, numeric) in fields.items():
        code = FOXGLOVE_DATATYPES.get(numeric)
        if code is None:
            if name in ("x", "y", "z"):
                raise DecodeError(f"field {name!r} has unknown numeric type {numeric}")
            continue
        typed[name] = (off, code)
    size = len(data)
    if point_stride <= 0:
        if size:
            raise DecodeError(f"point stride {point_stride} is not positive")
        return Cloud(stamp=stamp, frame_id=frame_id, points=np.zeros((0, 3)), total=0)
    if size % point_stride:
        raise DecodeError(f"cloud data of {size} bytes is not a multiple of the stride")
    count = size // point_stride
    pts, total = _xyz(
        data,
        rows=1,
        cols=count,
        row_step=count * point_stride,
        point_step=point_stride,
        fields=typed,
        order="<",
    )
    pts = apply_pose(pts, position, quat_xyzw)
    return Cloud(stamp=stamp, frame_id=frame_id, points=pts, total=total)


def apply_pose(
    points: F64, position: tuple[float, float, float], quat_xyzw: tuple[float, float, float, float]
) -> F64:
    """``R(q) p + t`` for ``(P, 3)`` points; the identity pose returns them unchanged."""
    x, y, z, w = quat_xyzw
    if (x, y, z) == (0.0, 0.0, 0.0) and w in (0.0, 1.0) and position == (0.0, 0.0, 0.0):
        return points
    norm = float(np.sqrt(x * x + y * y + z * z + w * w))
    if not np.isfinite(norm) or norm < 1e-12:
        raise DecodeError("cloud pose has a zero or non-finite quaternion")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return np.asarray(points @ rot.T + np.asarray(position), dtype=np.float64)
