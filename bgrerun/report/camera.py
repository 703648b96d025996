"""The camera view: the recording's video with every segment's points projected into it.

Each reconstruction is self-consistent, so segment ``k``'s points ``P`` are seen at
``X = R_k(i)^T (P - t_k(i))`` from its own camera pose at frame ``i`` (no relative scale
needed) and land on pixel ``u = fx X/Z + cx``, ``v = fy Y/Z + cy`` (the recording's
intrinsics, OpenCV / ROS convention). The points are coloured by role (the colours of the
3D replay) and labelled with the verdict; after a segment's last tracked frame of a run they
stay, faded, at its last pose ("last seen"), as in the replay.

Everything lives under the winner's camera entity (``{prefix}/hypotheses/{h}/world/camera``):
its ``Pinhole`` carries the real intrinsics, so the same image shows in the 3D replay's
frustum, and a 2D view with that origin is the camera view::

    .../camera/image           EncodedImage (as recorded, not decoded) or Image (raw)
    .../camera/mask            SegmentationImage (label images), AnnotationContext (static)
    .../camera/points/{k}      Points2D per drawn frame

Images are streamed from the recording at report time (:func:`readers.images.stream_images`:
a frame or two in memory): encoded ones are passed on untouched, every frame; raw ones and
masks only at the frames the replay draws (its decimation). Nothing here runs unless the
recording has a video with intrinsics.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import rerun as rr

from bgrerun.core.analysis import Analysis
from bgrerun.report.geometry import F64, I64, RGB, Frames, point_budget, subsample
from bgrerun.report.paths import Paths, part
from readers.records import CameraIntrinsics, ImageTopic

if TYPE_CHECKING:
    from readers.images import ImageFrame

#: Points projected per frame of the camera view, over every segment.
CAMERA_POINTS = 3000
#: Frames projected per ``send_columns`` call (bounds the arrays held at once).
BLOCK = 256
#: Encoded images sent per ``send_columns`` call: at most this many, or this many bytes.
IMAGE_BATCH = 32
IMAGE_BATCH_BYTES = 2 << 20
#: Opacity of the mask over the video; the background's class is fainter still (it covers
#: most of the frame), the objects' classes stand out.
MASK_OPACITY = 0.6
BACKGROUND_CLASS_ALPHA = 70
OBJECT_CLASS_ALPHA = 200
#: Opacity of points after their segment's last tracked frame ("last seen").
LAST_SEEN_ALPHA = 110
MEDIA_TYPES = {"jpeg": rr.MediaType.JPEG, "png": rr.MediaType.PNG}
ColorModel = Literal["L", "RGB", "RGBA", "BGR", "BGRA"]
#: Rerun colour models of the raw encodings (``8UC3``: OpenCV's BGR).
COLOR_MODELS: dict[str, ColorModel] = {"rgb8": "RGB", "rgba8": "RGBA", "bgr8": "BGR",
                                       "bgra8": "BGRA", "8UC3": "BGR", "8UC4": "BGRA"}

Log = Callable[[str, I64, I64, rr.ComponentColumnList], None]
"""``log(entity, frames, stamps_ns, columns)``: columns on the report's timelines."""
Row = Callable[[str, int, int, rr.AsComponents], None]
"""``row(entity, frame, stamp_ns, item)``: one item at one time on the report's timelines."""


@dataclass(frozen=True, slots=True)
class CameraSource:
    """The video and masks a report shows, and the camera's intrinsics."""

    path: Path
    video: ImageTopic
    mask: ImageTopic | None
    intrinsics: CameraIntrinsics
    labels: tuple[tuple[int, str], ...]


def camera_source(a: Analysis) -> CameraSource | None:
    """What the recording offers for a camera view, or ``None`` (no video, no intrinsics, or
    a recording that is not a file any more)."""
    rec = a.recording
    if rec.video_topic is None or rec.intrinsics is None:
        return None
    path = Path(rec.provenance.path)
    if not path.exists():
        return None
    topics = {t.topic: t for t in rec.images}
    video = topics.get(rec.video_topic)
    if video is None:
        return None
    mask = topics.get(rec.mask_topic) if rec.mask_topic else None
    return CameraSource(path=path, video=video, mask=mask, intrinsics=rec.intrinsics,
                        labels=rec.mask_labels)


