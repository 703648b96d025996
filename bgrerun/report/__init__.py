"""The Rerun report of an analysis: why a segment is the background, for a person to see.

- :func:`log_report` logs everything into an explicit :class:`rerun.RecordingStream`;
- :func:`report_blueprint` is the default layout for it;
- :func:`write_rrd` writes an ``.rrd`` file atomically;
- :func:`emit_report` is what ``bgrerun analyze --rrd/--spawn/--connect`` calls.

The scorer never imports this package (it imports Rerun).
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import rerun as rr
import rerun.blueprint as rrb

from bgrerun.errors import ReportError
from bgrerun.outputs import OutputError, Staging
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
    atomic: bool = True,
    blueprint: rrb.Blueprint | None = None,
) -> Path:
    """Write the report to ``path`` (through a temporary file beside it, then renamed:
    :class:`bgrerun.outputs.Staging`; ``atomic=False``: straight into ``path``, for a
    caller that staged it already).

    ``blueprint`` is the default layout (:func:`report_blueprint` when not given: pass it
    when the same report also goes elsewhere, so it is built once). Logging goes through
    :func:`log_report` into the file's own :class:`rerun.RecordingStream` (any other stream
    takes the same call). Returns the path written. Raises
    :class:`~bgrerun.errors.ReportError` when it cannot be written (the CLI prints it as one
    line).
    """
    target = Path(path)
    if not target.parent.is_dir():
        msg = f"cannot write {target}: no directory {target.parent}"
        raise ReportError(msg)
    if not atomic:
        _save(analysis, target, application_id=application_id, recording_id=recording_id,
              max_draw_frames=max_draw_frames, max_points=max_points, blueprint=blueprint)
        return target
    try:
        with Staging() as staged:
            _save(analysis, staged.path(target), application_id=application_id,
                  recording_id=recording_id, max_draw_frames=max_draw_frames,
                  max_points=max_points, blueprint=blueprint)
    except OutputError as err:
        msg = f"cannot write {target}: {err.problem}"
        raise ReportError(msg) from err
    return target


def _save(analysis: Analysis, file: Path, *, application_id: str, recording_id: str | None,
          max_draw_frames: int, max_points: int, blueprint: rrb.Blueprint | None) -> None:
    rec = rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()))
    rec.save(file, default_blueprint=blueprint or report_blueprint(analysis))
    log_report(analysis, rec, max_draw_frames=max_draw_frames, max_points=max_points)
    rec.flush()
    rec.disconnect()
    if not file.is_file() or file.stat().st_size == 0:
        msg = f"cannot write {file}: rerun wrote no file"
        raise ReportError(msg)


def emit_report(
    analysis: Analysis,
    *,
    rrd: str | os.PathLike[str] | None = None,
    spawn: bool = False,
    connect: str | None = None,
    application_id: str = APPLICATION_ID,
    atomic: bool = True,
) -> None:
    """Write the report to ``rrd``, open it in a new viewer (``spawn``) and/or send it to a
    running one (``connect``: a URL, ``""`` for Rerun's default). ``atomic=False``: ``rrd``
    is a temporary file the caller staged (:func:`write_rrd`)."""
    recording_id = str(uuid.uuid4())
    blueprint = report_blueprint(analysis)  # once for every destination
    if rrd:
        write_rrd(analysis, rrd, application_id=application_id, recording_id=recording_id,
                  atomic=atomic, blueprint=blueprint)
    if not spawn and connect is None:
        return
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
