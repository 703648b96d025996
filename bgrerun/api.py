"""File in, :class:`~bgrerun.core.analysis.Analysis` out: the library's entry point.

    import bgrerun

    analysis = bgrerun.analyze("drive.mcap")
    print(analysis.background, analysis.confidence)

:func:`analyze` reads a recording (:func:`readers.open_recording`) and scores it
(:func:`analyze_recording`); the CLI, the batch workers, ``annotate`` and the Rerun importer
all go through it. Both are re-exported from :mod:`bgrerun` (imported on first use, so that
``import bgrerun`` stays cheap).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

from bgrerun.core.analysis import Analysis
from bgrerun.core.defaults import MIN_COMMON_FRAMES, MIN_WINDOW_S
from bgrerun.core.scorer import ScoreOptions
from bgrerun.errors import ScoreOptionError, TooFewSegments
from readers.records import ReadOptions, Recording

#: ``progress(stage, done, total)``, called as the scorer goes.
Progress = Callable[[str, int, int], None]


def analyze(
    path: str | Path | Sequence[str | Path],
    *,
    read: ReadOptions = ReadOptions(),  # noqa: B008 - frozen, immutable
    score: ScoreOptions = ScoreOptions(),  # noqa: B008 - frozen, immutable
    progress: Progress | None = None,
) -> Analysis:
    """Read and score one recording: which segment is the background, each object's
    relative scale, how sure.

    Parameters
    ----------
    path:
        An MCAP file, a ROS 1 bag, a ROS 2 bag directory, a trajectory file, a COLMAP
        model or a folder of them; or several segment files (one per segment).
    read:
        How to turn the recording into segments (:class:`readers.ReadOptions`).
    score:
        How to score them (:class:`bgrerun.core.scorer.ScoreOptions`; ``evidence=True`` for a
        report's evidence over time, ``jobs`` for the pairs of a long recording).
    progress:
        Called as ``progress(stage, done, total)``.

    While it runs, descriptor 1 points at stderr (:func:`bgrerun.fdguard.stdout_to_stderr`):
    no text from a decoder or a numerical library reaches a stream written to stdout.

    Raises
    ------
    readers.ReaderError
        The input cannot be read.
    bgrerun.errors.ScoringError
        It is readable but cannot be analysed (fewer than two segments, too few common
        frames, degenerate poses).
    """
    from bgrerun.fdguard import stdout_to_stderr
    from readers.api import open_recording

    src = str(path) if isinstance(path, str | Path) else [str(p) for p in path]
    with stdout_to_stderr():  # no library text ever reaches descriptor 1 (fdguard)
        recording = open_recording(src, read)
        return analyze_recording(recording, score=score, progress=progress)


def analyze_recording(
    recording: Recording,
    *,
    score: ScoreOptions = ScoreOptions(),  # noqa: B008 - frozen, immutable
    progress: Progress | None = None,
) -> Analysis:
    """Score a recording already read (:func:`readers.open_recording`, or a synthetic
    scene's); see :func:`analyze`.

    Raises
    ------
    bgrerun.errors.ScoringError
        As :func:`analyze`; :class:`~bgrerun.errors.ScoreOptionError` for a refused option,
        :class:`~bgrerun.errors.TooFewSegments` for fewer than two segments.
    """
    from bgrerun.core.scorer import analyze as score_recording

    if score.min_common_frames < MIN_COMMON_FRAMES:
        raise ScoreOptionError("min_common_frames", f"must be at least {MIN_COMMON_FRAMES}")
    if not (math.isfinite(score.window_s) and score.window_s >= MIN_WINDOW_S):
        raise ScoreOptionError("window_s", f"must be a number of seconds of at least "
                               f"{MIN_WINDOW_S:g}, not {score.window_s:g}")
    if not (math.isfinite(score.switch_penalty) and score.switch_penalty >= 0):
        raise ScoreOptionError("switch_penalty", "must be a finite number of at least 0, not "
                               f"{score.switch_penalty:g}")
    rec = recording
    if len(rec.segments) < 2:
        found = ", ".join(f"{s.name} from {s.pose_topic}" for s in rec.segments)
        why = "; ".join(d.reason for d in rec.detections if not d.taken)
        detail = "; ".join(x for x in (f"found {found}" if found else "", why) if x)
        files = all(c in ("trajectory", "colmap") for c in rec.provenance.container.split("+"))
        raise TooFewSegments(len(rec.segments), detail=detail or "no pose topics",
                             segment_files=files)
    return score_recording(rec, score, progress=progress)
