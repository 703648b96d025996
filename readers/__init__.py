"""Readers: recordings (MCAP, ROS 1 bags, ROS 2 bags) and segment files (COLMAP models,
TUM / KITTI / EuRoC trajectories) into typed multi-body records.

Nothing in this package imports from ``bgrerun``.

Entry points: :func:`open_recording` (path -> :class:`Recording`), :func:`inspect_recording`
(the same, for ``bgrerun inspect``), :func:`sniff` (path -> its container, the one
vocabulary of every output), :func:`load_mapping` (TOML -> :class:`ReadOptions`),
:func:`parse_segment_arg` (``NAME=POSE_TOPIC[,POINTS_TOPIC]`` -> :class:`SegmentSpec`),
:func:`build_options` (CLI-style values -> :class:`ReadOptions`).

The names are imported on first use: ``import readers.records`` or ``import readers.containers``
loads no container library (MCAP, bag, sqlite3, compression, YAML).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from readers.api import input_files, inspect_recording, open_recording
    from readers.containers import ContainerKind, sniff
    from readers.errors import ReaderError
    from readers.options import build_options, load_mapping, parse_segment_arg
    from readers.pairing import PairedFrames, pair_tracks
    from readers.records import (
        CameraIntrinsics,
        Provenance,
        ReadOptions,
        Recording,
        SegmentDetection,
        SegmentSpec,
        SegmentTrack,
        TopicInfo,
    )

#: Each public name and the module it comes from.
_LAZY = {
    **dict.fromkeys(("input_files", "inspect_recording", "open_recording"), "readers.api"),
    "ReaderError": "readers.errors",
    **dict.fromkeys(("build_options", "load_mapping", "parse_segment_arg"), "readers.options"),
    **dict.fromkeys(("PairedFrames", "pair_tracks"), "readers.pairing"),
    **dict.fromkeys(("CameraIntrinsics", "Provenance", "ReadOptions", "Recording",
                     "SegmentDetection", "SegmentSpec", "SegmentTrack", "TopicInfo"),
                    "readers.records"),
    **dict.fromkeys(("ContainerKind", "sniff"), "readers.containers"),
}

__all__ = [
    "CameraIntrinsics",
    "ContainerKind",
    "PairedFrames",
    "Provenance",
    "ReadOptions",
    "ReaderError",
    "Recording",
    "SegmentDetection",
    "SegmentSpec",
    "SegmentTrack",
    "TopicInfo",
    "build_options",
    "input_files",
    "inspect_recording",
    "load_mapping",
    "open_recording",
    "pair_tracks",
    "parse_segment_arg",
    "sniff",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        msg = f"module 'readers' has no attribute {name!r}"
        raise AttributeError(msg)
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
