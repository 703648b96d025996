"""A camera's images, calibrations and segment masks written beside the segments
(:class:`Video`), and a dependency-free PNG encoder for the masks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bgrerun.synth.writers.messages import Encoded, Info, Payload, Raw, Stream
from readers.records import I64, CameraIntrinsics


@dataclass(frozen=True, eq=False)
class Video:
    """A camera's images to write beside the segments (every layout carries them).

    ROS layouts: ``sensor_msgs/CompressedImage`` on ``image_topic``,
    ``sensor_msgs/CameraInfo`` on ``info_topic`` (one per frame, as a camera driver
    publishes), ``sensor_msgs/Image`` (``mono8``) on ``mask_topic``. Foxglove layouts:
    ``foxglove.CompressedImage``, ``foxglove.CameraCalibration``, ``foxglove.RawImage``.
    Frames are built on demand while writing (one in memory at a time).

    Attributes
    ----------
    stamps_ns:
        ``(F,)`` the frames' stamps.
    intrinsics:
        The camera's (no distortion).
    image:
        ``image(i)``: frame ``i`` encoded (``format``, e.g. JPEG bytes).
    mask:
        ``mask(i)``: frame ``i``'s label image, ``(height, width)`` uint8; ``None``: no masks.
    raw:
        ``raw(i)``: frame ``i`` as ``(height, width, 3)`` uint8 RGB; when given, the images are
        written raw (``sensor_msgs/Image`` / ``foxglove.RawImage``, ``rgb8``) instead of
        ``image(i)``'s encoded bytes.
    mask_png:
        Write the masks as PNG (``CompressedImage``) instead of raw ``mono8``.
    """

    stamps_ns: I64
    intrinsics: CameraIntrinsics
    image: Callable[[int], bytes]
    mask: Callable[[int], NDArray[np.uint8]] | None = None
    raw: Callable[[int], NDArray[np.uint8]] | None = None
    mask_png: bool = False
    image_topic: str = "/camera/image/compressed"
    info_topic: str = "/camera/camera_info"
    mask_topic: str = "/camera/mask"
    frame_id: str = "camera"
    format: str = "jpeg"

    def streams(self, *, foxglove: bool) -> list[Stream]:
        """The topics to write."""
        times = np.asarray(self.stamps_ns, dtype=np.int64)
        intr = self.intrinsics

        raw = self.raw
        raw_type = "RawImage" if foxglove else "Image"

        def image(i: int) -> Payload:
            if raw is not None:
                px = np.ascontiguousarray(raw(i), dtype=np.uint8)
                h, w = px.shape[:2]
                return Raw(int(times[i]), self.frame_id, w, h, "rgb8", 3 * w, px.tobytes())
            return Encoded(int(times[i]), self.frame_id, self.format, self.image(i))

        def info(i: int) -> Payload:
            return Info(int(times[i]), self.frame_id, intr)

        out = [
            Stream(self.image_topic, raw_type if raw is not None else "CompressedImage", times,
                    image),
            Stream(self.info_topic, "CameraCalibration" if foxglove else "CameraInfo",
                    times, info),
        ]
        mask = self.mask
        if mask is not None:
            def label(i: int) -> Payload:
                m = np.ascontiguousarray(mask(i), dtype=np.uint8)
                h, w = m.shape
                if self.mask_png:
                    return Encoded(int(times[i]), self.frame_id, "png", png(m))
                return Raw(int(times[i]), self.frame_id, w, h, "mono8", w, m.tobytes())

            out.append(Stream(self.mask_topic, "CompressedImage" if self.mask_png
                               else raw_type, times, label))
        return out


def png(gray: NDArray[np.uint8]) -> bytes:
    """A ``(H, W)`` uint8 image as PNG (zlib, no filter: readers need no image library)."""
    import struct
    import zlib

    h, w = gray.shape
    rows = np.concatenate([np.zeros((h, 1), np.uint8), gray], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    head = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(rows, 6))
            + chunk(b"IEND", b""))
