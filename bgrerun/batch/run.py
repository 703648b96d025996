"""Analyse a fleet of recordings: :func:`run_batch` (what ``bgrerun batch`` calls).

Layout of the batch directory ``DIR``::

    DIR/index.parquet                        one row per recording (bgrerun.batch.index)
    DIR/summary.md                           verdicts, undecided, low confidence, failures
    DIR/recordings/<name>.analysis.json      bgrerun.analysis/1 of each recording
    DIR/recordings/<name>.rrd                with rrd=True
    DIR/recordings/<name>.annotated.mcap     with annotate=True, MCAP input (a full copy)
    DIR/recordings/<name>.sidecar.mcap       with annotate=True, bag input

``<name>`` is the recording's file (or bag directory) name without suffix plus 10 hex digits
of the SHA-256 of its absolute path: stable across runs, distinct for two ``x.mcap`` in
different directories.

Resuming. A recording is identified by its path. It is skipped when the index has a row for
that path with the same content hash (SHA-256 of the file, or of a ROS 2 bag directory's
manifest), the same options hash (reader and scorer options; a mapping file by its content)
and the same bgrerun version, and either all requested outputs are present or the row holds
a final error (the recording's own :class:`readers.ReaderError` or
:class:`~bgrerun.errors.ScoringError`; other errors are retried). When the file's size and
mtime are those of the row, the content hash is trusted without reading the file again, so
a batch that has nothing to do takes about as long as listing the files. The index is
rewritten (temporary file, fsync, rename) after every finished recording (in small batches
once it is so large that writing takes long); every output is
written to a temporary file and renamed. A recording analysed again keeps the report or
annotation of an identical earlier analysis; outputs of an earlier, different analysis of
the same path are removed (the row tells what is there). An interruption of any kind
(Ctrl-C, SIGTERM, SIGKILL) loses only the recordings in flight (SIGKILL on an index of many
thousand rows: also those finished in the last second or two), and the next run removes
the temporary files they left. Two batches on one directory at a time are refused (a lock file).
"""

from __future__ import annotations

import contextlib
import glob
import importlib.util
import os
import shutil
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO, TYPE_CHECKING

from bgrerun.batch.index import INDEX_FILE, IndexRow, atomic_write, read_index, write_index
from bgrerun.batch.jobs import (
    RECORDINGS_DIR,
    Job,
    Outcome,
    container_of,
    output_name,
    reusable,
    stat_key,
    tree_size,
)
from bgrerun.errors import BatchError
from bgrerun.options import AnalysisOptions
from bgrerun.outputs import OutputError, check_not_input

if TYPE_CHECKING:
    from bgrerun.batch.engines import Engine

__all__ = [
    "LOW_CONFIDENCE",
    "BatchInterrupted",
    "BatchResult",
    "find_recordings",
    "run_batch",
    "summary_markdown",
]

SUMMARY_FILE = "summary.md"
LOCK_FILE = ".bgrerun-batch.lock"
LOW_CONFIDENCE = 0.7
"""Decided verdicts below this confidence are listed in the summary."""

RECORDING_SUFFIXES = frozenset({".mcap", ".bag"})
"""File suffixes a directory search takes (plus ROS 2 bag directories)."""

_GLOB_CHARS = frozenset("*?[")


