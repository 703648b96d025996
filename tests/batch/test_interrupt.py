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


def _as_a_terminal_job() -> None:
    """Ctrl-C as a terminal's foreground job has it: a test run started in the background
    by a non-interactive shell (``.ci/run &``) inherits SIGINT ignored, and so would the
    batch, which then rightly ignores it too."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(inputs: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "bgrerun.cli.main", "batch", str(inputs), "--out", str(out),
         "--jobs", "1", *extra],
        env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own process group, as a shell job has
        preexec_fn=_as_a_terminal_job,  # noqa: PLW1509 - no threads of ours in the tests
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


def _gone(pids: set[int], timeout: float = 15.0) -> set[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = {p for p in pids if alive(p)}
        if not left:
            return set()
        time.sleep(0.1)
    return {p for p in pids if alive(p)}


def test_sigkill_then_rerun_continues(many: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start(many, out)
    _wait_for_rows(proc, out, 3)
    workers = descendants(proc.pid)
    proc.kill()
    proc.communicate()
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
    out = tmp_path / "out"
    proc = _start(many, out)
    _wait_for_rows(proc, out, 2)
    workers = descendants(proc.pid)
    if how.startswith("SIGTERM"):
        sig = signal.SIGTERM
        proc.send_signal(sig)
    else:  # a terminal sends SIGINT to the whole foreground process group
        sig = signal.SIGINT
        os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=30)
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
