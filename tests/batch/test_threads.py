"""Batch workers run one native (BLAS) thread each: two workers on two cores must not
start four busy BLAS threads."""

from __future__ import annotations

import os

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from bgrerun.batch.engines import LocalEngine
from bgrerun.core.numerics import one_native_thread
from tests.batch.helpers import blas_threads


def _parent_blas_threads() -> list[int]:
    assert np.__name__  # numpy (and its BLAS) loaded in this process
    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]


needs_threads = pytest.mark.skipif(
    not any(n > 1 for n in _parent_blas_threads()),
    reason="BLAS runs one thread here anyway (one CPU, or limited by the environment)")


@needs_threads
def test_pool_workers_run_one_blas_thread() -> None:
    engine = LocalEngine(2)
    executor = engine._executor(1)
    try:
        counts = executor.submit(blas_threads).result(timeout=60)
    finally:
        executor.shutdown()
    assert counts
    assert counts == [1] * len(counts)
    # the batch process itself keeps its pool
    assert any(n > 1 for n in _parent_blas_threads())


@needs_threads
def test_one_native_thread_limits_the_process() -> None:
    pid = os.fork()
    if pid == 0:  # child: limit, then report by exit status
        try:
            one_native_thread()
            os._exit(0 if set(blas_threads()) == {1} else 1)
        except BaseException:
            os._exit(2)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
