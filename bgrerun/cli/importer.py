"""``rerun-importer-bgrerun``: the analysis inside the Rerun viewer.

The viewer runs every executable called ``rerun-importer-*`` on ``PATH`` for a file it does
not read natively (ROS 1 ``.bag``, a ROS 2 bag directory, ``.db3``; never ``.mcap``, which
goes to its built-in importer). This one analyses the recording and streams the report
(:mod:`bgrerun.report`) as RRD to stdout, under the entity prefix ``bgrerun`` (joined to the
viewer's ``--entity-path-prefix``), with its blueprint.

Exit status:

- 66 (``rr.EXTERNAL_IMPORTER_INCOMPATIBLE_EXIT_CODE``) at once, having read no more than
  the first 16 bytes (or looked for ``metadata.yaml`` in a directory), for anything that is
  not a ROS 1 bag, a ROS 2 bag directory or a ``.db3``; and, quietly (one stderr line), for a
  bag that holds no analysable multi-body SfM recording (fewer than two segments, too few
  common frames, degenerate poses): other importers may well show that bag, ours has
  nothing to add;
- 2 for a file that looked like a bag but cannot be read (damaged, truncated, a
  decompression bomb, poses out of range): one ``bgrerun: error: ...`` line on stderr, as
  the CLI says it, so the viewer reports the failure; it is read under the same bounds as
  by the CLI (:mod:`readers.sources.inflate`);
- 0 after the report was written.

Streaming: the report reaches the viewer in two parts, as soon as each is ready. Once the
recording is read (and is one the scorer can take: at least two segments of enough frames),
every segment's camera poses as read go out first, columnar (``send_columns``) under
``{prefix}/trajectories/{segment}`` on the report's ``frame`` and ``time`` timelines, so the
viewer shows the trajectories while the scorer runs; the analysis (report and blueprint)
follows when it is ready. Nothing is written before the read succeeded, so every failure
above (66, 2) leaves stdout empty. Should the scorer still refuse the recording after the
trajectories went out (no two hypotheses share enough frames), the stream ends with a
``{prefix}/summary`` saying why, exit 0: the viewer shows what there is.

Rerun 0.41 streams a valid RRD only through one sink for the whole run (each read of a
``binary_stream`` is a complete RRD with its own header and manifest, and those do not
concatenate). Its file sink is opened on the saved stdout descriptor by name
(``/proc/self/fd/N``) when that is a pipe (what the viewer gives) or an empty regular file;
anything else (a socket, a terminal, a file with content) gets the report encoded in memory
and written at the end, in one piece, as before.

Nothing but the RRD stream is written to stdout; logs go to stderr, and for the whole run
descriptor 1 itself points at stderr (:mod:`bgrerun.fdguard`), so that not even C or
Fortran code (LAPACK) can write into the stream: the RRD bytes go to the saved descriptor
only. Only regular files and
directories are looked at: a FIFO, socket or device is 66 at once, never opened.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import select
import stat
import sys
import tempfile
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bgrerun.core.defaults import COMMON_FRAMES

if TYPE_CHECKING:
    import rerun as rr

    from readers.records import Recording

#: "Not a file this importer handles": ``rr.EXTERNAL_IMPORTER_INCOMPATIBLE_EXIT_CODE``.
INCOMPATIBLE = 66
#: The containers this importer shows (the readers' vocabulary, :data:`readers.ContainerKind`).
BAG_CONTAINERS = ("ros1bag", "ros2bag")
#: Timelines the report owns, and Rerun's built-in ones: the viewer's extra time points on
#: these are ignored (the SDK passes its ``log_time`` as a duration, which would clash).
SKIP_TIMELINES = ("frame", "time", "log_time", "log_tick")
#: Claims on a ROS 2 bag directory older than this are removed (seconds).
CLAIM_MAX_AGE_S = 24 * 3600
PREFIX = "bgrerun"


def ours(path: str | Path) -> bool:
    """Whether the importer shows ``path``: a ROS 1 bag or a ROS 2 bag (its directory, its
    ``metadata.yaml`` or a ``.db3`` file), told from at most the first 16 bytes
    (:func:`readers.containers.sniff` without the segment files); MCAP the viewer reads itself."""
    from readers.containers import sniff

    return sniff(path, segment_files=False) in BAG_CONTAINERS


def _say(message: str) -> None:
    print(f"bgrerun: {' '.join(str(message).split())}", file=sys.stderr)


def _times(args: argparse.Namespace) -> list[tuple[str, Any, int]]:
    """The viewer's extra time points as ``(timeline, kind, value)``; the current flags win
    over the legacy ``--sequence``/``--time`` for the same timeline."""
    out: list[tuple[str, Any, int]] = []
    seen: set[str] = set()
    specs = (
        ("sequence", args.time_sequence or []),
        ("duration", args.time_duration_nanos or []),
        ("timestamp", args.time_timestamp_nanos or []),
        ("sequence", args.sequence or []),
        ("timestamp", args.time or []),
    )
    for kind, values in specs:
        for spec in values:
            name, sep, value = str(spec).partition("=")
            if not sep or not name or name in seen or name in SKIP_TIMELINES:
                continue
            try:
                v = int(value)
            except ValueError:
                continue
            seen.add(name)
            out.append((name, kind, v))
    return out


def bag_root(path: str | Path) -> Path | None:
    """The ROS 2 bag directory ``path`` is, or is a file of (``metadata.yaml``, a ``.db3``
    beside one); ``None`` otherwise."""
    p = Path(path)
    if p.is_dir():
        return p
    if p.name == "metadata.yaml" or (p.parent / "metadata.yaml").is_file():
        return p.parent
    return None


def claim(root: Path, recording_id: str | None) -> bool:
    """Whether this process is the one to analyse ``root`` for ``recording_id``.

    Opening a ROS 2 bag directory, the viewer runs the importers on the directory and again
    on every file in it (``metadata.yaml``, the ``.db3``), in parallel and with the same
    recording id: the first to create the claim file analyses, the others exit 66.
    Without a recording id every call analyses.
    """
    if not recording_id:
        return True
    base = Path(tempfile.gettempdir()) / "bgrerun-importer"
    try:
        base.mkdir(exist_ok=True)
        now = time.time()
        for old in base.iterdir():
            with contextlib.suppress(OSError):
                if now - old.stat().st_mtime > CLAIM_MAX_AGE_S:
                    old.unlink()
        key = hashlib.sha256(f"{recording_id}\0{root.resolve()}".encode()).hexdigest()[:32]
        fd = os.open(base / key, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    except FileExistsError:
        return False
    except OSError:
        return True  # no writable temp dir: better twice than never
    os.close(fd)
    return True


def run(
    *,
    path: str,
    application_id: str | None = None,
    recording_id: str | None = None,
    opened_application_id: str | None = None,
    opened_recording_id: str | None = None,
    entity_path_prefix: str | None = None,
    extra_times: Sequence[tuple[str, Any, int]] = (),
) -> int:
    """Analyse ``path`` and stream the report to stdout; the exit code (module docstring)."""
    if not ours(path):
        return INCOMPATIBLE
    root = bag_root(path)
    if root is not None:
        if not claim(root, recording_id or opened_recording_id):
            return INCOMPATIBLE  # another call of this importer shows this bag
        path = str(root)
    # the heavy imports only once the file is ours: 66 comes back at once for the rest
    try:
        stream_fd = os.dup(1)  # the RRD stream; descriptor 1 itself points at stderr below
    except OSError:
        return INCOMPATIBLE
    try:
        return _run(path, stream_fd, application_id=application_id, recording_id=recording_id,
                    opened_application_id=opened_application_id,
                    opened_recording_id=opened_recording_id,
                    entity_path_prefix=entity_path_prefix, extra_times=extra_times)
    finally:
        os.close(stream_fd)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def streamable(fd: int) -> str | None:
    """The name Rerun's file sink can open ``fd`` by to stream into it (``/proc/self/fd/N``),
    or ``None``: only a pipe or FIFO, or an empty regular file at offset 0 (opening it by
    name truncates, which must lose nothing)."""
    name = f"/proc/self/fd/{fd}"
    try:
        st = os.fstat(fd)
        if not os.path.exists(name):
            return None
        if stat.S_ISFIFO(st.st_mode):
            return name
        if stat.S_ISREG(st.st_mode) and st.st_size == 0 and os.lseek(fd, 0, os.SEEK_CUR) == 0:
            return name
    except OSError:
        return None
    return None


def reader_gone(fd: int) -> bool:
    """Whether the reading end of the pipe ``fd`` was closed (the viewer went away)."""
    try:
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & select.POLLERR for _fd, ev in poller.poll(0))
    except (OSError, ValueError):
        return False


def _time_columns(frames: Any, stamps_ns: Any,
                  extra_times: Sequence[tuple[str, Any, int]]) -> list[rr.TimeColumn]:
    """The report's timelines (``frame``, ``time``) and the viewer's extra time points, as
    the report logs them (:mod:`bgrerun.report.log`)."""
    import numpy as np
    import rerun as rr

    n = int(frames.shape[0])
    out = [rr.TimeColumn("frame", sequence=frames.astype(np.int64)),
           rr.TimeColumn("time", timestamp=stamps_ns.astype(np.int64).astype("datetime64[ns]"))]
    for name, kind, value in extra_times:
        full = np.full(n, value, dtype=np.int64)
        if kind == "sequence":
            out.append(rr.TimeColumn(name, sequence=full))
        elif kind == "duration":
            out.append(rr.TimeColumn(name, duration=full.astype("timedelta64[ns]")))
        else:
            out.append(rr.TimeColumn(name, timestamp=full.astype("datetime64[ns]")))
    return out


#: Vertices of a trajectory's static path line (its poses are all sent, per frame).
PATH_VERTICES = 5000


def trajectory_path(prefix: str, segment: str) -> str:
    """Entity of one segment's raw trajectory."""
    import rerun as rr

    root = f"/{prefix.strip('/')}" if prefix.strip("/") else ""
    return f"{root}/trajectories/{rr.escape_entity_path_part(segment)}"


