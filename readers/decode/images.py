"""Images and camera intrinsics: ``sensor_msgs/Image``, ``sensor_msgs/CompressedImage``,
``sensor_msgs/CameraInfo`` (CDR and ROS 1), ``foxglove.CompressedImage``,
``foxglove.RawImage`` and ``foxglove.CameraCalibration`` (JSON and protobuf).

Nothing is decompressed or converted here: an encoded image stays the bytes it was
recorded as (JPEG, PNG, ...), a raw one a view of its rows. :func:`image_problem` checks
what can be checked without decoding (a JPEG or PNG cut short, a row step that does not fit
the width, data shorter than ``step x height``), so a bad frame is a warning naming its
topic and frame, never an exception in the middle of a report.
"""

from __future__ import annotations

import base64
import binascii
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from readers import msgtypes as mt
from readers.decode.batch import Cursor, cdr_start
from readers.decode.foxglove import Parsed
from readers.decode.vector import Buffer, DecodeError
from readers.records import CameraIntrinsics

#: Bytes per pixel of the raw encodings the report can show (ROS ``sensor_msgs`` names,
#: foxglove uses the same).
RAW_ENCODINGS: dict[str, tuple[int, int]] = {
    # name: (channels, bytes per channel)
    "mono8": (1, 1),
    "8UC1": (1, 1),
    "mono16": (1, 2),
    "16UC1": (1, 2),
    "rgb8": (3, 1),
    "bgr8": (3, 1),
    "8UC3": (3, 1),
    "rgba8": (4, 1),
    "bgra8": (4, 1),
    "8UC4": (4, 1),
}


@dataclass(frozen=True, slots=True)
class ImageMessage:
    """One image as recorded.

    Attributes
    ----------
    stamp_ns:
        Header stamp (foxglove ``timestamp``); ``None`` when the message has none.
    frame_id:
        The camera frame it was taken in.
    kind:
        ``encoded`` (``format`` names it: ``jpeg``, ``png``...) or ``raw``.
    format:
        Encoded: the format as recorded, lower case (``jpeg``, ``png``, ``rgb8; jpeg
        compressed bgr8``). Raw: the pixel encoding (``rgb8``, ``mono8``...).
    width, height, step:
        Raw images only (0 for encoded ones).
    big_endian:
        Raw images: multi-byte pixels stored big-endian.
    data:
        The image bytes (a view into the message; copy it to keep it).
    """

    stamp_ns: int | None
    frame_id: str
    kind: Literal["encoded", "raw"]
    format: str
    width: int
    height: int
    step: int
    big_endian: bool
    data: memoryview


def _cursor(raw: Buffer, *, cdr: bool) -> Cursor:
    if cdr:
        start, big = cdr_start(raw, 0, len(raw))
        return Cursor(raw, start, len(raw), cdr=True, big_endian=big)
    return Cursor(raw, 0, len(raw), cdr=False)


def _ros_image(raw: Buffer, *, cdr: bool, encoded: bool) -> ImageMessage:
    cur = _cursor(raw, cdr=cdr)
    stamp, frame = cur.header()
    if encoded:
        fmt = cur.string()
        data = cur.blob(cur.u32())
        return ImageMessage(stamp, frame, "encoded", fmt.strip().lower(), 0, 0, 0, False, data)
    height = cur.u32()
    width = cur.u32()
    encoding = cur.string()
    big = bool(cur.u8())
    step = cur.u32()
    data = cur.blob(cur.u32())
    return ImageMessage(stamp, frame, "raw", encoding.strip(), width, height, step, big, data)


def _ros_camera_info(raw: Buffer, *, cdr: bool, source: str) -> CameraIntrinsics:
    cur = _cursor(raw, cdr=cdr)
    _stamp, frame = cur.header()
    height = cur.u32()
    width = cur.u32()
    model = cur.string()
    count = cur.u32()
    if count * 8 > cur.end - cur.pos:
        raise DecodeError("distortion count exceeds the message size")
    dist = cur.f64s(count) if count else ()
    k = cur.f64s(9)
    return _intrinsics(width, height, k=k, model=model, dist=dist, frame=frame, source=source)


