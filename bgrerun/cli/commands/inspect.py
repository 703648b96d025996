"""``bgrerun inspect INPUT...``: what a recording (or a set of segment files) holds and which
segments were detected, and why.

Like ``mcap info`` for our purpose: container, time span, every topic with type, encoding and
message count, the segments (pose topic, points topic, frames, points) and every candidate
that was or was not taken, with the reason. Exit 0 for every readable recording (also one
without segments: then it says why), 2 for unreadable input (one stderr line).

``--json OUT`` writes the ``bgrerun.inspect/1`` document (atomically); ``--json -`` writes
it to stdout and nothing else.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, TextIO

from bgrerun.cli.commands._common import (
    INPUTS_HELP,
    add_reader_arguments,
    atomic_output,
    guarded,
    reader_options,
)
from bgrerun.options import AnalysisOptions

if TYPE_CHECKING:
    from readers import Recording

SCHEMA = "bgrerun.inspect/1"


def add_parser(sub: Any) -> None:
    """Register ``inspect``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "inspect",
        help="list topics, detected segments and image topics",
        description="List a recording's topics and the segments detected in it, with the "
        "reason each candidate was or was not taken, and its image, mask and camera-info "
        "topics (camera, count, encoding, size, which ones the report's camera view shows), "
        "the intrinsics and the mask labels.",
    )
    p.add_argument("path", nargs="+", metavar="INPUT", help=INPUTS_HELP)
    p.add_argument(
        "--json",
        dest="json_out",
        metavar="OUT",
        default=None,
        help="also write the bgrerun.inspect/1 JSON document to OUT ('-': stdout only)",
    )
    add_reader_arguments(p)
    p.set_defaults(
        handler=lambda a: run(path=a.path, json_out=a.json_out, options=reader_options(a))
    )


def to_json(rec: Recording) -> dict[str, Any]:
    """The ``bgrerun.inspect/1`` document of a recording."""
    prov = rec.provenance
    return {
        "schema": SCHEMA,
        "input": prov.path,
        "container": prov.container,
        "profile": prov.profile,
        "start_ns": prov.start_ns,
        "end_ns": prov.end_ns,
        "topics": [
            {"topic": t.topic, "type": t.type, "encoding": t.encoding, "count": t.count}
            for t in prov.topics
        ],
        "segments": [
            {
                "name": s.name,
                "pose_topic": s.pose_topic,
                "points_topic": s.points_topic,
                "frames": s.frames,
                "points": int(s.points.shape[0]),
            }
            for s in rec.segments
        ],
        "detections": [
            {
                "name": d.name,
                "pose_topic": d.pose_topic,
                "points_topic": d.points_topic,
                "taken": d.taken,
                "reason": d.reason,
                "frames": d.frames,
                "points": d.points,
            }
            for d in rec.detections
        ],
        "images": [
            {
                "topic": t.topic,
                "type": t.type,
                "role": t.role,
                "camera": t.frame_id,
                "camera_info": t.camera_info,
                "count": t.count,
                "encoding": t.encoding,
                "width": t.width,
                "height": t.height,
                "bad": t.bad,
                "shown": t.topic in (rec.video_topic, rec.mask_topic),
            }
            for t in rec.images
        ],
        "intrinsics": None if rec.intrinsics is None else {
            "width": rec.intrinsics.width, "height": rec.intrinsics.height,
            "fx": rec.intrinsics.fx, "fy": rec.intrinsics.fy, "cx": rec.intrinsics.cx,
            "cy": rec.intrinsics.cy, "model": rec.intrinsics.model,
            "distortion": list(rec.intrinsics.distortion), "frame_id": rec.intrinsics.frame_id,
            "source": rec.intrinsics.source,
        },
        "mask_labels": {str(v): name for v, name in rec.mask_labels},
        "warnings": list(rec.warnings),
    }


def _is_files(rec: Recording) -> bool:
    return all(part in ("trajectory", "colmap") for part in rec.provenance.container.split("+"))


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "-"
    when = datetime.fromtimestamp(ns / 1e9, tz=UTC)
    return f"{when:%Y-%m-%d %H:%M:%S.%f}"[:-3] + " UTC"


def _table(rows: Sequence[Sequence[str]], out: TextIO, indent: str = "  ") -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        cells = [c.ljust(w) if i < len(r) - 1 else c for i, (c, w) in enumerate(zip(r, widths,
                                                                                   strict=True))]
        print(indent + "  ".join(cells).rstrip(), file=out)


