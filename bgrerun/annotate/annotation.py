"""Write an analysis into a recording without losing or altering a byte of what was there.

MCAP input
    The output is a new MCAP holding every record of the input, copied raw (never decoded):
    the header's profile, every schema (name, encoding, data), every channel (topic, message
    encoding, metadata, schema), every message (channel, log time, publish time, sequence,
    data bytes) in file order, every attachment (name, media type, data, create and log
    times) and every metadata record, plus:

    ``/bgrerun/analysis``
        one ``json`` message, schema ``bgrerun.analysis/1`` (encoding ``jsonschema``, the
        JSON Schema :func:`analysis_json_schema`): the document of
        :meth:`bgrerun.core.analysis.Analysis.to_json`. Its log and publish time are the
        recording's *start* (the earliest log time of the input), so a player, which shows a
        topic's latest message at or before its cursor, shows the verdict over the whole
        playback; the verdict itself is over the whole recording.
    ``/bgrerun/evidence``
        one ``json`` message per evidence step (schema ``bgrerun.evidence/1``,
        :data:`EVIDENCE_JSON_SCHEMA`), log time = the step's end stamp, sequence = the step:
        per criterion and hypothesis the score on the frames seen so far, and the combiner's
        probability per hypothesis. No messages when the scorer computed no evidence (fewer
        than two scored hypotheses).
    a metadata record ``bgrerun.source``
        names the source file, its size and SHA-256, the container and bgrerun's version.

    What changes: schema and channel ids are renumbered 1, 2, ... in order of first
    appearance (the mcap writer assigns them; unchanged when the input numbered them that
    way); chunk boundaries (the input's largest chunk size is the output's chunk threshold,
    the first chunk's compression, zstd / lz4 / none, is the output's; an unchunked input
    stays unchunked); the summary section and indexes are always written complete (also
    when the input had none) and CRCs are on (chunk, data section, summary); an attachment
    or metadata record met while a chunk is being filled is written before that chunk
    (its order among attachments and among metadata records is kept); the header's
    library gets `` + bgrerun <version>`` appended (it names who wrote the file; pass
    ``library_suffix=False`` to :func:`copy_mcap` to keep it). Records the Python mcap
    reader does not know (user opcodes >= 0x80) are dropped; messages outside chunks in
    an otherwise chunked file go into chunks.

ROS 1 bag, ROS 2 bag directory or ``.db3`` input
    The output is a sidecar MCAP (empty profile) with the two channels above and the
    ``bgrerun.source`` metadata; the bag is only read.

The output is written to a temporary file beside it and renamed into place; on any error
the temporary file is removed and nothing is left. The input is never the output: the same
file through another path, a symlink or a hard link is refused, and so is an output inside
the input's ROS 2 bag directory.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import secrets
import struct
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, cast

import numpy as np
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from bgrerun import __version__
from bgrerun.core.analysis import SCHEMA as ANALYSIS_SCHEMA_NAME
from bgrerun.core.criteria import names
from bgrerun.errors import ReportError
from bgrerun.options import AnalysisOptions
from bgrerun.outputs import OutputError, check_outputs
from readers.api import third_party_errors
from readers.containers import MCAP_MAGIC, sniff
from readers.errors import ReaderError

if TYPE_CHECKING:
    from bgrerun.core.analysis import Analysis

__all__ = [
    "ANALYSIS_SCHEMA_NAME",
    "ANALYSIS_TOPIC",
    "EVIDENCE_JSON_SCHEMA",
    "EVIDENCE_SCHEMA_NAME",
    "EVIDENCE_TOPIC",
    "SOURCE_METADATA",
    "AnnotateError",
    "Annotated",
    "CopyStats",
    "JsonChannels",
    "analysis_json_schema",
    "annotate",
    "check_output",
    "content_sha256",
    "copy_mcap",
    "evidence_documents",
    "is_mcap",
]

ANALYSIS_TOPIC = "/bgrerun/analysis"
EVIDENCE_TOPIC = "/bgrerun/evidence"
EVIDENCE_SCHEMA_NAME = "bgrerun.evidence/1"
SOURCE_METADATA = "bgrerun.source"
LIBRARY = f"bgrerun {__version__}"

_DEFAULT_CHUNK = 1024 * 1024
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "": CompressionType.NONE,
}

# --------------------------------------------------------------------------------------
# JSON Schemas (draft 2020-12) of the two annotation channels.

_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_NUM = {"type": ["number", "null"], "description": "null where not finite or not computable"}


def analysis_json_schema() -> dict[str, Any]:
    """The JSON Schema of ``/bgrerun/analysis`` messages (the ``bgrerun.analysis/1``
    document): one ``criteria`` property per criterion of
    :func:`bgrerun.core.criteria.registry`."""
    return {
        "$schema": _DRAFT,
        "$id": "urn:bgrerun:schema:analysis:1",
        "title": ANALYSIS_SCHEMA_NAME,
        "description": (
            "Which motion segment of a multi-body SfM recording is the static background "
            "(bgrerun). The listed keys are the contract of /1; other keys are additions."
        ),
        "type": "object",
        "required": [
            "schema", "input", "segments", "background", "decided", "confidence", "co_moving",
            "criteria", "hypotheses",
        ],
        "properties": {
            "schema": {"const": ANALYSIS_SCHEMA_NAME},
            "input": {"type": "string", "description": "the analysed recording, as given"},
            "segments": {
                "type": "array",
                "items": {
                    "type": "object",
                    "required": ["name", "pose_topic"],
                    "properties": {
                        "name": {"type": "string"},
                        "pose_topic": {"type": "string"},
                        "points_topic": {"type": ["string", "null"]},
                        "frames": {"type": "integer", "minimum": 0},
                        "points": {"type": "integer", "minimum": 0},
                        "outliers_dropped": {"type": "integer", "minimum": 0},
                        "static_camera": {"type": "boolean"},
                        "scored": {"type": "boolean"},
                    },
                },
            },
            "background": {
                "type": ["string", "null"],
                "description": "the background segment; null when undecided",
            },
            "decided": {"type": "boolean"},
            "confidence": {**_NUM, "minimum": 0, "maximum": 1},
            "pick": {"type": ["string", "null"], "description": "best guess, also when undecided"},
            "method": {"type": "string"},
            "reasons": {"type": "array", "items": {"type": "string"}},
            "co_moving": {
                "type": "array",
                "description": "groups of segments found to be one rigid body",
                "items": {"type": "array", "items": {"type": "string"}},
            },
            "probabilities": {"$ref": "#/$defs/per_hypothesis"},
            "criteria": {
                "type": "object",
                "properties": {name: {"$ref": "#/$defs/criterion"} for name in names()},
                "additionalProperties": {"$ref": "#/$defs/criterion"},
            },
            "hypotheses": {
                "type": "object",
                "description": "per background hypothesis, every other segment's relative scale",
                "additionalProperties": {
                    "type": "object",
                    "required": ["objects"],
                    "properties": {
                        "probability": _NUM,
                        "objects": {
                            "type": "object",
                            "additionalProperties": {
                                "type": "object",
                                "required": ["relative_scale"],
                                "properties": {
                                    "relative_scale": _NUM,
                                    "scale_from": {"type": "string"},
                                    "relative_scale_interval": {
                                        "type": ["array", "null"], "items": _NUM,
                                        "minItems": 2, "maxItems": 2},
                                    "scale_observable": {"type": "boolean"},
                                    "scale_unobservable_reason": {"type": ["string", "null"]},
                                    "frames": {"type": "integer", "minimum": 0},
                                },
                            },
                        },
                    },
                },
            },
            "combiner": {"type": "object"},
            "warnings": {"type": "array", "items": {"type": "string"}},
            "seconds": {"type": "number", "minimum": 0},
        },
        "$defs": {
            "per_hypothesis": {"type": "object", "additionalProperties": _NUM},
            "criterion": {
                "type": "object",
                "required": ["background", "informative", "margin", "scores"],
                "properties": {
                    "background": {"type": ["string", "null"]},
                    "informative": {"type": "boolean"},
                    "margin": _NUM,
                    "scores": {"$ref": "#/$defs/per_hypothesis"},
                    "reasons": {"type": "array", "items": {"type": "string"}},
                },
            },
        },
    }



EVIDENCE_JSON_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "$id": "urn:bgrerun:schema:evidence:1",
    "title": EVIDENCE_SCHEMA_NAME,
    "description": (
        "The criteria and the combiner on the frames seen up to stamp_ns (bgrerun); one "
        "message per evidence step, log time = stamp_ns."
    ),
    "type": "object",
    "required": ["schema", "step", "steps", "stamp_ns", "frames", "probabilities", "scores"],
    "properties": {
        "schema": {"const": EVIDENCE_SCHEMA_NAME},
        "step": {"type": "integer", "minimum": 0},
        "steps": {"type": "integer", "minimum": 1},
        "stamp_ns": {"type": "integer", "description": "end stamp of the prefix"},
        "frames": {"type": "integer", "minimum": 0, "description": "distinct stamps so far"},
        "leader": {
            "type": ["string", "null"],
            "description": "the hypothesis of highest probability so far",
        },
        "probabilities": {
            "type": "object",
            "description": "combiner probability per background hypothesis",
            "additionalProperties": _NUM,
        },
        "scores": {
            "type": "object",
            "description": "scores[criterion][hypothesis] on the frames so far",
            "additionalProperties": {"type": "object", "additionalProperties": _NUM},
        },
    },
}
"""The JSON Schema of ``/bgrerun/evidence`` messages."""


# --------------------------------------------------------------------------------------
# Results and errors.


class AnnotateError(ReportError):
    """The annotation cannot be written (output refused or unwritable, input already
    annotated). The message starts with the file concerned."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = str(path)
        self.what = what
        super().__init__(f"{self.path}: {what}")