def log_trajectories(rec: rr.RecordingStream, recording: Recording, *, prefix: str,
                     extra_times: Sequence[tuple[str, Any, int]] = ()) -> list[str]:
    """Each segment's camera poses as read (camera in segment, the readers' convention),
    columnar: ``{trajectory}/camera`` a ``Transform3D`` per frame on the report's timelines
    (frame ``i`` is the ``i``-th distinct stamp over every segment, as in the report), and
    ``{trajectory}/path`` the static path (at most :data:`PATH_VERTICES` vertices). Returns
    the entity paths logged."""
    import numpy as np
    import rerun as rr

    segs = [s for s in recording.segments if s.frames]
    if not segs:
        return []
    stamps = np.unique(np.concatenate([s.stamps_ns for s in segs]))
    out: list[str] = []
    for s in segs:
        base = trajectory_path(prefix, s.name)
        frames = np.searchsorted(stamps, s.stamps_ns).astype(np.int64)
        rec.send_columns(f"{base}/camera", indexes=_time_columns(frames, s.stamps_ns, extra_times),
                         columns=rr.Transform3D.columns(translation=s.position,
                                                        quaternion=s.quat_xyzw))
        step = max(1, -(-s.frames // PATH_VERTICES))
        line = s.position[::step]
        if line.shape[0] and (s.frames - 1) % step:
            line = np.concatenate([line, s.position[-1:]])
        rec.log(f"{base}/path", rr.LineStrips3D([line]), static=True)
        if not out:
            rec.flush()  # the first segment out at once, the others as they are encoded
        out += [f"{base}/camera", f"{base}/path"]
    return out


#: ``ScoreOptions().min_common_frames``, from the numpy-free defaults so that the check
#: before the first bytes imports no scorer.
MIN_FRAMES = COMMON_FRAMES


def _score_options() -> Any:
    from bgrerun.core.scorer import ScoreOptions

    return ScoreOptions(evidence=True)


def scorable(recording: Recording, min_frames: int) -> bool:
    """Whether the scorer gets past its first checks on ``recording`` (two segments or more,
    at least two of ``min_frames`` frames); it refuses the others at once, before any work."""
    return sum(1 for s in recording.segments if s.frames >= min_frames) >= 2


def _run(
    path: str,
    stream_fd: int,
    *,
    application_id: str | None,
    recording_id: str | None,
    opened_application_id: str | None,
    opened_recording_id: str | None,
    entity_path_prefix: str | None,
    extra_times: Sequence[tuple[str, Any, int]],
) -> int:
    from bgrerun.fdguard import stdout_to_stderr

    # Everything below runs with descriptor 1 pointing at stderr: no print, no LAPACK or
    # other C-level text can reach the stream; the RRD bytes go to ``stream_fd`` only.
    with stdout_to_stderr():
        from bgrerun.errors import BgrerunError
        from bgrerun.messages import error_message
        from readers.errors import ReaderError

        try:
            from readers.api import open_recording
            from readers.records import ReadOptions

            recording = open_recording(path, ReadOptions())
            if not scorable(recording, MIN_FRAMES):
                from bgrerun.api import analyze_recording

                analyze_recording(recording, score=_score_options())  # says why, at once
        except ReaderError as err:
            _say(f"error: {error_message(err)}")
            return 2
        except BgrerunError as err:
            _say(f"{path}: nothing to show ({error_message(err)})")
            return INCOMPATIBLE
        import rerun as rr

        from bgrerun.cli.arrow import skip_pandas_probe

        skip_pandas_probe()  # 0.3-0.5 s before the first bytes otherwise
        base = (entity_path_prefix or "").strip("/")
        prefix = f"{base}/{PREFIX}" if base else PREFIX
        app = application_id or opened_application_id or PREFIX
        rid = recording_id or opened_recording_id or str(uuid.uuid4())
        rec = rr.RecordingStream(app, recording_id=rid)
        target = streamable(stream_fd)
        buffered = None
        if target is not None:
            rec.save(target)  # the file sink writes into the viewer's pipe as it goes
        else:
            buffered = rec.binary_stream()  # type: ignore[misc]
        # the raw trajectories first: the viewer shows them while the scorer runs
        log_trajectories(rec, recording, prefix=prefix, extra_times=extra_times)
        rec.flush()
        # the scorer's imports (scipy...) only now: they would delay the first bytes
        status = _analysis(rec, recording, _score_options(), path=path, prefix=prefix,
                           extra_times=extra_times)
        rec.flush()
        data = buffered.read(flush=True) or b"" if buffered is not None else b""
        rec.disconnect()
        try:
            if data:
                _write_all(stream_fd, data)
        except OSError as err:
            _say(f"{path}: the viewer closed the stream ({err.strerror or err})")
            return 1
        if target is not None and reader_gone(stream_fd):
            _say(f"{path}: the viewer closed the stream")
            return 1
        _say(status)
    return 0


def _analysis(rec: rr.RecordingStream, recording: Recording, score: Any, *, path: str,
              prefix: str, extra_times: Sequence[tuple[str, Any, int]]) -> str:
    """Score and log the report into ``rec``; the stderr line to end with."""
    import rerun as rr

    from bgrerun.api import analyze_recording
    from bgrerun.cli.commands._common import import_while_scoring
    from bgrerun.errors import BgrerunError
    from bgrerun.messages import error_message

    try:
        # the report's modules (its blueprint's half of rerun) imported while the pairs
        # are scored in worker processes
        analysis = analyze_recording(recording, score=score,
                                     progress=import_while_scoring(("bgrerun.report",)))
    except BgrerunError as err:
        # the trajectories are in the viewer already: say there why nothing follows
        why = error_message(err)
        root = f"/{prefix}"
        rec.log(f"{root}/summary", rr.TextDocument(
            f"# bgrerun: nothing to analyse\n\n{why}\n\nThe segments' trajectories, as "
            f"read, are under `{root}/trajectories`.", media_type=rr.MediaType.MARKDOWN),
            static=True)
        return f"{path}: trajectories only, nothing to analyse ({why})"
    from bgrerun.report import log_report, report_blueprint

    rec.send_blueprint(report_blueprint(analysis, prefix=prefix), make_active=False,
                       make_default=True)
    log_report(analysis, rec, prefix=prefix, extra_times=extra_times, recording_name=False)
    return f"{path}: {analysis.summary_lines()[0]}"


def build_parser() -> argparse.ArgumentParser:
    """The viewer's importer arguments (unknown ones are ignored)."""
    p = argparse.ArgumentParser(
        prog="rerun-importer-bgrerun", allow_abbrev=False,
        description="Rerun viewer importer: the bgrerun analysis of a ROS 1 bag, a ROS 2 bag "
                    "directory or a .db3, streamed to stdout as RRD.",
    )
    p.add_argument("path")
    p.add_argument("--application-id")
    p.add_argument("--opened-application-id")
    p.add_argument("--recording-id")
    p.add_argument("--opened-recording-id")
    p.add_argument("--entity-path-prefix")
    p.add_argument("--time_sequence", action="append")
    p.add_argument("--time_duration_nanos", action="append")
    p.add_argument("--time_timestamp_nanos", action="append")
    # legacy flags
    p.add_argument("--sequence", action="append")
    p.add_argument("--time", action="append")
    p.add_argument("--static", action="store_true", help="ignored: the replay is per frame")
    p.add_argument("--timeless", action="store_true", help="ignored (legacy --static)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console script entry point."""
    args, _unknown = build_parser().parse_known_args(argv)
    return run(
        path=args.path,
        application_id=args.application_id,
        recording_id=args.recording_id,
        opened_application_id=args.opened_application_id,
        opened_recording_id=args.opened_recording_id,
        entity_path_prefix=args.entity_path_prefix,
        extra_times=_times(args),
    )


if __name__ == "__main__":
    sys.exit(main())
