"""A ROS 2 bag whose segments' camera poses are only given by a multi-level TF tree, written
with rosbags directly (not by :mod:`bgrerun.synth.writers`, so the test does not read back what
the code under test wrote).

Per segment ``<seg>``::

    <seg> --(static, /tf_static)--> <seg>_odom --(dynamic, /tf)--> <seg>_base
          --(static, /tf_static)--> <seg>_cam_link --(dynamic, /tf, a wobble)--> camera

so the camera's stamps are those of the last dynamic edge, and the other dynamic edge is
stamped at the same frames (its composition needs no interpolation) or, with
``offset_ns``, half a frame later (it must be interpolated).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from readers.records import SegmentTrack

_TS = get_typestore(Stores.ROS2_HUMBLE)
_T = _TS.types


def _header(stamp: int, frame: str) -> Any:
    return _T["std_msgs/msg/Header"](
        stamp=_T["builtin_interfaces/msg/Time"](sec=int(stamp // 10**9),
                                               nanosec=int(stamp % 10**9)),
        frame_id=frame)


def _tf(stamp: int, parent: str, child: str, q: np.ndarray, t: np.ndarray) -> Any:
    return _T["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp, parent), child_frame_id=child,
        transform=_T["geometry_msgs/msg/Transform"](
            translation=_T["geometry_msgs/msg/Vector3"](x=float(t[0]), y=float(t[1]),
                                                        z=float(t[2])),
            rotation=_T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]),
                                                        z=float(q[2]), w=float(q[3]))))


def _cloud(stamp: int, frame: str, points: np.ndarray) -> Any:
    fields = [_T["sensor_msgs/msg/PointField"](name=n, offset=8 * i, datatype=8, count=1)
              for i, n in enumerate("xyz")]
    return _T["sensor_msgs/msg/PointCloud2"](
        header=_header(stamp, frame), height=1, width=points.shape[0], fields=fields,
        is_bigendian=False, point_step=24, row_step=24 * points.shape[0],
        data=np.frombuffer(points.astype("<f8").tobytes(), dtype=np.uint8), is_dense=True)


def write_tf_tree_bag(
    path: Path, segments: list[SegmentTrack], *, seed: int = 0, offset_ns: int = 0,
    camera: str = "camera",
) -> Path:
    """Write ``segments`` as the TF tree above; returns ``path`` (a bag directory)."""
    rng = np.random.default_rng(seed)
    tf_msgs: list[tuple[int, Any]] = []
    static: list[Any] = []
    clouds: list[tuple[str, int, Any]] = []
    for seg in segments:
        s = seg.name
        cam = Rotation.from_quat(seg.quat_xyzw)
        a_r = Rotation.random(random_state=rng.integers(1 << 30))  # <seg> -> odom, static
        a_t = rng.normal(size=3)
        m_r = Rotation.random(random_state=rng.integers(1 << 30))  # base -> cam_link, static
        m_t = rng.normal(size=3) * 0.2
        n = seg.frames
        # the camera link wobbles about the camera: cam_link -> camera, dynamic
        w_r = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.05)
        w_t = rng.normal(size=(n, 3)) * 0.01
        # solve base pose B_t so that A B_t M W_t = P_t
        inner_r = m_r * w_r
        inner_t = m_r.apply(w_t) + m_t
        inv_inner_r = inner_r.inv()
        inv_inner_t = -inv_inner_r.apply(inner_t)
        ab_r = cam * inv_inner_r
        ab_t = cam.apply(inv_inner_t) + seg.position
        b_r = a_r.inv() * ab_r
        b_t = a_r.inv().apply(ab_t - a_t)
        stamps = seg.stamps_ns
        static.append(_tf(int(stamps[0]), s, f"{s}_odom", a_r.as_quat(), a_t))
        static.append(_tf(int(stamps[0]), f"{s}_base", f"{s}_cam_link", m_r.as_quat(), m_t))
        bq, wq = b_r.as_quat(), w_r.as_quat()
        if offset_ns:
            # odom -> base sampled half a frame later: resample it by SLERP at shifted stamps,
            # plus one sample either side so no camera stamp needs extrapolation
            from scipy.spatial.transform import Slerp

            shifted = np.concatenate([[stamps[0] - offset_ns], stamps + offset_ns])
            inside = np.clip(shifted, stamps[0], stamps[-1])
            slerp = Slerp(stamps.astype(np.float64), b_r)
            bq = slerp(inside.astype(np.float64)).as_quat()
            b_t = np.stack([np.interp(inside, stamps, b_t[:, k]) for k in range(3)], axis=1)
            b_stamps = shifted
        else:
            b_stamps = stamps
        for k, st in enumerate(b_stamps):
            tf_msgs.append((int(st), _tf(int(st), f"{s}_odom", f"{s}_base", bq[k], b_t[k])))
        for k, st in enumerate(stamps):
            tf_msgs.append((int(st), _tf(int(st), f"{s}_cam_link", camera, wq[k], w_t[k])))
        if seg.points.shape[0]:
            clouds.append((s, int(stamps[-1]), _cloud(int(stamps[-1]), s, seg.points)))
    tf_msgs.sort(key=lambda x: x[0])
    with Writer(path, version=9) as w:
        c_static = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=_TS)
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=_TS)
        t0 = int(min(int(s.stamps_ns[0]) for s in segments))
        w.write(c_static, t0, _TS.serialize_cdr(
            _T["tf2_msgs/msg/TFMessage"](transforms=static), "tf2_msgs/msg/TFMessage"))
        for stamp, msg in tf_msgs:
            w.write(c_tf, stamp, _TS.serialize_cdr(
                _T["tf2_msgs/msg/TFMessage"](transforms=[msg]), "tf2_msgs/msg/TFMessage"))
        for name, stamp, cloud in clouds:
            conn = w.add_connection(f"/sfm/{name}/points", "sensor_msgs/msg/PointCloud2",
                                    typestore=_TS)
            w.write(conn, stamp, _TS.serialize_cdr(cloud, "sensor_msgs/msg/PointCloud2"))
    return path


def write_edges(
    path: Path,
    edges: list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray, bool]],
) -> Path:
    """A ROS 2 bag of arbitrary TF edges ``(parent, child, stamps, quat_xyzw, pos, static)``
    (static edges: their first sample, on ``/tf_static``)."""
    static = [_tf(int(s[0]), p, c, q[0], t[0]) for p, c, s, q, t, st in edges if st]
    dynamic = sorted(
        ((int(s[k]), _tf(int(s[k]), p, c, q[k], t[k])) for p, c, s, q, t, st in edges
         if not st for k in range(len(s))),
        key=lambda x: x[0])
    with Writer(path, version=9) as w:
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=_TS)
        if static:
            c_static = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=_TS)
            w.write(c_static, 1, _TS.serialize_cdr(
                _T["tf2_msgs/msg/TFMessage"](transforms=static), "tf2_msgs/msg/TFMessage"))
        for stamp, msg in dynamic:
            w.write(c_tf, stamp, _TS.serialize_cdr(
                _T["tf2_msgs/msg/TFMessage"](transforms=[msg]), "tf2_msgs/msg/TFMessage"))
    return path
