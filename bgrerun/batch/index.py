"""The index of a batch: one Parquet row per recording (schema ``bgrerun.batch-index/1``).

``DIR/index.parquet`` is a plain Parquet file that pandas, Polars, DuckDB or Spark read
directly. Its columns (in this order; ``?`` marks a nullable one):

======================== ============== =================================================
column                   type           meaning
======================== ============== =================================================
path                     string         the recording, absolute (not resolved) path
name                     string         stem of its outputs under ``DIR/recordings/``
container                string         ``mcap``, ``ros1bag``, ``ros2bag``, ``trajectory``,
                                        ``colmap`` or ``unknown`` (:func:`readers.sniff`)
content_sha256           string?        SHA-256 of the file; for a ROS 2 bag directory of
                                        its manifest (``annotation.content_sha256``)
size_bytes               int64?         bytes (all files of a bag directory)
stat_key                 string?        size and mtime signature; an unchanged one lets a
                                        resumed batch skip hashing the recording again
segment_count            int32?         segments found
segments                 list<string>?  their names, in recording order
segment_frames           list<int64>?   frames of each segment (aligned with ``segments``)
frames                   int64?         the most frames of any segment
background               string?        the background segment; null when undecided
decided                  bool?          whether the verdict is decided
pick                     string?        the best guess (also when undecided)
confidence               float64?       calibrated confidence of ``pick``
criterion_<name>         string?        each criterion's pick, one column per criterion
                                        of :func:`bgrerun.core.criteria.registry`
                                        (``independence``, ``heading``, ``planarity``,
                                        ``rotation_independence``, ``rank``)
warnings                 list<string>   the analysis' warnings
runtime_s                float64        seconds spent on the recording (hash, analysis,
                                        outputs) by the worker
error                    string?        null, or the one-line message of what failed
error_type               string?        ``ReaderError``, ``ScoringError``,
                                        ``AnnotateError``, ``WorkerDied``, or the type of
                                        an unexpected exception
options_sha256           string         hash of the reader and scorer options
bgrerun_version          string         version that wrote the row
analysis_json            string?        outputs, relative to ``DIR`` (POSIX separators);
rrd                      string?        null when not written
annotated                string?
======================== ============== =================================================

The file's schema metadata holds ``bgrerun.schema = bgrerun.batch-index/1``. Columns may be
added within ``/1``; none is removed or changes type.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import secrets
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import pyarrow as pa
import pyarrow.parquet as pq

from bgrerun.errors import BatchError

INDEX_SCHEMA_NAME = "bgrerun.batch-index/1"
INDEX_FILE = "index.parquet"

CRITERION_PREFIX = "criterion_"


def criteria() -> tuple[str, ...]:
    """The criteria whose picks the index holds (:func:`bgrerun.core.criteria.names`, imported
    on use: this module alone loads no scorer)."""
    from bgrerun.core.criteria import names

    return names()


def criterion_columns() -> tuple[str, ...]:
    """``criterion_<name>`` for every criterion, in order."""
    return tuple(CRITERION_PREFIX + c for c in criteria())


@dataclass(frozen=True, slots=True)
class IndexRow:
    """One recording of the index (see the module docstring for the columns)."""

    path: str
    name: str
    container: str
    options_sha256: str
    bgrerun_version: str
    runtime_s: float = 0.0
    content_sha256: str | None = None
    size_bytes: int | None = None
    stat_key: str | None = None
    segment_count: int | None = None
    segments: tuple[str, ...] | None = None
    segment_frames: tuple[int, ...] | None = None
    frames: int | None = None
    background: str | None = None
    decided: bool | None = None
    pick: str | None = None
    confidence: float | None = None
    picks: tuple[tuple[str, str | None], ...] = ()
    warnings: tuple[str, ...] = ()
    error: str | None = None
    error_type: str | None = None
    analysis_json: str | None = None
    rrd: str | None = None
    annotated: str | None = None

    @property
    def ok(self) -> bool:
        """Whether everything asked for was produced."""
        return self.error is None

    def criteria(self) -> dict[str, str | None]:
        """Each criterion's pick, by criterion name (``picks``: the ``criterion_<name>``
        columns, ``None`` for a criterion the row does not name)."""
        own = dict(self.picks)
        return {c: own.get(c) for c in criteria()}

    def outputs(self) -> dict[str, str | None]:
        """The output paths (relative to the batch directory), by kind."""
        return {"analysis_json": self.analysis_json, "rrd": self.rrd,
                "annotated": self.annotated}


def _column_order() -> tuple[str, ...]:
    return (
        "path", "name", "container", "content_sha256", "size_bytes", "stat_key",
        "segment_count", "segments", "segment_frames", "frames",
        "background", "decided", "pick", "confidence", *criterion_columns(), "warnings",
        "runtime_s", "error", "error_type", "options_sha256", "bgrerun_version",
        "analysis_json", "rrd", "annotated",
    )


def _list(item: pa.DataType) -> pa.DataType:
    # Parquet names a list's item "element"; naming it so here makes the schema round-trip.
    return pa.list_(pa.field("element", item))


_TYPES: dict[str, pa.DataType] = {
    "path": pa.string(), "name": pa.string(), "container": pa.string(),
    "content_sha256": pa.string(), "size_bytes": pa.int64(), "stat_key": pa.string(),
    "segment_count": pa.int32(), "segments": _list(pa.string()),
    "segment_frames": _list(pa.int64()), "frames": pa.int64(),
    "background": pa.string(), "decided": pa.bool_(), "pick": pa.string(),
    "confidence": pa.float64(),
    "warnings": _list(pa.string()), "runtime_s": pa.float64(), "error": pa.string(),
    "error_type": pa.string(), "options_sha256": pa.string(),
    "bgrerun_version": pa.string(), "analysis_json": pa.string(), "rrd": pa.string(),
    "annotated": pa.string(),
}

_REQUIRED = frozenset({"path", "name", "container", "warnings", "runtime_s",
                       "options_sha256", "bgrerun_version"})

def index_schema() -> pa.Schema:
    """The Arrow schema of ``index.parquet`` (one ``criterion_<name>`` column per
    registered criterion)."""
    return pa.schema(
        [pa.field(c, _TYPES.get(c, pa.string()), nullable=c not in _REQUIRED)
         for c in _column_order()],
        metadata={b"bgrerun.schema": INDEX_SCHEMA_NAME.encode()},
    )


_FIELDS = frozenset(f.name for f in dataclasses.fields(IndexRow))


def rows_to_table(rows: Iterable[IndexRow]) -> pa.Table:
    """The rows as an Arrow table of :func:`index_schema`, sorted by path."""
    ordered = sorted(rows, key=lambda r: r.path)
    order = _column_order()
    return pa.Table.from_pylist([_to_dict(r, order) for r in ordered], schema=index_schema())


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Call ``write`` on a new hidden file ``.<name>.<random>.tmp`` beside ``path`` (mode
    0666 less the umask), fsync it and rename it onto ``path``; on any exception the
    temporary file is removed and ``path`` is left as it was."""
    target = Path(path)
    while True:
        tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o666)
        except FileExistsError:
            continue
        break
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_index(path: str | Path, rows: Iterable[IndexRow]) -> None:
    """Write ``rows`` to ``path`` atomically (see :func:`atomic_write`)."""
    table = rows_to_table(rows)
    atomic_write(path, lambda handle: pq.write_table(table, handle, compression="zstd"))