def pinhole(intr: CameraIntrinsics | None, *, size: float, color: list[int]) -> rr.Pinhole:
    """The camera's frustum: the real intrinsics when known (else a nominal 640x480 one).

    ``line_width`` is a radius: negative means UI points (a positive 1.5 is 1.5 scene units,
    which drew a filled disc over a small scene)."""
    if intr is None:
        return rr.Pinhole(focal_length=500.0, width=640, height=480,
                          camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=size,
                          color=color, line_width=-1.5)
    k = np.array([[intr.fx, 0.0, intr.cx], [0.0, intr.fy, intr.cy], [0.0, 0.0, 1.0]])
    return rr.Pinhole(image_from_camera=k, resolution=[intr.width, intr.height],
                      camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=size,
                      color=color, line_width=-1.5)


#: Distortion models applied as OpenCV's radial-tangential (k1, k2, p1, p2[, k3]).
RADTAN_MODELS = ("plumb_bob", "rational_polynomial", "radtan", "opencv", "pinhole",
                 "simple_radial", "radial")


def distortion_applied(intr: CameraIntrinsics) -> bool:
    """Whether :func:`project` applies the intrinsics' distortion (radial-tangential
    models) rather than ignoring it (others, e.g. equidistant: the summary says so)."""
    return intr.model.lower() in RADTAN_MODELS or not any(intr.distortion)


def project(points: F64, rot: F64, centre: F64, intr: CameraIntrinsics) -> tuple[F64, F64]:
    """Pixels ``(N, P, 2)`` and depths ``(N, P)`` of ``points`` ``(P, 3)`` (segment frame)
    seen from ``N`` camera poses (``rot`` camera -> segment, ``centre`` in the segment), with
    the radial-tangential distortion of the intrinsics applied (OpenCV's ``k1, k2, p1, p2,
    k3``; the ``k4..k6`` of ``rational_polynomial`` divide as in OpenCV)."""
    # R^T (P - t) for every pose at once: (N, P, 3) @ (N, 3, 3)
    cam = np.matmul(points[None, :, :] - centre[:, None, :], rot)
    z = cam[..., 2]
    safe = np.where(z > 1e-9, z, 1.0)
    x, y = cam[..., 0] / safe, cam[..., 1] / safe
    d = tuple(intr.distortion) + (0.0,) * 8
    if any(d) and distortion_applied(intr):
        k1, k2, p1, p2, k3, k4, k5, k6 = d[:8]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
    uv = np.stack([intr.fx * x + intr.cx, intr.fy * y + intr.cy], axis=-1)
    return np.asarray(uv, dtype=np.float64), np.asarray(z, dtype=np.float64)


def is_background(a: Analysis, k: str) -> bool:
    """Whether ``k`` is (part of) the verdict's background body, or the best guess's."""
    v = a.verdict
    target = v.background or v.pick
    try:
        body = a.bodies.group_of(target) if target else ()
    except KeyError:
        body = (target,) if target else ()
    return k == target or k in body


def role_label(a: Analysis, k: str) -> str:
    """How the verdict names segment ``k`` in the camera view."""
    v = a.verdict
    target = v.background or v.pick
    if is_background(a, k):
        if v.decided:
            return f"{k}: the background ({v.confidence:.2f})"
        return f"{k}: the background? (undecided, best guess, {v.confidence:.2f})"
    ch = a.scales.get(target or "", {}).get(k)
    if ch is not None and ch.m is not None:
        return f"{k}: moving object (relative scale {ch.m:.3g})"
    return f"{k}: moving object"


@dataclass
class CameraStats:
    """What the camera view showed."""

    video_topic: str = ""
    encoding: str = ""
    frames_total: int = 0
    frames_shown: int = 0
    frames_bad: int = 0
    passed_encoded: bool = False
    mask_topic: str | None = None
    masks_total: int = 0
    masks_shown: int = 0
    points_per_frame: int = 0
    distortion_ignored: str = ""
    entities: set[str] = field(default_factory=set)


