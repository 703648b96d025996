"""Trajectory text files, one per segment: TUM, KITTI odometry, EuRoC / ASL CSV.

The format is sniffed from the content (:func:`sniff_text`), never from the suffix alone:

==========  ====================================================================  =========
format      one line per pose                                                     stamps
==========  ====================================================================  =========
``tum``     ``t x y z qx qy qz qw`` (space separated; ``#`` comments)              seconds
``kitti``   the 12 numbers of the 3x4 matrix ``[R | t]``, row-major (or the 16   times file
            of the 4x4 matrix, last row ``0 0 0 1``)                              or ``fps``
``euroc``   CSV ``timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z[, ...]``            ns
==========  ====================================================================  =========

Every format is the camera's (or body's) pose in the segment's frame, i.e.
``X_seg = R X_cam + t`` (``camera-in-segment``); ``segment-in-camera`` inverts.

- TUM stamps are decimal seconds, converted exactly to integer nanoseconds.
- KITTI stamps come from a times file beside the poses (``<stem>_times.txt``,
  ``<stem>.times`` or ``times.txt``: one time in seconds per line, as many lines as poses),
  or from ``fps`` (pose ``i`` at ``i / fps`` s), which wins when given. The rotation part is
  projected onto the nearest rotation (KITTI files print 7 digits).
- EuRoC CSV: integer nanosecond stamps; a ``#timestamp,...`` header names the columns
  (``p_RS_R_x``... ``q_RS_w``...: any names ending in ``_x``/``_y``/``_z`` after ``p`` and
  ``_w``/``_x``/``_y``/``_z`` after ``q``); without a header the first eight columns are
  taken in that order. Further columns (velocities, biases) are ignored.

The optional points file has the trajectory's stem: ``<stem>.ply`` (ASCII or binary
PLY, ``vertex`` element with ``x y z``) or ``<stem>.xyz`` (``x y z`` per line; further
columns ignored), in the segment's frame.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from readers.errors import ReaderError
from readers.records import F64, I64
from readers.sources.textfile import (
    LineOf,
    data_lines,
    fast_table,
    first_tokens,
    line_finder,
    number_table,
    read_bytes,
    read_text,
    stamps_from_nanoseconds,
    stamps_from_seconds,
)

FORMATS = ("tum", "kitti", "euroc")
POINTS_SUFFIXES = (".ply", ".xyz")
SNIFF_BYTES = 64 * 1024
_NUM = re.compile(r"^[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|nan|inf|infinity)$",
                  re.IGNORECASE)


def _numeric(tokens: list[str]) -> bool:
    return bool(tokens) and all(_NUM.match(t) for t in tokens)


def sniff_text(head: bytes) -> str | None:
    """``tum``, ``kitti``, ``euroc`` or ``None`` from a file's first bytes."""
    if b"\x00" in head:
        return None
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        # a multi-byte character cut by the sniff window: look at what decodes
        text = head[: max(0, len(head) - 4)].decode("utf-8", errors="ignore")
    lines = text.splitlines()
    if len(head) >= SNIFF_BYTES and lines:
        lines = lines[:-1]  # the last line may be cut
    first_comment = next((ln.strip() for ln in lines if ln.strip()), "")
    if first_comment.startswith("#") and "," in first_comment and \
            "timestamp" in first_comment.lower():
        return "euroc"
    data = [ln.strip() for ln in lines if ln.strip() and not ln.strip().startswith("#")]
    if not data:
        return None
    sample = data[:20]
    # a format is recognised when most sampled lines fit it (the parser then names the line
    # that does not), and the first data line does
    if sum("," in ln for ln in sample) * 2 > len(sample):
        rows = [[t.strip() for t in ln.split(",")] for ln in sample]
        fits = [len(r) >= 8 and _numeric(r) and r[0].isdigit() for r in rows]
        return "euroc" if fits[0] and sum(fits) * 2 > len(fits) else None
    rows = [ln.split() for ln in sample]
    for fmt, width in (("tum", 8), ("kitti", 12), ("kitti", 16)):
        fits = [len(r) == width and _numeric(r) for r in rows]
        if fits[0] and sum(fits) * 2 > len(fits):
            return fmt
    return None


@dataclass(frozen=True)
class Trajectory:
    """One trajectory file as read: stamps, poses, where each came from."""

    path: Path
    format: str
    stamps: I64
    quat_xyzw: F64
    position: F64
    line_of: LineOf
    stamps_from: str


