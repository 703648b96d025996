"""Input readers, chosen by what the input is (not its extension).

:func:`readers.containers.detect` (re-exported here) names the kind of an input, by its first
bytes or its directory's entries; the file formats' openers are the :data:`SOURCES`
registry. Recordings (MCAP, bags) are streamed by a :class:`Source` from
:func:`open_source`; the file inputs (:data:`FILE_KINDS`) have no topics and are read whole
by :func:`readers.sources.segment_files.read_files`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from readers.containers import FILE_KINDS, InputKind, detect
from readers.errors import ReaderError
from readers.sources.base import ChannelDesc, Progress, ScanResult, Select, Sink, Source
from readers.sources.mcap import McapSource
from readers.sources.rosbag import Ros1BagSource, Ros2BagSource, Ros2Db3Source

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

@dataclass(frozen=True, slots=True)
class SourceKind:
    """One entry of the registry: the input kind (:data:`readers.containers.MAGICS`) and how to
    open it."""

    name: InputKind
    open: Callable[[Path], Source]


SOURCES: tuple[SourceKind, ...] = (
    SourceKind("mcap", McapSource),
    SourceKind("ros1bag", Ros1BagSource),
    SourceKind("ros2-db3", Ros2Db3Source),
)
"""The streaming readers of the file formats :func:`detect` tells by their magic."""


def open_source(path: Path, kind: InputKind | None = None) -> Source:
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
