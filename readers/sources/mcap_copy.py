"""The raw MCAP record copier: every record of an MCAP file copied into a new one, never
decoded (what ``bgrerun annotate`` builds its copy on).

Copied: the header's profile, every schema (name, encoding, data), every channel (topic,
message encoding, metadata, schema), every message (channel, log time, publish time,
sequence, data bytes) in file order, every attachment and every metadata record. What
changes: schema and channel ids are renumbered 1, 2, ... in order of first appearance (the
mcap writer assigns them); chunk boundaries (the input's largest chunk size is the output's
chunk threshold, the first chunk's compression, zstd / lz4 / none, is the output's; an
unchunked input stays unchunked); the summary section and indexes are always written
complete and CRCs are on; an attachment or metadata record met while a chunk is being
filled is written before that chunk; the header's library gets `` + <library_suffix>``
appended when one is given. Records the Python mcap reader does not know (user opcodes
>= 0x80) are dropped; messages outside chunks in an otherwise chunked file go into chunks.

Read problems raise :class:`~readers.errors.ReaderError` naming the input; a channel on one
of ``refuse_topics`` raises :class:`RefusedTopic` (the caller words it).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, BinaryIO, cast

from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from readers.containers import MCAP_MAGIC
from readers.errors import ReaderError
from readers.third_party import third_party_errors

__all__ = ["CopyStats", "RefusedTopic", "copy_records"]

_DEFAULT_CHUNK = 1024 * 1024
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "": CompressionType.NONE,
}


class RefusedTopic(Exception):
    """The input has a channel on a topic the caller refused (``path``, ``topic``)."""

    def __init__(self, path: Path, topic: str) -> None:
        self.path = path
        self.topic = topic
        super().__init__(f"{path}: has a {topic} channel")


@dataclass(frozen=True, slots=True)
class CopyStats:
    """What :func:`copy_records` copied from the input (annotations not counted).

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
    def __init__(self, path: Path, out: IO[bytes], layout: _Layout, *,
                 library_suffix: str | None, refuse_topics: Collection[str]) -> None:
        self.path = path
        self.out = out
        self.layout = layout
        self.library_suffix = library_suffix
        self.refuse_topics = frozenset(refuse_topics)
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
        return f"{lib} + {self.library_suffix}" if lib else self.library_suffix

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
        if rec.topic in self.refuse_topics:
            raise RefusedTopic(self.path, rec.topic)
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


def copy_records(
    path: Path,
    out: IO[bytes],
    *,
    library_suffix: str | None = None,
    refuse_topics: Collection[str] = (),
    extra: Callable[[Any, CopyStats], None] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> CopyStats:
    """Copy every record of the MCAP file ``path`` into ``out`` (see the module's text).

    ``extra(writer, stats)`` is called after the copy, before the summary, with the
    ``mcap.writer.Writer`` to add channels, messages or metadata; ``progress("copy",
    bytes_done, bytes_total)`` now and then. Raises :class:`ReaderError` (the input is
    unreadable or corrupt), :class:`RefusedTopic`; write errors are ``out``'s own.
    """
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
        copier = _Copier(path, out, layout, library_suffix=library_suffix,
                         refuse_topics=refuse_topics)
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
            extra(writer, stats)
        writer.finish()
        if progress is not None:
            progress("copy", total, total)
    return stats
