"""Where the recordings of a batch are processed: a local process pool, or Ray.

Both engines run :func:`bgrerun.batch.worker.process_job` (through
:func:`bgrerun.batch.jobs.run_job`) once per recording and hand each
:class:`~bgrerun.batch.jobs.Outcome` to ``on_result`` in the calling thread, as it comes;
``tick`` is called at least twice a second (for the progress line). On ``KeyboardInterrupt``
(Ctrl-C, or SIGTERM turned into it by the batch) they stop their workers and re-raise;
whatever a stopped worker was writing stays a hidden temporary file that the next batch on
the same directory removes.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from bgrerun import __version__
from bgrerun.batch.index import IndexRow
from bgrerun.batch.jobs import Job, Outcome, describe, init_worker, local_process_job, run_job
from bgrerun.errors import BatchError

OnResult = Callable[[Outcome], None]
Tick = Callable[[], None]

RAY_MISSING = "--engine ray needs Ray: pip install 'bgrerun[ray]'"

_PRELOAD = ["bgrerun.batch.jobs", "bgrerun.batch.worker", "bgrerun.core.scorer", "readers"]
"""Modules the fork server imports once, so that workers start without importing them."""

_TICK_S = 0.5


class Engine(Protocol):
    """Runs jobs, reports outcomes (see the module docstring)."""

    name: str
    workers: int

    def prepare(self) -> None:
        """Start what takes long to start, while the batch lists its recordings."""

    def run(self, jobs: Sequence[Job], on_result: OnResult, tick: Tick) -> None:
        """Process every job; call ``on_result`` for each outcome."""


def failed(job: Job, message: str, error_type: str) -> Outcome:
    """The outcome of a job whose worker gave no row."""
    return Outcome(IndexRow(path=job.path, name=job.name, container=job.container,
                            options_sha256=job.options_sha256, bgrerun_version=__version__,
                            stat_key=job.stat_key, error=message, error_type=error_type))


def _died(job: Job) -> Outcome:
    return failed(job, "the worker process analysing it died (a crash or out of memory)",
                  "WorkerDied")


# --------------------------------------------------------------------------------------
# Local process pool.


class LocalEngine:
    """A pool of ``workers`` processes (fork server where available, else spawn).

    A worker that dies (segfault, out-of-memory kill) breaks the pool: every job that was
    in flight is then run again alone in a fresh worker, and the one that kills that too
    gets a ``WorkerDied`` row; the batch goes on with a new pool.
    """

    name = "local"

    def __init__(self, workers: int, *, func: Callable[[Job], Outcome] | None = None) -> None:
        if workers < 1:
            msg = f"--jobs must be at least 1, not {workers}"
            raise BatchError(msg)
        self.workers = workers
        self._func = func or local_process_job

    def _context(self) -> Any:
        if "forkserver" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(_PRELOAD)
            return ctx
        return multiprocessing.get_context("spawn")

    def prepare(self) -> None:
        """Start the fork server (it imports the scorer once for all workers)."""
        if self._context().get_start_method() == "forkserver":
            from multiprocessing import forkserver

            forkserver.ensure_running()

    def _executor(self, workers: int) -> ProcessPoolExecutor:
        ctx = self._context()
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                   initializer=init_worker, initargs=(os.getpid(),))

    def run(self, jobs: Sequence[Job], on_result: OnResult, tick: Tick) -> None:
        """Process ``jobs`` with at most ``workers`` at a time."""
        if not jobs:
            return
        width = min(self.workers, len(jobs))
        pending = deque(jobs)
        inflight: dict[Future[Outcome], Job] = {}
        executor = self._executor(width)
        try:
            while pending or inflight:
                while pending and len(inflight) < 2 * width:
                    job = pending.popleft()
                    inflight[executor.submit(self._func, job)] = job
                done, _ = wait(inflight, timeout=_TICK_S, return_when=FIRST_COMPLETED)
                suspects: list[Job] = []
                for fut in done:
                    job = inflight.pop(fut)
                    try:
                        outcome = fut.result()
                    except BrokenProcessPool:
                        suspects.append(job)
                        continue
                    except Exception as err:  # e.g. an unpicklable result
                        outcome = failed(job, *describe(err))
                    on_result(outcome)
                tick()
                if suspects:
                    suspects.extend(inflight.values())
                    inflight.clear()
                    executor.shutdown(wait=True, cancel_futures=True)
                    for job in suspects:
                        on_result(self._alone(job, tick))
                    executor = self._executor(width)
        except BaseException:
            _terminate(executor)
            raise
        executor.shutdown(wait=True)

    def _alone(self, job: Job, tick: Tick) -> Outcome:
        executor = self._executor(1)
        try:
            fut = executor.submit(self._func, job)
            while True:
                try:
                    return fut.result(timeout=_TICK_S)
                except TimeoutError:
                    tick()
                except BrokenProcessPool:
                    return _died(job)
                except Exception as err:
                    return failed(job, *describe(err))
        except BaseException:
            _terminate(executor)
            raise
        finally:
            executor.shutdown(wait=True)


def _terminate(executor: ProcessPoolExecutor) -> None:
    """Stop the workers now: SIGTERM (a worker abandons its job, removing its temporary
    files), SIGKILL after 5 s."""
    # The pool has no public way to stop busy workers; its process table is the way in.
    procs: list[Any] = list((getattr(executor, "_processes", None) or {}).values())
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    executor.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)


# --------------------------------------------------------------------------------------
# Ray.


def import_ray() -> Any:
    """The ``ray`` module; :class:`BatchError` with the install hint when missing."""
    try:
        import ray
    except ImportError as err:
        raise BatchError(RAY_MISSING) from err
    return ray


class RayEngine:
    """One Ray task per recording (``num_cpus=1`` each), on the cluster at ``address`` or,
    without one, on a local Ray instance of ``workers`` CPUs started for the batch and shut
    down after it.

    On a cluster the recordings and the batch directory must be on a file system every
    node sees at the same path; bgrerun (with its dependencies) must be importable on
    every node. The driver alone writes the index.
    """

    name = "ray"

    def __init__(self, workers: int, *, address: str | None = None) -> None:
        if workers < 1:
            msg = f"--jobs must be at least 1, not {workers}"
            raise BatchError(msg)
        self.workers = workers
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        import_ray()

    def prepare(self) -> None:
        """Nothing: Ray starts (or connects) when there is work."""

    def run(self, jobs: Sequence[Job], on_result: OnResult, tick: Tick) -> None:
        """Submit every job as a task; collect outcomes as they finish."""
        if not jobs:
            return
        ray = import_ray()
        started = False
        if not ray.is_initialized():
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                       "logging_level": logging.ERROR}
            if self.address:
                ray.init(address=self.address, **options)
            else:
                ray.init(num_cpus=self.workers, **options)
            started = True
        refs: dict[Any, Job] = {}
        try:
            task = ray.remote(num_cpus=1, max_retries=1)(run_job)
            refs = {task.remote(job): job for job in jobs}
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=_TICK_S)
                for ref in ready:
                    job = refs.pop(ref)
                    try:
                        outcome = ray.get(ref)
                    except ray.exceptions.WorkerCrashedError:
                        outcome = _died(job)
                    except Exception as err:  # one task never stops the batch
                        outcome = failed(job, *describe(err))
                    on_result(outcome)
                tick()
        except BaseException:
            for ref in refs:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            raise
        finally:
            if started:
                ray.shutdown()
