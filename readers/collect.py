"""Sinks: what happens to the payloads of each topic during the one scan.

The :class:`Collector` picks, per channel, a decoder by type and encoding and a sink:

- pose-like topics (one or more poses per message): decoded batch by batch into arrays;
- whole-trajectory topics (Path, PosesInFrame) and point topics in ``latest`` mode: only
  the bytes of the latest message (by stamp) are kept and decoded at the end;
- point topics in ``union`` mode: every cloud decoded as it comes; the union keeps each
  distinct point once.

With an explicit mapping only the mapped topics are decoded; otherwise every topic of a
known type is (discovery decides afterwards which become segments).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from readers import msgtypes as mt
from readers.decode.batch import PoseBatch, PoseDecoder, empty_batch, remap
from readers.decode.foxglove import (
    FoxglovePoseDecoder,
    Parsed,
    decode_point_cloud,
    json_parser,
    message_time,
    protobuf_parser,
)
from readers.decode.points import Cloud
from readers.decode.ros import RosPoseDecoder, decode_path, decode_pointcloud2, message_stamp
from readers.decode.vector import I32, Buffer, DecodeError
from readers.errors import ReaderError
from readers.heap import release_free_heap
from readers.images import ImageCollector
from readers.records import F64, I64, PointsMode, ReadOptions
from readers.sources.base import ChannelDesc, Sink

ROS_ENCODINGS = ("cdr", "ros1")
FOXGLOVE_ENCODINGS = ("json", "protobuf")


@dataclass
class PoseTopic:
    """All pose samples of one topic, in file order.

    Arrays are ``(M,)`` / ``(M, 4)`` / ``(M, 3)``; ``msg`` is the message index within the
    topic, ``index`` the position inside the message (TF, Path), ``frame``/``child`` codes
    into ``frame_names``/``child_names``.
    """

    topic: str
    type: str
    kind: mt.Kind
    messages: int
    msg: I64
    index: I64
    stamp: I64
    log_time: I64
    stamped: NDArray[np.bool_]
    quat: F64
    pos: F64
    frame: I32
    frame_names: list[str]
    child: I32 | None
    child_names: list[str] | None
    notes: list[str] = field(default_factory=list)

    @property
    def size(self) -> int:
        """Number of samples."""
        return int(self.msg.shape[0])


@dataclass
class PointsTopic:
    """The points of one topic: the latest cloud, or the union of all clouds."""

    topic: str
    type: str
    messages: int
    frame_id: str
    points: F64
    clouds: int
    stamp: int | None


def _fail(path: Path, topic: str, err: DecodeError, base: int) -> ReaderError:
    if err.index is None:
        return ReaderError(path, f"{err.what} (message {base})", topic=topic)
    return ReaderError(path, f"{err.what} (message {base + err.index})", topic=topic)


def _topic_from_batch(
    desc: ChannelDesc, kind: mt.Kind, messages: int, batch: PoseBatch, logs: I64
) -> PoseTopic:
    # all stamped / not indexed: one shared read-only value, no array per sample
    stamped = (batch.stamped if batch.stamped is not None
               else np.broadcast_to(np.ones(1, dtype=bool), (batch.size,)))
    return PoseTopic(
        topic=desc.topic,
        type=desc.type,
        kind=kind,
        messages=messages,
        msg=batch.msg,
        index=(batch.index if batch.index is not None
               else np.broadcast_to(np.zeros(1, np.int64), (batch.size,))),
        stamp=batch.stamp,
        log_time=logs,
        stamped=stamped,
        quat=batch.quat,
        pos=batch.pos,
        frame=batch.frame,
        frame_names=batch.frame_names,
        child=batch.child,
        child_names=batch.child_names,
    )


class PoseSink:
    """Decodes every batch of a pose-like topic into arrays."""

    def __init__(self, path: Path, desc: ChannelDesc, kind: mt.Kind, decoder: PoseDecoder) -> None:
        self.path = path
        self.desc = desc
        self.kind = kind
        self.decoder = decoder
        self.parts: list[PoseBatch] = []
        self.logs: list[I64] = []
        self.n = 0

    def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
        """Decode one batch."""
        try:
            batch = self.decoder.decode(buf, offsets, lengths)
        except DecodeError as err:
            raise _fail(self.path, self.desc.topic, err, self.n) from err
        self.logs.append(log_times[batch.msg])
        batch.msg = batch.msg + self.n
        self.n += int(offsets.shape[0])
        self.parts.append(batch)

    def finish(self) -> PoseTopic:
        """All samples. The batches are joined one field at a time and let go as they are
        (the sink keeps none of them), so that the peak is the batches and one joined
        field, not the batches twice."""
        with_child = self.kind in ("transform", "tf") or self.desc.type == mt.ODOMETRY
        parts = [p for p in self.parts if p.size] or [empty_batch(with_child=with_child)]
        self.parts = []
        frame_table: dict[str, int] = {}
        frame_names: list[str] = []
        child_table: dict[str, int] = {}
        child_names: list[str] = []
        frames = [remap(p.frame, p.frame_names, frame_table, frame_names) for p in parts]
        has_child = all(p.child is not None for p in parts)
        children = [
            remap(p.child, p.child_names or [], child_table, child_names)
            for p in parts
            if p.child is not None
        ]

        def join(name: str) -> NDArray[Any]:
            out = np.concatenate([getattr(q, name) for q in parts])
            for q in parts:
                setattr(q, name, None)  # let go of this field's batches now
            return out

        stamped = (
            None
            if all(p.stamped is None for p in parts)
            else np.concatenate(
                [p.stamped if p.stamped is not None else np.ones(p.size, bool) for p in parts]
            )
        )
        index = (
            None
            if all(p.index is None for p in parts)
            else np.concatenate(
                [p.index if p.index is not None else np.zeros(p.size, np.int64) for p in parts]
            )
        )
        for p in parts:
            p.index = p.stamped = None
        frame = np.concatenate(frames)
        del frames
        child = np.concatenate(children) if has_child else None
        del children
        msg, stamp, quat, pos = join("msg"), join("stamp"), join("quat"), join("pos")
        parts.clear()
        batch = PoseBatch(
            msg=msg,
            stamp=stamp,
            stamped=stamped,
            quat=quat,
            pos=pos,
            frame=frame,
            frame_names=frame_names,
            child=child,
            child_names=child_names if has_child else None,
            index=index,
        )
        logs = np.concatenate(self.logs) if self.logs else np.zeros(0, np.int64)
        self.logs = []
        return _topic_from_batch(self.desc, self.kind, self.n, batch, logs)


StampOf = Callable[[Buffer], int | None]


class LatestSink:
    """Keeps only the bytes of the latest message (largest stamp; ties: the later one)."""

    def __init__(self, path: Path, desc: ChannelDesc, stamp_of: StampOf) -> None:
        self.path = path
        self.desc = desc
        self.stamp_of = stamp_of
        self.best: tuple[int, int, bytes, int] | None = None
        self.n = 0

    def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
        """Look at each message's stamp, keep the latest."""
        view = memoryview(buf)
        for i, (o, ln, t) in enumerate(
            zip(offsets.tolist(), lengths.tolist(), log_times.tolist(), strict=True)
        ):
            raw = view[o : o + ln]
            try:
                stamp = self.stamp_of(raw)
            except DecodeError as err:
                raise _fail(self.path, self.desc.topic, err, self.n + i) from err
            key = t if stamp is None else stamp
            if self.best is None or key >= self.best[0]:
                self.best = (key, self.n + i, bytes(raw), t)
        self.n += int(offsets.shape[0])