def _intrinsics(width: int, height: int, *, k: tuple[float, ...] | list[float], model: str,
                dist: tuple[float, ...] | list[float], frame: str,
                source: str) -> CameraIntrinsics:
    if len(k) != 9:
        raise DecodeError(f"intrinsic matrix K has {len(k)} values, not 9")
    fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
    if not (fx > 0 and fy > 0) or width <= 0 or height <= 0:
        raise DecodeError(f"unusable intrinsics (fx {fx}, fy {fy}, {width}x{height})")
    return CameraIntrinsics(width=int(width), height=int(height), fx=fx, fy=fy, cx=cx, cy=cy,
                            model=model or "pinhole",
                            distortion=tuple(float(d) for d in dist), frame_id=frame,
                            source=source)


def _get(obj: Parsed, name: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _fox_stamp(obj: Parsed) -> int | None:
    t = _get(obj, "timestamp")
    if t is None:
        return None
    if isinstance(t, dict):
        return int(t.get("sec", 0)) * 1_000_000_000 + int(t.get("nsec", 0))
    if isinstance(obj, dict):
        return None
    if not obj.HasField("timestamp"):
        return None
    return int(t.seconds) * 1_000_000_000 + int(t.nanos)


def _fox_data(obj: Parsed) -> memoryview:
    data = _get(obj, "data", b"")
    if isinstance(data, str):
        try:
            return memoryview(base64.b64decode(data, validate=True))
        except (binascii.Error, ValueError) as err:
            raise DecodeError(f"image data is not base64: {err}") from err
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError("image data is not bytes")
    return memoryview(data)


def _int(obj: Parsed, name: str) -> int:
    v = _get(obj, name, 0)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise DecodeError(f"{name} is not a non-negative integer: {v!r}")
    return v


def _fox_image(obj: Parsed, *, encoded: bool) -> ImageMessage:
    frame = str(_get(obj, "frame_id", "") or "")
    stamp = _fox_stamp(obj)
    data = _fox_data(obj)
    if encoded:
        fmt = str(_get(obj, "format", "") or "").strip().lower()
        return ImageMessage(stamp, frame, "encoded", fmt, 0, 0, 0, False, data)
    return ImageMessage(stamp, frame, "raw", str(_get(obj, "encoding", "") or "").strip(),
                        _int(obj, "width"), _int(obj, "height"), _int(obj, "step"), False, data)


def _fox_camera_info(obj: Parsed, source: str) -> CameraIntrinsics:
    k = list(_get(obj, "K", None) or _get(obj, "k", None) or [])
    dist = list(_get(obj, "D", None) or _get(obj, "d", None) or [])
    return _intrinsics(_int(obj, "width"), _int(obj, "height"), k=k,
                       model=str(_get(obj, "distortion_model", "") or ""), dist=dist,
                       frame=str(_get(obj, "frame_id", "") or ""), source=source)


ImageDecoder = Callable[[Buffer], ImageMessage]
InfoDecoder = Callable[[Buffer], CameraIntrinsics]


def image_decoder(type_name: str, encoding: str,
                  parse: Callable[[Buffer], Parsed] | None = None) -> ImageDecoder:
    """A decoder of one image type in one message encoding (``parse``: the foxglove
    JSON / protobuf parser)."""
    encoded = mt.image_kind(type_name) == "encoded"
    if encoding in ("cdr", "ros1"):
        cdr = encoding == "cdr"

        def ros(raw: Buffer) -> ImageMessage:
            return _ros_image(raw, cdr=cdr, encoded=encoded)

        return ros
    if parse is None:
        raise DecodeError(f"{type_name} in encoding {encoding!r} is not supported")
    fox_parse = parse

    def fox(raw: Buffer) -> ImageMessage:
        return _fox_image(fox_parse(raw), encoded=encoded)

    return fox


def info_decoder(encoding: str, source: str,
                 parse: Callable[[Buffer], Parsed] | None = None) -> InfoDecoder:
    """A decoder of camera intrinsics (CameraInfo, CameraCalibration)."""
    if encoding in ("cdr", "ros1"):
        cdr = encoding == "cdr"

        def ros(raw: Buffer) -> CameraIntrinsics:
            return _ros_camera_info(raw, cdr=cdr, source=source)

        return ros
    if parse is None:
        raise DecodeError(f"camera intrinsics in encoding {encoding!r} are not supported")
    fox_parse = parse

    def fox(raw: Buffer) -> CameraIntrinsics:
        return _fox_camera_info(fox_parse(raw), source)

    return fox


def encoded_kind(fmt: str, data: Buffer) -> str:
    """``jpeg``, ``png`` or the format as recorded: ROS formats read ``jpeg``, ``png``,
    ``rgb8; jpeg compressed bgr8``...; the bytes' own magic decides when they say."""
    head = bytes(data[:8])
    if head.startswith(b"\xff\xd8"):
        return "jpeg"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if "jpeg" in fmt or "jpg" in fmt:
        return "jpeg"
    if "png" in fmt:
        return "png"
    return fmt or "unknown"


def encoded_size(data: Buffer) -> tuple[int, int] | None:
    """``(width, height)`` from a JPEG's frame header or a PNG's IHDR, without decoding."""
    head = bytes(data[:32])
    if head.startswith(b"\x89PNG\r\n\x1a\n") and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if not head.startswith(b"\xff\xd8"):
        return None
    view = bytes(data[: 1 << 16])  # the frame header comes before the scan data
    pos = 2
    while pos + 9 < len(view):
        if view[pos] != 0xFF:
            return None
        marker = view[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        length = int.from_bytes(view[pos + 2 : pos + 4], "big")
        # SOF0..SOF15 except DHT (C4), JPG (C8), DAC (CC)
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h = int.from_bytes(view[pos + 5 : pos + 7], "big")
            w = int.from_bytes(view[pos + 7 : pos + 9], "big")
            return w, h
        if marker == 0xDA or length < 2:
            return None
        pos += 2 + length
    return None


def image_problem(msg: ImageMessage) -> str | None:
    """Why ``msg`` cannot be shown (checked without decoding it), or ``None``."""
    data = msg.data
    n = len(data)
    if msg.kind == "encoded":
        if n == 0:
            return "empty image data"
        kind = encoded_kind(msg.format, data)
        if kind == "jpeg":
            if bytes(data[:2]) != b"\xff\xd8":
                return "not a JPEG (no start-of-image marker)"
            # the end-of-image marker, possibly followed by padding
            if b"\xff\xd9" not in bytes(data[max(0, n - 64):]):
                return "truncated JPEG (no end-of-image marker)"
            return None
        if kind == "png":
            if bytes(data[:8]) != b"\x89PNG\r\n\x1a\n":
                return "not a PNG (bad signature)"
            if b"IEND" not in bytes(data[max(0, n - 16):]):
                return "truncated PNG (no IEND chunk)"
            return None
        return f"unsupported image format {msg.format!r}"
    layout = RAW_ENCODINGS.get(msg.format)
    if layout is None:
        return f"unsupported pixel encoding {msg.format!r}"
    if msg.width == 0 or msg.height == 0:
        return f"empty image ({msg.width}x{msg.height})"
    row = msg.width * layout[0] * layout[1]
    if msg.step < row:
        return (f"row step {msg.step} is shorter than width {msg.width} x "
                f"{layout[0] * layout[1]} bytes ({msg.format})")
    if n < msg.step * msg.height:
        return (f"{n} bytes of data, step {msg.step} x height {msg.height} needs "
                f"{msg.step * msg.height}")
    return None