def _camera_points(rec: rr.RecordingStream, log: Log, a: Analysis, *, paths: Paths, h: str,
                   frames: Frames, colors: dict[str, RGB], src: CameraSource,
                   segments: list[str], stats: CameraStats) -> None:
    sizes = {k: int(a.recording.segment(k).points.shape[0]) for k in segments}
    budget = point_budget(sizes, CAMERA_POINTS)
    stats.points_per_frame = sum(budget.values())
    intr = src.intrinsics
    base = paths.camera(h)
    for k in segments:
        pts = subsample(a.recording.segment(k).points, budget.get(k, 0))
        if pts.shape[0] == 0:
            continue
        stamps, rot, centre = a.camera_poses(k)
        fidx = frames.index(stamps)
        keep = frames.keep(fidx)
        # the last frame of every visible run is drawn, and faded one frame later
        gap = np.flatnonzero(np.diff(fidx) > 1)
        keep[gap] = True
        keep[-1] = True
        rows = np.flatnonzero(keep)
        entity = f"{base}/points/{part(k)}"
        color = colors.get(k, (255, 255, 255))
        label = role_label(a, k)
        for s in range(0, rows.shape[0], BLOCK):
            sel = rows[s : s + BLOCK]
            uv, z = project(pts, rot[sel], centre[sel], intr)
            inside = ((z > 0) & (uv[..., 0] >= -0.5) & (uv[..., 0] < intr.width - 0.5)
                      & (uv[..., 1] >= -0.5) & (uv[..., 1] < intr.height - 0.5))
            counts = inside.sum(axis=1)
            log(entity, fidx[sel], stamps[sel], rr.Points2D.columns(
                positions=uv[inside].astype(np.float32)).partition(counts.tolist()))
            log(entity, fidx[sel], stamps[sel], rr.Points2D.columns(
                colors=np.tile(np.array([*color, 255], np.uint8), (sel.shape[0], 1)),
                labels=[label] * sel.shape[0]))
        rec.log(entity, rr.Points2D.from_fields(radii=rr.Radius.ui_points(2.0),
                                                draw_order=2.0, show_labels=True), static=True)
        # faded at the last pose after each run, until the segment is tracked again
        ends = np.concatenate([gap, [fidx.shape[0] - 1]])
        after = fidx[ends] + 1
        ok = after < frames.count
        if np.any(ok):
            ends, after = ends[ok], after[ok]
            log(entity, after, frames.stamps_ns[after], rr.Points2D.columns(
                colors=np.tile(np.array([*color, LAST_SEEN_ALPHA], np.uint8),
                               (ends.shape[0], 1)),
                labels=[f"{label} (last seen)"] * ends.shape[0]))
        stats.entities.add(entity)


def _raw_array(f: ImageFrame) -> np.ndarray | None:
    from readers.decode.images import RAW_ENCODINGS

    channels, depth = RAW_ENCODINGS[f.format]
    dtype = np.dtype(">u2" if f.big_endian else "<u2") if depth == 2 else np.dtype(np.uint8)
    rows = np.frombuffer(f.data, dtype=np.uint8)[: f.step * f.height].reshape(f.height, f.step)
    px = rows[:, : f.width * channels * depth].copy().view(dtype)
    arr = px.reshape(f.height, f.width, channels) if channels > 1 else px.reshape(f.height,
                                                                                     f.width)
    return np.asarray(arr.astype(dtype.newbyteorder("=")))


def _decoded_mask(f: ImageFrame) -> np.ndarray | None:
    if f.kind == "raw":
        arr = _raw_array(f)
        return None if arr is None or arr.ndim != 2 else arr
    from PIL import Image

    with Image.open(io.BytesIO(f.data)) as im:
        return np.asarray(im) if im.mode in ("L", "I", "I;16", "P") else None