def times_file(path: Path) -> Path | None:
    """The KITTI times file beside ``path``, if any."""
    for cand in (path.with_name(f"{path.stem}_times.txt"), path.with_suffix(".times"),
                 path.with_name("times.txt")):
        if cand != path and cand.is_file():
            return cand
    return None


def points_file(path: Path) -> Path | None:
    """The points file with ``path``'s stem, if any."""
    for suffix in POINTS_SUFFIXES:
        cand = path.with_suffix(suffix)
        if cand != path and cand.is_file():
            return cand
    return None


def read_trajectory(path: Path, fmt: str, *, fps: float | None = None) -> Trajectory:
    """Parse one trajectory file of format ``fmt`` (see the module docstring)."""
    text = read_text(path, what="trajectory file")
    if fmt == "tum":
        return _tum(path, text)
    if fmt == "kitti":
        return _kitti(path, text, fps)
    if fmt == "euroc":
        return _euroc(path, text)
    raise ReaderError(path, f"unknown trajectory format {fmt!r}")


def _need_rows(path: Path, n: int, what: str) -> None:
    if not n:
        raise ReaderError(path, f"{what} file holds no poses")


def _tum(path: Path, text: str) -> Trajectory:
    first = first_tokens(text)
    _need_rows(path, len(first), "TUM trajectory")
    table = fast_table(path, text, columns=8, what="a TUM pose (t x y z qx qy qz qw)")
    line_of = line_finder(text)
    stamps = stamps_from_seconds(path, first, line_of)
    return Trajectory(path, "tum", stamps, table[:, 4:8].copy(), table[:, 1:4].copy(),
                      line_of, "the file (seconds)")