@dataclass(frozen=True, slots=True)
class CopyStats:
    """What :func:`copy_mcap` copied from the input (annotations not counted).

    ``compression`` is the output's chunk compression (``"zstd"``, ``"lz4"``, ``""``),
    ``chunk_size`` its chunk threshold in bytes (0 when unchunked). ``start_ns`` and
    ``end_ns`` span the input messages' log times (``None`` without messages).
    """

    profile: str
    library: str
    chunked: bool
    compression: str
    chunk_size: int
    schemas: int
    channels: int
    messages: int
    attachments: int
    metadata: int
    start_ns: int | None
    end_ns: int | None
    bytes_read: int


@dataclass(frozen=True, slots=True)
class Annotated:
    """What :func:`annotate` wrote.

    ``kind`` is ``"copy"`` (an MCAP input copied with the annotation) or ``"sidecar"`` (a ROS
    bag's annotation alone); ``copied`` the copy's statistics (``None`` for a sidecar).
    """

    path: Path
    source: Path
    kind: str
    copied: CopyStats | None
    analysis_time_ns: int
    evidence_messages: int
    source_sha256: str
    bytes: int
    seconds: float


# --------------------------------------------------------------------------------------
# Small helpers.


def is_mcap(path: str | Path) -> bool:
    """Whether ``path`` is a file starting with the MCAP magic."""
    return sniff(path, segment_files=False) == "mcap"