def read_index(path: str | Path) -> dict[str, IndexRow]:
    """The rows of an index by recording path; empty when ``path`` does not exist.

    Raises
    ------
    BatchError
        ``path`` is not a readable batch index.
    """
    target = Path(path)
    if not target.exists():
        return {}
    try:
        table = pq.read_table(target)
    except (OSError, pa.ArrowException) as err:
        msg = f"{target}: not a readable bgrerun batch index ({err}); move it away to start anew"
        raise BatchError(msg) from err
    meta = table.schema.metadata or {}
    if meta.get(b"bgrerun.schema") != INDEX_SCHEMA_NAME.encode():
        found = meta.get(b"bgrerun.schema", b"none").decode(errors="replace")
        msg = (f"{target}: not a bgrerun batch index (schema {found}, expected "
               f"{INDEX_SCHEMA_NAME}); move it away or choose another --out")
        raise BatchError(msg)
    rows: dict[str, IndexRow] = {}
    for record in table.to_pylist():
        row = _from_dict(record)
        rows[row.path] = row
    return rows


_ESCAPED = re.compile(r"\\x([89a-f][0-9a-f])")


def to_text(value: str) -> str:
    """``value`` as valid UTF-8 text: the bytes of a file name that are not UTF-8 (held by
    Python as surrogates) become ``\\xNN``, which :func:`from_text` turns back."""
    return value.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def from_text(value: str) -> str:
    """The inverse of :func:`to_text` (``\\x80``-``\\xff`` back to surrogates)."""
    if "\\x" not in value:
        return value
    return _ESCAPED.sub(lambda m: chr(0xDC00 + int(m.group(1), 16)), value)


def _clean(value: Any) -> Any:
    if isinstance(value, str):
        return to_text(value)
    if isinstance(value, tuple | list):
        return [_clean(v) for v in value]
    return value


def _to_dict(row: IndexRow, order: tuple[str, ...]) -> dict[str, Any]:
    picks = {CRITERION_PREFIX + c: p for c, p in row.picks}
    return {f: _clean(picks.get(f) if f.startswith(CRITERION_PREFIX) else getattr(row, f))
            for f in order}


def _from_dict(record: Mapping[str, Any]) -> IndexRow:
    kwargs: dict[str, Any] = {}
    picks: list[tuple[str, str | None]] = []
    for key, value in record.items():
        if key.startswith(CRITERION_PREFIX):
            picks.append((key[len(CRITERION_PREFIX):], value))
            continue
        if key not in _FIELDS:
            continue  # a column added by a later version
        if isinstance(value, list):
            kwargs[key] = tuple(value)
        elif key in ("path", "name") and isinstance(value, str):
            kwargs[key] = from_text(value)
        else:
            kwargs[key] = value
    if kwargs.get("warnings") is None:
        kwargs["warnings"] = ()
    return IndexRow(**kwargs, picks=tuple(picks))
