"""The video beside the segments: image, mask and camera-intrinsics topics.

Images never go into the records (a video is far larger than its poses). During the one
scan that reads the segments, :class:`ImageCollector` only looks at each image message's
header (counts, camera frame, format, size, whether it can be shown) and decodes the camera
intrinsics; :func:`stream_images` reads the images again when a report wants them, one at a
time, with memory bounded by a couple of frames.

Conventions (``docs/input-layout.md``):

- every ``sensor_msgs/Image``, ``sensor_msgs/CompressedImage``, ``foxglove.CompressedImage``
  and ``foxglove.RawImage`` topic is an image topic; one whose last name part is ``mask``,
  ``masks``, ``labels`` or ``segmentation`` (e.g. ``/camera/mask``) is a segment mask: a
  label image (``mono8`` / ``mono16`` / ``8UC1`` / ``16UC1``, or a PNG of one), pixel value
  ``v`` meaning the ``v``-th segment when the segments are ordered by their first stamp,
  ties by name (1-based; 0: none; ``bgrerun inspect`` prints the table), unless the
  mapping has a ``[mask-labels]`` table (then it labels exactly the segments it lists);
- ``sensor_msgs/CameraInfo`` / ``foxglove.CameraCalibration`` give the intrinsics; an image
  topic belongs to the camera whose intrinsics share its frame id (else its namespace:
  ``/cam/image_raw/compressed`` and ``/cam/camera_info``);
- the video shown is the mapping's ``images`` topic, else the image topic (not a mask) with
  intrinsics and the most frames; the mask is the mapping's ``masks`` topic, else the mask
  topic of the same camera.

Nothing here imports from ``bgrerun``.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from readers import msgtypes as mt
from readers.decode.foxglove import Parsed, json_parser, protobuf_parser
from readers.decode.images import (
    ImageDecoder,
    ImageMessage,
    InfoDecoder,
    encoded_kind,
    encoded_size,
    image_decoder,
    image_problem,
    info_decoder,
)
from readers.decode.vector import Buffer, DecodeError
from readers.errors import ReaderError
from readers.records import I64, CameraIntrinsics, ImageTopic, ReadOptions
from readers.sources.base import ChannelDesc, Sink

MASK_NAMES = ("mask", "masks", "labels", "segmentation")
#: Bad frames named one by one in the warnings, per topic (then a count).
NAMED_BAD = 3


def _parts(topic: str) -> list[str]:
    return [p for p in topic.split("/") if p]


def is_mask_topic(topic: str) -> bool:
    """Whether ``topic`` is a segment mask by name (see the module docstring)."""
    parts = _parts(topic)
    return bool(parts) and parts[-1].lower() in MASK_NAMES


def _namespace(topic: str) -> str:
    parts = _parts(topic)
    # /cam/image_raw/compressed -> cam; /cam/camera_info -> cam; /cam/mask -> cam
    if len(parts) >= 3 and parts[-1] in ("compressed", "compressedDepth"):
        parts = parts[:-1]
    return "/".join(parts[:-1])


def _parser(desc: ChannelDesc) -> Callable[[Buffer], Parsed] | None:
    if desc.encoding == "json":
        return json_parser()
    if desc.encoding == "protobuf" and desc.schema_encoding == "protobuf":
        return protobuf_parser(desc.schema_name, desc.schema_data)
    return None


def _supported(desc: ChannelDesc) -> str | None:
    ros = desc.type in (mt.IMAGE, mt.COMPRESSED_IMAGE, mt.CAMERA_INFO)
    if ros and desc.encoding not in ("cdr", "ros1"):
        return f"{mt.short_name(desc.type)} in encoding {desc.encoding!r} is not supported"
    if not ros and desc.encoding not in ("json", "protobuf"):
        return f"{mt.short_name(desc.type)} in encoding {desc.encoding!r} is not supported"
    if desc.encoding == "protobuf" and desc.schema_encoding != "protobuf":
        return "protobuf channel without a protobuf schema"
    return None


def _decoder(desc: ChannelDesc) -> ImageDecoder:
    return image_decoder(desc.type, desc.encoding, _parser(desc))


class _ImageSummary:
    """Looks at every image's header: count, first frame's meta, bad frames."""

    def __init__(self, desc: ChannelDesc, decode: ImageDecoder, warnings: list[str]) -> None:
        self.desc = desc
        self.decode = decode
        self.warnings = warnings
        self.n = 0
        self.bad = 0
        self.first: ImageMessage | None = None
        self.fmt = ""
        self.frames: set[str] = set()
        self.sizes: set[tuple[int, int]] = set()

    def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
        view = memoryview(buf)
        del log_times
        for o, ln in zip(offsets.tolist(), lengths.tolist(), strict=True):
            i = self.n
            self.n += 1
            try:
                msg = self.decode(view[o : o + ln])
                problem = image_problem(msg)
            except DecodeError as err:
                problem, msg = err.what, None
            if msg is not None and problem is None:
                if self.first is None:
                    self.first = msg
                    self.fmt = (encoded_kind(msg.format, msg.data) if msg.kind == "encoded"
                                else msg.format)
                self.frames.add(msg.frame_id)
                if msg.kind == "raw":
                    self.sizes.add((msg.width, msg.height))
                elif len(self.sizes) < 2:
                    size = encoded_size(msg.data)
                    if size is not None:
                        self.sizes.add(size)
            if problem is not None:
                self.bad += 1
                if self.bad <= NAMED_BAD:
                    self.warnings.append(f"{self.desc.topic}: frame {i}: {problem}; "
                                         "the frame is not shown")

    def finish(self) -> None:
        if self.bad > NAMED_BAD:
            self.warnings.append(f"{self.desc.topic}: {self.bad} of {self.n} frames cannot be "
                                 "shown (the first ones are named above)")


class _InfoSink:
    """Decodes camera intrinsics; keeps the latest."""

    def __init__(self, desc: ChannelDesc, decode: InfoDecoder) -> None:
        self.desc = desc
        self.decode = decode
        self.n = 0
        self.latest: CameraIntrinsics | None = None
        self.problem: str | None = None

    def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
        view = memoryview(buf)
        del log_times
        for o, ln in zip(offsets.tolist(), lengths.tolist(), strict=True):
            self.n += 1
            try:
                self.latest = self.decode(view[o : o + ln])
            except DecodeError as err:
                if self.problem is None:
                    self.problem = f"message {self.n - 1}: {err.what}"


@dataclass
class VideoChoice:
    """What the readers make of a recording's image topics."""

    topics: tuple[ImageTopic, ...] = ()
    intrinsics: CameraIntrinsics | None = None
    video: str | None = None
    mask: str | None = None
    warnings: list[str] = field(default_factory=list)


