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
