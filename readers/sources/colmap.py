"""COLMAP sparse models (``cameras``, ``images``, ``points3D``; text or binary), parsed
here from COLMAP's documented formats (no pycolmap at run time; the tests check this parser
against pycolmap).

- ``images``: ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` then a line of 2D points
  (text); the same fields, the name NUL-terminated and the 2D points as
  ``(x, y: float64, point3D_id: int64)`` records (binary). The pose is **world to camera**
  (``X_cam = R(q) X_world + t``); the reader inverts it into the camera in the model's
  frame.
- ``cameras``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...``; binary: ``int32 id, int32
  model id, uint64 width, uint64 height, float64 params[n(model)]``.
- ``points3D``: ``POINT3D_ID X Y Z R G B ERROR TRACK...``; binary: ``uint64 id, 3 float64,
  3 uint8, float64 error, uint64 track length, (int32, int32) * length``.

Newer COLMAP models also hold ``rigs`` and ``frames`` files; they are not needed here.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from readers.errors import ReaderError
from readers.records import F64, CameraIntrinsics
from readers.sources.textfile import read_bytes, read_text

MODEL_FILES = ("cameras", "images", "points3D")

# id -> (name, number of params); COLMAP's src/colmap/sensor/models.h
CAMERA_MODELS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
    4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16), 12: ("SIMPLE_DIVISION", 4), 13: ("DIVISION", 5),
    14: ("SIMPLE_FISHEYE", 3), 15: ("FISHEYE", 4), 16: ("EUCM", 6), 17: ("EQUIRECTANGULAR", 2),
}
MODEL_IDS = {name: (mid, n) for mid, (name, n) in CAMERA_MODELS.items()}
# models whose params start with one focal length (f, cx, cy, ...)
_ONE_FOCAL = {"SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE",
              "RADIAL_FISHEYE", "SIMPLE_DIVISION", "SIMPLE_FISHEYE"}


@dataclass(frozen=True)
class Camera:
    """One COLMAP camera."""

    camera_id: int
    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def intrinsics(self, source: str) -> CameraIntrinsics | None:
        """Pinhole intrinsics and distortion, or ``None`` for a model without a focal length
        (equirectangular)."""
        p = self.params
        if self.model == "EQUIRECTANGULAR":
            return None
        if self.model in _ONE_FOCAL:
            fx = fy = p[0]
            cx, cy, dist = p[1], p[2], p[3:]
        else:
            fx, fy, cx, cy, dist = p[0], p[1], p[2], p[3], p[4:]
        return CameraIntrinsics(width=self.width, height=self.height, fx=fx, fy=fy, cx=cx,
                                cy=cy, model=self.model, distortion=tuple(dist),
                                frame_id="camera", source=source)


@dataclass(frozen=True)
class Model:
    """One sparse model: images (world-to-camera poses) keyed by order, cameras, points."""

    directory: Path
    binary: bool
    image_ids: list[int]
    names: list[str]
    camera_ids: list[int]
    qvec_wxyz: F64
    tvec: F64
    cameras: dict[int, Camera]
    points: F64
    images_file: Path
    points_file: Path | None


def model_files(directory: Path) -> tuple[bool, dict[str, Path]] | None:
    """``(binary, {kind: path})`` when ``directory`` holds a model (cameras and images, in
    one format; points3D optional), else ``None``."""
    for binary, suffix in ((True, ".bin"), (False, ".txt")):
        files = {k: directory / f"{k}{suffix}" for k in MODEL_FILES}
        if files["cameras"].is_file() and files["images"].is_file():
            return binary, files
    return None


def read_model(directory: Path) -> Model:
    """Parse the model in ``directory`` (see :func:`model_files`)."""
    found = model_files(directory)
    if found is None:
        raise ReaderError(directory, "no COLMAP model here (cameras and images .txt or .bin)")
    binary, files = found
    if binary:
        cameras = _cameras_bin(files["cameras"])
        ids, names, cams, q, t = _images_bin(files["images"])
    else:
        cameras = _cameras_txt(files["cameras"])
        ids, names, cams, q, t = _images_txt(files["images"])
    for k, cid in enumerate(cams):
        if cid not in cameras:
            have = ", ".join(str(c) for c in sorted(cameras)) or "none"
            raise ReaderError(files["images"], f"image {ids[k]} ({names[k]!r}) references "
                              f"camera {cid}, which {files['cameras'].name} does not hold "
                              f"(cameras: {have})")
    pfile: Path | None = files["points3D"]
    if pfile is not None and pfile.is_file():
        points = _points_bin(pfile) if binary else _points_txt(pfile)
    else:
        pfile = None
        points = np.zeros((0, 3))
    return Model(directory, binary, ids, names, cams, q, t, cameras, points,
                 files["images"], pfile)


# --------------------------------------------------------------------------- text


def _lines(path: Path) -> list[tuple[int, str]]:
    text = read_text(path, what=f"COLMAP {path.stem} file")
    return [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), start=1)]


def _num(path: Path, lineno: int, tok: str, kind: type, what: str) -> float:
    try:
        value = kind(tok)
    except ValueError:
        raise ReaderError(path, f"line {lineno}: {what} {tok[:40]!r} is not "
                          f"{'an integer' if kind is int else 'a number'}") from None
    if kind is float and not np.isfinite(value):
        raise ReaderError(path, f"line {lineno}: non-finite {what} {tok!r}")
    return float(value) if kind is float else value


def _cameras_txt(path: Path) -> dict[int, Camera]:
    cams: dict[int, Camera] = {}
    for n, ln in _lines(path):
        if not ln or ln.startswith("#"):
            continue
        t = ln.split()
        if len(t) < 4:
            raise ReaderError(path, f"line {n}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS")
        model = t[1]
        if model not in MODEL_IDS:
            raise ReaderError(path, f"line {n}: unknown camera model {model[:40]!r}")
        want = MODEL_IDS[model][1]
        if len(t) != 4 + want:
            raise ReaderError(path, f"line {n}: camera model {model} takes {want} parameters, "
                              f"got {len(t) - 4}")
        cid = int(_num(path, n, t[0], int, "camera id"))
        params = tuple(_num(path, n, x, float, "camera parameter") for x in t[4:])
        cams[cid] = Camera(cid, model, int(_num(path, n, t[2], int, "width")),
                           int(_num(path, n, t[3], int, "height")), params)
    return cams


def _images_txt(path: Path) -> tuple[list[int], list[str], list[int], F64, F64]:
    lines = _lines(path)
    ids: list[int] = []
    names: list[str] = []
    cams: list[int] = []
    poses: list[list[float]] = []
    i = 0
    while i < len(lines):
        n, ln = lines[i]
        i += 1
        if not ln or ln.startswith("#"):
            continue
        t = ln.split(maxsplit=9)
        if len(t) < 10:
            raise ReaderError(path, f"line {n}: expected IMAGE_ID QW QX QY QZ TX TY TZ "
                              f"CAMERA_ID NAME, got {len(t)} fields")
        ids.append(int(_num(path, n, t[0], int, "image id")))
        poses.append([_num(path, n, x, float, "pose value") for x in t[1:8]])
        cams.append(int(_num(path, n, t[8], int, "camera id")))
        names.append(t[9])
        i += 1  # the POINTS2D line (possibly empty) belongs to this image
    arr = np.array(poses, dtype=np.float64).reshape(-1, 7)
    return ids, names, cams, arr[:, :4].copy(), arr[:, 4:].copy()


def _points_txt(path: Path) -> F64:
    rows: list[list[str]] = []
    for n, ln in _lines(path):
        if not ln or ln.startswith("#"):
            continue
        t = ln.split()
        if len(t) < 8:
            raise ReaderError(path, f"line {n}: expected POINT3D_ID X Y Z R G B ERROR TRACK")
        for x in t[1:4]:
            _num(path, n, x, float, "coordinate")
        rows.append(t[1:4])
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- binary


class _Buf:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = read_bytes(path, what=f"COLMAP {path.stem} file")
        self.at = 0

    def take(self, fmt: str, what: str) -> tuple[int | float, ...]:
        size = struct.calcsize(fmt)
        if self.at + size > len(self.data):
            raise ReaderError(self.path, f"truncated: {what} at byte {self.at} needs {size} "
                              f"bytes, the file ends at {len(self.data)}")
        out = struct.unpack_from(fmt, self.data, self.at)
        self.at += size
        return out

    def skip(self, count: int, size: int, what: str) -> None:
        need = count * size
        if count < 0 or self.at + need > len(self.data):
            raise ReaderError(self.path, f"truncated or corrupt: {what} ({count} records) at "
                              f"byte {self.at} runs past the end ({len(self.data)} bytes)")
        self.at += need

    def cstring(self, what: str) -> str:
        end = self.data.find(b"\x00", self.at)
        if end < 0:
            raise ReaderError(self.path, f"truncated: {what} at byte {self.at} has no end")
        raw = self.data[self.at:end]
        self.at = end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as err:
            raise ReaderError(self.path, f"{what} at byte {self.at} is not UTF-8") from err

    def count(self, what: str, min_size: int) -> int:
        (n,) = self.take("<Q", what)
        left = len(self.data) - self.at
        if int(n) * min_size > left:
            raise ReaderError(self.path, f"corrupt or truncated: {what} says {n}, but only "
                              f"{left} bytes follow")
        return int(n)

    def end(self) -> None:
        if self.at != len(self.data):
            raise ReaderError(self.path, f"{len(self.data) - self.at} unexpected bytes after "
                              f"the last record (byte {self.at})")


def _cameras_bin(path: Path) -> dict[int, Camera]:
    b = _Buf(path)
    n = b.count("number of cameras", 24)
    cams: dict[int, Camera] = {}
    for k in range(n):
        cid, mid, w, h = b.take("<iiQQ", f"camera {k}")
        if int(mid) not in CAMERA_MODELS:
            raise ReaderError(path, f"camera {cid}: unknown camera model id {mid}")
        name, nparams = CAMERA_MODELS[int(mid)]
        params = b.take(f"<{nparams}d", f"camera {cid}'s parameters")
        if not np.isfinite(params).all():
            raise ReaderError(path, f"camera {cid}: non-finite parameters")
        cams[int(cid)] = Camera(int(cid), name, int(w), int(h), tuple(float(p) for p in params))
    b.end()
    return cams


def _images_bin(path: Path) -> tuple[list[int], list[str], list[int], F64, F64]:
    b = _Buf(path)
    n = b.count("number of images", 64 + 1 + 8)
    ids: list[int] = []
    names: list[str] = []
    cams: list[int] = []
    poses = np.empty((n, 7), dtype=np.float64)
    for k in range(n):
        fields = b.take("<i7di", f"image {k}")
        ids.append(int(fields[0]))
        poses[k] = fields[1:8]
        cams.append(int(fields[8]))
        names.append(b.cstring(f"image {fields[0]}'s name"))
        (npts,) = b.take("<Q", f"image {fields[0]}'s number of 2D points")
        b.skip(int(npts), 24, f"image {fields[0]}'s 2D points")
    b.end()
    bad = ~np.isfinite(poses).all(axis=1)
    if bool(bad.any()):
        raise ReaderError(path, f"image {ids[int(np.argmax(bad))]}: non-finite pose")
    return ids, names, cams, poses[:, :4].copy(), poses[:, 4:].copy()


def _points_bin(path: Path) -> F64:
    b = _Buf(path)
    n = b.count("number of points", 51)
    out = np.empty((n, 3), dtype=np.float64)
    for k in range(n):
        fields = b.take("<Q3d3BdQ", f"point {k}")
        out[k] = fields[1:4]
        b.skip(int(fields[8]), 8, f"point {fields[0]}'s track")
    b.end()
    bad = ~np.isfinite(out).all(axis=1)
    if bool(bad.any()):
        raise ReaderError(path, f"point {int(np.argmax(bad))}: non-finite coordinates")
    return out
