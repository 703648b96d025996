"""Readers: recordings (MCAP, ROS 1 bags, ROS 2 bags) and segment files (COLMAP models,
TUM / KITTI / EuRoC trajectories) into typed multi-body records.

Nothing in this package imports from ``bgrerun``.

Entry points: :func:`open_recording` (path -> :class:`Recording`), :func:`inspect_recording`
(the same, for ``bgrerun inspect``), :func:`load_mapping` (TOML -> :class:`ReadOptions`),
:func:`parse_segment_arg` (``NAME=POSE_TOPIC[,POINTS_TOPIC]`` -> :class:`SegmentSpec`),
:func:`build_options` (CLI-style values -> :class:`ReadOptions`).
"""

from readers.api import input_files, inspect_recording, open_recording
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

__all__ = [
    "CameraIntrinsics",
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
]