@dataclass(frozen=True)
class BatchResult:
    """What a batch did.

    Attributes
    ----------
    rows:
        The index rows of this batch's recordings, in input order (also the skipped ones;
        after an interruption, only those done).
    total:
        Recordings found in the inputs.
    analysed, skipped, failed:
        Recordings analysed now, skipped (already in the index), with an error (now or
        before).
    """

    out: Path
    index: Path
    summary: Path
    rows: tuple[IndexRow, ...]
    total: int
    analysed: int
    skipped: int
    failed: int
    engine: str
    workers: int
    seconds: float
    interrupted: bool
    summary_text: str


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped the batch; the index and summary hold what finished.

    ``result`` is the partial :class:`BatchResult`, ``signum`` the signal."""

    def __init__(self, result: BatchResult, signum: int) -> None:
        super().__init__(f"interrupted after {result.analysed} recordings")
        self.result = result
        self.signum = signum


# --------------------------------------------------------------------------------------
# Finding recordings.


def _is_bag_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _bag_ancestor(path: Path) -> Path | None:
    """The innermost ROS 2 bag directory holding ``path``, if any."""
    for parent in Path(os.path.abspath(path)).parents:
        if _is_bag_dir(parent):
            return parent
    return None


def _inside(path: Path, root: Path | None) -> bool:
    """Whether ``path`` is ``root`` (a real path) or lies inside it."""
    if root is None:
        return False
    real, top = os.path.realpath(path), str(root)
    return real == top or real.startswith(top.rstrip(os.sep) + os.sep)


def _walk(root: Path, exclude: Path | None) -> Iterator[Path]:
    """Recordings under ``root``: ``.mcap``/``.bag`` files and ROS 2 bag directories (not
    descended into), sorted; hidden entries and ``exclude`` are skipped."""
    for top, dirs, files in os.walk(root):
        here = Path(top)
        if _inside(here, exclude):
            dirs[:] = []
            continue
        if _is_bag_dir(here):
            dirs[:] = []
            yield here
            continue
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(files):
            if not name.startswith(".") and Path(name).suffix.lower() in RECORDING_SUFFIXES:
                yield here / name


def find_recordings(inputs: Sequence[str | os.PathLike[str]], *,
                    exclude: str | os.PathLike[str] | None = None) -> list[str]:
    """Expand ``inputs`` into recordings (absolute paths, input order, no duplicates).

    - a file: taken as it is (any suffix: the readers decide);
    - a ROS 2 bag directory (holding ``metadata.yaml``): one recording;
    - another directory: searched recursively for ``.mcap`` and ``.bag`` files and ROS 2
      bag directories (whose own files are not listed again); hidden entries are skipped;
    - a pattern with ``*``, ``?`` or ``[`` that names no existing path: expanded (``**``
      recursive), each match as above, except that a matching file is taken only if it is
      ``.mcap``, ``.bag`` or ``.db3``, and a match anywhere inside a ROS 2 bag directory
      stands for the directory.

    Anything inside ``exclude`` (the batch directory) is left out. Raises
    :class:`BatchError` for a path that does not exist and is no pattern.
    """
    ex = Path(os.path.realpath(exclude)) if exclude is not None else None
    found: list[str] = []
    seen: set[str] = set()

    def add(p: Path) -> None:
        if _inside(p, ex):
            return
        real = os.path.realpath(p)
        if real not in seen:
            seen.add(real)
            found.append(os.path.abspath(p))

    def expand_dir(p: Path) -> None:
        for q in [p] if _is_bag_dir(p) else _walk(p, ex):
            add(q)

    for item in inputs:
        text = os.fspath(item)
        p = Path(text)
        if os.path.lexists(p):
            if p.is_dir():
                expand_dir(p)
            else:
                add(p)
            continue
        if not _GLOB_CHARS & set(text):
            msg = f"{text}: no such file or directory"
            raise BatchError(msg)
        for match in sorted(glob.glob(text, recursive=True)):
            m = Path(match)
            if (bag := _bag_ancestor(m)) is not None:
                add(bag)
            elif m.is_dir():
                expand_dir(m)
            elif m.suffix.lower() in {*RECORDING_SUFFIXES, ".db3"}:
                add(m)
    return found


# --------------------------------------------------------------------------------------
# Progress.


def _clock(seconds: float) -> str:
    s = max(0, round(seconds))
    if s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


class BatchProgress:
    """Count, rate and ETA on ``stream``: one live line on a terminal (redrawn at most
    five times a second), else a plain line every ``interval`` seconds and at the end."""

    def __init__(self, total: int, *, stream: IO[str] | None, interval: float = 5.0) -> None:
        self.total = total
        self.done = 0
        self.failed = 0
        self._stream = stream
        self._tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self._interval = 0.2 if self._tty else interval
        self._start = time.monotonic()
        self._last = self._start
        self._shown = False

    def line(self) -> str:
        """The current progress text."""
        elapsed = time.monotonic() - self._start
        rate = self.done / elapsed if self.done and elapsed > 0 else 0.0
        eta = f"ETA {_clock((self.total - self.done) / rate)}" if rate else "ETA -"
        failed = f", {self.failed} failed" if self.failed else ""
        return (f"batch: {self.done}/{self.total} done{failed}  {rate:.2f} rec/s  {eta}  "
                f"elapsed {_clock(elapsed)}")

    def result(self, outcome: Outcome) -> None:
        """Count one finished recording."""
        self.done += 1
        if outcome.row.error is not None:
            self.failed += 1
        self.tick()

    def tick(self) -> None:
        """Show the line if it is due."""
        now = time.monotonic()
        if self._stream is None or now - self._last < self._interval:
            return
        self._last = now
        self._show()

    def _show(self) -> None:
        assert self._stream is not None
        if self._tty:
            self._stream.write(f"\r{self.line()}\x1b[K")
            self._shown = True
        else:
            self._stream.write(self.line() + "\n")
        self._stream.flush()

    def close(self) -> None:
        """Clear the live line, or print the last plain one."""
        if self._stream is None:
            return
        if self._tty:
            if self._shown:
                self._stream.write("\r\x1b[K")
                self._stream.flush()
        elif self.total:
            self._show()


# --------------------------------------------------------------------------------------
# Summary.


def _display_names(rows: Sequence[IndexRow]) -> dict[str, str]:
    if not rows:
        return {}
    parents = [os.path.dirname(r.path) for r in rows]
    try:
        base = os.path.commonpath(parents)
    except ValueError:  # different drives
        return {r.path: r.path for r in rows}
    return {r.path: os.path.relpath(r.path, base) for r in rows}


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|")


def summary_markdown(
    rows: Sequence[IndexRow], *, out: Path, total: int, analysed: int, skipped: int,
    interrupted: bool = False, limit: int | None = None, seconds: float | None = None,
) -> str:
    """The batch summary (Markdown): counts, verdicts, undecided and low-confidence
    recordings, failures. ``limit`` caps each list (the file has them all)."""
    names = _display_names(rows)
    ok = [r for r in rows if r.decided is not None]
    failures = [r for r in rows if r.error is not None]
    undecided = [r for r in ok if not r.decided]
    low = [r for r in ok if r.decided and (r.confidence or 0.0) < LOW_CONFIDENCE]
    lines = [f"# bgrerun batch: {total} recording{'s' if total != 1 else ''}", ""]
    took = f" in {seconds:.1f} s" if seconds is not None else ""
    lines.append(f"- analysed now: {analysed}{took}; skipped (already in the index): "
                 f"{skipped}; failed: {len(failures)}")
    if interrupted:
        missing = total - analysed - skipped
        lines.append(f"- **interrupted**: {missing} not done yet; run the same command again "
                     "to continue")
    lines.append(f"- index: `{out / INDEX_FILE}`")
    lines.append("")

    def section(title: str, header: Sequence[str], body: list[list[object]]) -> None:
        if not body:
            return
        lines.extend([f"## {title} ({len(body)})", ""])
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "|".join("---" for _ in header) + "|")
        shown = body if limit is None else body[:limit]
        lines.extend("| " + " | ".join(_cell(c) for c in row) + " |" for row in shown)
        if len(shown) < len(body):
            lines.append(f"| ... and {len(body) - len(shown)} more (see "
                         f"{out / SUMMARY_FILE}) |" + " |" * (len(header) - 1))
        lines.append("")

    verdicts = Counter(r.background if r.decided else "(undecided)" for r in ok)
    section("Verdicts", ["background", "recordings"],
            [[k, v] for k, v in sorted(verdicts.items(), key=lambda kv: (-kv[1], kv[0]))])
    section("Undecided", ["recording", "best guess", "confidence"],
            [[names[r.path], r.pick or "-", f"{r.confidence or 0.0:.2f}"] for r in undecided])
    section(f"Low confidence (< {LOW_CONFIDENCE})", ["recording", "background", "confidence"],
            [[names[r.path], r.background, f"{r.confidence or 0.0:.2f}"] for r in low])
    section("Failures", ["recording", "error"],
            [[names[r.path], r.error] for r in failures])
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------------------
# The batch.


def default_jobs() -> int:
    """CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold ``DIR/.bgrerun-batch.lock`` (an advisory lock; released by the OS even on
    SIGKILL)."""
    try:
        handle = (out / LOCK_FILE).open("a+")
    except OSError as err:
        msg = f"--out {out}: cannot write there ({err.strerror or err})"
        raise BatchError(msg) from err
    with handle:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows: no lock
            yield
            return
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            msg = f"--out {out}: another bgrerun batch is writing there; wait for it to end"
            raise BatchError(msg) from err
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def _remove_temporaries(out: Path) -> int:
    """Remove the hidden ``.*.tmp`` files and directories an interrupted batch left."""
    removed = 0
    for d in (out, out / RECORDINGS_DIR):
        if not d.is_dir():
            continue
        for entry in d.iterdir():
            if entry.name.startswith(".") and entry.name.endswith(".tmp"):
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry, ignore_errors=True)
                else:
                    entry.unlink(missing_ok=True)
                removed += 1
    return removed


@contextlib.contextmanager
def _sigterm_as_interrupt(seen: list[int]) -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        seen.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


_ALWAYS_WRITE = 1000


class _IndexWriter:
    """Rewrites the index after every finished recording while it has at most
    :data:`_ALWAYS_WRITE` rows (tens of milliseconds a write); a larger one in small
    batches, ``10 x`` the last write's duration apart (at most 2 s), so that writing takes
    at most about a tenth of the batch process' time."""

    def __init__(self, path: Path, rows: dict[str, IndexRow]) -> None:
        self._path = path
        self._rows = rows
        self._dirty = not path.exists()
        self._last_end = 0.0
        self._last_took = 0.0

    def changed(self, *, new: bool = True) -> None:
        """Note a changed row (``new``) and write if due."""
        self._dirty = self._dirty or new
        if self._dirty and (len(self._rows) <= _ALWAYS_WRITE or time.monotonic()
                            - self._last_end >= min(2.0, 10.0 * self._last_took)):
            self.flush()

    def flush(self) -> None:
        """Write now if anything changed."""
        if not self._dirty:
            return
        t0 = time.monotonic()
        try:
            write_index(self._path, self._rows.values())
        except OSError as err:
            msg = f"{self._path}: cannot write the index ({err.strerror or err})"
            raise BatchError(msg) from err
        self._last_end = time.monotonic()
        self._last_took = self._last_end - t0
        self._dirty = False


def _size_or_zero(job: Job) -> int:
    try:
        return tree_size(job.path)
    except OSError:
        return 0  # the worker reports the error


def _make_engine(engine: str | Engine, jobs: int, ray_address: str | None) -> Engine:
    from bgrerun.batch.engines import LocalEngine, RayEngine

    if not isinstance(engine, str):
        return engine
    if engine == "local":
        if ray_address:
            msg = "--ray-address needs --engine ray"
            raise BatchError(msg)
        return LocalEngine(jobs)
    if engine == "ray":
        return RayEngine(jobs, address=ray_address)
    msg = f"--engine must be 'local' or 'ray', not {engine!r}"
    raise BatchError(msg)


def run_batch(
    inputs: Sequence[str | os.PathLike[str]],
    *,
    out: str | os.PathLike[str],
    jobs: int | None = None,
    engine: str | Engine = "local",
    ray_address: str | None = None,
    rrd: bool = False,
    annotate: bool = False,
    force: bool = False,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
    progress: IO[str] | None = None,
    progress_interval: float = 5.0,
) -> BatchResult:
    """Analyse every recording of ``inputs`` into the batch directory ``out``.

    Parameters
    ----------
    inputs:
        Files, directories and glob patterns (see :func:`find_recordings`).
    out:
        The batch directory (created if needed); see the module docstring for its layout
        and for what a rerun skips.
    jobs:
        Workers (default: the CPUs of this machine); for Ray without ``ray_address``, the
        CPUs of the local Ray instance.
    engine:
        ``"local"`` (a process pool) or ``"ray"`` (one task per recording).
    ray_address:
        Address of an existing Ray cluster (``auto``, ``ray://host:10001``, ...).
    rrd, annotate:
        Also write the Rerun report / the annotated MCAP (sidecar MCAP for bags).
    force:
        Analyse every recording again, whatever the index holds.
    options:
        Reader and scorer options (:class:`bgrerun.options.AnalysisOptions`).
    progress:
        Stream for the progress display (``None``: none).
    progress_interval:
        Seconds between plain progress lines when ``progress`` is not a terminal.

    Returns
    -------
    BatchResult
        Also when recordings failed: their errors are in their rows.

    Raises
    ------
    BatchError
        No recordings found, ``out`` unusable or busy, bad options, Ray missing.
    BatchInterrupted
        Ctrl-C or SIGTERM; what finished is in the index.
    """
    t0 = time.monotonic()
    workers = jobs if jobs is not None else default_jobs()
    runner = _make_engine(engine, workers, ray_address)
    if rrd and importlib.util.find_spec("bgrerun.report") is None:
        msg = "--rrd needs the Rerun report module (bgrerun.report), missing from this install"
        raise BatchError(msg)
    try:
        options_sha = options.digest()
    except OSError as err:
        msg = f"--mapping {options.mapping}: cannot read ({err.strerror or err})"
        raise BatchError(msg) from err
    out_dir = Path(os.path.abspath(out))
    if out_dir.exists() and not out_dir.is_dir():
        msg = f"--out {out_dir}: exists and is not a directory"
        raise BatchError(msg)
    runner.prepare()
    paths = find_recordings(inputs, exclude=out_dir)
    if not paths:
        shown = " ".join(os.fspath(i) for i in inputs)
        msg = (f"no recordings found in {shown} (looked for .mcap and .bag files and "
               "ROS 2 bag directories)")
        raise BatchError(msg)
    try:  # never write into an input (a ROS 2 bag directory) or over one
        check_not_input(paths, out_dir)
    except OutputError as err:
        msg = f"--out {out_dir}: {err.problem}"
        raise BatchError(msg) from None
    try:
        (out_dir / RECORDINGS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"--out {out_dir}: cannot write there ({err.strerror or err})"
        raise BatchError(msg) from err

    with _locked(out_dir):
        removed = _remove_temporaries(out_dir)
        index_path = out_dir / INDEX_FILE
        rows = read_index(index_path)
        todo: list[Job] = []
        skipped = 0
        current: set[str] = set()
        for path in paths:
            key = stat_key(path)
            prev = rows.get(path)
            job = Job(path=path, name=output_name(path), container=container_of(path),
                      out_dir=str(out_dir), options=options, options_sha256=options_sha,
                      rrd=rrd, annotate=annotate, stat_key=key, previous=prev,
                      force=force)
            if (not force and prev is not None and key is not None and prev.stat_key == key
                    and reusable(prev, job)):
                skipped += 1
                current.add(path)
            else:
                todo.append(job)
        if progress is not None:
            extra = f"; removed {removed} unfinished file(s) of an earlier run" if removed else ""
            progress.write(f"batch: {len(paths)} recordings, {skipped} already in the index, "
                           f"{len(todo)} to analyse ({runner.name}, {runner.workers} "
                           f"worker{'s' if runner.workers != 1 else ''}){extra}\n")
            progress.flush()

        # Largest first: the last recordings to finish are then short ones, and no worker
        # sits idle while another finishes a long one.
        todo.sort(key=_size_or_zero, reverse=True)
        meter = BatchProgress(len(todo), stream=progress, interval=progress_interval)
        writer = _IndexWriter(index_path, rows)
        # Written now (and its Parquet writer loaded) while the workers start, not while
        # they work.
        writer.flush()
        analysed = 0

        def on_result(outcome: Outcome) -> None:
            nonlocal analysed, skipped
            rows[outcome.row.path] = outcome.row
            current.add(outcome.row.path)
            if outcome.reused:
                skipped += 1
            else:
                analysed += 1
            writer.changed()
            meter.result(outcome)

        def tick() -> None:
            writer.changed(new=False)
            meter.tick()

        signals: list[int] = []
        interrupted = False
        try:
            with _sigterm_as_interrupt(signals):
                runner.run(todo, on_result, tick)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            meter.close()
        writer.flush()
        mine = tuple(rows[p] for p in paths if p in current)
        seconds = time.monotonic() - t0
        failed = sum(1 for r in mine if r.error is not None)
        text = summary_markdown(mine, out=out_dir, total=len(paths), analysed=analysed,
                                skipped=skipped,
                                interrupted=interrupted, seconds=seconds)
        summary_path = out_dir / SUMMARY_FILE
        atomic_write(summary_path, lambda fh: fh.write(text.encode()))
        result = BatchResult(
            out=out_dir, index=index_path, summary=summary_path, rows=mine, total=len(paths),
            analysed=analysed, skipped=skipped, failed=failed, engine=runner.name,
            workers=runner.workers, seconds=seconds, interrupted=interrupted,
            summary_text=summary_markdown(mine, out=out_dir, total=len(paths), analysed=analysed,
                                          skipped=skipped, interrupted=interrupted,
                                          limit=20, seconds=seconds),
        )
    if interrupted:
        raise BatchInterrupted(result, signals[0] if signals else signal.SIGINT)
    return result


def main_summary(result: BatchResult, stream: IO[str] | None = None) -> None:
    """Print the (capped) summary of ``result`` and where the files are."""
    fh = stream or sys.stdout
    fh.write(result.summary_text)
    fh.write(f"\nwrote {result.index} and {result.summary}\n")
    if result.failed:
        fh.write(f"{result.failed} recording{'s' if result.failed != 1 else ''} failed "
                 "(see the error column of the index); the others were analysed\n")
