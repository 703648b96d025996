"""Pieces shared by the sub-commands: reader options, error reporting, atomic output."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from bgrerun.errors import BgrerunError
from readers.errors import ReaderError

PROG = "bgrerun"


def error_line(message: str) -> None:
    """Print one ``bgrerun: error: ...`` line on stderr."""
    text = " ".join(str(message).split())
    print(f"{PROG}: error: {text}", file=sys.stderr)


def guarded(func: Callable[[], int], *, path: str | None = None) -> int:
    """Run ``func``; reader and bgrerun errors become one stderr line and exit status 2.

    ``path`` is prefixed to :class:`BgrerunError` messages (reader errors name their file
    themselves).
    """
    try:
        return func()
    except ReaderError as err:
        error_line(str(err))
        return 2
    except BgrerunError as err:
        error_line(f"{path}: {err}" if path else str(err))
        return 2
    except KeyboardInterrupt:
        error_line("interrupted")
        return 130


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; rename it over ``path`` only on success.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` for writers that want a file name, renamed on success."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def add_reader_arguments(parser: argparse.ArgumentParser) -> None:
    """The reader options shared by ``inspect``, ``analyze`` and ``annotate``."""
    group = parser.add_argument_group(
        "reading",
        "How topics become segments. With none of these, segments are auto-detected "
        "(see docs/input-layout.md: /sfm/<seg>/camera_pose, /sfm/<seg>/odom, "
        "/sfm/<seg>/points, /tf).",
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
        help="read the segment mapping and the options below from a TOML file",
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
        help="camera-in-segment (default) or segment-in-camera (world-to-camera, e.g. COLMAP)",
    )
    group.add_argument(
        "--points-mode",
        choices=["latest", "union"],
        default=None,
        help="several clouds on one points topic: use the latest (default) or their union",
    )