def render(rec: Recording, out: TextIO) -> None:
    """The human-readable report."""
    prov = rec.provenance
    print(f"file:       {prov.path}", file=out)
    profile = f" (profile {prov.profile})" if prov.profile else ""
    print(f"container:  {prov.container}{profile}", file=out)
    if prov.start_ns is not None and prov.end_ns is not None:
        span = (prov.end_ns - prov.start_ns) / 1e9
        print(f"time span:  {_stamp(prov.start_ns)} .. {_stamp(prov.end_ns)} ({span:.3f} s)",
              file=out)
    else:
        print("time span:  - (no messages)", file=out)
    total = sum(t.count for t in prov.topics)
    files = _is_files(rec)
    if files:
        # segment files: one "topic" per file read (poses, points)
        print(f"files:      {len(prov.topics)} ({total} poses and points)", file=out)
    else:
        print(f"topics:     {len(prov.topics)} ({total} messages)", file=out)
    if prov.topics:
        head = ("FILE", "CONTENT", "FORMAT", "COUNT") if files else \
            ("TOPIC", "TYPE", "ENCODING", "COUNT")
        rows: list[tuple[str, ...]] = [head]
        rows += [(t.topic, t.type, t.encoding, str(t.count)) for t in prov.topics]
        _table(rows, out)
    if rec.intrinsics is not None and not rec.images:
        # intrinsics without a video (a COLMAP model's camera); with one, under images below
        k = rec.intrinsics
        dist = f", distortion {list(k.distortion)}" if k.distortion else ""
        print(f"intrinsics: {k.model} {k.width}x{k.height}, fx {k.fx:g} fy {k.fy:g} cx {k.cx:g} "
              f"cy {k.cy:g}{dist} (from {k.source or '-'})", file=out)
    print(f"segments:   {len(rec.segments)}", file=out)
    if rec.segments:
        rows = [("NAME", "POSE TOPIC", "POINTS TOPIC", "FRAMES", "POINTS")]
        rows += [
            (s.name, s.pose_topic, s.points_topic or "-", str(s.frames), str(s.points.shape[0]))
            for s in rec.segments
        ]
        _table(rows, out)
    if rec.images:
        print(f"images:     {len(rec.images)} topics (camera view: "
              f"{rec.video_topic or 'none'}; masks: {rec.mask_topic or 'none'})", file=out)
        rows = [("TOPIC", "ROLE", "CAMERA", "COUNT", "ENCODING", "SIZE", "SHOWN")]
        for t in rec.images:
            size = f"{t.width}x{t.height}" if t.width else "-"
            bad = f" ({t.bad} bad)" if t.bad else ""
            shown = "yes" if t.topic in (rec.video_topic, rec.mask_topic) else "-"
            rows.append((t.topic, t.role.replace("_", " "), t.frame_id or "-",
                         f"{t.count}{bad}", t.encoding or "-", size, shown))
        _table(rows, out)
        if rec.intrinsics is not None:
            c = rec.intrinsics
            print(f"  intrinsics: {c.width}x{c.height}, fx {c.fx:.6g}, fy {c.fy:.6g}, "
                  f"cx {c.cx:.6g}, cy {c.cy:.6g} ({c.model}, from {c.source})", file=out)
        if rec.mask_labels:
            print("  mask labels: " + ", ".join(f"{v} = {n}" for v, n in rec.mask_labels),
                  file=out)
    if rec.detections:
        print("detections:", file=out)
        rows = [("", "SEGMENT", "TOPIC", "REASON")]
        for d in rec.detections:
            topic = d.pose_topic or "-"
            if d.points_topic:
                topic = f"{topic} + {d.points_topic}" if d.pose_topic else d.points_topic
            rows.append(("taken" if d.taken else "not taken", d.name or "-", topic, d.reason))
        _table(rows, out)
    if rec.warnings:
        print("warnings:", file=out)
        for w in rec.warnings:
            print(f"  - {w}", file=out)


def run(
    *,
    path: str | Sequence[str],
    json_out: str | None = None,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
) -> int:
    """Inspect ``path`` (one input, or several segment files) with the reader half of
    ``options``; returns the exit status (0 readable, 2 unreadable)."""
    paths = [path] if isinstance(path, str) else list(path)

    def work() -> int:
        # imported on use: the CLI's --help loads no reader
        from bgrerun.outputs import check_outputs
        from readers import input_files, inspect_recording

        read = options.read_options()
        check_outputs(input_files(paths), [json_out])
        rec = inspect_recording(paths, read)
        doc = to_json(rec)
        if json_out == "-":
            json.dump(doc, sys.stdout, indent=2)
            sys.stdout.write("\n")
            return 0
        if json_out is not None:
            with atomic_output(json_out) as handle:
                json.dump(doc, handle, indent=2)
                handle.write("\n")
        render(rec, sys.stdout)
        return 0

    return guarded(work, path=", ".join(paths))