class ImageCollector:
    """Sinks for the image-side topics during the segments' scan."""

    def __init__(self, path: Path, options: ReadOptions) -> None:
        self.path = path
        self.options = options
        self.images: dict[str, _ImageSummary] = {}
        self.infos: dict[str, _InfoSink] = {}
        self.types: dict[str, str] = {}
        self.warnings: list[str] = []

    def select(self, desc: ChannelDesc) -> Sink | None:
        """The sink of an image-side channel (``None``: not decodable, a warning says why)."""
        kind = mt.image_kind(desc.type)
        if kind is None or desc.topic in self.types:
            return self.images.get(desc.topic) or self.infos.get(desc.topic)
        self.types[desc.topic] = desc.type
        why = _supported(desc)
        if why is not None:
            self.warnings.append(f"{desc.topic}: {why}; not shown")
            return None
        try:
            if kind == "camera_info":
                sink = _InfoSink(desc, info_decoder(desc.encoding, desc.topic, _parser(desc)))
                self.infos[desc.topic] = sink
                return sink
            summary = _ImageSummary(desc, _decoder(desc), self.warnings)
        except DecodeError as err:
            self.warnings.append(f"{desc.topic}: {err.what}; not shown")
            return None
        self.images[desc.topic] = summary
        return summary

    def finish(self, segment_names: Sequence[str]) -> VideoChoice:
        """Topics for ``inspect``, the intrinsics and the video and mask topics chosen."""
        del segment_names
        out = VideoChoice(warnings=list(self.warnings))
        for s in self.images.values():
            s.finish()
        out.warnings = list(self.warnings)
        cams: dict[str, CameraIntrinsics] = {}
        for topic, info in self.infos.items():
            if info.latest is not None:
                cams[topic] = info.latest
            elif info.n:
                out.warnings.append(f"{topic}: no usable intrinsics ({info.problem})")
        want_video = self.options.image_topic
        want_mask = self.options.mask_topic
        topics: list[ImageTopic] = []
        owner: dict[str, str | None] = {}
        for topic, s in self.images.items():
            frame = sorted(s.frames)[0] if s.frames else ""
            info_topic = _match_info(topic, frame, cams)
            owner[topic] = info_topic
            mask = topic == want_mask or (want_mask is None and is_mask_topic(topic))
            if topic == want_video:
                mask = False
            w, h = sorted(s.sizes)[0] if s.sizes else (0, 0)
            if (w, h) == (0, 0) and info_topic is not None:
                w, h = cams[info_topic].width, cams[info_topic].height
            topics.append(ImageTopic(
                topic=topic, type=s.desc.type, role="mask" if mask else "image", count=s.n,
                frame_id=frame, encoding=s.fmt, width=w, height=h, bad=s.bad,
                camera_info=info_topic))
        for topic, info in self.infos.items():
            cam = cams.get(topic)
            topics.append(ImageTopic(
                topic=topic, type=info.desc.type, role="camera_info", count=info.n,
                frame_id=cam.frame_id if cam else "", encoding=cam.model if cam else "",
                width=cam.width if cam else 0, height=cam.height if cam else 0,
                bad=0 if cam else info.n, camera_info=topic))
        out.topics = tuple(topics)
        by_topic = {t.topic: t for t in topics}
        for want, what in ((want_video, "images"), (want_mask, "masks")):
            if want is not None and want not in by_topic:
                raise ReaderError(self.path, f"{what} topic {want} is not an image topic of "
                                  f"the recording (image topics: "
                                  f"{', '.join(sorted(self.images)) or 'none'})", topic=want)
        videos = [t for t in topics if t.role == "image" and owner.get(t.topic)
                  and t.count > t.bad]
        if want_video is not None:
            video = by_topic[want_video]
            if owner.get(want_video) is None:
                out.warnings.append(f"{want_video}: no camera intrinsics (CameraInfo or "
                                    "CameraCalibration) for its frame or namespace; the "
                                    "camera view needs them")
                videos = []
            else:
                videos = [video]
        elif not videos and any(t.role == "image" for t in topics):
            out.warnings.append("images without camera intrinsics (CameraInfo or "
                                "CameraCalibration of the same frame or namespace): no "
                                "camera view")
        if videos:
            video = max(videos, key=lambda t: (t.count - t.bad, -topics.index(t)))
            out.video = video.topic
            info_topic = owner[video.topic]
            assert info_topic is not None
            out.intrinsics = cams[info_topic]
            c = out.intrinsics
            if video.width and (video.width, video.height) != (c.width, c.height):
                out.warnings.append(
                    f"{video.topic}: the images are {video.width}x{video.height} but the "
                    f"intrinsics ({info_topic}) are for {c.width}x{c.height}: the projected "
                    "points will not sit on the image")
            masks = [t for t in topics if t.role == "mask"]
            if want_mask is not None:
                out.mask = want_mask
            elif masks:
                same = [t for t in masks if owner.get(t.topic) == info_topic
                        or _namespace(t.topic) == _namespace(video.topic)]
                pick = same or masks
                out.mask = pick[0].topic
        elif cams:
            out.intrinsics = next(iter(cams.values()))
        return out


