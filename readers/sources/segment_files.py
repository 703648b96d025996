"""Segments kept as files, one per segment: COLMAP models and trajectory files.

Unlike the recordings (:mod:`readers.sources.mcap`, :mod:`readers.sources.rosbag`), these
inputs have no topics: each input is one segment (a trajectory file, a COLMAP model
directory) or a directory of them, and :func:`read_files` builds the
:class:`~readers.records.Recording` directly.

Inputs (``kind`` from :func:`readers.sources.detect`):

- ``trajectory``: one TUM / KITTI / EuRoC file (:mod:`readers.sources.trajectory`); the
  segment is named by the file's stem; points from ``<stem>.ply`` or ``<stem>.xyz``.
- ``trajectory-dir``: every trajectory file directly in the directory (points and times
  files beside them are companions, not segments).
- ``colmap-model``: a directory holding ``cameras``/``images``/``points3D`` (``.txt`` or
  ``.bin``), or a ``sparse/0/`` below it; named by the directory (``car/sparse/0`` ->
  ``car``).
- ``colmap-dir``: a directory whose sub-directories are ``colmap-model`` s, one per segment.

COLMAP stamps, in this order of preference:

1. ``--fps N``: the frame index is the last number in the image's file name
   (``frame_000123.png`` -> 123), the stamp ``index / N`` seconds;
2. ``timestamps.txt`` in the segment's directory or in the directory above it: lines
   ``NAME SECONDS`` (``#`` comments), matched on the image's name, or on its base name;
3. the name itself, when it is a time: a 16- to 19-digit integer is nanoseconds
   (``1403636579763555584.png``, EuRoC), a decimal number seconds
   (``1305031098.6659.png``, TUM).

Frames are thus matched across segments by image name: the same video frame gets the same
stamp in every model. (The file is not called ``frames.txt``: COLMAP 3.12 and later write
one of their own, rig frames, into every model.)
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from readers.discover import sanitise
from readers.errors import OptionHint, ReaderError
from readers.records import (
    CameraIntrinsics,
    Provenance,
    ReadOptions,
    Recording,
    SegmentDetection,
    SegmentTrack,
    TopicInfo,
)
from readers.sources import colmap, trajectory
from readers.sources.segment_dirs import (
    TIMESTAMPS_FILE,
    colmap_model_dir,
    colmap_segment_dirs,
    sniff_trajectory,
    trajectory_files,
)
from readers.sources.textfile import data_lines, read_text, stamps_from_seconds
from readers.sources.tracks import finish_track

FILE_KINDS = ("trajectory", "trajectory-dir", "colmap-model", "colmap-dir")
_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")
_NS_NAME = re.compile(r"^\d{16,19}$")
_SECONDS_NAME = re.compile(r"^\d{1,10}\.\d{1,9}$")

_FORMAT_LABEL = {"tum": "TUM", "kitti": "KITTI", "euroc": "EuRoC/ASL CSV"}


def companions(path: Path) -> list[Path]:
    """The files read beside a trajectory file input (points, times), where they exist."""
    if not path.is_file():
        return []
    found = [trajectory.points_file(path), trajectory.times_file(path)]
    return [p for p in found if p is not None]


def _segment_name(directory: Path) -> str:
    """``car`` for ``car``, ``car/sparse``, ``car/sparse/0``."""
    d = directory.resolve() if directory.name in ("", ".", "..") else directory
    parts = [d.name, d.parent.name, d.parent.parent.name]
    if parts[0] == "sparse":
        return parts[1]
    if parts[0].isdigit() and parts[1] == "sparse":
        return parts[2]
    return parts[0]


@dataclass
class _Built:
    track: SegmentTrack
    topics: list[TopicInfo]
    reason: str
    cameras: Counter[tuple[Path, int]]
    model: colmap.Model | None = None


def read_files(
    paths: Sequence[Path], kinds: Sequence[str], options: ReadOptions
) -> Recording:
    """The recording made of file inputs (see the module docstring)."""
    if options.segments:
        raise OptionHint(paths[0], "explicit segment mappings ({option}, a mapping file's "
                         "segments) apply to recordings with topics; file inputs are one "
                         "segment each, named by their file or directory", option="segments")
    warnings: list[str] = []
    built: list[_Built] = []
    containers: set[str] = set()
    for path, kind in zip(paths, kinds, strict=True):
        if kind == "trajectory":
            built.append(_trajectory(path, options, warnings))
            containers.add("trajectory")
        elif kind == "trajectory-dir":
            files = trajectory_files(path)
            if not files:
                raise ReaderError(path, "directory holds no trajectory files")
            built += [_trajectory(f, options, warnings) for f in files]
            containers.add("trajectory")
        elif kind == "colmap-model":
            model_dir = colmap_model_dir(path)
            assert model_dir is not None
            built.append(_colmap(path, model_dir, _segment_name(model_dir), options, warnings))
            containers.add("colmap")
        elif kind == "colmap-dir":
            subs = colmap_segment_dirs(path)
            if not subs:
                raise ReaderError(path, "no COLMAP models in the sub-directories")
            for sub in subs:
                model_dir = colmap_model_dir(sub)
                assert model_dir is not None
                _note_other_models(sub, model_dir, warnings)
                built.append(_colmap(sub, model_dir, sanitise(sub.name) or "segment", options,
                                     warnings))
            containers.add("colmap")
        else:
            raise ReaderError(path, f"not a file input ({kind})")
    seen: dict[str, Path] = {}
    for b in built:
        name = b.track.name
        if name in seen:
            raise ReaderError(b.track.pose_topic, f"segment name {name!r} is also the name of "
                              f"{seen[name]}; give each segment file its own stem")
        seen[name] = Path(b.track.pose_topic)
    if "colmap" in containers and options.pose_direction == "segment-in-camera":
        warnings.append("COLMAP poses are world-to-camera by definition and always inverted; "
                        "the pose direction option applies to trajectory files only")
    intrinsics = _intrinsics(built, warnings)
    stamps = [b.track.stamps_ns for b in built if b.track.frames]
    start = int(min(int(s[0]) for s in stamps)) if stamps else None
    end = int(max(int(s[-1]) for s in stamps)) if stamps else None
    label = str(paths[0]) if len(paths) == 1 else ", ".join(str(p) for p in paths)
    provenance = Provenance(
        path=label,
        container="+".join(sorted(containers)),
        profile=",".join(sorted({b.topics[0].encoding for b in built})),
        topics=tuple(t for b in built for t in b.topics),
        start_ns=start,
        end_ns=end,
    )
    detections = tuple(
        SegmentDetection(name=b.track.name, pose_topic=b.track.pose_topic,
                         points_topic=b.track.points_topic, taken=True, reason=b.reason,
                         frames=b.track.frames, points=int(b.track.points.shape[0]))
        for b in built
    )
    return Recording(provenance=provenance, segments=tuple(b.track for b in built),
                     detections=detections, warnings=tuple(warnings), intrinsics=intrinsics)


def _note_other_models(sub: Path, model_dir: Path, warnings: list[str]) -> None:
    sparse = sub / "sparse"
    if model_dir.parent == sparse:
        others = sorted(p.name for p in sparse.iterdir() if p.is_dir() and p != model_dir and
                        colmap.model_files(p) is not None)
        if others:
            warnings.append(f"{sparse}: models {', '.join(others)} ignored; {model_dir.name} "
                            "is used (the first model COLMAP's mapper writes)")


def _trajectory(path: Path, options: ReadOptions, warnings: list[str]) -> _Built:
    fmt = sniff_trajectory(path)
    if fmt is None:
        raise ReaderError(path, "not a trajectory file (neither TUM, KITTI nor EuRoC CSV)")
    traj = trajectory.read_trajectory(path, fmt, fps=options.fps)
    name = sanitise(path.stem) or "segment"
    pfile = trajectory.points_file(path)
    points = trajectory.read_points(pfile) if pfile is not None else np.zeros((0, 3))
    line_of = traj.line_of
    track = finish_track(
        path, name=name, pose_source=str(path),
        points_source=str(pfile) if pfile is not None else None, stamps=traj.stamps,
        quat_xyzw=traj.quat_xyzw, position=traj.position, points=points,
        direction=options.pose_direction, warnings=warnings,
        where=lambda i: f"line {line_of(i)}",
    )
    label = _FORMAT_LABEL[fmt]
    reason = (f"{label} trajectory {path.name} (sniffed from its content); stamps from "
              f"{traj.stamps_from}; segment name from the file name")
    if options.pose_direction == "segment-in-camera":
        reason += "; poses inverted (segment-in-camera)"
    reason += (f"; points from {pfile.name} ({points.shape[0]})" if pfile is not None else
               f"; no points file ({path.stem}.ply or {path.stem}.xyz)")
    topics = [TopicInfo(str(path), f"trajectory/{fmt}", fmt, track.frames)]
    if pfile is not None:
        topics.append(TopicInfo(str(pfile), f"points/{pfile.suffix.lstrip('.').lower()}",
                                fmt, int(points.shape[0])))
    return _Built(track, topics, reason, Counter())


def _timestamps(seg_dir: Path) -> tuple[Path, dict[str, int]] | None:
    for cand in (seg_dir / TIMESTAMPS_FILE, seg_dir.parent / TIMESTAMPS_FILE):
        if cand.is_file():
            rows = data_lines(read_text(cand, what="timestamps file"))
            names, secs = [], []
            for n, ln in rows:
                toks = ln.rsplit(maxsplit=1)
                if len(toks) != 2:
                    raise ReaderError(cand, f"line {n}: expected NAME SECONDS")
                names.append(toks[0])
                secs.append(toks[1])
            lines = [n for n, _ln in rows]
            ns = stamps_from_seconds(cand, secs, lines.__getitem__)
            return cand, dict(zip(names, (int(v) for v in ns), strict=True))
    return None


def _name_stamp(name: str) -> int | None:
    stem = Path(name).stem
    if _NS_NAME.match(stem):
        return int(stem)
    if _SECONDS_NAME.match(stem):
        whole, frac = stem.split(".")
        return int(whole) * 1_000_000_000 + int(frac.ljust(9, "0"))
    return None


def _colmap_stamps(
    seg_dir: Path, model: colmap.Model, fps: float | None
) -> tuple[np.ndarray, str]:
    names = model.names
    if fps is not None:
        idx = np.empty(len(names), dtype=np.int64)
        for k, nm in enumerate(names):
            m = _LAST_NUMBER.search(Path(nm).stem)
            if m is None:
                raise OptionHint(model.images_file, f"image {model.image_ids[k]} ({nm!r}): no "
                                 "frame number in its name for {option} (e.g. 000123.png)",
                                 option="fps")
            idx[k] = int(m.group(1))
        return (np.round(idx * (1e9 / fps)).astype(np.int64),
                f"--fps {fps:g} (frame index from the image name)")
    table = _timestamps(seg_dir)
    if table is not None:
        tfile, stamps = table
        by_base = {Path(k).name: v for k, v in stamps.items()}
        out = np.empty(len(names), dtype=np.int64)
        for k, nm in enumerate(names):
            value = stamps.get(nm, by_base.get(Path(nm).name))
            if value is None:
                raise ReaderError(tfile, f"no time for image {nm!r} of {model.images_file}")
            out[k] = value
        return out, f"{tfile} (by image name)"
    out = np.empty(len(names), dtype=np.int64)
    for k, nm in enumerate(names):
        value = _name_stamp(nm)
        if value is None:
            raise OptionHint(model.images_file, f"no stamp for image {nm!r}: give "
                             "{option} N (frame index = the last number in the name), or "
                             f"{TIMESTAMPS_FILE} (NAME SECONDS per line) in {seg_dir} or "
                             "the directory above it", option="fps")
        out[k] = value
    return out, "the image names (times)"


def _colmap(
    seg_dir: Path, model_dir: Path, name: str, options: ReadOptions, warnings: list[str]
) -> _Built:
    model = colmap.read_model(model_dir)
    if not model.names:
        raise ReaderError(model.images_file, "the model holds no registered images")
    stamps, how = _colmap_stamps(seg_dir, model, options.fps)
    quat_xyzw = model.qvec_wxyz[:, [1, 2, 3, 0]]
    names = model.names
    ids = model.image_ids
    track = finish_track(
        model.images_file, name=name, pose_source=str(model.images_file),
        points_source=str(model.points_file) if model.points_file is not None else None,
        stamps=stamps, quat_xyzw=quat_xyzw, position=model.tvec, points=model.points,
        direction="segment-in-camera", warnings=warnings,
        where=lambda i: f"image {ids[i]} ({names[i]!r})",
    )
    fmt = "binary" if model.binary else "text"
    reason = (f"COLMAP model ({fmt}) in {model_dir}; {len(names)} images, world-to-camera "
              f"poses inverted; stamps from {how}; segment name from the directory")
    reason += (f"; points from {model.points_file.name} ({model.points.shape[0]})"
               if model.points_file is not None else "; no points3D file")
    topics = [TopicInfo(str(model.images_file), "colmap/images", fmt, len(names))]
    if model.points_file is not None:
        topics.append(TopicInfo(str(model.points_file), "colmap/points3D", fmt,
                                int(model.points.shape[0])))
    cams: Counter[tuple[Path, int]] = Counter((model_dir, c) for c in model.camera_ids)
    return _Built(track, topics, reason, cams, model)


def _intrinsics(built: list[_Built], warnings: list[str]) -> CameraIntrinsics | None:
    counts: Counter[tuple[Path, int]] = Counter()
    models = {b.model.directory: b.model for b in built if b.model is not None}
    for b in built:
        counts.update(b.cameras)
    if not counts:
        return None
    (model_dir, cid), _n = counts.most_common(1)[0]
    model = models[model_dir]
    cam = model.cameras[cid]
    distinct = {(models[d].cameras[c].model, models[d].cameras[c].width,
                 models[d].cameras[c].height, models[d].cameras[c].params) for d, c in counts}
    if len(distinct) > 1:
        warnings.append(f"the COLMAP models hold {len(distinct)} different cameras; the "
                        f"intrinsics of camera {cid} in {model_dir} (the most used) are kept")
    suffix = ".bin" if model.binary else ".txt"
    return cam.intrinsics(str(model_dir / f"cameras{suffix}"))
