"""Input readers, chosen by what the input is (not its extension): the one sniffer.

:func:`detect` names the kind of an input:

- a directory: ``ros2bag`` (holds ``metadata.yaml``), ``colmap-model`` (holds a COLMAP
  model, or ``sparse/0/`` with one), ``colmap-dir`` (its sub-directories hold models),
  ``trajectory-dir`` (holds trajectory files);
- a file, by its first bytes: MCAP magic, ``#ROSBAG V2.0``, ``SQLite format 3`` (the
  :data:`SOURCES` registry), else a trajectory's text (TUM, KITTI, EuRoC CSV:
  :func:`readers.sources.trajectory.sniff_text`) -> ``trajectory``.

Recordings (MCAP, bags) are streamed by a :class:`Source` from :func:`open_source`; the file
inputs (:data:`FILE_KINDS`) have no topics and are read whole by
:func:`readers.sources.segment_files.read_files`.
"""

from __future__ import annotations

import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from readers.errors import ReaderError
from readers.sources.base import ChannelDesc, Progress, ScanResult, Select, Sink, Source
from readers.sources.files import check_openable
from readers.sources.mcap import MAGIC, McapSource
from readers.sources.rosbag import ROSBAG1_MAGIC, Ros1BagSource, Ros2BagSource, Ros2Db3Source

__all__ = [
    "FILE_KINDS",
    "SOURCES",
    "ChannelDesc",
    "Progress",
    "ScanResult",
    "Select",
    "Sink",
    "Source",
    "SourceKind",
    "detect",
    "open_source",
]

SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass(frozen=True, slots=True)
class SourceKind:
    """One entry of the registry: how to recognise a file and how to open it."""

    name: str
    sniff: Callable[[bytes], bool]
    open: Callable[[Path], Source]


SOURCES: tuple[SourceKind, ...] = (
    SourceKind("mcap", lambda head: head.startswith(MAGIC), McapSource),
    SourceKind("ros1bag", lambda head: head.startswith(ROSBAG1_MAGIC), Ros1BagSource),
    SourceKind("ros2-db3", lambda head: head.startswith(SQLITE_MAGIC), Ros2Db3Source),
)
"""File readers, tried in order on the first 16 bytes."""


FILE_KINDS: tuple[str, ...] = ("trajectory", "trajectory-dir", "colmap-model", "colmap-dir")
"""Kinds :func:`detect` returns for inputs read by :mod:`readers.sources.segment_files`."""


def _detect_dir(path: Path) -> str:
    from readers.sources import segment_files as files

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


def detect(path: Path) -> str:
    """The kind of input ``path`` is (see the module docstring).

    Raises
    ------
    ReaderError
        Missing path, symbolic link loop, FIFO / socket / device, empty file, unknown
        format.
    """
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
    for kind in SOURCES:
        if kind.sniff(head[:16]):
            return kind.name
    if path.name == "metadata.yaml":
        return "ros2bag-metadata"
    if MAGIC.startswith(head[:16]) or ROSBAG1_MAGIC.startswith(head[:16]):
        raise ReaderError(path, "truncated file (incomplete magic bytes)")
    if sniff_text(head) is not None:
        return "trajectory"
    raise ReaderError(
        path, "not a recording: neither MCAP, ROS 1 bag, ROS 2 bag, sqlite3, nor a trajectory "
        f"file (TUM, KITTI, EuRoC CSV) (unknown first bytes {head[:8]!r})"
    )


def open_source(path: Path, kind: str | None = None) -> Source:
    """The streaming reader for the recording ``path`` (``kind`` from :func:`detect`).

    Raises
    ------
    ReaderError
        Missing path, empty file, directory without ``metadata.yaml``, unknown format, or
        a file input (:data:`FILE_KINDS`), which has no streaming reader.
    """
    kind = kind or detect(path)
    if kind == "ros2bag":
        return Ros2BagSource(path)
    if kind == "ros2bag-metadata":
        return Ros2BagSource(path.parent)
    for entry in SOURCES:
        if entry.name == kind:
            return entry.open(path)
    raise ReaderError(path, f"a {kind} input is not a recording with topics")
