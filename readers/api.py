"""The readers' entry points: a path in, a :class:`~readers.records.Recording` out."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from readers import msgtypes as mt
from readers.assemble import build_track
from readers.collect import Collector
from readers.containers import FILE_KINDS, InputKind, detect
from readers.discover import discover
from readers.errors import ReaderError
from readers.heap import release_free_heap
from readers.images import mask_labels
from readers.records import Provenance, ReadOptions, Recording, SegmentDetection
from readers.sources import open_source
from readers.sources.inflate import InflateLimits
from readers.sources.inflate import limits as inflate_limits
from readers.third_party import (
    describe_error,
    from_third_party,
    third_party_errors,
)


def _why_none(rec_topics: int, detections: list[SegmentDetection], pose_topics: int) -> str:
    if rec_topics == 0:
        return "no segment found: the recording holds no topics"
    if pose_topics == 0 and not detections:
        kinds = ", ".join(mt.short_name(t) for t, k in mt.KINDS.items() if k != "points")
        return f"no segment found: no pose topics (types {kinds})"
    reasons = "; ".join(
        f"{d.pose_topic or d.points_topic}: {d.reason}" for d in detections[:5]
    )
    more = f" (and {len(detections) - 5} more)" if len(detections) > 5 else ""
    return f"no segment found: {reasons}{more}"


Inputs = str | os.PathLike[str] | Sequence[str | os.PathLike[str]]
"""One input path, or several (file inputs: one segment per trajectory file or model)."""


def input_paths(inputs: Inputs) -> list[Path]:
    """The input paths, as a list."""
    if isinstance(inputs, str | os.PathLike):
        return [Path(inputs)]
    return [Path(p) for p in inputs]


def input_files(inputs: Inputs) -> list[Path]:
    """Every path a read of ``inputs`` may open: the inputs, and the points and times files
    beside trajectory files (what outputs must never overwrite)."""
    from readers.sources.segment_files import companions

    paths = input_paths(inputs)
    extra = [c for p in paths for c in companions(p)]
    return paths + extra


def _read_inputs(
    paths: list[Path], options: ReadOptions, progress: Callable[[int, int], None] | None
) -> Recording:
    if not paths:
        raise ReaderError("-", "no input given")
    kinds = [detect(p) for p in paths]
    files = [k in FILE_KINDS for k in kinds]
    if all(files):
        from readers.sources.segment_files import read_files

        return read_files(paths, kinds, options)
    if len(paths) > 1:
        k = next(i for i, f in enumerate(files) if not f)
        raise ReaderError(paths[k], f"a recording ({kinds[k]}) is read alone; several inputs "
                          "are for segment files (trajectories, COLMAP models), one segment each")
    return _read(paths[0], options, progress, kinds[0])


def _read(
    path: Path, options: ReadOptions, progress: Callable[[int, int], None] | None,
    kind: InputKind | None = None,
) -> Recording:
    source = open_source(path, kind)
    collector = Collector(path, options)
    result = source.scan(collector.select, progress)
    poses, points = collector.finish()
    found = discover(
        path, result.topics, poses, points, options, unsupported=collector.unsupported
    )
    warnings = list(result.warnings) + collector.warnings + found.warnings
    tracks = []
    detections: list[SegmentDetection] = []
    for take in found.takes:
        track = build_track(path, take, direction=options.pose_direction, warnings=warnings)
        for part in take.parts:
            warnings.extend(f"{part.topic.topic}: {note}" for note in part.topic.notes)
        tracks.append(track)
        reason = take.reason
        if take.points is not None:
            reason += f"; {take.points_reason}"
        else:
            reason += "; no points topic"
        detections.append(
            SegmentDetection(
                name=take.name,
                pose_topic=take.pose_topic,
                points_topic=track.points_topic,
                taken=True,
                reason=reason,
                frames=track.frames,
                points=int(track.points.shape[0]),
            )
        )
    detections += found.detections
    if not tracks:
        n_pose = sum(1 for t in result.topics if mt.kind_of(t.type) not in (None, "points"))
        warnings.append(_why_none(len(result.topics), found.detections, n_pose))
    provenance = Provenance(
        path=str(path),
        container=source.container,
        profile=result.profile,
        topics=tuple(result.topics),
        start_ns=result.start_ns,
        end_ns=result.end_ns,
    )
    # mask labels count segments by first stamp, ties by name (readers.images)
    order = [t.name for t in sorted((t for t in tracks if t.frames),
                                    key=lambda t: (int(t.stamps_ns[0]), t.name))]
    video = collector.images.finish(order)
    warnings += video.warnings
    return Recording(
        provenance=provenance,
        segments=tuple(tracks),
        detections=tuple(detections),
        warnings=tuple(warnings),
        intrinsics=video.intrinsics,
        images=video.topics,
        video_topic=video.video,
        mask_topic=video.mask,
        mask_labels=mask_labels(order, options.mask_labels) if video.mask else (),
    )


def open_recording(
    path: Inputs,
    options: ReadOptions = ReadOptions(),  # noqa: B008 - frozen, immutable default
    *,
    progress: Callable[[int, int], None] | None = None,
) -> Recording:
    """Read a recording into one multi-body record.

    Parameters
    ----------
    path:
        MCAP file, ROS 1 bag, ROS 2 bag directory (or its ``.db3``); or one or several
        segment files (TUM / KITTI / EuRoC trajectories, COLMAP model directories) or
        directories of them (:mod:`readers.sources.segment_files`).
    options:
        Segment mapping and conventions (:class:`~readers.records.ReadOptions`).
    progress:
        Called as ``progress(done, total)`` now and then (bytes or messages).

    Returns
    -------
    Recording
        Segments (possibly none: ``detections`` and ``warnings`` say why), provenance,
        detections with reasons, warnings.

    Raises
    ------
    ReaderError
        Anything wrong with the input; every third-party exception is wrapped.
    """
    paths = input_paths(path)
    bounds = InflateLimits(ratio=options.max_inflate_ratio, max_bytes=options.max_inflate_bytes)
    try:
        with inflate_limits(bounds):
            recording = _read_inputs(paths, options, progress)
    except ReaderError:
        raise
    except third_party_errors() as err:
        if not from_third_party(err):
            raise  # our own ValueError, KeyError, ...: a bug, not a bad file
        where = getattr(err, "filename", None) or (paths[0] if paths else "-")
        raise ReaderError(where, describe_error(err)) from err
    # what the decoders freed goes back to the system
    release_free_heap()
    return recording


def inspect_recording(
    path: Inputs,
    options: ReadOptions = ReadOptions(),  # noqa: B008 - frozen, immutable default
) -> Recording:
    """What :func:`open_recording` makes of a recording; ``detections`` tell why.

    The same full read (so frame and point counts are those the scorer gets).
    """
    return open_recording(path, options)