def _match_info(topic: str, frame: str, cams: dict[str, CameraIntrinsics]) -> str | None:
    if frame:
        for t, cam in cams.items():
            if cam.frame_id.strip("/") == frame.strip("/"):
                return t
    ns = _namespace(topic)
    for t in cams:
        if _namespace(t) == ns:
            return t
    if len(cams) == 1 and not frame:
        return next(iter(cams))
    return None


def mask_labels(order: Sequence[str], overrides: Sequence[tuple[str, int]]) -> tuple[
        tuple[int, str], ...]:
    """``(label value, segment)`` pairs: the mapping's ``overrides`` when it gives any (then
    only the segments it lists are labelled), else each segment's 1-based position in
    ``order``."""
    if overrides:
        return tuple(sorted((v, k) for k, v in overrides))
    return tuple((i, name) for i, name in enumerate(order, start=1))


# ---------------------------------------------------------------------------- streaming


@dataclass(frozen=True, slots=True)
class ImageFrame:
    """One image read back for a report.

    ``stamp_ns`` is the header stamp (the log time when the message has none); ``index``
    the message's number on its topic; ``data`` the bytes as recorded (encoded) or the
    pixel rows (raw, ``step`` bytes each); ``problem`` why it cannot be shown (then ``data``
    is empty).
    """

    topic: str
    index: int
    stamp_ns: int
    frame_id: str
    kind: Literal["encoded", "raw"]
    format: str
    width: int
    height: int
    step: int
    big_endian: bool
    data: bytes
    problem: str | None = None


