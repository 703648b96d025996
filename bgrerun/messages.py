"""The one error-to-message function of the front ends: the CLI's error line, the batch
index's ``error`` column and the Rerun importer's stderr line all come from
:func:`error_message`.

The layers below raise typed errors with fields (:class:`readers.errors.OptionError`,
:class:`readers.errors.OptionHint`, :class:`bgrerun.errors.ScoreOptionError`,
:class:`~bgrerun.errors.TooFewSegments`,
:class:`~bgrerun.errors.TooFewCommonFrames`) and library wording; here they get the
command line's words: the flag of an option, the hint a user at a shell can follow.
Importing this module costs the standard library only.
"""

from __future__ import annotations

#: The command-line flag of each reader and scorer option (``ReadOptions`` and
#: ``ScoreOptions`` field names).
FLAGS = {
    "segments": "--segment",
    "pose_direction": "--pose-direction",
    "points_mode": "--points-mode",
    "camera_frame": "--camera-frame",
    "fps": "--fps",
    "max_inflate_ratio": "--max-inflate-ratio",
    "max_inflate_bytes": "--max-inflate-size",
    "min_common_frames": "--min-frames",
    "tolerance_ns": "--tolerance",
    "interpolate": "--interpolate",
    "window_s": "--window-s",
    "switch_penalty": "--switch-penalty",
}


def one_line(text: str) -> str:
    """``text`` on one line (whitespace runs become one space)."""
    return " ".join(str(text).split())


def error_message(err: BaseException, *, path: str | None = None) -> str:
    """What to tell a user at the command line about ``err``, on one line.

    Reader and output errors name their file themselves; any other :class:`BgrerunError`
    gets ``path`` (the input) in front when given; an unexpected exception is
    ``Type: message``.
    """
    from bgrerun.errors import (
        BgrerunError,
        MissingExtra,
        ScoreOptionError,
        TooFewCommonFrames,
        TooFewSegments,
    )
    from bgrerun.outputs import OutputError
    from readers.errors import OptionError, OptionHint, ReaderError

    if isinstance(err, OptionError):
        return one_line(f"{FLAGS.get(err.option, err.option)}: {err.what}")
    if isinstance(err, OptionHint):
        return one_line(err.worded(FLAGS.get(err.option, err.option)))
    if isinstance(err, ReaderError | OutputError):
        return one_line(str(err))
    if isinstance(err, BgrerunError):
        if isinstance(err, ScoreOptionError):
            text = f"{FLAGS.get(err.option, err.option)} {err.what}"
        elif isinstance(err, TooFewSegments):
            hint = ("give one trajectory file or COLMAP model per segment, or the directory "
                    "holding them" if err.segment_files else "map topics to segments with "
                    "--segment NAME=POSE_TOPIC (see 'bgrerun inspect')")
            detail = f" ({err.detail})" if err.detail else ""
            text = f"{err.count_text()}{detail}; {hint}"
        elif isinstance(err, TooFewCommonFrames):
            text = f"{err.what()}; try --interpolate or a larger --tolerance"
        elif isinstance(err, MissingExtra):
            text = (f"this command needs the optional dependencies bgrerun[{err.extra}] "
                    f"(module {err.module!r} is not installed): "
                    f"pip install 'bgrerun[{err.extra}]'")
        else:
            text = str(err)
        return one_line(f"{path}: {text}" if path else text)
    kind = type(err).__name__
    return one_line(f"{kind}: {err}") if str(err) else kind
