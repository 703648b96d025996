"""The jobs of a batch and the plumbing of the processes that run them, without the
analysis itself (:mod:`bgrerun.batch.worker`), so that the batch process stays light:
importing this module does not import the scorer.

:class:`Job` and :class:`Outcome` are plain picklable dataclasses; :func:`run_job` is what
an engine sends to a worker (it imports the analysis there). In a process-pool worker
:func:`init_worker` handles signals and the death of the batch process.
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from bgrerun import __version__
from bgrerun.batch.index import IndexRow
from bgrerun.messages import error_message
from bgrerun.options import AnalysisOptions
from readers.containers import ContainerKind, sniff

RECORDINGS_DIR = "recordings"
"""Sub-directory of the batch directory holding the per-recording outputs."""

FINAL_ERRORS = frozenset({"ReaderError", "ScoringError"})
"""Error types that come from the recording itself: a resumed batch does not retry them
(same content, same options, same result). Other errors (output, worker death, bugs) are
retried."""



@dataclass(frozen=True, slots=True)
class Job:
    """One recording to process.

    ``previous`` is its row of the index (same path) if any: a worker that finds the same
    content hash there, with the outputs present, returns it instead of analysing again
    (unless ``force``).
    """

    path: str
    name: str
    container: str
    out_dir: str
    options: AnalysisOptions
    options_sha256: str
    rrd: bool = False
    annotate: bool = False
    stat_key: str | None = None
    previous: IndexRow | None = None
    force: bool = False

    def output(self, kind: str) -> str:
        """The output path of ``kind`` (``analysis_json``, ``rrd``, ``annotated``) relative
        to the batch directory."""
        suffix = {
            "analysis_json": ".analysis.json",
            "rrd": ".rrd",
            "annotated": ".annotated.mcap" if self.container == "mcap" else ".sidecar.mcap",
        }[kind]
        return f"{RECORDINGS_DIR}/{self.name}{suffix}"


@dataclass(frozen=True, slots=True)
class Outcome:
    """What a worker returns: the row, and whether it was the previous row reused because
    the content turned out unchanged."""

    row: IndexRow
    reused: bool = False


# --------------------------------------------------------------------------------------
# Naming, hashing, deciding what to redo.


def output_name(path: str) -> str:
    """A stable, collision-free file stem for the outputs of the recording at ``path``
    (absolute): its sanitised name plus 10 hex digits of the path's SHA-256."""
    p = Path(path)
    stem = p.name if p.is_dir() or not p.suffix else p.stem
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._-")[:60] or "recording"
    digest = hashlib.sha256(os.fsencode(path)).hexdigest()[:10]
    return f"{safe}-{digest}"


def container_of(path: str) -> ContainerKind:
    """The recording's container, in the readers' one vocabulary (:func:`readers.containers`):
    ``mcap``, ``ros1bag``, ``ros2bag``, ``trajectory``, ``colmap`` or ``unknown``."""
    return sniff(path)


def stat_key(path: str) -> str | None:
    """Size and modification time of a file (of every file of a directory) as a short
    string; ``None`` when it cannot be read."""
    p = Path(path)
    try:
        if not p.is_dir():
            st = p.stat()
            return f"f:{st.st_size}:{st.st_mtime_ns}"
        lines = []
        for q in sorted(p.rglob("*")):
            if q.is_file():
                st = q.stat()
                lines.append(f"{q.relative_to(p).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}")
        return "d:" + hashlib.sha256("\n".join(lines).encode()).hexdigest()[:32]
    except OSError:
        return None


def reusable(row: IndexRow, job: Job) -> bool:
    """Whether ``row`` (of the same recording, content checked by the caller) answers
    ``job``: same options and bgrerun version, and either a final error (the recording's
    own, see :data:`FINAL_ERRORS`) or every requested output present."""
    if row.options_sha256 != job.options_sha256 or row.bgrerun_version != __version__:
        return False
    if row.error is not None:
        return row.error_type in FINAL_ERRORS
    wanted = [row.analysis_json]
    if job.rrd:
        wanted.append(row.rrd)
    if job.annotate:
        wanted.append(row.annotated)
    return all(w is not None and (Path(job.out_dir) / w).is_file() for w in wanted)


def tree_size(path: str) -> int:
    """Bytes of a file, or of every file of a directory."""
    p = Path(path)
    if p.is_dir():
        return sum(q.stat().st_size for q in p.rglob("*") if q.is_file())
    return p.stat().st_size


def describe(err: BaseException) -> tuple[str, str]:
    """``(message, error_type)`` of an exception, for the index: the message is the CLI's
    (:func:`bgrerun.messages.error_message`), the type ``ReaderError`` or ``ScoringError``
    for every error of the recording itself (:data:`FINAL_ERRORS`), else the class name."""
    from bgrerun.errors import ScoringError
    from readers.errors import ReaderError

    kind = type(err).__name__
    if isinstance(err, ReaderError):
        kind = "ReaderError"
    elif isinstance(err, ScoringError):
        kind = "ScoringError"
    return error_message(err), kind


# --------------------------------------------------------------------------------------
# Process-pool workers: signals and the parent's death.

_in_job = False


class _Terminated(BaseException):
    """SIGTERM during a job: unwinds it (temporary outputs are removed on the way)."""


def _on_sigterm(signum: int, frame: object) -> None:
    if _in_job:
        raise _Terminated
    os._exit(128 + signum)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs; a zombie (killed, not yet reaped) does not."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # the pid was reused by another user's process
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            state = fh.read().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc: trust kill()
    return state not in (b"Z", b"X")


def _watch_parent(parent_pid: int) -> None:
    while _alive(parent_pid):
        time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5.0)
    os._exit(1)


def init_worker(parent_pid: int) -> None:
    """Initialiser of a process-pool worker: Ctrl-C is the batch's to handle (the batch
    terminates its workers); SIGTERM abandons the job, removing its temporary files; the
    worker ends itself when the batch process dies (even by SIGKILL)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    # a batch runs one recording per core (imported here: numerics loads numpy)
    from bgrerun.core.numerics import one_native_thread

    one_native_thread()
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                     name="bgrerun-batch-watch-parent").start()


def run_job(job: Job) -> Outcome:
    """:func:`bgrerun.batch.worker.process_job` (imported on first use, in the worker),
    with one native thread (see :func:`bgrerun.core.numerics.one_native_thread`)."""
    from bgrerun.batch.worker import process_job
    from bgrerun.core.numerics import one_native_thread

    one_native_thread()
    return process_job(job)


def local_process_job(job: Job) -> Outcome:
    """:func:`run_job` in a process-pool worker (see :func:`init_worker`)."""
    global _in_job  # noqa: PLW0603 - one flag per worker process, read by the signal handler
    _in_job = True
    try:
        return run_job(job)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)
    finally:
        _in_job = False