def _kitti(path: Path, text: str, fps: float | None) -> Trajectory:
    first = first_tokens(text)
    n = len(first)
    _need_rows(path, n, "KITTI trajectory")
    line_of = line_finder(text)
    head = next(ln for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#"))
    if len(head.split()) == 16:
        table = fast_table(path, text, columns=16, what="a pose as a 4x4 matrix")
        last = table[:, 12:]
        off = np.flatnonzero(np.abs(last - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1) > 1e-6)
        if off.size:
            raise ReaderError(path, f"line {line_of(int(off[0]))}: the 4x4 matrix's last row "
                              f"is {last[int(off[0])].tolist()}, not 0 0 0 1")
        table = table[:, :12]
    else:
        table = fast_table(path, text, columns=12, what="a KITTI pose (3x4 matrix)")
    mats = table.reshape(-1, 3, 4)
    rot = mats[:, :, :3]
    det = np.linalg.det(rot)
    bad = np.flatnonzero(np.abs(det - 1.0) > 0.05)
    if bad.size:
        i = int(bad[0])
        raise ReaderError(path, f"line {line_of(i)}: the 3x3 part is not a rotation "
                          f"(determinant {det[i]:.4g})")
    from scipy.spatial.transform import Rotation  # on use: scipy is slow to import

    quat = Rotation.from_matrix(rot).as_quat()
    if fps is not None:
        stamps = np.round(np.arange(n) * (1e9 / fps)).astype(np.int64)
        how = f"--fps {fps:g} (pose i at i / fps s)"
    else:
        tfile = times_file(path)
        if tfile is None:
            raise ReaderError(path, f"KITTI poses carry no stamps: give --fps N, or put a "
                              f"times file beside it ({path.stem}_times.txt or times.txt, "
                              "one time in seconds per line)")
        ttext = read_text(tfile, what="times file")
        trows = data_lines(ttext)
        bad_rows = [ln for ln, row in trows if len(row.split()) != 1]
        if bad_rows:
            raise ReaderError(tfile, f"line {bad_rows[0]}: expected one time in seconds per "
                              "line")
        if len(trows) != n:
            raise ReaderError(tfile, f"holds {len(trows)} times for the {n} poses of "
                              f"{path.name}")
        stamps = stamps_from_seconds(tfile, [row for _ln, row in trows],
                                     lambda k: trows[k][0])
        how = f"times file {tfile.name}"
    return Trajectory(path, "kitti", stamps, quat, mats[:, :, 3].copy(), line_of, how)


def _euroc_columns(path: Path, header: str) -> list[int]:
    names = [c.strip().lower() for c in header.lstrip("#").split(",")]
    base = [re.sub(r"\s*\[.*?\]\s*$", "", n).strip() for n in names]

    def find(prefix: str, axis: str) -> int:
        for i, n in enumerate(base):
            if n.startswith(prefix) and n.endswith(f"_{axis}"):
                return i
        raise ReaderError(path, f"CSV header has no column {prefix}..._{axis} "
                          f"(columns: {', '.join(base[:10])})")

    cols = [0] + [find("p", a) for a in "xyz"] + [find("q", a) for a in "wxyz"]
    if not base[0].startswith("timestamp") and base[0] not in ("t", "time", "stamp"):
        raise ReaderError(path, f"CSV header's first column is {base[0]!r}, not the timestamp")
    return cols


def _euroc(path: Path, text: str) -> Trajectory:
    head = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
    cols = list(range(8))
    if head.startswith("#"):
        cols = _euroc_columns(path, head)
    first = first_tokens(text, ",")
    _need_rows(path, len(first), "EuRoC CSV trajectory")
    line_of = line_finder(text)
    stamps = stamps_from_nanoseconds(path, first, line_of)
    table = fast_table(path, text, columns=7, delimiter=",", usecols=tuple(cols[1:]),
                       what="a EuRoC pose (p_x p_y p_z q_w q_x q_y q_z)")
    quat = table[:, [4, 5, 6, 3]].copy()
    return Trajectory(path, "euroc", stamps, quat, table[:, 0:3].copy(), line_of,
                      "the file (nanoseconds)")


# --------------------------------------------------------------------------- points files

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_points(path: Path) -> F64:
    """``(P, 3)`` float64 points from a ``.ply`` or ``.xyz`` file."""
    if path.suffix.lower() == ".ply":
        return _ply(path)
    text = read_text(path, what="points file")
    if not first_tokens(text):
        return np.zeros((0, 3))
    delimiter = "," if "," in text[:4096] else None
    return fast_table(path, text, columns=3, delimiter=delimiter, usecols=(0, 1, 2),
                      what="a point (x y z)")


def _ply(path: Path) -> F64:
    data = read_bytes(path, what="points file")
    if not data.startswith(b"ply"):
        raise ReaderError(path, "not a PLY file (no 'ply' magic)")
    end = data.find(b"end_header")
    if end < 0:
        raise ReaderError(path, "PLY header has no end_header (truncated?)")
    nl = data.find(b"\n", end)
    body_at = len(data) if nl < 0 else nl + 1
    header = data[:end].decode("ascii", errors="replace").splitlines()
    fmt = ""
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for raw in header[1:]:
        parts = raw.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format" and len(parts) >= 2:
            fmt = parts[1]
        elif parts[0] == "element" and len(parts) == 3 and parts[2].isdigit():
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property" and elements:
            if len(parts) == 3:
                if parts[1] not in _PLY_TYPES:
                    raise ReaderError(path, f"PLY property type {parts[1]!r} unknown")
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]]))
            else:
                elements[-1][2].append((parts[-1], "list"))
        else:
            raise ReaderError(path, f"PLY header line {raw.strip()[:60]!r} not understood")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ReaderError(path, f"PLY format {fmt!r} unknown")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise ReaderError(path, "PLY file has no vertex element")
    k = names.index("vertex")
    if any(t == "list" for e in elements[: k + 1] for _n, t in e[2]):
        raise ReaderError(path, "PLY vertex (or an element before it) has list properties")
    _name, count, props = elements[k]
    pnames = [n for n, _t in props]
    if not all(a in pnames for a in "xyz"):
        raise ReaderError(path, f"PLY vertex has no x, y, z properties ({', '.join(pnames)})")
    if fmt == "ascii":
        lines = data[body_at:].decode("ascii", errors="replace").splitlines()
        skip = sum(e[1] for e in elements[:k])
        chunk = lines[skip: skip + count]
        if len(chunk) < count:
            raise ReaderError(path, f"PLY file holds {len(chunk)} of its {count} vertices "
                              "(truncated)")
        idx = [pnames.index(a) for a in "xyz"]
        toks = [(body_at + skip + i, ln.split()) for i, ln in enumerate(chunk)]
        table = number_table(path, toks, columns=len(props), what="a PLY vertex")
        return np.ascontiguousarray(table[:, idx])
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body_at
    for e in elements[:k]:
        offset += e[1] * int(np.dtype([(n, order + t) for n, t in e[2]]).itemsize)
    dtype = np.dtype([(n, order + t) for n, t in props])
    need = offset + count * dtype.itemsize
    if need > len(data):
        raise ReaderError(path, f"PLY file is {len(data)} bytes; its {count} vertices need "
                          f"{need} (truncated)")
    arr = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    pts = np.stack([arr[a].astype(np.float64) for a in "xyz"], axis=1)
    bad = ~np.isfinite(pts).all(axis=1)
    if bool(bad.any()):
        raise ReaderError(path, f"vertex {int(np.argmax(bad))}: non-finite coordinates")
    return pts