Keep = Callable[[str, int, int], bool]
"""``keep(topic, index, stamp_ns)``: whether a frame is wanted (decided before its bytes are
copied)."""

_END = object()


class _Stop(Exception):
    pass


@dataclass(frozen=True, slots=True)
class _Failed:
    error: BaseException


def stream_images(path: str | Path, topics: Sequence[str], *, keep: Keep | None = None,
                  buffered: int = 2) -> Iterator[ImageFrame]:
    """The images of ``topics``, in file order, read from the recording at ``path``.

    The recording is scanned in a background thread that hands over one frame at a time
    (at most ``buffered`` wait), so memory holds a couple of frames, never the video.
    Frames that ``keep`` declines are skipped before their bytes are copied. Closing the
    iterator early stops the scan.

    Raises
    ------
    ReaderError
        The recording cannot be read (the same errors as :func:`readers.open_recording`).
    """
    from readers.sources import open_source
    from readers.third_party import describe_error, third_party_errors

    p = Path(path)
    wanted = set(topics)
    q: queue.Queue[object] = queue.Queue(maxsize=max(1, buffered))
    stop = threading.Event()

    def put(item: object) -> None:
        while True:
            try:
                q.put(item, timeout=0.05)
                return
            except queue.Full:
                if stop.is_set():
                    raise _Stop from None

    class _StreamSink:
        def __init__(self, desc: ChannelDesc, decode: ImageDecoder) -> None:
            self.desc = desc
            self.decode = decode
            self.n = 0

        def feed(self, buf: Buffer, offsets: I64, lengths: I64, log_times: I64) -> None:
            view = memoryview(buf)
            for o, ln, t in zip(offsets.tolist(), lengths.tolist(), log_times.tolist(),
                                strict=True):
                if stop.is_set():
                    raise _Stop
                i = self.n
                self.n += 1
                try:
                    msg: ImageMessage | None = self.decode(view[o : o + ln])
                    assert msg is not None
                    problem = image_problem(msg)
                except DecodeError as err:
                    msg, problem = None, err.what
                stamp = msg.stamp_ns if msg is not None and msg.stamp_ns is not None else t
                if keep is not None and not keep(self.desc.topic, i, int(stamp)):
                    continue
                if msg is None or problem is not None:
                    put(ImageFrame(self.desc.topic, i, int(stamp), "", "raw", "", 0, 0, 0,
                                   False, b"", problem or "undecodable"))
                    continue
                fmt = (encoded_kind(msg.format, msg.data) if msg.kind == "encoded"
                       else msg.format)
                put(ImageFrame(self.desc.topic, i, int(stamp), msg.frame_id, msg.kind, fmt,
                               msg.width, msg.height, msg.step, msg.big_endian,
                               bytes(msg.data)))

    def select(desc: ChannelDesc) -> Sink | None:
        if desc.topic not in wanted or mt.image_kind(desc.type) not in ("encoded", "raw"):
            return None
        if _supported(desc) is not None:
            return None
        try:
            return _StreamSink(desc, _decoder(desc))
        except DecodeError:
            return None

    def run() -> None:
        try:
            open_source(p).scan(select)
            put(_END)
        except _Stop:
            return
        except BaseException as err:  # handed to the consumer, who raises it
            try:
                put(_Failed(err))
            except _Stop:
                return

    worker = threading.Thread(target=run, name="bgrerun-images", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, _Failed):
                err = item.error
                if isinstance(err, ReaderError):
                    raise err
                if isinstance(err, third_party_errors()):
                    raise ReaderError(p, describe_error(err)) from err
                raise err
            assert isinstance(item, ImageFrame)
            yield item
    finally:
        stop.set()
        while worker.is_alive():
            with contextlib.suppress(queue.Empty):
                q.get(timeout=0.05)
        worker.join()
