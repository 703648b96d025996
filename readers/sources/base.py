"""What every container reader offers: one streaming scan that hands batches of raw payloads
to sinks, and returns the topic list and time span.

A source never decodes messages itself. For each channel it asks ``select`` for a sink
(``None``: only count this channel's messages) and feeds that sink batches: one buffer,
the offset and length of every payload in it, and the log times. The buffer is only valid
during the call; a sink that keeps bytes copies them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from readers.decode.vector import Buffer
from readers.records import I64, TopicInfo

Progress = Callable[[int, int], None]
"""``progress(done, total)``: bytes (files) or messages (sqlite), called now and then."""


@dataclass(frozen=True, slots=True)
class ChannelDesc:
    """One channel (MCAP) / connection (ROS 1) / topic (ROS 2 bag).

    ``type`` is normalised (:func:`readers.msgtypes.normalise_type`); ``encoding`` is
    ``cdr``, ``ros1``, ``json``, ``protobuf`` or whatever the file says.
    """

    topic: str
    type: str
    encoding: str
    schema_name: str = ""
    schema_encoding: str = ""
    schema_data: bytes = b""


class Sink(Protocol):
    """Receives the raw payloads of one topic."""

    def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
        """One batch: payload ``i`` is ``buf[offsets[i] : offsets[i] + lengths[i]]``."""
        ...


Select = Callable[[ChannelDesc], Sink | None]


@dataclass
class ScanResult:
    """What a scan found besides the decoded payloads."""

    profile: str
    topics: list[TopicInfo]
    start_ns: int | None
    end_ns: int | None
    warnings: list[str] = field(default_factory=list)


class Source(Protocol):
    """A container reader (MCAP file, ROS 1 bag, ROS 2 bag, sqlite3 database)."""

    path: Path
    container: str

    def scan(self, select: Select, progress: Progress | None = None) -> ScanResult:
        """Read the whole recording once, streaming payloads into the selected sinks."""
        ...


class TopicCounter:
    """Message counts per (topic, type, encoding), in order of first appearance."""

    def __init__(self) -> None:
        self.counts: dict[tuple[str, str, str], int] = {}
        self.start: int | None = None
        self.end: int | None = None

    def add(self, desc: ChannelDesc, count: int) -> None:
        """Count ``count`` more messages (0 registers the topic)."""
        key = (desc.topic, desc.type, desc.encoding)
        self.counts[key] = self.counts.get(key, 0) + int(count)

    def span(self, log_times: I64) -> None:
        """Extend the time span by a batch of log times."""
        if log_times.shape[0] == 0:
            return
        lo, hi = int(np.min(log_times)), int(np.max(log_times))
        self.start = lo if self.start is None else min(self.start, lo)
        self.end = hi if self.end is None else max(self.end, hi)

    def span_values(self, lo: int | None, hi: int | None) -> None:
        """Extend the time span by known bounds."""
        if lo is not None:
            self.start = lo if self.start is None else min(self.start, lo)
        if hi is not None:
            self.end = hi if self.end is None else max(self.end, hi)

    def topics(self) -> list[TopicInfo]:
        """The topic list."""
        return [TopicInfo(t, ty, enc, n) for (t, ty, enc), n in self.counts.items()]
