"""Errors of the bgrerun layers (the readers have their own, :class:`readers.ReaderError`)."""

from __future__ import annotations


class BgrerunError(Exception):
    """Root of the errors bgrerun raises on purpose; the CLI prints them as one line, exit 2."""


class ScoringError(BgrerunError):
    """A recording is readable but cannot be analysed (fewer than two segments, too few common
    frames, degenerate poses). The message starts with what is wrong, the CLI adds the file."""


class ReportError(BgrerunError):
    """The report or annotation could not be written."""


class BatchError(BgrerunError):
    """A batch cannot start: no recordings found, an unusable output directory, a missing
    optional engine. Problems of single recordings never raise it: they go into the index."""


class ScoreOptionError(ScoringError):
    """A scorer option's value is refused. ``option`` names the
    :class:`~bgrerun.core.scorer.ScoreOptions` field, ``what`` the problem."""

    def __init__(self, option: str, what: str) -> None:
        self.option = option
        self.what = what
        super().__init__(f"{option} {what}")


class TooFewSegments(ScoringError):
    """Fewer than two segments to compare. ``found`` is how many, ``detail`` what was found
    and why other topics were not taken, ``segment_files`` whether the input was segment
    files (trajectories, COLMAP models) rather than a recording with topics."""

    def __init__(self, found: int, *, detail: str = "", segment_files: bool = False) -> None:
        self.found = found
        self.detail = detail
        self.segment_files = segment_files
        hint = ("give one segment file per segment" if segment_files else
                "map topics to segments (ReadOptions.segments; readers.inspect_recording "
                "lists the topics)")
        super().__init__(f"{self.count_text()}{f' ({detail})' if detail else ''}; {hint}")

    def count_text(self) -> str:
        """``"1 segment found, at least two are needed"``."""
        return (f"{self.found} segment{'s' if self.found != 1 else ''} found, at least two "
                "are needed")


class TooFewCommonFrames(ScoringError):
    """No two segments share ``min_common_frames`` frames; ``short`` lists the pairs as
    ``"h/k: frames"``."""

    def __init__(self, min_common_frames: int, short: tuple[str, ...]) -> None:
        self.min_common_frames = min_common_frames
        self.short = short
        super().__init__(f"{self.what()}; resample the segments (ScoreOptions.interpolate) or "
                         "widen the stamp tolerance (ScoreOptions.tolerance_ns)")

    def what(self) -> str:
        """What is wrong, without the remedy."""
        listed = ", ".join(self.short[:5]) + (f" and {len(self.short) - 5} more"
                                               if len(self.short) > 5 else "")
        return (f"too few common frames between segments (fewer than "
                f"{self.min_common_frames}{': ' + listed if listed else ''})")
