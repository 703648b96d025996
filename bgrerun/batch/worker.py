"""What a batch worker does with one recording: hash it, analyse it, write its outputs,
and describe all that as one :class:`~bgrerun.batch.index.IndexRow`.

:func:`process_job` never raises for a problem of the recording: reader and scoring errors,
output errors and unexpected exceptions all end up in the row's ``error`` and
``error_type``. It runs in a process-pool worker or a Ray task (through
:func:`bgrerun.batch.jobs.run_job`).
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from bgrerun import __version__
from bgrerun.annotate.annotation import annotate, content_sha256
from bgrerun.api import analyze
from bgrerun.batch.index import IndexRow, atomic_write, criteria
from bgrerun.batch.jobs import Job, Outcome, describe, reusable, tree_size

# --------------------------------------------------------------------------------------
# The work.


def process_job(job: Job) -> Outcome:
    """Hash, analyse and write the outputs of one recording; never raises for a problem
    of the recording (see the module docstring)."""
    t0 = time.perf_counter()
    base = IndexRow(path=job.path, name=job.name, container=job.container,
                    options_sha256=job.options_sha256, bgrerun_version=__version__,
                    stat_key=job.stat_key)
    try:
        digest = content_sha256(job.path)
        size = tree_size(job.path)
    except OSError as err:
        msg = f"{job.path}: cannot read: {err.strerror or err}"
        return Outcome(replace(base, runtime_s=time.perf_counter() - t0, error=msg,
                               error_type="OSError"))
    prev = job.previous
    if (not job.force and prev is not None and prev.content_sha256 == digest
            and reusable(prev, job)):
        return Outcome(replace(prev, stat_key=job.stat_key), reused=True)
    base = replace(base, content_sha256=digest, size_bytes=size)
    return Outcome(_settle(_analyse(job, base, t0), job))


def _settle(row: IndexRow, job: Job) -> IndexRow:
    """Outputs not written now: a report or annotation of the same analysis (same content,
    options and version) from before is kept in the row; any other file of this
    recording's name is stale and removed, so that the row tells what is there."""
    prev = job.previous
    same = (prev is not None and prev.content_sha256 == row.content_sha256
            and prev.options_sha256 == row.options_sha256
            and prev.bgrerun_version == row.bgrerun_version and row.analysis_json is not None)
    kept: dict[str, Any] = {}
    for kind in ("analysis_json", "rrd", "annotated"):
        if getattr(row, kind) is not None:
            continue
        rel = job.output(kind)
        path = Path(job.out_dir) / rel
        if same and kind != "analysis_json" and getattr(prev, kind) == rel and path.is_file():
            kept[kind] = rel
        else:
            path.unlink(missing_ok=True)
    return replace(row, **kept) if kept else row


def _analyse(job: Job, base: IndexRow, t0: float) -> IndexRow:
    out_dir = Path(job.out_dir)
    fields: dict[str, Any] = {}
    error: str | None = None
    error_type: str | None = None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # One process per recording: the batch runs one worker per core already.
            analysis = analyze(job.path, read=job.options.read_options(),
                               score=job.options.score_options(
                                   evidence=job.rrd or job.annotate, jobs=1))
        doc = analysis.to_json()
        fields.update(verdict_fields(doc, [f"{w.category.__name__}: {w.message}"
                                           for w in caught]))
        rel = job.output("analysis_json")
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
        atomic_write(out_dir / rel, lambda fh: fh.write(text.encode()))
        fields["analysis_json"] = rel
        if job.rrd:
            # Imported on use: Rerun is needed only for reports.
            from bgrerun.report import write_rrd

            rel = job.output("rrd")
            # The recording id follows the content: a viewer shows one report per recording.
            write_rrd(analysis, out_dir / rel,
                      recording_id=f"bgrerun-{job.name}-{str(base.content_sha256)[:16]}")
            fields["rrd"] = rel
        if job.annotate:
            rel = job.output("annotated")
            annotate(job.path, out_dir / rel, analysis=analysis, force=True)
            fields["annotated"] = rel
    except Exception as err:  # one bad recording never stops the batch
        error, error_type = describe(err)
    return replace(base, runtime_s=time.perf_counter() - t0, error=error,
                   error_type=error_type, **fields)


def verdict_fields(doc: dict[str, Any], extra_warnings: Sequence[str] = ()) -> dict[str, Any]:
    """The index columns taken from an analysis JSON document (``bgrerun.analysis/1``)."""
    segs = doc.get("segments", [])
    frames = tuple(int(s["frames"]) for s in segs)
    crit = doc.get("criteria", {})
    out: dict[str, Any] = {
        "segment_count": len(segs),
        "segments": tuple(str(s["name"]) for s in segs),
        "segment_frames": frames,
        "frames": max(frames) if frames else None,
        "background": doc.get("background"),
        "decided": bool(doc.get("decided")),
        "pick": doc.get("pick"),
        "confidence": doc.get("confidence"),
        "warnings": tuple(dict.fromkeys([*map(str, doc.get("warnings", [])),
                                         *extra_warnings])),
    }
    picks: list[tuple[str, str | None]] = []
    for c in criteria():
        entry = crit.get(c)
        picks.append((c, entry.get("background") if isinstance(entry, dict) else None))
    out["picks"] = tuple(picks)
    return out
