"""Readers: recordings (MCAP, ROS 1 bags, ROS 2 bags) into typed multi-body records.

Nothing in this package imports from ``bgrerun``.
"""

from readers.errors import ReaderError
from readers.pairing import PairedFrames, pair_tracks
from readers.records import (
    Provenance,
    ReadOptions,
    Recording,
    SegmentDetection,
    SegmentSpec,
    SegmentTrack,
    TopicInfo,
)

__all__ = [
    "PairedFrames",
    "Provenance",
    "ReadOptions",
    "ReaderError",
    "Recording",
    "SegmentDetection",
    "SegmentSpec",
    "SegmentTrack",
    "TopicInfo",
    "pair_tracks",
]
