"""MCAP files (any profile), read with a lean record walker instead of ``mcap``'s reader.

The file is streamed once, front to back, in blocks. Chunks are decompressed (zstd, lz4 or
none) through :func:`readers.sources.inflate.inflate`, bounded by the size their header
declares (itself refused when implausible), and their CRC checked; opcode 0x00 (outside the
spec's ranges: what a zeroed region reads as) and an empty record of a spec opcode end the
walk at once; inside a chunk the
Python loop only notes where each message record starts, and channel ids, log times and
payload offsets are then gathered with numpy and handed per channel to the sinks. The data
section CRC (DataEnd) and the summary CRC (Footer) are checked when the writer stored them,
and the file must end with the magic.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from readers.decode.vector import Buffer, gather
from readers.errors import ReaderError
from readers.msgtypes import normalise_type
from readers.sources.base import ChannelDesc, Progress, ScanResult, Select, Sink, TopicCounter
from readers.sources.inflate import InflateError, inflate

MAGIC = b"\x89MCAP0\r\n"
_REC = struct.Struct("<BQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_BLOCK = 1 << 22
_RUN = 1 << 14
_MAX_SUMMARY = 1 << 26  # summaries larger than this are CRC-checked, not compared

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_DATA_END = 0x0F
_NEEDED = frozenset({OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK,
                     OP_DATA_END})
"""Top-level records the scan reads; any other record larger than a block is skipped."""

_DT_U16 = np.dtype("<u2")
_DT_U64 = np.dtype("<u8")


def _bad_record(op: int) -> str:
    """Why a record header cannot be real: opcode 0x00 is outside the spec's ranges, and
    every record the spec defines (0x01-0x7F) has a non-empty body. Refusing these at once
    keeps a corrupt region from being walked 9 bytes at a time."""
    if op == 0:
        return "invalid record opcode 0x00"
    return f"empty record of opcode 0x{op:02x}"


def _string(buf: Buffer, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise ValueError("string length past the record end")
    (ln,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + ln > end:
        raise ValueError("string past the record end")
    return bytes(buf[pos : pos + ln]).decode("utf-8"), pos + ln


class _Walker:
    """State of one scan: schemas, channels, sinks, counts."""

    def __init__(self, path: Path, select: Select) -> None:
        self.path = path
        self.select = select
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, ChannelDesc] = {}
        self.sinks: dict[int, Sink | None] = {}
        self.counts: dict[int, int] = {}
        self.counter = TopicCounter()
        self.profile = ""
        self.encodings: dict[str, int] = {}
        self.chunks_seen: list[tuple[int, int, int]] = []  # (start, end log time, size)

    def fail(self, what: str) -> ReaderError:
        return ReaderError(self.path, what)

    # ------------------------------------------------------------------ records

    def schema(self, buf: Buffer, pos: int, end: int) -> None:
        (sid,) = _U16.unpack_from(buf, pos)
        name, p = _string(buf, pos + 2, end)
        encoding, p = _string(buf, p, end)
        if p + 4 > end:
            raise ValueError("schema data length past the record end")
        (ln,) = _U32.unpack_from(buf, p)
        if p + 4 + ln > end:
            raise ValueError("schema data past the record end")
        self.schemas.setdefault(sid, (name, encoding, bytes(buf[p + 4 : p + 4 + ln])))

    def channel(self, buf: Buffer, pos: int, end: int) -> None:
        if pos + 4 > end:
            raise ValueError("channel record too short")
        cid, sid = struct.unpack_from("<HH", buf, pos)
        topic, p = _string(buf, pos + 4, end)
        encoding, p = _string(buf, p, end)
        if cid in self.channels:
            return
        if sid != 0 and sid not in self.schemas:
            raise self.fail(f"channel {cid} ({topic}) refers to unknown schema {sid}")
        name, schema_enc, data = self.schemas.get(sid, ("", "", b""))
        desc = ChannelDesc(
            topic=topic,
            type=normalise_type(name),
            encoding=encoding,
            schema_name=name,
            schema_encoding=schema_enc,
            schema_data=data,
        )
        self.channels[cid] = desc
        self.counts[cid] = 0
        self.sinks[cid] = self.select(desc)

    def header(self, buf: Buffer, pos: int, end: int) -> None:
        self.profile, _ = _string(buf, pos, end)

    def messages(self, buf: Buffer, positions: list[int] | NDArray[np.int64]) -> None:
        """Dispatch the message records starting at ``positions`` of ``buf``."""
        if len(positions) == 0:
            return
        pos = np.asarray(positions, dtype=np.int64)
        lens = gather(buf, pos + 1, _DT_U64)[:, 0].astype(np.int64)
        short = lens < 22
        if bool(short.any()):
            raise self.fail(f"message record of {int(lens[np.argmax(short)])} bytes is too short")
        chans = gather(buf, pos + 9, _DT_U16)[:, 0].astype(np.int64)
        logs = gather(buf, pos + 15, _DT_U64)[:, 0].astype(np.int64)
        offs = pos + 31
        plen = lens - 22
        ids = np.unique(chans)
        for cid in ids.tolist():
            if cid not in self.channels:
                raise self.fail(f"message on unknown channel {cid}")
        self.counter.span(logs)
        for cid in ids.tolist():
            if ids.shape[0] == 1:
                o, n, t = offs, plen, logs
            else:
                mask = chans == cid
                o, n, t = offs[mask], plen[mask], logs[mask]
            self.counts[cid] += int(o.shape[0])
            sink = self.sinks[cid]
            if sink is not None:
                sink.feed(buf, o, n, t)

    def walk(self, buf: Buffer, start: int, end: int) -> None:
        """All records of a decompressed chunk.

        The loop notes message record offsets. Runs of equal-size message records (one
        type, frame ids of one length: the common case) are found with numpy: after two
        records of one size, the next offsets are predicted at a fixed stride and checked
        vectorised, so the Python loop only sees the records that break a run.
        """
        unpack = _REC.unpack_from
        runs: list[NDArray[np.int64]] = []
        singles: list[int] = []
        append = singles.append
        a = np.frombuffer(buf, dtype=np.uint8)
        pos = start
        limit = end - 9
        prev = -1
        backoff = 0
        message = OP_MESSAGE
        while pos <= limit:
            op, ln = unpack(buf, pos)
            if op == message:
                if ln == prev and backoff <= 0:
                    stride = 9 + ln
                    count = min((end - pos) // stride, _RUN)
                    if count >= 8:
                        cand = pos + stride * np.arange(count, dtype=np.int64)
                        ok = (a[cand] == message) & (
                            gather(buf, cand + 1, _DT_U64)[:, 0] == ln
                        )
                        good = count if bool(ok.all()) else int(np.argmin(ok))
                        if good > 1:
                            if singles:
                                runs.append(np.array(singles, dtype=np.int64))
                                singles.clear()
                            runs.append(cand[:good])
                            pos += stride * good
                            continue
                    backoff = 16
                backoff -= 1
                prev = ln
                append(pos)
            elif op == OP_SCHEMA:
                self.schema(buf, pos + 9, min(end, pos + 9 + ln))
            elif op == OP_CHANNEL:
                self.channel(buf, pos + 9, min(end, pos + 9 + ln))
            elif op == 0 or (ln == 0 and op < 0x80):
                raise self.fail(f"chunk records: {_bad_record(op)} at chunk offset {pos} "
                                "(a zeroed or corrupt region)")
            pos += 9 + ln
        if pos != end:
            raise self.fail("chunk records do not add up to the chunk size (corrupt chunk)")
        if singles:
            runs.append(np.array(singles, dtype=np.int64))
        if runs:
            self.messages(buf, np.concatenate(runs) if len(runs) > 1 else runs[0])

    def chunk(self, body: memoryview, offset: int) -> None:
        end = len(body)
        if end < 32:
            raise self.fail(f"chunk at offset {offset} is too short")
        t0, t1, usize, ucrc = struct.unpack_from("<QQQI", body, 0)
        self.chunks_seen.append((t0, t1, usize))
        compression, p = _string(body, 28, end)
        if p + 8 > end:
            raise self.fail(f"chunk at offset {offset} is truncated")
        (rlen,) = _U64.unpack_from(body, p)
        p += 8
        if p + rlen != end:
            raise self.fail(f"chunk at offset {offset}: records length does not match")
        if compression not in ("", "zstd", "lz4"):
            raise self.fail(f"chunk at offset {offset}: unsupported chunk compression "
                            f"{compression!r}")
        try:
            data = inflate(compression, body[p:end], declared=usize,
                           what=f"chunk at offset {offset}")
        except InflateError as err:
            raise self.fail(str(err)) from None
        if ucrc and zlib.crc32(data) != ucrc:
            raise self.fail(f"chunk at offset {offset}: CRC mismatch (corrupt data)")
        self.walk(data, 0, usize)

    def result(self) -> ScanResult:
        for cid, desc in self.channels.items():
            self.counter.add(desc, self.counts[cid])
        profile = self.profile
        if not profile:
            encs = {d.encoding for cid, d in self.channels.items() if self.counts[cid]}
            profile = encs.pop() if len(encs) == 1 else ""
        return ScanResult(
            profile=profile,
            topics=self.counter.topics(),
            start_ns=self.counter.start,
            end_ns=self.counter.end,
        )


class _Blocks:
    """Front-to-back buffered reading of the top-level records, with a running CRC."""

    def __init__(self, f: BinaryIO, size: int, path: Path) -> None:
        self.f = f
        self.size = size
        self.path = path
        self.buf = b""
        self.pos = 0
        self.base = len(MAGIC)  # file offset of buf[0]
        self.crc = zlib.crc32(MAGIC)
        self.crc_from = 0

    def offset(self) -> int:
        return self.base + self.pos

    def ensure(self, need: int, on_flush: Callable[[], None]) -> bool:
        """Make ``need`` bytes available at ``pos``; ``False`` at a clean end of file."""
        if len(self.buf) - self.pos >= need:
            return True
        on_flush()
        self.crc = zlib.crc32(memoryview(self.buf)[self.crc_from : self.pos], self.crc)
        rest = self.buf[self.pos :]
        self.base += self.pos
        want = max(_BLOCK, need - len(rest))
        more = self.f.read(want)
        self.buf = rest + more
        self.pos = 0
        self.crc_from = 0
        return len(self.buf) >= need

    def skip(self, n: int) -> None:
        """Consume ``n`` bytes from ``pos`` (they exist: the caller checked the file size),
        CRC included, reading past the buffer in blocks that are not kept."""
        self.crc = zlib.crc32(memoryview(self.buf)[self.crc_from : self.pos], self.crc)
        have = len(self.buf) - self.pos
        if n <= have:
            self.crc = zlib.crc32(memoryview(self.buf)[self.pos : self.pos + n], self.crc)
            self.pos += n
            self.crc_from = self.pos
            return
        self.crc = zlib.crc32(memoryview(self.buf)[self.pos :], self.crc)
        left = n - have
        self.base += len(self.buf)
        while left > 0:
            block = self.f.read(min(left, _BLOCK))
            if not block:
                raise ReaderError(self.path, "truncated MCAP file (inside a record)")
            self.crc = zlib.crc32(block, self.crc)
            left -= len(block)
            self.base += len(block)
        self.buf = b""
        self.pos = 0
        self.crc_from = 0

    def crc_upto(self, pos: int) -> int:
        return zlib.crc32(memoryview(self.buf)[self.crc_from : pos], self.crc)


class McapSource:
    """An MCAP file (ROS 2, ROS 1, JSON or protobuf payloads)."""

    container = "mcap"

    def __init__(self, path: Path) -> None:
        self.path = path

    def scan(self, select: Select, progress: Progress | None = None) -> ScanResult:
        """Stream the file; see the module docstring."""
        with open(self.path, "rb") as f:
            return scan_mcap(self.path, f, select, progress)


def scan_mcap(
    path: Path, f: BinaryIO, select: Select, progress: Progress | None = None
) -> ScanResult:
    """Scan an open MCAP file."""
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise ReaderError(path, "empty file (0 bytes)")
    head = f.read(len(MAGIC))
    if head != MAGIC:
        if MAGIC.startswith(head):
            raise ReaderError(path, "truncated MCAP file (incomplete magic)")
        raise ReaderError(path, "not an MCAP file (bad magic bytes)")
    walker = _Walker(path, select)
    blocks = _Blocks(f, size, path)
    pending: list[int] = []

    def flush() -> None:
        if pending:
            walker.messages(blocks.buf, pending)
            pending.clear()

    footer_seen = False
    summary = b""
    while True:
        if not blocks.ensure(9, flush):
            raise ReaderError(path, f"truncated MCAP file (ends at offset {blocks.offset()} "
                                    "without a footer)")
        start = blocks.offset()
        op, ln = _REC.unpack_from(blocks.buf, blocks.pos)
        if op == 0 or (ln == 0 and op < 0x80):
            raise ReaderError(path, f"corrupt MCAP file: {_bad_record(op)} at offset {start} "
                                    "(a zeroed or corrupt region)")
        if start + 9 + ln > size:
            raise ReaderError(
                path,
                f"truncated or corrupt MCAP file: record at offset {start} (opcode 0x{op:02x}) "
                f"claims {ln} bytes, past the end of the file ({size} bytes)",
            )
        if ln > _BLOCK and op not in _NEEDED:
            # an attachment, metadata or index record we do not read: CRC it in blocks
            # and skip it, never holding it (a video attachment can be gigabytes)
            flush()
            blocks.skip(9 + ln)
            continue
        if not blocks.ensure(9 + ln, flush):
            raise ReaderError(path, f"truncated MCAP file (record at offset {start})")
        p = blocks.pos + 9
        end = p + ln
        buf = blocks.buf
        if op == OP_MESSAGE:
            pending.append(blocks.pos)
        else:
            flush()
            if op == OP_CHUNK:
                walker.chunk(memoryview(buf)[p:end], start)
                if progress is not None:
                    progress(start + 9 + ln, size)
            elif op == OP_SCHEMA:
                walker.schema(buf, p, end)
            elif op == OP_CHANNEL:
                walker.channel(buf, p, end)
            elif op == OP_HEADER:
                walker.header(buf, p, end)
            elif op == OP_DATA_END:
                if ln < 4:
                    raise ReaderError(path, "corrupt DataEnd record")
                (want,) = _U32.unpack_from(buf, p)
                got = blocks.crc_upto(blocks.pos)
                if want and want != got:
                    raise ReaderError(path, "data section CRC mismatch (corrupt file)")
            elif op == OP_FOOTER:
                if ln < 20:
                    raise ReaderError(path, "corrupt footer record")
                summary_start, _summary_offset, summary_crc = struct.unpack_from(
                    "<QQI", buf, p
                )
                summary = _check_summary(path, f, summary_start=summary_start,
                                         summary_crc=summary_crc, footer_at=start)
                footer_seen = True
        blocks.pos = end
        if footer_seen:
            break
    f.seek(size - len(MAGIC))
    if start + 9 + ln + len(MAGIC) != size or f.read(len(MAGIC)) != MAGIC:
        raise ReaderError(path, "MCAP file does not end with the magic after its footer")
    if progress is not None:
        progress(size, size)
    result = walker.result()
    result.warnings.extend(_missing(walker, summary))
    return result


_OP_CHUNK_INDEX = 0x08
_OP_STATISTICS = 0x0B


def _missing(walker: _Walker, summary: bytes) -> list[str]:
    """What the summary section lists that the data section does not hold: chunks its
    chunk indexes name (by log time span and size) and messages its statistics count."""
    indexed: list[tuple[int, int, int]] = []
    stats_count: int | None = None
    pos = 0
    try:
        while pos + 9 <= len(summary):
            op, ln = _REC.unpack_from(summary, pos)
            body = pos + 9
            if body + ln > len(summary):
                break
            if op == _OP_CHUNK_INDEX and ln >= 40:
                t0, t1, _start, _length = struct.unpack_from("<QQQQ", summary, body)
                (map_len,) = _U32.unpack_from(summary, body + 32)
                p = body + 36 + map_len + 8
                (clen,) = _U32.unpack_from(summary, p)
                p += 4 + clen + 8
                (usize,) = _U64.unpack_from(summary, p)
                indexed.append((t0, t1, usize))
            elif op == _OP_STATISTICS and ln >= 8:
                (stats_count,) = _U64.unpack_from(summary, body)
            pos = body + ln
    except struct.error:
        return ["summary section unreadable past its chunk indexes (not used)"]
    out: list[str] = []
    seen = Counter(walker.chunks_seen)
    lost = []
    for c in indexed:
        if seen[c] > 0:
            seen[c] -= 1
        else:
            lost.append(c)
    if lost:
        span = f"log times {min(c[0] for c in lost)}..{max(c[1] for c in lost)} ns"
        out.append(f"{len(lost)} of the {len(indexed)} chunks the summary indexes are not in "
                   f"the file ({span}, {sum(c[2] for c in lost)} bytes uncompressed): "
                   "removed or lost, their messages are missing")
    held = sum(walker.counts.values())
    if stats_count is not None and stats_count > held:
        out.append(f"the summary counts {stats_count} messages, the file holds {held}: "
                   f"{stats_count - held} missing")
    return out


def _check_summary(
    path: Path, f: BinaryIO, *, summary_start: int, summary_crc: int, footer_at: int
) -> bytes:
    """The summary section (empty when there is none), its CRC checked when stored."""
    if not summary_start:
        return b""
    if summary_start > footer_at:
        raise ReaderError(path, "footer points past itself (corrupt footer)")
    here = f.tell()
    f.seek(summary_start)
    left = footer_at + 1 + 8 + 8 + 8 - summary_start
    crc = 0
    kept: list[bytes] = []
    keep = footer_at - summary_start <= _MAX_SUMMARY
    while left > 0:  # in blocks: a corrupt summary start costs no memory
        block = f.read(min(left, _BLOCK))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        if keep:
            kept.append(block)
        left -= len(block)
    f.seek(here)
    if summary_crc and crc != summary_crc:
        raise ReaderError(path, "summary section CRC mismatch (corrupt file)")
    return b"".join(kept)[: footer_at - summary_start]
