"""Pieces shared by the sub-commands: reader options, error reporting, progress."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Callable
from typing import IO

from bgrerun.core.defaults import MIN_WINDOW_S, MIN_WINDOWS, SWITCH_PENALTY, WINDOW_S
from bgrerun.errors import BgrerunError
from bgrerun.messages import error_message
from bgrerun.options import AnalysisOptions
from bgrerun.outputs import atomic_output

__all__ = [
    "INPUTS_HELP",
    "PROG",
    "Progress",
    "add_reader_arguments",
    "add_scorer_arguments",
    "analysis_options",
    "atomic_output",
    "error_line",
    "guarded",
    "import_while_scoring",
]
from readers.errors import ReaderError

PROG = "bgrerun"


def error_line(message: str) -> None:
    """Print one ``bgrerun: error: ...`` line on stderr."""
    text = " ".join(str(message).split())
    print(f"{PROG}: error: {text}", file=sys.stderr)


def guarded(func: Callable[[], int], *, path: str | None = None) -> int:
    """Run ``func``; reader and bgrerun errors become one stderr line and exit status 2.

    ``path`` is prefixed to :class:`BgrerunError` messages (reader errors name their file
    themselves); the words are :func:`bgrerun.messages.error_message`'s.
    """
    try:
        return func()
    except (ReaderError, BgrerunError) as err:
        error_line(error_message(err, path=path))
        return 2
    except KeyboardInterrupt:
        error_line("interrupted")
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (``bgrerun analyze x --json - | head``): stop quietly,
        # as a shell tool does on SIGPIPE
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def add_reader_arguments(parser: argparse.ArgumentParser) -> None:
    """The reader options shared by ``inspect``, ``analyze`` and ``annotate``."""
    group = parser.add_argument_group(
        "reading",
        "How inputs become segments. With none of these, a recording's segments are "
        "auto-detected (see docs/input-layout.md: /sfm/<seg>/camera_pose, /sfm/<seg>/odom, "
        "/sfm/<seg>/points, /tf, TF chains to the camera frame); a trajectory file or a "
        "COLMAP model is one segment, named by its file or directory.",
    )
    group.add_argument(
        "--segment",
        action="append",
        default=[],
        metavar="NAME=POSE_TOPIC[,POINTS_TOPIC]",
        help="explicit segment mapping (repeatable); disables auto-detection",
    )
    group.add_argument(
        "--mapping",
        metavar="TOML",
        help="read the segment mapping and the options below from a TOML file (it may also "
        "name the video and mask topics: images, masks, [mask-labels])",
    )
    group.add_argument(
        "--camera-frame",
        default=None,
        metavar="FRAME",
        help="child frame id of the camera in /tf (default: camera)",
    )
    group.add_argument(
        "--pose-direction",
        choices=["camera-in-segment", "segment-in-camera"],
        default=None,
        help="camera-in-segment (default) or segment-in-camera (world-to-camera poses in a "
        "recording or a trajectory file; COLMAP models are world-to-camera by definition and "
        "always inverted)",
    )
    group.add_argument(
        "--fps",
        type=float,
        default=None,
        metavar="N",
        help="frame rate for inputs without stamps: COLMAP models (frame index = the last "
        "number in the image name) and KITTI trajectories (pose index); default: the "
        "input's own times (times file, timestamps.txt, image names that are times)",
    )
    group.add_argument(
        "--points-mode",
        choices=["latest", "union"],
        default=None,
        help="several clouds on one points topic: use the latest (default) or their union",
    )
    bombs = parser.add_argument_group(
        "decompression limits",
        "Compressed chunks, messages and files are inflated incrementally and refused as "
        "decompression bombs (exit 2) when they declare or reach more than these; raise "
        "them only for a recording you trust (e.g. chunks of blank images).",
    )
    bombs.add_argument(
        "--max-inflate-ratio",
        type=float,
        default=None,
        metavar="R",
        help="largest inflated / compressed size of one chunk or message, and of the "
        "recording as a whole (default: 1000; 1 MiB is always allowed)",
    )
    bombs.add_argument(
        "--max-inflate-size",
        type=parse_size,
        default=None,
        metavar="SIZE",
        help="largest inflated size of one chunk or message, e.g. 4G, 512M "
        "(default: 1G)",
    )


def parse_size(text: str) -> int:
    """``"512M"``, ``"4G"``, ``"1048576"``: a size in bytes (binary units)."""
    units = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    num, unit = (t[:-1], t[-1]) if t and t[-1] in units else (t, "")
    try:
        value = float(num) * units[unit]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (e.g. 4G, 512M)") from None
    if not value >= 1:
        raise argparse.ArgumentTypeError(f"not a positive size: {text!r}")
    return int(value)


INPUTS_HELP = (
    "a recording (MCAP file, ROS 1 bag, ROS 2 bag directory or .db3), or segment files, "
    "one segment each: TUM / KITTI / EuRoC CSV trajectories (points from <stem>.ply or "
    "<stem>.xyz beside them), COLMAP model directories, or a directory of either"
)


def reader_options(args: argparse.Namespace) -> AnalysisOptions:
    """The reader half of :class:`AnalysisOptions` from a namespace parsed with
    :func:`add_reader_arguments` (``inspect``, ``convert``); the scorer's fields keep their
    defaults."""
    return AnalysisOptions(
        segments=tuple(args.segment), mapping=args.mapping, camera_frame=args.camera_frame,
        pose_direction=args.pose_direction, points_mode=args.points_mode,
        fps=getattr(args, "fps", None),
        max_inflate_ratio=getattr(args, "max_inflate_ratio", None),
        max_inflate_bytes=getattr(args, "max_inflate_size", None),
    )


def analysis_options(args: argparse.Namespace) -> AnalysisOptions:
    """The :class:`AnalysisOptions` of a namespace parsed with :func:`add_reader_arguments`
    and :func:`add_scorer_arguments`."""
    return dataclasses.replace(
        reader_options(args), tolerance_ms=args.tolerance_ms, interpolate=args.interpolate,
        min_frames=args.min_frames, seed=args.seed,
        window_s=getattr(args, "window_s", None),
        switch_penalty=getattr(args, "switch_penalty", None),
    )


def add_scorer_arguments(parser: argparse.ArgumentParser) -> None:
    """The scorer options shared by ``analyze``, ``annotate`` and ``batch``."""
    group = parser.add_argument_group("scoring")
    group.add_argument(
        "--tolerance-ms",
        type=float,
        default=None,
        metavar="MS",
        help="stamps of two segments closer than this are one frame "
        "(default: a quarter of the shorter median period)",
    )
    group.add_argument(
        "--interpolate",
        action="store_true",
        help="resample segments at the hypothesis' stamps (linear + SLERP) instead of "
        "matching stamps; for segments stamped by different clocks or rates",
    )
    group.add_argument(
        "--min-frames",
        type=int,
        default=20,
        metavar="N",
        help="fewest common frames for two segments to be compared (default: 20)",
    )
    group.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the heading criterion's random sampling (default: 0)",
    )
    group.add_argument(
        "--window-s",
        type=float,
        default=None,
        metavar="S",
        help="window of the background timeline of a long recording, seconds (default: "
        f"{WINDOW_S:g}; at least {MIN_WINDOW_S:g}); a recording is judged as a timeline when "
        f"it lasts {MIN_WINDOWS} windows and some segment is tracked over less than half "
        "of it",
    )
    group.add_argument(
        "--switch-penalty",
        type=float,
        default=None,
        metavar="LOGODDS",
        help="cost of a change of background between two windows of the timeline, in "
        f"log-odds of the windows' evidence (default: {SWITCH_PENALTY:g}; 0 lets every "
        "window choose for itself)",
    )


class Progress:
    """A one-line progress display on stderr, shown only on a terminal and only for work
    that has taken more than ``after`` seconds."""

    def __init__(self, label: str, *, after: float = 1.0, stream: IO[str] | None = None) -> None:
        import time

        self._time = time.monotonic
        self._start = self._time()
        self._after = after
        self._label = label
        self._stream = stream or sys.stderr
        self._shown = False
        self._tty = bool(getattr(self._stream, "isatty", lambda: False)())

    def __call__(self, stage: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` for ``stage``."""
        if not self._tty or self._time() - self._start < self._after:
            return
        pct = f"{100.0 * done / total:5.1f}%" if total else ""
        elapsed = self._time() - self._start
        self._stream.write(f"\r{self._label}: {stage} {pct}  {elapsed:5.1f}s \x1b[K")
        self._stream.flush()
        self._shown = True

    def done(self) -> None:
        """Clear the line."""
        if self._shown:
            self._stream.write("\r\x1b[K")
            self._stream.flush()


def import_while_scoring(modules: tuple[str, ...],
                         progress: Callable[[str, int, int], None] | None = None, *,
                         then: Callable[[], None] | None = None,
                         ) -> Callable[[str, int, int], None]:
    """A scorer ``progress`` callback (calling ``progress`` too, when given) that imports
    ``modules`` (then calls ``then``) once, when the first pair's scores come in and others
    are still being scored: with the pairs in worker processes the main process only waits
    for them then, so the import (``rerun``'s half second for a report) overlaps the
    scoring instead of following it. The workers were forked before (the pool forks them
    all at once, when the work is submitted); without a pool the import only happens
    earlier."""
    pending: list[str | Callable[[], None]] = [*modules, *([then] if then else [])]

    def call(stage: str, done: int, total: int) -> None:
        if progress is not None:
            progress(stage, done, total)
        if pending and stage == "criteria" and done < total:
            import importlib

            while pending:
                item = pending.pop(0)
                if isinstance(item, str):
                    importlib.import_module(item)
                else:
                    item()

    return call
