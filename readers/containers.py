"""What an input is, by its first bytes or its directory's entries (never its extension):
the one sniffer, and the one container vocabulary every output uses.

Two names per input:

- its **container** (:data:`ContainerKind`), the format family every output names:
  ``mcap``, ``ros1bag``, ``ros2bag`` (a bag directory, its ``metadata.yaml`` or one of its
  ``.db3`` files), ``trajectory`` (TUM, KITTI, EuRoC CSV files or a folder of them),
  ``colmap`` (a COLMAP model or a folder of them), or ``unknown``; it is what
  ``Provenance.container``, the batch index's ``container`` column and an annotation's
  ``container`` metadata hold. :func:`sniff` gives it and never raises.
- its **input kind** (:data:`InputKind`), how the readers open it: :func:`detect`, which
  raises :class:`~readers.errors.ReaderError` for what no reader takes.

A directory: ``ros2bag`` (holds ``metadata.yaml``), ``colmap-model`` (holds a COLMAP model,
or ``sparse/0/`` with one), ``colmap-dir`` (its sub-directories hold models),
``trajectory-dir`` (holds trajectory files). A file, by its first 16 bytes: MCAP magic,
``#ROSBAG V2.0``, ``SQLite format 3`` (:data:`MAGICS`), else a trajectory's text
(:func:`readers.sources.trajectory.sniff_text`, the only step that reads more and imports
numpy).

Importing this module costs nothing beyond the standard library.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Literal, get_args

from readers.errors import ReaderError

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
HEAD_BYTES = 16
"""Bytes :func:`sniff` reads to tell a recording (the magics fit)."""

ContainerKind = Literal["mcap", "ros1bag", "ros2bag", "trajectory", "colmap", "unknown"]
InputKind = Literal["mcap", "ros1bag", "ros2-db3", "ros2bag", "ros2bag-metadata",
                    "trajectory", "trajectory-dir", "colmap-model", "colmap-dir"]

CONTAINERS: tuple[ContainerKind, ...] = get_args(ContainerKind)

MAGICS: tuple[tuple[InputKind, bytes], ...] = (
    ("mcap", MCAP_MAGIC),
    ("ros1bag", ROSBAG1_MAGIC),
    ("ros2-db3", SQLITE_MAGIC),
)
"""File formats by their first bytes, tried in order."""

FILE_KINDS: tuple[InputKind, ...] = ("trajectory", "trajectory-dir", "colmap-model",
                                     "colmap-dir")
"""Input kinds read whole by :mod:`readers.sources.segment_files` (no topics)."""

_CONTAINER: dict[InputKind, ContainerKind] = {
    "mcap": "mcap", "ros1bag": "ros1bag", "ros2-db3": "ros2bag", "ros2bag": "ros2bag",
    "ros2bag-metadata": "ros2bag", "trajectory": "trajectory", "trajectory-dir": "trajectory",
    "colmap-model": "colmap", "colmap-dir": "colmap",
}


def container(kind: InputKind) -> ContainerKind:
    """The container an input kind belongs to."""
    return _CONTAINER[kind]


def kind_of_head(head: bytes) -> InputKind | None:
    """The recording format whose magic ``head`` starts with, else ``None``."""
    for kind, magic in MAGICS:
        if head.startswith(magic):
            return kind
    return None


def _detect_dir(path: Path) -> InputKind:
    from readers.sources import segment_dirs as files

    if (path / "metadata.yaml").exists():
        return "ros2bag"
    if files.colmap_model_dir(path) is not None:
        return "colmap-model"
    if files.colmap_segment_dirs(path):
        return "colmap-dir"
    if files.trajectory_files(path):
        return "trajectory-dir"
    # a bag directory missing its metadata: let the bag reader say so
    if any(p.suffix in (".db3", ".mcap") for p in path.iterdir()):
        return "ros2bag"
    raise ReaderError(
        path, "directory is neither a ROS 2 bag (metadata.yaml), a COLMAP model, a directory "
        "of COLMAP models (<segment>/ or <segment>/sparse/0/) nor a directory of trajectory "
        "files (TUM, KITTI, EuRoC CSV)"
    )


def detect(path: Path) -> InputKind:
    """The kind of input ``path`` is (see the module docstring).

    Raises
    ------
    ReaderError
        Missing path, symbolic link loop, FIFO / socket / device, empty file, unknown
        format.
    """
    from readers.sources.files import check_openable

    st = check_openable(path)  # regular files and directories only (no FIFO, device, loop)
    if stat.S_ISDIR(st.st_mode):
        try:
            return _detect_dir(path)
        except OSError as err:
            raise ReaderError(path, f"cannot read directory: {err.strerror or err}") from err
    from readers.sources.trajectory import SNIFF_BYTES, sniff_text

    try:
        with path.open("rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError as err:
        raise ReaderError(path, f"cannot read: {err.strerror or err}") from err
    if not head:
        raise ReaderError(path, "empty file (0 bytes)")
    kind = kind_of_head(head[:HEAD_BYTES])
    if kind is not None:
        return kind
    if path.name == "metadata.yaml":
        return "ros2bag-metadata"
    if MCAP_MAGIC.startswith(head[:16]) or ROSBAG1_MAGIC.startswith(head[:16]):
        raise ReaderError(path, "truncated file (incomplete magic bytes)")
    if sniff_text(head) is not None:
        return "trajectory"
    raise ReaderError(
        path, "not a recording: neither MCAP, ROS 1 bag, ROS 2 bag, sqlite3, nor a trajectory "
        f"file (TUM, KITTI, EuRoC CSV) (unknown first bytes {head[:8]!r})"
    )


def sniff(path: str | Path, *, segment_files: bool = True) -> ContainerKind:
    """The container of ``path`` (:data:`ContainerKind`); ``unknown`` for anything no reader
    takes, a path that cannot be read, a FIFO, socket or device (never opened).

    With ``segment_files=False`` only recordings are told: a file is judged by its first
    :data:`HEAD_BYTES` bytes, a directory by its ``metadata.yaml``, and nothing beyond the
    standard library is imported (the Rerun importer's quick refusal).
    """
    p = Path(path)
    if segment_files:
        try:
            return container(detect(p))
        except (ReaderError, OSError):
            return "unknown"
    try:
        if p.is_dir():
            return "ros2bag" if (p / "metadata.yaml").is_file() else "unknown"
        if not p.is_file():
            return "unknown"
        if p.name == "metadata.yaml":
            return "ros2bag"
        with p.open("rb") as f:
            head = f.read(HEAD_BYTES)
    except OSError:
        return "unknown"
    kind = kind_of_head(head)
    return "unknown" if kind is None else container(kind)
