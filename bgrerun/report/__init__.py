"""The Rerun report of an analysis: why a segment is the background, for a person to see.

- :func:`log_report` logs everything into an explicit :class:`rerun.RecordingStream`;
- :func:`report_blueprint` is the default layout for it;
- :func:`write_rrd` writes an ``.rrd`` file atomically;
- :func:`emit_report` is what ``bgrerun analyze --rrd/--spawn/--connect`` calls.

The scorer never imports this package (it imports Rerun).
"""

from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import rerun as rr

from bgrerun.errors import ReportError
from bgrerun.report.blueprint import report_blueprint
from bgrerun.report.log import ExtraTimes, ReportStats, log_report

if TYPE_CHECKING:
    from bgrerun.core.analysis import Analysis

__all__ = ["ExtraTimes", "ReportStats", "emit_report", "log_report", "report_blueprint",
           "write_rrd"]

APPLICATION_ID = "bgrerun"


def write_rrd(
    analysis: Analysis,
    path: str | os.PathLike[str],
    *,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    max_draw_frames: int = 5000,
    max_points: int = 20000,
) -> Path:
    """Write the report to ``path`` (through a temporary file beside it, then renamed).

    Returns the path written. Raises :class:`~bgrerun.errors.ReportError` when it cannot be
    written (the CLI prints it as one line).
    """
    target = Path(path)
    if not target.parent.is_dir():
        msg = f"cannot write {target}: no directory {target.parent}"
        raise ReportError(msg)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex[:8]}.tmp")
    rec = rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()))
    try:
        rec.save(tmp, default_blueprint=report_blueprint(analysis))
        log_report(analysis, rec, max_draw_frames=max_draw_frames, max_points=max_points)
        rec.flush()
        rec.disconnect()
        if not tmp.exists():
            msg = f"cannot write {target}: rerun wrote no file"
            raise ReportError(msg)
        try:
            tmp.replace(target)
        except OSError as err:
            msg = f"cannot write {target}: {err.strerror or err}"
            raise ReportError(msg) from err
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    return target


def emit_report(
    analysis: Analysis,
    *,
    rrd: str | os.PathLike[str] | None = None,
    spawn: bool = False,
    connect: str | None = None,
    application_id: str = APPLICATION_ID,
) -> None:
    """Write the report to ``rrd``, open it in a new viewer (``spawn``) and/or send it to a
    running one (``connect``: a URL, ``""`` for Rerun's default)."""
    recording_id = str(uuid.uuid4())
    if rrd:
        write_rrd(analysis, rrd, application_id=application_id, recording_id=recording_id)
    if not spawn and connect is None:
        return
    blueprint = report_blueprint(analysis)
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    if spawn:
        rec.spawn(default_blueprint=blueprint)
    if connect is not None:
        if spawn:
            # spawn already connected this stream to the new viewer; a second stream goes to
            # the given viewer
            other = rr.RecordingStream(application_id, recording_id=recording_id)
            other.connect_grpc(connect or None, default_blueprint=blueprint)
            log_report(analysis, other)
            other.flush()
            other.disconnect()
        else:
            rec.connect_grpc(connect or None, default_blueprint=blueprint)
    log_report(analysis, rec)
    rec.flush()
    rec.disconnect()
