"""Run a command on an input in a subprocess, as a user would, and record what it costs:
exit status, stderr lines, stdout bytes, wall time and peak resident memory (the command's
own ``ru_maxrss``, through a small launcher, and ``/proc`` polled every 10 ms), with a
watchdog that kills it past a time or memory limit. Also digests an input (file or bag
directory) to check that it is left unchanged.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

COMMANDS = ("inspect", "analyze", "annotate", "importer")


@dataclass(frozen=True)
class Outcome:
    """What one run did."""

    code: int
    stderr: list[str]
    stdout_bytes: int
    seconds: float
    peak_mb: float
    killed: str = ""  # why the watchdog killed it, if it did
    stdout_head: str = ""  # the first 64 KiB of stdout, as text

    def line(self) -> str:
        return self.stderr[-1] if self.stderr else ""


def argv(command: str, path: Path, out: Path) -> list[str]:
    """The command line of ``command`` on ``path``, writing under ``out`` (a directory)."""
    py = sys.executable
    if command == "importer":
        return [py, "-m", "bgrerun.cli.importer", os.fsdecode(path)]
    base = [py, "-m", "bgrerun.cli.main", command, os.fsdecode(path)]
    if command == "inspect":
        return [*base, "--json", os.fsdecode(out / "inspect.json")]
    if command == "analyze":
        return [*base, "--json", os.fsdecode(out / "analysis.json")]
    if command == "annotate":
        return [*base, os.fsdecode(out / "annotated.mcap")]
    raise ValueError(command)


_LAUNCHER = """
import os, sys
pid = os.fork()
if pid == 0:
    try:
        os.execvp(sys.argv[2], sys.argv[2:])
    finally:
        os._exit(127)
_, status, usage = os.wait4(pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(f"{usage.ru_maxrss} {status}")
sys.exit(0)
"""
"""Runs the command as its own child and reports that child's ``ru_maxrss`` and raw wait
status. A child's ``ru_maxrss`` starts at its parent's size at fork (kept across
``exec``), so the command is forked from this small interpreter, never from the (large)
test process; polling ``/proc`` alone misses a peak in the last milliseconds before exit."""


def _mem_mb(pid: int) -> tuple[float, float]:
    """``(resident, peak resident)`` in MB from ``/proc``; zeros once the process is gone.

    Polled for the watchdog (and as a floor of the peak: the launcher's report is lost
    when the watchdog kills it).
    """
    rss = hwm = 0.0
    try:
        with open(f"/proc/{pid}/status", "rb") as f:
            for line in f:
                if line.startswith(b"VmRSS:"):
                    rss = int(line.split()[1]) / 1024.0
                elif line.startswith(b"VmHWM:"):
                    hwm = int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return rss, hwm


def run(cmd: Sequence[str], *, timeout: float = 30.0, max_mb: float = 1500.0) -> Outcome:
    """Run ``cmd``; kill it after ``timeout`` seconds or above ``max_mb`` MB resident."""
    env = dict(os.environ, RERUN_ANALYTICS="0", PYTHONUNBUFFERED="1")
    fd, report_name = tempfile.mkstemp(prefix="bgrerun-probe-")
    os.close(fd)
    report = Path(report_name)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-I", "-S", "-c", _LAUNCHER, report_name, *cmd],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, start_new_session=True)
    killed: list[str] = []
    peak = [0.0]
    done = threading.Event()

    def watch() -> None:
        while not done.wait(0.01):
            rss, hwm = _mem_mb(proc.pid)
            peak[0] = max(peak[0], rss, hwm)
            if time.perf_counter() - t0 > timeout:
                killed.append(f"over {timeout:g} s")
            elif rss > max_mb:
                killed.append(f"over {max_mb:g} MB")
            if killed:
                os.killpg(proc.pid, signal.SIGKILL)
                return

    out_n = [0]
    head: list[bytes] = []
    err: list[bytes] = []

    def drain_out() -> None:
        assert proc.stdout is not None
        while chunk := proc.stdout.read(1 << 16):
            if out_n[0] < 1 << 16:
                head.append(chunk)
            out_n[0] += len(chunk)

    def drain_err() -> None:
        assert proc.stderr is not None
        err.append(proc.stderr.read())

    threads = [threading.Thread(target=f, daemon=True) for f in (watch, drain_out, drain_err)]
    for t in threads:
        t.start()
    _pid, status, _usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    done.set()
    for t in threads:
        t.join()
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    text_report = report.read_text() if report.exists() else ""
    report.unlink(missing_ok=True)
    if text_report:  # the command's own peak and exit status, from its launcher
        maxrss, child_status = (int(x) for x in text_report.split())
        peak[0] = max(peak[0], maxrss / 1024.0)
        proc.returncode = os.waitstatus_to_exitcode(child_status)
    text = b"".join(err).decode("utf-8", "backslashreplace")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return Outcome(code=proc.returncode, stderr=lines, stdout_bytes=out_n[0], seconds=seconds,
                   peak_mb=peak[0], killed=killed[0] if killed else "",
                   stdout_head=b"".join(head)[: 1 << 16].decode("utf-8", "replace"))


def digest(path: Path) -> str:
    """A digest of a file's bytes or of every file in a directory (names included); the
    kind of a special file (its bytes are not read)."""
    if path.is_symlink() and not path.exists():
        return f"link:{os.readlink(path)}"
    st = os.stat(path) if path.exists() else None
    if st is None:
        return "missing"
    if path.is_dir():
        h = hashlib.sha256()
        for p in sorted(path.rglob("*")):
            if p.is_file():
                h.update(os.fsencode(p.relative_to(path)) + b"\0" + digest(p).encode())
        return h.hexdigest()
    if not path.is_file():
        return f"special:{st.st_mode:o}"
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(1 << 22):
            h.update(chunk)
    return h.hexdigest()