def log_camera_view(rec: rr.RecordingStream, log: Log, row: Row, a: Analysis, *,
                    paths: Paths, h: str, frames: Frames, colors: dict[str, RGB],
                    src: CameraSource, segments: list[str],
                    warn: Callable[[str], None]) -> CameraStats:
    """Log the camera view of hypothesis ``h``'s replay (``h``: the displayed one).

    ``log`` and ``row`` send on the report's timelines (:data:`Log`, :data:`Row`); ``warn``
    receives problems met while streaming (frames the reader already found bad are skipped
    silently: its warnings named them).
    """
    from readers.errors import ReaderError
    from readers.images import stream_images

    base = paths.camera(h)
    stats = CameraStats(video_topic=src.video.topic, encoding=src.video.encoding,
                        frames_total=src.video.count, frames_bad=src.video.bad,
                        mask_topic=src.mask.topic if src.mask else None,
                        masks_total=src.mask.count if src.mask else 0,
                        distortion_ignored="" if distortion_applied(src.intrinsics)
                        else src.intrinsics.model)
    _camera_points(rec, log, a, paths=paths, h=h, frames=frames, colors=colors, src=src,
                   segments=segments, stats=stats)
    image_entity = f"{base}/image"
    mask_entity = f"{base}/mask"
    encoded = src.video.encoding in MEDIA_TYPES
    stats.passed_encoded = encoded
    if src.mask is not None:
        infos = []
        for v, name in src.labels:
            c = colors.get(name, (255, 255, 255))
            alpha = (BACKGROUND_CLASS_ALPHA if is_background(a, name) else OBJECT_CLASS_ALPHA)
            infos.append(rr.AnnotationInfo(id=v, label=role_label(a, name),
                                           color=(c[0], c[1], c[2], alpha)))
        rec.log(mask_entity, rr.AnnotationContext(infos), static=True)
        rec.log(mask_entity, rr.SegmentationImage.from_fields(opacity=MASK_OPACITY,
                                                              draw_order=1.0), static=True)
        stats.entities.add(mask_entity)
    last_bucket: dict[str, int] = {}

    def keep(topic: str, index: int, stamp: int) -> bool:
        del index
        if topic == src.video.topic and encoded:
            return True
        fi = int(frames.index(np.array([stamp], dtype=np.int64))[0])
        bucket = fi // max(frames.stride, 1)
        if last_bucket.get(topic) == bucket:
            return False
        last_bucket[topic] = bucket
        return True

    topics = [src.video.topic] + ([src.mask.topic] if src.mask else [])
    if encoded:
        rec.log(image_entity, rr.EncodedImage.from_fields(draw_order=0.0), static=True)
    # encoded images go out a few at a time (one send per image costs more than the image),
    # never more than about two raw frames' worth of bytes
    blobs: list[bytes] = []
    medias: list[str] = []
    blob_stamps: list[int] = []
    held = 0

    def flush() -> None:
        nonlocal held
        if not blobs:
            return
        st = np.asarray(blob_stamps, dtype=np.int64)
        log(image_entity, frames.index(st), st, rr.EncodedImage.columns(blob=blobs,
                                                                        media_type=medias))
        blobs.clear()
        medias.clear()
        blob_stamps.clear()
        held = 0

    try:
        for f in stream_images(src.path, topics, keep=keep):
            if f.problem is not None:
                continue
            fi = frames.index(np.array([f.stamp_ns], dtype=np.int64))
            if f.topic == src.video.topic:
                if f.kind == "encoded":
                    media = MEDIA_TYPES.get(f.format)
                    if media is None:
                        continue
                    blobs.append(f.data)
                    medias.append(str(media))
                    blob_stamps.append(f.stamp_ns)
                    held += len(f.data)
                    if len(blobs) >= IMAGE_BATCH or held >= IMAGE_BATCH_BYTES:
                        flush()
                else:
                    arr = _raw_array(f)
                    if arr is None:
                        continue
                    model = COLOR_MODELS.get(f.format, "L" if arr.ndim == 2 else "RGB")
                    row(image_entity, int(fi[0]), f.stamp_ns,
                        rr.Image(arr, color_model=model, draw_order=0.0))
                stats.frames_shown += 1
                stats.entities.add(image_entity)
            else:
                try:
                    lab = _decoded_mask(f)
                except (OSError, ValueError) as err:
                    warn(f"{f.topic}: frame {f.index}: cannot read the mask ({err})")
                    continue
                if lab is None:
                    warn(f"{f.topic}: frame {f.index}: a mask must be a single-channel label "
                         "image")
                    continue
                row(mask_entity, int(fi[0]), f.stamp_ns, rr.SegmentationImage(lab))
                stats.masks_shown += 1
    except ReaderError as err:
        warn(f"the images could not all be read: {err.what}")
    flush()
    return stats