def check_output(source: str | Path, out: str | Path, *, force: bool = False) -> None:
    """Refuse an output that is (or would overwrite) the input, lies inside the input's bag
    directory, is a directory, exists without ``force``, or has no parent directory.

    Raises
    ------
    ReaderError
        ``source`` does not exist.
    AnnotateError
        The output is refused (the message says why).
    """
    src, dst = Path(source), Path(out)
    if not os.path.lexists(src):
        raise ReaderError(src, "no such file or directory")
    try:  # the input, its bag directory, not a regular file, no directory to live in
        check_outputs([src], [dst])
    except OutputError as err:
        raise AnnotateError(err.path, err.problem) from None
    if os.path.lexists(dst) and not force:
        raise AnnotateError(dst, "exists (use --force to replace it)")


def content_sha256(path: str | Path) -> str:
    """SHA-256 of a file, or of a directory's manifest.

    For a directory (a ROS 2 bag) it is the SHA-256 of the text ``<sha256>  <relative
    path>\\n`` per regular file, sorted by relative POSIX path (what ``find . -type f | sort
    | xargs sha256sum`` prints, without the ``./``).
    """
    p = Path(path)
    if not p.is_dir():
        if not p.is_file():  # never open a FIFO (it would block), a device, a link loop
            from readers.sources.files import check_openable

            try:
                check_openable(p)
            except ReaderError as err:
                raise OSError(errno.EINVAL, err.what, str(p)) from None
        with p.open("rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    lines: list[str] = []
    files = sorted(
        (q for q in p.rglob("*") if q.is_file()), key=lambda q: q.relative_to(p).as_posix()
    )
    for q in files:
        with q.open("rb") as f:
            digest = hashlib.file_digest(f, "sha256").hexdigest()
        lines.append(f"{digest}  {q.relative_to(p).as_posix()}\n")
    return hashlib.sha256("".join(lines).encode()).hexdigest()


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(q.stat().st_size for q in path.rglob("*") if q.is_file())
    return path.stat().st_size


def _num(v: float) -> float | None:
    f = float(v)
    return f if math.isfinite(f) else None


def _text(name: str) -> str:
    """A file name as UTF-8 text: bytes that are not UTF-8 (held as surrogates by Python)
    are written as ``\\xNN`` escapes, so that MCAP's UTF-8 strings can hold any name."""
    return os.fsencode(name).decode("utf-8", "backslashreplace")


def _dumps(doc: Mapping[str, Any]) -> bytes:
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()


def evidence_documents(analysis: Analysis) -> list[dict[str, Any]]:
    """The ``/bgrerun/evidence`` documents of ``analysis``, one per step, in stamp order
    (empty when it has no evidence)."""
    ev = analysis.evidence
    if ev is None:
        return []
    stamps = np.asarray(ev.stamps_ns, dtype=np.int64)
    frames = np.asarray(ev.frames, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    docs: list[dict[str, Any]] = []
    for step, i in enumerate(order):
        probs = {h: _num(v[i]) for h, v in ev.probabilities.items()}
        finite = {h: p for h, p in probs.items() if p is not None}
        docs.append({
            "schema": EVIDENCE_SCHEMA_NAME,
            "step": step,
            "steps": int(stamps.shape[0]),
            "stamp_ns": int(stamps[i]),
            "frames": int(frames[i]),
            "leader": max(finite, key=lambda h: finite[h]) if finite else None,
            "probabilities": probs,
            "scores": {
                crit: {h: _num(v[i]) for h, v in per_h.items()}
                for crit, per_h in ev.scores.items()
            },
        })
    return docs


# --------------------------------------------------------------------------------------
# Writing.


class _Output:
    """The temporary output file; write errors become :class:`AnnotateError`."""

    def __init__(self, handle: BinaryIO, name: Path) -> None:
        self._handle = handle
        self._name = name

    def write(self, data: bytes | memoryview) -> int:
        try:
            return self._handle.write(data)
        except OSError as err:
            raise AnnotateError(self._name, f"cannot write: {err.strerror or err}") from err

    def tell(self) -> int:
        return self._handle.tell()

    def flush(self) -> None:
        self._handle.flush()


@contextlib.contextmanager
def _atomic(out: Path, *, force: bool) -> Iterator[_Output]:
    """A new temporary file beside ``out``, moved to ``out`` on success, removed on error.

    Without ``force`` the move never replaces a file that appeared meanwhile (a hard link
    is made, which fails if ``out`` exists).
    """
    while True:
        tmp = out.parent / f".{out.name}.{secrets.token_hex(4)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise AnnotateError(out, f"cannot write: {err.strerror or err}") from err
        break
    try:
        with os.fdopen(fd, "wb") as handle:
            yield _Output(handle, out)
            handle.flush()
            os.fsync(handle.fileno())
        _place(tmp, out, force=force)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _place(tmp: Path, out: Path, *, force: bool) -> None:
    try:
        if force:
            os.replace(tmp, out)
            return
        try:
            os.link(tmp, out)
        except FileExistsError as err:
            raise AnnotateError(out, "exists (use --force to replace it)") from err
        except OSError:  # no hard links on this file system
            if os.path.lexists(out):
                raise AnnotateError(out, "exists (use --force to replace it)") from None
            os.replace(tmp, out)
            return
        os.unlink(tmp)
    except AnnotateError:
        raise
    except OSError as err:
        raise AnnotateError(out, f"cannot write: {err.strerror or err}") from err


class JsonChannels:
    """Adds JSON channels (``jsonschema`` schemas), messages and metadata to an mcap writer."""

    def __init__(self, writer: Any) -> None:
        self._writer = writer

    def channel(self, topic: str, schema: Mapping[str, Any]) -> int:
        """Register ``topic`` with a JSON Schema (its ``title`` names the schema); its id."""
        sid = self._writer.register_schema(
            name=str(schema["title"]), encoding="jsonschema", data=_dumps(schema)
        )
        return int(self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=sid, metadata={}
        ))

    def message(self, channel: int, log_time: int, doc: Mapping[str, Any], *,
                sequence: int = 0) -> None:
        """One message (compact JSON), publish time = log time."""
        t = max(0, int(log_time))
        self._writer.add_message(channel, log_time=t, data=_dumps(doc), publish_time=t,
                                 sequence=int(sequence) & 0xFFFFFFFF)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record."""
        self._writer.add_metadata(name, dict(data))


def _write_annotation(sink: JsonChannels, analysis: Analysis, *, start_ns: int) -> int:
    """The two annotation channels; returns the number of evidence messages."""
    a = sink.channel(ANALYSIS_TOPIC, analysis_json_schema())
    e = sink.channel(EVIDENCE_TOPIC, EVIDENCE_JSON_SCHEMA)
    sink.message(a, start_ns, analysis.to_json())
    docs = evidence_documents(analysis)
    for doc in docs:
        sink.message(e, doc["stamp_ns"], doc, sequence=doc["step"])
    return len(docs)


# --------------------------------------------------------------------------------------
# The raw MCAP copy.


@dataclass(frozen=True, slots=True)
class _Layout:
    chunked: bool
    compression: str
    chunk_size: int


def _scan_layout(handle: BinaryIO) -> _Layout:
    """The chunking of an MCAP file from its top-level record headers (bodies are skipped).

    Chunked with the first chunk's compression and the largest uncompressed chunk size as
    the threshold; unchunked when a message comes before any chunk. Parse problems just
    end the scan (the copy itself reports them).
    """
    handle.seek(0, os.SEEK_END)
    size = handle.tell()
    pos = len(MCAP_MAGIC)
    compression: str | None = None
    largest = 0
    head = struct.Struct("<BQ")
    fixed = struct.Struct("<QQQII")
    while pos + head.size <= size:
        handle.seek(pos)
        op, length = head.unpack(handle.read(head.size))
        body = pos + head.size
        if op == Opcode.CHUNK:
            raw = handle.read(fixed.size)
            if len(raw) < fixed.size:
                break
            _, _, usize, _, clen = fixed.unpack(raw)
            name = handle.read(clen) if clen <= 16 else b"?"
            if compression is None:
                compression = name.decode("utf-8", "replace")
            largest = max(largest, usize)
        elif op == Opcode.MESSAGE and compression is None:
            return _Layout(chunked=False, compression="", chunk_size=0)
        elif op in (Opcode.DATA_END, Opcode.FOOTER):
            break
        pos = body + length
    if compression is None:
        return _Layout(chunked=True, compression="zstd", chunk_size=_DEFAULT_CHUNK)
    if compression not in _COMPRESSION:
        compression = "zstd"
    return _Layout(chunked=True, compression=compression,
                   chunk_size=largest if largest > 0 else _DEFAULT_CHUNK)


def _describe(err: BaseException) -> str:
    text = " ".join(str(err).split())
    name = type(err).__name__
    if isinstance(err, PermissionError):
        return "permission denied"
    if name == "EndOfFile" or isinstance(err, EOFError):
        return f"truncated or corrupt MCAP ({name}{': ' + text if text else ''})"
    return f"corrupt or unreadable MCAP ({name}{': ' + text if text else ''})"


def _records(handle: BinaryIO, path: Path) -> Iterator[Any]:
    """Every record of the file in order, chunks opened; read errors become ReaderError."""
    errors = third_party_errors()
    reader = StreamReader(handle, emit_chunks=True, validate_crcs=True)
    it = iter(reader.records)
    while True:
        try:
            record = next(it)
            if isinstance(record, Chunk):
                inner = breakup_chunk(record, validate_crc=True)
        except StopIteration:
            return
        except errors as err:
            raise ReaderError(path, _describe(err)) from err
        if isinstance(record, Chunk):
            yield from inner
        else:
            yield record


class _Copier:
    def __init__(self, path: Path, out: _Output, layout: _Layout, *, library_suffix: bool) -> None:
        self.path = path
        self.out = out
        self.layout = layout
        self.library_suffix = library_suffix
        self.writer: Any = None
        self.header: Header | None = None
        self.schemas: dict[int, tuple[Schema, int]] = {}
        self.channels: dict[int, tuple[Channel, int]] = {}
        self.messages = 0
        self.attachments = 0
        self.metadata = 0
        self.start: int | None = None
        self.end: int | None = None

    def library(self) -> str:
        lib = self.header.library if self.header else ""
        if not self.library_suffix:
            return lib
        return f"{lib} + {LIBRARY}" if lib else LIBRARY

    def open(self) -> Any:
        if self.writer is None:
            if self.header is None:
                raise ReaderError(self.path, "corrupt MCAP (no header record)")
            kw: dict[str, Any] = {"use_chunking": self.layout.chunked}
            if self.layout.chunked:
                kw["chunk_size"] = self.layout.chunk_size
            self.writer = McapWriter(
                cast(Any, self.out), compression=_COMPRESSION[self.layout.compression],
                enable_crcs=True, enable_data_crcs=True, **kw,
            )
            self.writer.start(profile=self.header.profile, library=self.library())
        return self.writer

    def schema(self, rec: Schema) -> None:
        seen = self.schemas.get(rec.id)
        if seen is not None:
            old = seen[0]
            if (old.name, old.encoding, old.data) != (rec.name, rec.encoding, rec.data):
                raise ReaderError(self.path, f"corrupt MCAP (schema id {rec.id} redefined)")
            return
        new = self.open().register_schema(name=rec.name, encoding=rec.encoding, data=rec.data)
        self.schemas[rec.id] = (rec, int(new))

    def channel(self, rec: Channel) -> None:
        seen = self.channels.get(rec.id)
        if seen is not None:
            old = seen[0]
            if (old.topic, old.message_encoding, old.schema_id, old.metadata) != (
                rec.topic, rec.message_encoding, rec.schema_id, rec.metadata
            ):
                raise ReaderError(self.path, f"corrupt MCAP (channel id {rec.id} redefined)")
            return
        if rec.topic in (ANALYSIS_TOPIC, EVIDENCE_TOPIC):
            raise AnnotateError(self.path, f"already annotated (has a {rec.topic} channel); "
                                "annotate the original recording")
        if rec.schema_id == 0:
            schema_id = 0
        elif rec.schema_id in self.schemas:
            schema_id = self.schemas[rec.schema_id][1]
        else:
            raise ReaderError(self.path, f"corrupt MCAP (channel {rec.topic!r} refers to "
                              f"schema id {rec.schema_id}, not defined before it)")
        new = self.open().register_channel(
            topic=rec.topic, message_encoding=rec.message_encoding, schema_id=schema_id,
            metadata=dict(rec.metadata),
        )
        self.channels[rec.id] = (rec, int(new))

    def message(self, rec: Message) -> None:
        seen = self.channels.get(rec.channel_id)
        if seen is None:
            raise ReaderError(self.path, f"corrupt MCAP (message on channel id "
                              f"{rec.channel_id}, not defined before it)")
        self.writer.add_message(seen[1], log_time=rec.log_time, data=rec.data,
                                publish_time=rec.publish_time, sequence=rec.sequence)
        self.messages += 1
        t = rec.log_time
        self.start = t if self.start is None else min(self.start, t)
        self.end = t if self.end is None else max(self.end, t)

    def stats(self, bytes_read: int) -> CopyStats:
        return CopyStats(
            profile=self.header.profile if self.header else "",
            library=self.library(),
            chunked=self.layout.chunked,
            compression=self.layout.compression,
            chunk_size=self.layout.chunk_size,
            schemas=len(self.schemas),
            channels=len(self.channels),
            messages=self.messages,
            attachments=self.attachments,
            metadata=self.metadata,
            start_ns=self.start,
            end_ns=self.end,
            bytes_read=bytes_read,
        )


def _copy_into(
    path: Path,
    out: _Output,
    *,
    library_suffix: bool,
    extra: Callable[[JsonChannels, CopyStats], None] | None,
    progress: Callable[[str, int, int], None] | None,
) -> CopyStats:
    try:
        handle: BinaryIO = path.open("rb")
    except OSError as err:
        raise ReaderError(path, f"cannot read: {err.strerror or err}") from err
    with handle:
        try:
            layout = _scan_layout(handle)
            handle.seek(0)
            total = os.fstat(handle.fileno()).st_size
        except (OSError, struct.error) as err:
            raise ReaderError(path, _describe(err)) from err
        copier = _Copier(path, out, layout, library_suffix=library_suffix)
        in_data = True
        for rec in _records(handle, path):
            if isinstance(rec, Header):
                copier.header = rec
            elif not in_data:
                continue  # summary section: regenerated by the writer
            elif isinstance(rec, Schema):
                copier.schema(rec)
            elif isinstance(rec, Channel):
                copier.channel(rec)
            elif isinstance(rec, Message):
                copier.message(rec)
                if progress is not None and copier.messages % 4096 == 0:
                    progress("copy", handle.tell(), total)
            elif isinstance(rec, Attachment):
                copier.open().add_attachment(
                    create_time=rec.create_time, log_time=rec.log_time, name=rec.name,
                    media_type=rec.media_type, data=rec.data,
                )
                copier.attachments += 1
            elif isinstance(rec, Metadata):
                copier.open().add_metadata(rec.name, dict(rec.metadata))
                copier.metadata += 1
            elif isinstance(rec, DataEnd):
                in_data = False
        writer = copier.open()
        stats = copier.stats(total)
        if extra is not None:
            extra(JsonChannels(writer), stats)
        writer.finish()
        if progress is not None:
            progress("copy", total, total)
    return stats


def copy_mcap(
    source: str | Path,
    out: str | Path,
    *,
    force: bool = False,
    library_suffix: bool = True,
    extra: Callable[[JsonChannels, CopyStats], None] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> CopyStats:
    """Copy every record of the MCAP file ``source`` into a new MCAP ``out``, raw.

    Parameters
    ----------
    source, out:
        Input MCAP and output path (checked with :func:`check_output`).
    force:
        Replace an existing ``out``.
    library_suffix:
        Append `` + bgrerun <version>`` to the header's library.
    extra:
        Called as ``extra(channels, stats)`` after the copy, before the summary, to add
        channels, messages or metadata.
    progress:
        Called as ``progress("copy", bytes_done, bytes_total)`` now and then.

    Raises
    ------
    ReaderError
        The input is unreadable or corrupt (truncated, bad CRC, ...).
    AnnotateError
        The output is refused or cannot be written.
    """
    src, dst = Path(source), Path(out)
    check_output(src, dst, force=force)
    with _atomic(dst, force=force) as handle:
        return _copy_into(src, handle, library_suffix=library_suffix, extra=extra,
                          progress=progress)


def _sidecar(
    out: Path, *, force: bool, write: Callable[[JsonChannels], None]
) -> None:
    with _atomic(out, force=force) as handle:
        writer: Any = McapWriter(cast(Any, handle), compression=CompressionType.ZSTD,
                                 enable_crcs=True, enable_data_crcs=True)
        writer.start(profile="", library=LIBRARY)
        write(JsonChannels(writer))
        writer.finish()


def annotate(
    source: str | Path,
    out: str | Path,
    *,
    analysis: Analysis | None = None,
    force: bool = False,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
    progress: Callable[[str, int, int], None] | None = None,
) -> Annotated:
    """Analyse ``source`` (unless ``analysis`` is given) and write the annotated ``out``.

    An MCAP ``source`` is copied whole into ``out`` with the ``/bgrerun/analysis`` and
    ``/bgrerun/evidence`` channels added; for a ROS 1 bag or ROS 2 bag ``out`` is a sidecar
    MCAP with those channels only. The reader and scorer options are those of
    :func:`bgrerun.analyze` (with ``evidence=True``); a given
    ``analysis`` should have been computed with evidence, or the evidence channel is empty.

    Raises
    ------
    ReaderError
        The input is unreadable.
    ScoringError
        The input cannot be analysed.
    AnnotateError
        The output is refused or cannot be written, or the input is already annotated.
    """
    t0 = time.perf_counter()
    src, dst = Path(source), Path(out)
    check_output(src, dst, force=force)
    if analysis is None:
        from bgrerun.api import analyze

        done: Analysis = analyze(src, read=options.read_options(),
                                 score=options.score_options(evidence=True), progress=progress)
    else:
        done = analysis
    for topic in done.recording.provenance.topics:
        if topic.topic in (ANALYSIS_TOPIC, EVIDENCE_TOPIC):
            raise AnnotateError(src, f"already annotated (has a {topic.topic} channel); "
                                "annotate the original recording")
    try:
        digest = content_sha256(src)
        size = _size(src)
        container = sniff(src)
    except OSError as err:
        raise ReaderError(src, f"cannot read: {err.strerror or err}") from err
    source_meta = {
        "path": _text(str(src)),
        "name": _text(src.name),
        "sha256": digest,
        "sha256_of": "directory manifest" if src.is_dir() else "file",
        "size": str(size),
        "container": container,
        "bgrerun_version": __version__,
    }
    counted: list[int] = []
    prov_start = done.recording.provenance.start_ns

    def add(sink: JsonChannels, start_ns: int | None) -> int:
        fallback = prov_start
        if fallback is None and done.evidence is not None and done.evidence.stamps_ns.size:
            fallback = int(np.min(done.evidence.stamps_ns))
        start = start_ns if start_ns is not None else (fallback or 0)
        counted.append(_write_annotation(sink, done, start_ns=start))
        sink.metadata(SOURCE_METADATA, source_meta)
        return start

    starts: list[int] = []
    copied: CopyStats | None = None
    if container == "mcap":
        copied = copy_mcap(
            src, dst, force=force, progress=progress,
            extra=lambda sink, stats: starts.append(add(sink, stats.start_ns)),
        )
        kind = "copy"
    else:
        _sidecar(dst, force=force, write=lambda sink: starts.append(add(sink, prov_start)))
        kind = "sidecar"
    return Annotated(
        path=dst, source=src, kind=kind, copied=copied, analysis_time_ns=starts[0],
        evidence_messages=counted[0], source_sha256=digest, bytes=dst.stat().st_size,
        seconds=time.perf_counter() - t0,
    )