class UnionSink:
    """Decodes every cloud of a points topic."""

    def __init__(self, path: Path, desc: ChannelDesc, decode: Callable[[Buffer], Cloud]) -> None:
        self.path = path
        self.desc = desc
        self.decode = decode
        self.clouds: list[Cloud] = []
        self.n = 0

    def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
        """Decode each cloud."""
        view = memoryview(buf)
        for i, (o, ln) in enumerate(zip(offsets.tolist(), lengths.tolist(), strict=True)):
            try:
                self.clouds.append(self.decode(view[o : o + ln]))
            except DecodeError as err:
                raise _fail(self.path, self.desc.topic, err, self.n + i) from err
        self.n += int(offsets.shape[0])
        del log_times


def _ros_stamp(cdr: bool) -> StampOf:
    def stamp(raw: Buffer) -> int:
        return message_stamp(raw, 0, len(raw), cdr=cdr)

    return stamp


def _fox_stamp(parse: Callable[[Buffer], Parsed]) -> StampOf:
    def stamp(raw: Buffer) -> int | None:
        return message_time(parse, raw)

    return stamp


def _parser(desc: ChannelDesc) -> Callable[[Buffer], Parsed]:
    if desc.encoding == "json":
        return json_parser()
    return protobuf_parser(desc.schema_name, desc.schema_data)


