"""Writers of segment files: COLMAP models (text or binary) and TUM / KITTI / EuRoC
trajectories with ``.ply`` / ``.xyz`` points, for the tests, benchmarks and users who want
to hand their own segments to other tools.

Numbers are written with 17 significant digits and stamps as exact decimals, so reading
the files back gives the same float64 poses and integer nanosecond stamps (KITTI rotations
pass through a 3x3 matrix, which costs a few ulps).

Needs no extra: numpy, scipy and the readers' COLMAP constants only.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from readers.assemble import invert
from readers.records import F64, I64, CameraIntrinsics, SegmentTrack
from readers.sources.colmap import MODEL_IDS

__all__ = ["seconds_text", "write_colmap_model", "write_points", "write_trajectory"]

_G = "{:.17g}"


def seconds_text(ns: int) -> str:
    """Exact decimal seconds of an integer nanosecond stamp (``1.000000001``)."""
    sign = "-" if ns < 0 else ""
    ns = abs(int(ns))
    return f"{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def _row(values: Sequence[float] | F64) -> str:
    return " ".join(_G.format(float(v)) for v in values)


def write_trajectory(path: str | Path, track: SegmentTrack, fmt: str, *,
                     times_file: bool = True, header: bool = True) -> Path:
    """Write ``track`` (camera in segment) as a ``tum``, ``kitti`` or ``euroc`` file.

    KITTI: with ``times_file``, the stamps (seconds from the first) go to
    ``<stem>_times.txt`` beside it.
    """
    p = Path(path)
    q, t, s = track.quat_xyzw, track.position, track.stamps_ns
    lines: list[str] = []
    if fmt == "tum":
        if header:
            lines.append("# timestamp tx ty tz qx qy qz qw")
        lines += [f"{seconds_text(int(s[i]))} {_row([*t[i], *q[i]])}" for i in range(len(s))]
    elif fmt == "kitti":
        mats = Rotation.from_quat(q).as_matrix()
        rows = np.concatenate([mats, t[:, :, None]], axis=2).reshape(-1, 12)
        lines += [_row(r) for r in rows]
        if times_file:
            t0 = int(s[0]) if len(s) else 0
            p.with_name(f"{p.stem}_times.txt").write_text(
                "".join(f"{seconds_text(int(v) - t0)}\n" for v in s))
    elif fmt == "euroc":
        if header:
            lines.append("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],"
                         "q_RS_x [],q_RS_y [],q_RS_z []")
        lines += [f"{int(s[i])}," + ",".join(_G.format(float(v)) for v in
                                              (*t[i], q[i, 3], q[i, 0], q[i, 1], q[i, 2]))
                  for i in range(len(s))]
    else:
        msg = f"unknown trajectory format {fmt!r}"
        raise ValueError(msg)
    p.write_text("\n".join(lines) + "\n")
    return p


def write_points(path: str | Path, points: F64, *, binary: bool = False) -> Path:
    """``.xyz`` (``x y z`` lines) or ``.ply`` (ASCII, or binary little-endian float64)."""
    p = Path(path)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.suffix.lower() == ".ply":
        head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\n"
                "comment bgrerun segment points\n"
                f"element vertex {pts.shape[0]}\nproperty double x\nproperty double y\n"
                "property double z\nend_header\n")
        if binary:
            p.write_bytes(head.encode() + pts.astype("<f8").tobytes())
        else:
            p.write_text(head + "".join(_row(r) + "\n" for r in pts))
    else:
        p.write_text("".join(_row(r) + "\n" for r in pts))
    return p


def write_colmap_model(
    directory: str | Path,
    track: SegmentTrack,
    names: Sequence[str],
    *,
    binary: bool = False,
    camera: CameraIntrinsics | None = None,
    image_ids: I64 | None = None,
) -> Path:
    """Write ``track`` as a COLMAP sparse model in ``directory`` (created): one camera, one
    image per pose (named ``names[i]``, world-to-camera as COLMAP stores it), the points
    with empty tracks."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    cam = camera or CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0,
                                     cy=240.0, model="PINHOLE")
    model = cam.model.upper() if cam.model.upper() in MODEL_IDS else "PINHOLE"
    params = [cam.fx, cam.fy, cam.cx, cam.cy]
    if model != "PINHOLE":
        params += list(cam.distortion)
    if len(params) != MODEL_IDS[model][1] or model.startswith("SIMPLE"):
        msg = f"camera model {model} with {len(params)} parameters cannot be written"
        raise ValueError(msg)
    q, t = invert(track.quat_xyzw, track.position)  # world-to-camera
    ids = np.arange(1, track.frames + 1) if image_ids is None else np.asarray(image_ids)
    pts = track.points
    if binary:
        mid, _n = MODEL_IDS[model]
        (d / "cameras.bin").write_bytes(struct.pack("<Q", 1) + struct.pack(
            "<iiQQ", 1, mid, cam.width, cam.height) + struct.pack(f"<{len(params)}d", *params))
        out = [struct.pack("<Q", track.frames)]
        for i in range(track.frames):
            out.append(struct.pack("<i7di", int(ids[i]), q[i, 3], q[i, 0], q[i, 1], q[i, 2],
                                   *t[i], 1))
            out.append(names[i].encode() + b"\x00" + struct.pack("<Q", 0))
        (d / "images.bin").write_bytes(b"".join(out))
        rec = [struct.pack("<Q", pts.shape[0])]
        rec += [struct.pack("<Q3d3BdQ", k + 1, *pts[k], 128, 128, 128, 0.5, 0)
                for k in range(pts.shape[0])]
        (d / "points3D.bin").write_bytes(b"".join(rec))
        return d
    (d / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        f"1 {model} {cam.width} {cam.height} {_row(params)}\n")
    lines = ["# Image list with two lines of data per image:",
             "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
             "#   POINTS2D[] as (X, Y, POINT3D_ID)"]
    for i in range(track.frames):
        lines.append(f"{int(ids[i])} {_row([q[i, 3], q[i, 0], q[i, 1], q[i, 2], *t[i]])} 1 "
                     f"{names[i]}")
        lines.append("")
    (d / "images.txt").write_text("\n".join(lines) + "\n")
    (d / "points3D.txt").write_text(
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        + "".join(f"{k + 1} {_row(pts[k])} 128 128 128 0.5\n" for k in range(pts.shape[0])))
    return d
