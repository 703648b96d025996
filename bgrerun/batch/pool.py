"""The plumbing of the processes that run a batch's jobs: :func:`run_job` is what an engine
sends to a worker (it imports :mod:`bgrerun.batch.worker`, and with it the analysis, there,
on first use); in a process-pool worker :func:`init_worker` handles signals and the death of
the batch process. Importing this module does not import the scorer.

Imports go one way: ``jobs`` <- ``worker`` <- ``pool`` <- ``engines`` (``worker`` never
imports this module).
"""

from __future__ import annotations

import os
import signal
import threading
import time

from bgrerun.batch.jobs import Job, Outcome

__all__ = ["init_worker", "local_process_job", "run_job"]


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
