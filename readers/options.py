"""Reader options from the command line and from TOML mapping files.

A mapping file uses the CLI flags' names (dashes or underscores)::

    camera-frame = "camera"
    pose-direction = "segment-in-camera"
    points-mode = "union"
    segment = ["car=/car/pose,/car/points", "world=/world/pose"]

    # or, equivalently, one table per segment
    [segments.car]
    pose = "/car/pose"
    points = "/car/points"

    # the video and its segment masks (default: found by convention, readers.images)
    images = "/cam/image_raw/compressed"
    masks = "/cam/labels"
    [mask-labels]                 # label value of each segment in the masks (default:
    world = 1                     # by first stamp, ties by name, 1-based); with this
    car = 2                       # table, exactly the segments listed are labelled

Flags given on the command line win over the file; ``--segment`` flags replace the file's
segments.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast, get_args

from readers.discover import valid_name
from readers.errors import ReaderError
from readers.records import PointsMode, PoseDirection, ReadOptions, SegmentSpec

_DIRECTIONS = get_args(PoseDirection)
_MODES = get_args(PointsMode)
_KEYS = ("segment", "segments", "camera-frame", "pose-direction", "points-mode", "images",
         "masks", "mask-labels", "fps")


def parse_segment_arg(text: str, *, source: str = "--segment") -> SegmentSpec:
    """``NAME=POSE_TOPIC[,POINTS_TOPIC]`` as a :class:`SegmentSpec`.

    Raises
    ------
    ReaderError
        Malformed text (the error's "file" is ``source``, e.g. ``--segment``).
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    topics = [t.strip() for t in rest.split(",")] if sep else []
    if not sep or not name or not topics or not topics[0] or len(topics) > 2:
        raise ReaderError(
            source, f"expected NAME=POSE_TOPIC[,POINTS_TOPIC], got {text!r}"
        )
    if not valid_name(name):
        raise ReaderError(
            source, f"segment name {name!r} may only hold letters, digits, '_' and '-'"
        )
    points = topics[1] if len(topics) == 2 and topics[1] else None
    return SegmentSpec(name=name, pose_topic=topics[0], points_topic=points)


def _key(raw: str) -> str:
    return raw.replace("_", "-")


def _str(path: Path, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ReaderError(path, f"{key} must be a non-empty string, got {value!r}")
    return value


MAX_TEXT = 16 << 20
"""Largest mapping file or ``metadata.yaml`` read (16 MiB; real ones are a few KB)."""


def load_mapping(toml_path: str | Path) -> ReadOptions:
    """A :class:`ReadOptions` from a TOML mapping file (see the module docstring).

    Raises
    ------
    ReaderError
        Missing or unreadable file, invalid TOML, unknown keys or values.
    """
    path = Path(toml_path)
    if os.path.lexists(path) and not path.is_file():
        from readers.sources.files import check_openable

        check_openable(path)  # a FIFO would block, a directory or a link loop: one line
        raise ReaderError(path, "mapping file is not a regular file")
    if path.is_file() and path.stat().st_size > MAX_TEXT:
        raise ReaderError(path, f"mapping file is over {MAX_TEXT >> 20} MiB: not a mapping")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ReaderError(path, "mapping file not found") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ReaderError(path, f"cannot read mapping file: {err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ReaderError(path, f"invalid TOML: {err}") from err
    return _from_doc(path, doc)


def _from_doc(path: Path, doc: dict[str, Any]) -> ReadOptions:
    norm = {_key(k): v for k, v in doc.items()}
    unknown = sorted(set(norm) - set(_KEYS))
    if unknown:
        raise ReaderError(path, f"unknown keys {unknown}; expected some of {list(_KEYS)}")
    specs: list[SegmentSpec] = []
    seg = norm.get("segment", [])
    if isinstance(seg, str):
        seg = [seg]
    if not isinstance(seg, list):
        raise ReaderError(path, "segment must be a list of 'NAME=POSE_TOPIC[,POINTS]' strings")
    for item in seg:
        if not isinstance(item, str):
            raise ReaderError(path, f"segment entries must be strings, got {item!r}")
        specs.append(parse_segment_arg(item, source=str(path)))
    tables = norm.get("segments", {})
    if not isinstance(tables, dict):
        raise ReaderError(path, "segments must be a table of segment tables")
    for name, raw in tables.items():
        body = {"pose": raw} if isinstance(raw, str) else raw
        if not isinstance(body, dict):
            raise ReaderError(path, f"segments.{name} must be a table with pose and points")
        extra = sorted(set(body) - {"pose", "points", "pose_topic", "points_topic"})
        if extra:
            raise ReaderError(path, f"segments.{name}: unknown keys {extra}")
        pose = body.get("pose", body.get("pose_topic"))
        points = body.get("points", body.get("points_topic"))
        if not valid_name(name):
            raise ReaderError(path, f"segment name {name!r} may only hold letters, digits, "
                              "'_' and '-'")
        specs.append(
            SegmentSpec(
                name=name,
                pose_topic=_str(path, f"segments.{name}.pose", pose),
                points_topic=None if points is None else _str(path, f"segments.{name}.points",
                                                               points),
            )
        )
    opts: dict[str, Any] = {"segments": tuple(specs)}
    if "camera-frame" in norm:
        opts["camera_frame"] = _str(path, "camera-frame", norm["camera-frame"])
    if "pose-direction" in norm:
        value = norm["pose-direction"]
        if value not in _DIRECTIONS:
            raise ReaderError(path, f"pose-direction must be one of {list(_DIRECTIONS)}, "
                              f"got {value!r}")
        opts["pose_direction"] = value
    if "points-mode" in norm:
        value = norm["points-mode"]
        if value not in _MODES:
            raise ReaderError(path, f"points-mode must be one of {list(_MODES)}, got {value!r}")
        opts["points_mode"] = value
    if "fps" in norm:
        opts["fps"] = _fps(path, norm["fps"])
    if "images" in norm:
        opts["image_topic"] = _str(path, "images", norm["images"])
    if "masks" in norm:
        opts["mask_topic"] = _str(path, "masks", norm["masks"])
    if "mask-labels" in norm:
        table = norm["mask-labels"]
        if not isinstance(table, dict):
            raise ReaderError(path, "mask-labels must be a table of segment = label value")
        labels: list[tuple[str, int]] = []
        for name, value in table.items():
            if not isinstance(value, int) or isinstance(value, bool) or not 0 < value < 65536:
                raise ReaderError(path, f"mask-labels.{name} must be an integer label value "
                                  f"from 1 to 65535, got {value!r}")
            labels.append((str(name), value))
        values = [v for _, v in labels]
        if len(set(values)) != len(values):
            raise ReaderError(path, "mask-labels: two segments share a label value")
        opts["mask_labels"] = tuple(labels)
    return ReadOptions(**opts)


def _fps(source: str | Path, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or \
            not math.isfinite(value) or not 0 < value <= 1e6:
        raise ReaderError(source, f"fps must be a frame rate above 0 (frames per second), "
                          f"got {value!r}")
    return float(value)


def build_options(
    *,
    segments: Sequence[str] = (),
    mapping: str | Path | None = None,
    camera_frame: str | None = None,
    pose_direction: str | None = None,
    points_mode: str | None = None,
    fps: float | None = None,
    max_inflate_ratio: float | None = None,
    max_inflate_bytes: int | None = None,
) -> ReadOptions:
    """Options from CLI-style values: ``mapping`` first, then the flags on top of it."""
    base = load_mapping(mapping) if mapping else ReadOptions()
    specs = tuple(parse_segment_arg(s) for s in segments) if segments else base.segments
    if pose_direction is not None and pose_direction not in _DIRECTIONS:
        raise ReaderError("--pose-direction", f"must be one of {list(_DIRECTIONS)}")
    if points_mode is not None and points_mode not in _MODES:
        raise ReaderError("--points-mode", f"must be one of {list(_MODES)}")
    if max_inflate_ratio is not None and not max_inflate_ratio >= 1:
        raise ReaderError("--max-inflate-ratio", "must be a number of at least 1")
    if max_inflate_bytes is not None and max_inflate_bytes < 1:
        raise ReaderError("--max-inflate-size", "must be a positive size")
    return ReadOptions(
        segments=specs,
        camera_frame=camera_frame or base.camera_frame,
        pose_direction=cast(PoseDirection, pose_direction or base.pose_direction),
        points_mode=cast(PointsMode, points_mode or base.points_mode),
        fps=_fps("--fps", fps) if fps is not None else base.fps,
        max_inflate_ratio=base.max_inflate_ratio if max_inflate_ratio is None
        else max_inflate_ratio,
        max_inflate_bytes=base.max_inflate_bytes if max_inflate_bytes is None
        else max_inflate_bytes,
        image_topic=base.image_topic,
        mask_topic=base.mask_topic,
        mask_labels=base.mask_labels,
    )
