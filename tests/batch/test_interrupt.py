"""Interrupting a batch (SIGKILL, SIGTERM) loses only the recordings in flight: the rerun
finds a complete index of what finished, leaves those alone and removes what the killed
workers left half-written."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from bgrerun.batch.index import read_index
from bgrerun.batch.run import run_batch
from tests.batch.helpers import ROOT, Fleet, alive, descendants, temporaries

#: Enough that a batch cannot finish the rest between the test seeing its first rows and the
#: signal (it once did with 16 on a loaded machine).
COPIES = 40


@pytest.fixture
def many(fleet: Fleet, tmp_path: Path) -> Path:
    """``COPIES`` recordings (copies of the fleet's files, each its own path)."""
    d = tmp_path / "many"
    files = [p for p in fleet.paths if os.path.isfile(p)]
    for i in range(COPIES):
        src = Path(files[i % len(files)])
        sub = d / f"part{i % 3}"
        sub.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, sub / f"rec{i:02d}{src.suffix}")
    return d


def _start(inputs: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "bgrerun.cli.main", "batch", str(inputs), "--out", str(out),
         "--jobs", "1", *extra],
        env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own process group, as a shell job has
    )


def _rows(out: Path) -> int:
    try:
        return int(pq.read_metadata(out / "index.parquet").num_rows)
    except (OSError, ValueError):
        return 0


def _wait_for_rows(proc: subprocess.Popen[str], out: Path, n: int) -> None:
    deadline = time.monotonic() + 60
    while _rows(out) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the batch made no progress"
        time.sleep(0.02)


def _interrupted(inputs: Path, tmp_path: Path, rows: int,
                 send: Callable[[subprocess.Popen[str]], None]
                 ) -> tuple[subprocess.Popen[str], Path, set[int], str]:
    """A batch over ``inputs`` that ``send`` interrupts once its index holds ``rows`` rows:
    the process (ended), its output folder, the worker processes seen before the signal
    and its stderr. On a loaded machine the test itself may only see the rows once the
    batch has done everything, and the signal then comes after the end: that run does not
    test an interruption, and the scene is played again (at most three times)."""
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        proc = _start(inputs, out)
        _wait_for_rows(proc, out, rows)
        workers = descendants(proc.pid)
        send(proc)
        _, err = proc.communicate(timeout=30)
        if not (proc.returncode == 0 and _rows(out) == COPIES):
            break
    return proc, out, workers, err


def _gone(pids: set[int], timeout: float = 15.0) -> set[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = {p for p in pids if alive(p)}
        if not left:
            return set()
        time.sleep(0.1)
    return {p for p in pids if alive(p)}


def test_sigkill_then_rerun_continues(many: Path, tmp_path: Path) -> None:
    proc, out, workers, _ = _interrupted(many, tmp_path, 3, lambda p: p.kill())
    assert proc.returncode == -signal.SIGKILL
    assert workers, "no worker processes seen"
    # The workers notice that the batch is gone and end themselves.
    assert not _gone(workers), "workers outlived the killed batch"

    finished = read_index(out / "index.parquet")
    assert 3 <= len(finished) < COPIES
    assert all(r.error is None for r in finished.values())
    stamps = {p: (out / str(r.analysis_json)).stat().st_mtime_ns
              for p, r in finished.items()}
    # What a worker killed mid-write would leave behind.
    (out / "recordings" / ".rec99.analysis.json.dead.tmp").write_text("{")

    again = run_batch([many], out=out, jobs=2)
    assert again.skipped == len(finished)
    assert again.analysed == COPIES - len(finished)
    rows = read_index(out / "index.parquet")
    assert len(rows) == COPIES
    assert all(r.error is None for r in rows.values())
    assert all((out / str(r.analysis_json)).is_file() for r in rows.values())
    assert {p: (out / str(finished[p].analysis_json)).stat().st_mtime_ns
            for p in finished} == stamps
    assert not temporaries(out)


@pytest.mark.parametrize("how", ["SIGTERM to the batch", "Ctrl-C on the terminal"])
def test_sigterm_and_ctrl_c_stop_cleanly(how: str, many: Path, tmp_path: Path) -> None:
    if how.startswith("SIGTERM"):
        sig = signal.SIGTERM

        def send(proc: subprocess.Popen[str]) -> None:
            proc.send_signal(sig)
    else:  # a terminal sends SIGINT to the whole foreground process group
        sig = signal.SIGINT

        def send(proc: subprocess.Popen[str]) -> None:
            os.killpg(proc.pid, sig)
    proc, out, workers, err = _interrupted(many, tmp_path, 2, send)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    assert "bgrerun: error: interrupted:" in err
    assert "run the same command again" in err
    assert not _gone(workers)
    assert not temporaries(out)
    done = read_index(out / "index.parquet")
    assert 2 <= len(done) < COPIES
    text = (out / "summary.md").read_text()
    assert "**interrupted**" in text
    assert run_batch([many], out=out, jobs=2).analysed == COPIES - len(done)
