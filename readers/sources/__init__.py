"""Container readers behind one protocol, chosen by what the file is (not its extension).

:func:`open_source` sniffs: a directory must hold ``metadata.yaml`` (ROS 2 bag); a file is
recognised by its first bytes (MCAP magic, ``#ROSBAG V2.0``, ``SQLite format 3``).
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
    "SOURCES",
    "ChannelDesc",
    "Progress",
    "ScanResult",
    "Select",
    "Sink",
    "Source",
    "SourceKind",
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


def open_source(path: Path) -> Source:
    """The reader for ``path``.

    Raises
    ------
    ReaderError
        Missing path, symbolic link loop, FIFO / socket / device, empty file, directory
        without ``metadata.yaml``, unknown format.
    """
    st = check_openable(path)  # regular files and directories only (no FIFO, device, loop)
    if stat.S_ISDIR(st.st_mode):
        return Ros2BagSource(path)
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as err:
        raise ReaderError(path, f"cannot read: {err.strerror or err}") from err
    if not head:
        raise ReaderError(path, "empty file (0 bytes)")
    for kind in SOURCES:
        if kind.sniff(head):
            return kind.open(path)
    if path.name == "metadata.yaml":
        return Ros2BagSource(path.parent)
    if MAGIC.startswith(head) or ROSBAG1_MAGIC.startswith(head):
        raise ReaderError(path, "truncated file (incomplete magic bytes)")
    raise ReaderError(
        path, "not a recording: neither MCAP, ROS 1 bag, ROS 2 bag nor sqlite3 (unknown magic "
        f"bytes {head[:8]!r})"
    )