def supported(desc: ChannelDesc) -> str | None:
    """``None`` if the readers decode this channel, else why not."""
    kind = mt.kind_of(desc.type)
    if kind is None:
        return f"type {desc.type or '(none)'} is not a pose or points type"
    if desc.type in mt.ROS_TYPES and desc.encoding not in ROS_ENCODINGS:
        return f"{mt.short_name(desc.type)} in encoding {desc.encoding!r} is not supported"
    if desc.type in mt.FOXGLOVE_TYPES and desc.encoding not in FOXGLOVE_ENCODINGS:
        return f"{mt.short_name(desc.type)} in encoding {desc.encoding!r} is not supported"
    if desc.encoding == "protobuf" and desc.schema_encoding != "protobuf":
        return "protobuf channel without a protobuf schema"
    return None


#: Samples of a pose topic from which :meth:`Collector.finish` returns the memory its
#: batches held (about 100 bytes a sample) before the next topic's: a millisecond a call.
TRIM_SAMPLES = 10_000


class Collector:
    """Chooses sinks during the scan and turns them into decoded topics afterwards."""

    def __init__(self, path: Path, options: ReadOptions) -> None:
        self.path = path
        self.options = options
        self.explicit = bool(options.segments)
        self.wanted: set[str] = set()
        for spec in options.segments:
            self.wanted.add(spec.pose_topic.strip("/"))
            head, _sep, base = spec.pose_topic.strip("/").rpartition("/")
            if base == "tf":
                # a TF chain may run through static transforms: read the sibling topic too
                self.wanted.add(f"{head}/tf_static" if head else "tf_static")
            if spec.points_topic:
                self.wanted.add(spec.points_topic.strip("/"))
        self.sinks: dict[str, tuple[ChannelDesc, Sink]] = {}
        self.unsupported: dict[str, str] = {}
        self.warnings: list[str] = []
        self.images = ImageCollector(path, options)

    def select(self, desc: ChannelDesc) -> Sink | None:
        """The sink for a channel, or ``None`` to only count it."""
        if mt.image_kind(desc.type) is not None:
            return self.images.select(desc)
        if self.explicit and desc.topic.strip("/") not in self.wanted:
            return None
        reason = supported(desc)
        if reason is not None:
            if mt.kind_of(desc.type) is not None or self.explicit:
                self.unsupported.setdefault(desc.topic, reason)
            return None
        have = self.sinks.get(desc.topic)
        if have is not None:
            first = have[0]
            if (first.type, first.encoding) == (desc.type, desc.encoding):
                return have[1]
            self.warnings.append(
                f"{desc.topic}: channels of different types ({first.type}, {desc.type}); "
                f"only {first.type} is read"
            )
            return None
        try:
            sink = self._make(desc)
        except DecodeError as err:
            raise ReaderError(self.path, err.what, topic=desc.topic) from err
        self.sinks[desc.topic] = (desc, sink)
        return sink

    def _make(self, desc: ChannelDesc) -> Sink:
        kind = mt.kind_of(desc.type)
        ros = desc.encoding in ROS_ENCODINGS
        cdr = desc.encoding == "cdr"
        mode: PointsMode = self.options.points_mode
        if kind == "points":
            if ros:
                def decode(raw: Buffer) -> Cloud:
                    return decode_pointcloud2(raw, 0, len(raw), cdr=cdr)
                if mode == "union":
                    return UnionSink(self.path, desc, decode)
                return LatestSink(self.path, desc, _ros_stamp(cdr))
            parse = _parser(desc)

            def decode_fox(raw: Buffer) -> Cloud:
                return decode_point_cloud(parse, raw)

            if mode == "union":
                return UnionSink(self.path, desc, decode_fox)
            return LatestSink(self.path, desc, _fox_stamp(parse))
        if kind == "path":
            if ros:
                return LatestSink(self.path, desc, _ros_stamp(cdr))
            return LatestSink(self.path, desc, _fox_stamp(_parser(desc)))
        assert kind is not None
        decoder: PoseDecoder
        if ros:
            decoder = RosPoseDecoder(desc.type, cdr=cdr)
        else:
            decoder = FoxglovePoseDecoder(desc.type, _parser(desc))
        return PoseSink(self.path, desc, kind, decoder)

    # ------------------------------------------------------------------ results

    def finish(self) -> tuple[dict[str, PoseTopic], dict[str, PointsTopic]]:
        """Decoded pose topics and points topics, by topic name."""
        poses: dict[str, PoseTopic] = {}
        points: dict[str, PointsTopic] = {}
        for topic, (desc, sink) in self.sinks.items():
            kind = mt.kind_of(desc.type)
            if isinstance(sink, PoseSink):
                poses[topic] = got = sink.finish()
                if got.size >= TRIM_SAMPLES:
                    # its batches, let go field by field, back to the system before the
                    # next topic's joined fields take pages of their own
                    release_free_heap()
            elif kind == "path" and isinstance(sink, LatestSink):
                poses[topic] = self._finish_path(desc, sink)
            elif isinstance(sink, LatestSink):
                points[topic] = self._finish_latest_points(desc, sink)
            elif isinstance(sink, UnionSink):
                points[topic] = _union(desc, sink)
        return poses, points

    def _finish_path(self, desc: ChannelDesc, sink: LatestSink) -> PoseTopic:
        if sink.best is None:
            return _topic_from_batch(desc, "path", 0, empty_batch(with_child=False),
                                     np.zeros(0, np.int64))
        _key, index, raw, log = sink.best
        try:
            if desc.encoding in ROS_ENCODINGS:
                batch = decode_path(raw, 0, len(raw), cdr=desc.encoding == "cdr")
            else:
                offs = np.zeros(1, dtype=np.int64)
                lens = np.array([len(raw)], dtype=np.int64)
                batch = FoxglovePoseDecoder(desc.type, _parser(desc)).decode(raw, offs, lens)
        except DecodeError as err:
            raise _fail(self.path, desc.topic, DecodeError(err.what), index) from err
        notes: list[str] = []
        if sink.n > 1:
            notes.append(f"{sink.n} messages, the latest used")
        if desc.type == mt.FG_POSES_IN_FRAME and batch.size > 1:
            batch.stamp = np.arange(batch.size, dtype=np.int64)
            batch.stamped = None
            notes.append("PosesInFrame has no per-pose stamps: poses numbered 0..N-1 as stamps")
        batch.msg = np.full(batch.size, index, dtype=np.int64)
        out = _topic_from_batch(desc, "path", sink.n, batch, np.full(batch.size, log, np.int64))
        out.notes.extend(notes)
        return out

    def _finish_latest_points(self, desc: ChannelDesc, sink: LatestSink) -> PointsTopic:
        if sink.best is None:
            return PointsTopic(desc.topic, desc.type, 0, "", np.zeros((0, 3)), 0, None)
        _key, index, raw, _log = sink.best
        try:
            if desc.encoding in ROS_ENCODINGS:
                cloud = decode_pointcloud2(raw, 0, len(raw), cdr=desc.encoding == "cdr")
            else:
                cloud = decode_point_cloud(_parser(desc), raw)
        except DecodeError as err:
            raise _fail(self.path, desc.topic, DecodeError(err.what), index) from err
        return PointsTopic(
            desc.topic, desc.type, sink.n, cloud.frame_id, cloud.points, 1, cloud.stamp
        )


def _union(desc: ChannelDesc, sink: UnionSink) -> PointsTopic:
    clouds = sink.clouds
    if not clouds:
        return PointsTopic(desc.topic, desc.type, 0, "", np.zeros((0, 3)), 0, None)
    pts = np.concatenate([c.points for c in clouds])
    if len(clouds) > 1 and pts.shape[0]:
        # a set union: points repeated in several clouds count once (first kept, order kept)
        _, first = np.unique(pts, axis=0, return_index=True)
        if first.shape[0] < pts.shape[0]:
            pts = pts[np.sort(first)]
    latest = max(range(len(clouds)), key=lambda i: (clouds[i].stamp, i))
    return PointsTopic(
        desc.topic,
        desc.type,
        sink.n,
        clouds[latest].frame_id,
        pts,
        len(clouds),
        clouds[latest].stamp,
    )
