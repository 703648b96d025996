"""ROS 1 bags (a record walker of our own) and ROS 2 bags (sqlite3 read directly; MCAP
storage through :mod:`readers.sources.mcap`).

ROS 1: a front-to-back walk of the bag's records (chunks none/bz2/lz4); each chunk's
payloads go to the vectorised decoders as one batch. ROS 2 sqlite3: the ``messages`` table is
read in bulk with ``apsw`` (the SQLite binding rosbags itself uses; read-only and
immutable, so the file is never touched), one scan of the table in row order, the blobs of
each batch joined into one buffer. Per-message zstd compression
(``compression_mode: message``) is undone per blob; file compression is undone into a
temporary copy.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sqlite3
import struct
import tempfile
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import apsw
import numpy as np
from numpy.typing import NDArray
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from readers.containers import ROSBAG1_MAGIC
from readers.decode.vector import Buffer
from readers.errors import CorruptRecord, ReaderError
from readers.msgtypes import normalise_type
from readers.records import I64
from readers.sources.base import (
    ChannelDesc,
    Progress,
    ScanResult,
    Select,
    Sink,
    TopicCounter,
)
from readers.sources.inflate import InflateError, inflate, inflate_file, inflate_zstd_blobs
from readers.sources.mcap import McapSource

BATCH = 32768
_MAX_METADATA = 16 << 20


def _text(path: Path, info: dict[str, Any], key: str) -> str:
    """A scalar of ``metadata.yaml`` as text; anything else (a list, a mapping, an alias
    to a huge nested structure) is refused rather than turned into text."""
    value = info.get(key)
    if value is None:
        return ""
    if not isinstance(value, str | int | float | bool):
        raise ReaderError(path, f"metadata.yaml: {key} is not a scalar "
                          f"({type(value).__name__})")
    return str(value)


_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
_OP_MSG = 2
_OP_BAG_HEADER = 3
_OP_INDEX = 4
_OP_CHUNK = 5
_OP_CHUNK_INFO = 6
_OP_CONNECTION = 7


def _fields(buf: Buffer, start: int, end: int) -> dict[bytes, bytes]:
    """The ``name=value`` fields of a ROS 1 bag record header."""
    out: dict[bytes, bytes] = {}
    pos = start
    while pos < end:
        if pos + 4 > end:
            raise CorruptRecord("record header field length cut off")
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + n > end:
            raise CorruptRecord("record header field runs past the header")
        name, sep, value = bytes(buf[pos : pos + n]).partition(b"=")
        if not sep:
            raise CorruptRecord("record header field without '='")
        out[name] = value
        pos += n
    return out


def _op(fields: dict[bytes, bytes]) -> int:
    op = fields.get(b"op")
    if op is None or len(op) != 1:
        raise CorruptRecord("record without an op field")
    return op[0]


def _u32(fields: dict[bytes, bytes], name: bytes) -> int:
    v = fields.get(name)
    if v is None or len(v) != 4:
        raise CorruptRecord(f"record field {name.decode()!r} missing or malformed")
    return int(_U32.unpack(v)[0])


def _field_spans(buf: Buffer, start: int, end: int) -> dict[bytes, tuple[int, int]]:
    """Where each field's value lies in a well-formed record header, relative to ``start``
    (``(start, end)``; the last of a repeated name, as :func:`_fields` keeps)."""
    out: dict[bytes, tuple[int, int]] = {}
    pos = start
    while pos < end:
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        name, _sep, _value = bytes(buf[pos : pos + n]).partition(b"=")
        out[name] = (pos - start + len(name) + 1, pos - start + n)
        pos += n
    return out


def _message_layout(data: Buffer, start: int, hl: int) -> tuple[NDArray[np.bool_], int, int] | None:
    """For a message record header at ``start`` (``hl`` bytes): which header bytes every
    message header of the same layout shares (field lengths and names, the op), and where
    its ``conn`` (4 bytes) and ``time`` (8 bytes) values start. ``None`` when it is not a
    well-formed message header (such records are read one by one)."""
    try:
        fields = _fields(data, start, start + hl)
    except CorruptRecord:
        return None
    op, conn, t = fields.get(b"op"), fields.get(b"conn"), fields.get(b"time")
    if op is None or len(op) != 1 or op[0] != _OP_MSG:
        return None
    if conn is None or len(conn) != 4 or t is None or len(t) != 8:
        return None
    spans = _field_spans(data, start, start + hl)
    fixed = np.ones(hl, dtype=bool)
    for name, (lo, hi) in spans.items():
        if name != b"op":
            fixed[lo:hi] = False
    return fixed, spans[b"conn"][0], spans[b"time"][0]


class Ros1BagSource:
    """A ROS 1 bag (version 2.0, chunks none/bz2/lz4), walked front to back.

    Chunks are read in file order (not in the index's time order, which re-reads chunks
    of interleaved bags); inside a chunk the walk notes each message's connection, time
    and payload span, and the payloads are handed to the sinks per connection. An
    unindexed bag reads the same way; connections come from the chunks and the index.
    """

    container = "ros1bag"

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, what: str) -> ReaderError:
        return ReaderError(self.path, what)

    def scan(self, select: Select, progress: Progress | None = None) -> ScanResult:
        """Stream the bag."""
        self.descs: dict[int, ChannelDesc] = {}
        self.sinks: dict[int, Sink | None] = {}
        self.counts: dict[int, int] = {}
        self.select = select
        self.counter = TopicCounter()
        self.infos: list[tuple[int, int, int]] = []  # the index's chunks
        self.seen: list[tuple[int, int, int]] = []  # the chunks walked
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            magic = f.read(len(ROSBAG1_MAGIC))
            if magic != ROSBAG1_MAGIC:
                raise self.fail("not a ROS 1 bag (version 2.0 magic missing)")
            pos = len(ROSBAG1_MAGIC)
            index_pos = 0
            first = True
            while pos < size:
                fields, data, end = self._record(f, pos, size)
                op = _op(fields)
                if first:
                    if op != _OP_BAG_HEADER:
                        raise self.fail("ROS 1 bag without a bag header record")
                    v = fields.get(b"index_pos")
                    index_pos = int.from_bytes(v, "little") if v and len(v) == 8 else 0
                    if index_pos and (index_pos < end or index_pos > size):
                        raise self.fail(f"bag header index position {index_pos} is outside "
                                        "the file (truncated or corrupt)")
                    first = False
                elif op == _OP_CHUNK:
                    compression = fields.get(b"compression", b"").decode("ascii")
                    if compression not in ("none", "bz2", "lz4"):
                        raise self.fail(f"chunk at offset {pos}: unsupported chunk "
                                        f"compression {compression!r}")
                    usize = _u32(fields, b"size")
                    try:
                        raw = inflate(compression, data, declared=usize,
                                      what=f"chunk at offset {pos}")
                    except InflateError as err:
                        raise self.fail(str(err)) from None
                    self._chunk(raw, pos)
                    if progress is not None:
                        progress(end, size)
                elif op == _OP_CONNECTION:
                    self._connection(fields, data)
                elif op == _OP_CHUNK_INFO:
                    self._chunk_info(fields, data)
                elif op == _OP_MSG:
                    self._messages(data_msgs=[(fields, data)])
                pos = end
            if first:
                raise self.fail("ROS 1 bag without a bag header record")
        for cid, desc in self.descs.items():
            self.counter.add(desc, self.counts.get(cid, 0))
        if progress is not None:
            progress(size, size)
        return ScanResult(
            profile="ros1",
            topics=self.counter.topics(),
            start_ns=self.counter.start,
            end_ns=self.counter.end,
            warnings=self._missing(),
        )

    def _chunk_info(self, fields: dict[bytes, bytes], data: Buffer) -> None:
        """A chunk info record of the index: the chunk's message time span and count."""
        t0, t1 = fields.get(b"start_time", b""), fields.get(b"end_time", b"")
        if len(t0) != 8 or len(t1) != 8:
            return
        s0, n0 = _TIME.unpack(t0)
        s1, n1 = _TIME.unpack(t1)
        total = sum(_U32.unpack_from(data, p + 4)[0] for p in range(0, len(data) - 7, 8))
        self.infos.append((s0 * 1_000_000_000 + n0, s1 * 1_000_000_000 + n1, total))

    def _missing(self) -> list[str]:
        """The chunks the index lists (by time span and message count) that the walk did
        not meet: cut out of the file, their messages missing."""
        seen = Counter(self.seen)
        lost = []
        for c in self.infos:
            if seen[c] > 0:
                seen[c] -= 1
            else:
                lost.append(c)
        if not lost:
            return []
        return [f"{len(lost)} of the {len(self.infos)} chunks the bag's index lists are not in "
                f"the file (stamps {min(c[0] for c in lost)}..{max(c[1] for c in lost)} ns, "
                f"{sum(c[2] for c in lost)} messages): removed or lost, their messages are "
                "missing"]

    def _record(self, f: BinaryIO, pos: int, size: int) -> tuple[dict[bytes, bytes], bytes, int]:
        f.seek(pos)
        head = f.read(4)
        if len(head) < 4:
            raise self.fail(f"truncated ROS 1 bag (record at offset {pos})")
        (hl,) = _U32.unpack(head)
        if pos + 8 + hl > size:
            raise self.fail(f"truncated or corrupt ROS 1 bag: record header at offset {pos} "
                            f"claims {hl} bytes past the end of the file")
        header = f.read(hl + 4)
        fields = _fields(header, 0, hl)
        (dl,) = _U32.unpack_from(header, hl)
        end = pos + 8 + hl + dl
        if end > size:
            raise self.fail(f"truncated or corrupt ROS 1 bag: record at offset {pos} claims "
                            f"{dl} data bytes past the end of the file")
        data = f.read(dl)
        return fields, data, end

    def _connection(self, fields: dict[bytes, bytes], data: Buffer) -> None:
        cid = _u32(fields, b"conn")
        if cid in self.descs:
            return
        topic = fields.get(b"topic", b"").decode("utf-8")
        info = _fields(data, 0, len(data))
        type_name = info.get(b"type", b"").decode("utf-8")
        desc = ChannelDesc(
            topic=topic,
            type=normalise_type(type_name),
            encoding="ros1",
            schema_name=type_name,
            schema_encoding="ros1msg",
            schema_data=info.get(b"message_definition", b""),
        )
        self.descs[cid] = desc
        self.counts[cid] = 0
        self.sinks[cid] = self.select(desc)

    def _chunk(self, data: Buffer, at: int) -> None:
        """One chunk: a walk that only reads the record lengths, then the headers parsed as
        arrays, one layout at a time (a topic's message headers share theirs: same field
        names and lengths, only ``conn`` and ``time`` differ); headers of any other layout,
        connection records and anything malformed, one by one as before, in file order."""
        n = len(data)
        starts: list[int] = []
        hls: list[int] = []
        dls: list[int] = []
        unpack = _U32.unpack_from
        pos = 0
        walk_error: ReaderError | None = None
        try:
            while pos < n:
                if pos + 4 > n:
                    raise self.fail(f"chunk at offset {at}: record cut off")
                (hl,) = unpack(data, pos)
                he = pos + 4 + hl
                if he + 4 > n:
                    raise self.fail(f"chunk at offset {at}: record header runs past the chunk")
                (dl,) = unpack(data, he)
                de = he + 4 + dl
                if de > n:
                    raise self.fail(f"chunk at offset {at}: record data runs past the chunk")
                starts.append(pos)
                hls.append(hl)
                dls.append(dl)
                pos = de
        except ReaderError as err:
            walk_error = err  # raised after the records before it (their errors come first)
        st = np.array(starts, dtype=np.int64)
        hl_a = np.array(hls, dtype=np.int64)
        dl_a = np.array(dls, dtype=np.int64)
        m = int(st.shape[0])
        conn = np.zeros(m, dtype=np.int64)
        when = np.zeros(m, dtype=np.int64)
        is_msg = np.zeros(m, dtype=bool)
        one_by_one: list[int] = []
        arr = np.frombuffer(data, dtype=np.uint8)
        for hl in np.unique(hl_a).tolist():
            idx = np.flatnonzero(hl_a == hl)
            layout = _message_layout(data, int(st[idx[0]]) + 4, hl) if walk_error is None else None
            if layout is None:
                one_by_one += idx.tolist()
                continue
            fixed, c0, t0 = layout
            rows = arr[(st[idx] + 4)[:, None] + np.arange(hl, dtype=np.int64)]
            ok = (rows[:, fixed] == rows[0, fixed]).all(axis=1)
            good = idx[ok]
            rows = rows[ok]
            conn[good] = np.ascontiguousarray(rows[:, c0 : c0 + 4]).view("<u4").ravel()
            secs = np.ascontiguousarray(rows[:, t0 : t0 + 8]).view("<u4").reshape(-1, 2)
            when[good] = secs[:, 0].astype(np.int64) * 1_000_000_000 + secs[:, 1]
            is_msg[good] = True
            one_by_one += idx[~ok].tolist()
        for i in sorted(one_by_one):
            hs = int(st[i]) + 4
            he = hs + int(hl_a[i])
            fields = _fields(data, hs, he)
            op = _op(fields)
            if op == _OP_MSG:
                conn[i] = _u32(fields, b"conn")
                t = fields.get(b"time")
                if t is None or len(t) != 8:
                    raise self.fail(f"chunk at offset {at}: message without a valid time")
                sec, nsec = _TIME.unpack(t)
                when[i] = sec * 1_000_000_000 + nsec
                is_msg[i] = True
            elif op == _OP_CONNECTION:
                self._connection(fields, memoryview(data)[he + 4 : he + 4 + int(dl_a[i])])
        if walk_error is not None:
            raise walk_error
        msgs = np.flatnonzero(is_msg)
        if not msgs.shape[0]:
            return
        t_all = when[msgs]
        self.seen.append((int(t_all.min()), int(t_all.max()), int(t_all.shape[0])))
        self._dispatch(data, conn[msgs], t_all, st[msgs] + 8 + hl_a[msgs], dl_a[msgs])

    def _messages(self, data_msgs: list[tuple[dict[bytes, bytes], bytes]]) -> None:
        for fields, payload in data_msgs:
            t = fields.get(b"time", b"")
            if len(t) != 8:
                raise self.fail("message without a valid time")
            sec, nsec = _TIME.unpack(t)
            self._dispatch(payload, np.array([_u32(fields, b"conn")], dtype=np.int64),
                           np.array([sec * 1_000_000_000 + nsec], dtype=np.int64),
                           np.zeros(1, dtype=np.int64),
                           np.array([len(payload)], dtype=np.int64))

    def _dispatch(self, buf: Buffer, c: I64, t: I64, o: I64, ln: I64) -> None:
        if not c.shape[0]:
            return
        self.counter.span(t)
        ids = np.unique(c).tolist()
        for cid in ids:
            if cid not in self.descs:
                raise self.fail(f"message on unknown connection {cid}")
        for cid in ids:
            if len(ids) == 1:
                sel = (o, ln, t)
            else:
                m = c == cid
                sel = (o[m], ln[m], t[m])
            self.counts[cid] += int(sel[0].shape[0])
            sink = self.sinks[cid]
            if sink is not None:
                sink.feed(buf, sel[0], sel[1], sel[2])


# ---------------------------------------------------------------------------- ROS 2


def _connect(path: Path) -> apsw.Connection:
    uri = f"{path.resolve().as_uri()}?mode=ro&immutable=1"
    return apsw.Connection(uri, flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI)


_PIECE_BYTES = 32 << 20
"""Inflated bytes handed to the sinks at a time (per-message compression): each blob is
bounded on its own, and a batch is cut once its blobs add up to this, so that many small
blobs that each inflate to the 1 MiB floor cannot add up to gigabytes."""


def _pieces(
    report: Path, batch: list[tuple[Any, ...]], first: int, compressed: bool
) -> Iterator[tuple[tuple[Any, ...], tuple[Any, ...], tuple[Buffer, ...]]]:
    """``(topic ids, stamps, blobs)`` of a batch of rows, blobs inflated when
    ``compressed``, in pieces of at most about :data:`_PIECE_BYTES` inflated bytes."""
    tids, stamps, blobs = zip(*batch, strict=True)
    if not compressed:
        yield tids, stamps, blobs
        return
    start = 0
    while start < len(blobs):
        rest = stamps[start:]
        at = first + start

        def what(i: int, rest: tuple[Any, ...] = rest, at: int = at) -> str:
            return f"message {at + i} (stamp {rest[i]})"

        try:
            out = inflate_zstd_blobs(blobs[start:], what, max_total=_PIECE_BYTES)
        except InflateError as err:
            raise ReaderError(report, str(err)) from None
        stop = start + len(out)
        yield tids[start:stop], stamps[start:stop], tuple(out)
        start = stop


def scan_db3(
    path: Path,
    report: Path,
    select: Select,
    counter: TopicCounter,
    *,
    message_compression: bool = False,
    progress: Progress | None = None,
) -> None:
    """Scan one rosbag2 sqlite3 database into ``counter`` and the sinks.

    ``report`` is the path named in errors (the bag directory or the ``.db3``).
    """
    con = _connect(path)
    try:
        cur = con.cursor()
        tables = {r[0] for r in cur.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise ReaderError(report, "sqlite3 database without rosbag2 topics/messages tables")
        rows: list[tuple[Any, ...]] = list(
            cur.execute("SELECT id, name, type, serialization_format FROM topics")
        )
        span: list[tuple[Any, ...]] = list(
            cur.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages")
        )
        lo, hi = span[0] if span else (None, None)
        counter.span_values(None if lo is None else int(lo), None if hi is None else int(hi))
        defs: dict[str, str] = {}
        if "message_definitions" in tables:
            with contextlib.suppress(apsw.Error):
                defs = {
                    str(k): str(v)
                    for k, v in cur.execute(
                        "SELECT topic_type, encoded_message_definition FROM message_definitions"
                    )
                }
        selected: dict[int, Sink] = {}
        descs: dict[int, ChannelDesc] = {}
        for tid, name, type_name, fmt in rows:
            desc = ChannelDesc(
                topic=str(name),
                type=normalise_type(str(type_name)),
                encoding=str(fmt),
                schema_name=str(type_name),
                schema_encoding="ros2msg",
                schema_data=defs.get(str(type_name), "").encode(),
            )
            descs[int(tid)] = desc
            sink = select(desc)
            if sink is not None:
                selected[int(tid)] = sink
        total = 0
        counts: dict[int, int] = dict.fromkeys(descs, 0)
        done = 0
        if selected:
            where = ""
            if len(selected) < len(rows):
                where = f" WHERE topic_id IN ({', '.join(str(t) for t in selected)})"
            q = con.execute(f"SELECT topic_id, timestamp, data FROM messages{where} ORDER BY id")
            while True:
                batch = list(itertools.islice(q, BATCH))
                if not batch:
                    break
                for tids, stamps, blobs in _pieces(report, batch, done, message_compression):
                    n = len(blobs)
                    try:  # sqlite3 is typed per value: a damaged row may hold NULL or text
                        lengths = np.fromiter(map(len, blobs), dtype=np.int64, count=n)
                        buf = b"".join(blobs)
                        tid = np.fromiter(tids, dtype=np.int64, count=n)
                        ts = np.fromiter(stamps, dtype=np.int64, count=n)
                    except (TypeError, ValueError, OverflowError) as err:
                        raise ReaderError(report, "malformed row in the messages table "
                                          f"(a topic id, stamp or data of the wrong type: "
                                          f"{err})") from None
                    offsets = np.zeros(n, dtype=np.int64)
                    np.cumsum(lengths[:-1], out=offsets[1:])
                    ids = np.unique(tid).tolist()
                    for t in ids:
                        if t not in selected:
                            raise ReaderError(report, f"message of unknown topic id {t}")
                        if len(ids) == 1:
                            counts[t] += n
                            selected[t].feed(buf, offsets, lengths, ts)
                        else:
                            m = tid == t
                            counts[t] += int(m.sum())
                            selected[t].feed(buf, offsets[m], lengths[m], ts[m])
                    done += n
                    if progress is not None:
                        progress(done, max(done, total))
        others = [t for t in descs if t not in selected]
        if others:
            # counts of the other topics: one GROUP BY scan that does not read the blobs
            q = con.execute(
                "SELECT topic_id, COUNT(*) FROM messages WHERE topic_id IN "
                f"({', '.join(str(t) for t in others)}) GROUP BY topic_id"
            )
            counts.update({int(t): int(c) for t, c in q})
        for tid, desc in descs.items():
            counter.add(desc, counts.get(tid, 0))
    finally:
        con.close()


class Ros2Db3Source:
    """One rosbag2 sqlite3 database given directly (``x.db3``, no metadata needed)."""

    container = "ros2bag"

    def __init__(self, path: Path) -> None:
        self.path = path

    def scan(self, select: Select, progress: Progress | None = None) -> ScanResult:
        """Scan the database (honouring per-message compression if a ``metadata.yaml``
        beside it says so)."""
        counter = TopicCounter()
        compressed = False
        if (self.path.parent / "metadata.yaml").is_file():
            info = _metadata(self.path.parent)
            mode = _text(self.path, info, "compression_mode").lower()
            compressed = mode == "message" and _text(self.path, info,
                                                     "compression_format") == "zstd"
        scan_db3(self.path, self.path, select, counter, message_compression=compressed,
                 progress=progress)
        return ScanResult("sqlite3", counter.topics(), counter.start, counter.end)


def _metadata(path: Path) -> dict[str, Any]:
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise ReaderError(path, "ROS 2 bag directory without metadata.yaml")
    if meta.stat().st_size > _MAX_METADATA:
        raise ReaderError(path, f"metadata.yaml is over {_MAX_METADATA >> 20} MiB: not a "
                          "rosbag2 metadata file")
    try:
        doc = YAML(typ="safe").load(meta.read_text(encoding="utf-8"))
    except (YAMLError, UnicodeDecodeError) as err:
        raise ReaderError(path, f"metadata.yaml is not valid YAML: {err}") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise ReaderError(path, "metadata.yaml has no rosbag2_bagfile_information")
    info: dict[str, Any] = doc["rosbag2_bagfile_information"]
    return info


@contextlib.contextmanager
def _decompressed(bag: Path, files: list[Path], fmt: str) -> Iterator[list[Path]]:
    """File-compressed bag files, inflated (bounded: :func:`inflate_file`) into a temporary
    directory that is removed afterwards."""
    if fmt != "zstd":
        raise ReaderError(bag, f"unsupported compression format {fmt!r}")
    with tempfile.TemporaryDirectory(prefix="bgrerun-") as tmp:
        out: list[Path] = []
        for f in files:
            target = Path(tmp) / (f.stem if f.suffix == ".zstd" else f.name)
            try:
                with f.open("rb") as src, target.open("wb") as dst:
                    inflate_file(fmt, src, dst, compressed=os.fstat(src.fileno()).st_size,
                                 what=f.name)
            except InflateError as err:
                raise ReaderError(bag, str(err)) from None
            except OSError as err:
                raise ReaderError(bag, f"{f.name}: cannot inflate ({err.strerror or err})"
                                  ) from None
            out.append(target)
        yield out


def _as_input(bag: Path, inflated: Path, original: Path, err: BaseException) -> ReaderError:
    """An error met reading the temporary inflated copy of ``original``, said of the input
    (the temporary file is gone by the time anyone reads the message)."""
    if isinstance(err, ReaderError):
        what = err.what
    elif isinstance(err, apsw.Error | sqlite3.Error):
        what = f"unreadable sqlite3 database ({' '.join(str(err).split())})"
    else:
        what = f"corrupt or unreadable ({type(err).__name__}: {' '.join(str(err).split())})"
    what = what.replace(str(inflated), original.name)
    topic = err.topic if isinstance(err, ReaderError) else None
    return ReaderError(bag, f"{original.name} (inflated from zstd): {what}", topic=topic)


class Ros2BagSource:
    """A rosbag2 directory with ``metadata.yaml`` (sqlite3 or MCAP storage)."""

    container = "ros2bag"

    def __init__(self, path: Path) -> None:
        self.path = path
        self.info = _metadata(path)
        storage = _text(path, self.info, "storage_identifier")
        if storage not in ("sqlite3", "mcap"):
            raise ReaderError(path, f"unsupported rosbag2 storage {storage!r}")
        self.storage = str(storage)
        files = self.info.get("relative_file_paths")
        if not isinstance(files, list) or not files:
            raise ReaderError(path, "metadata.yaml lists no relative_file_paths")
        if not all(isinstance(f, str) for f in files):
            raise ReaderError(path, "metadata.yaml: relative_file_paths holds non-strings")
        self.files = [path / Path(str(f)).name for f in files]
        missing = [f.name for f in self.files if not f.is_file()]
        if missing:
            raise ReaderError(path, f"bag files listed in metadata.yaml are missing: {missing}")
        mode = _text(path, self.info, "compression_mode").lower()
        self.compression_mode = "" if mode in ("", "none") else mode
        self.compression_format = _text(path, self.info, "compression_format")
        if self.compression_mode not in ("", "file", "message"):
            raise ReaderError(path, f"unsupported compression mode {mode!r}")
        if self.compression_mode and self.compression_format != "zstd":
            raise ReaderError(path, f"unsupported compression {self.compression_format!r}")

    def scan(self, select: Select, progress: Progress | None = None) -> ScanResult:
        """Scan every storage file in order."""
        if self.compression_mode != "file":
            return self._scan(self.files, select, progress)
        from readers.api import third_party_errors  # lazy: readers.api imports this module

        with _decompressed(self.path, self.files, self.compression_format) as files:
            caught: tuple[type[BaseException], ...] = (ReaderError, *third_party_errors())
            try:
                return self._scan(files, select, progress)
            except caught as err:
                inflated = next((f for f in files if str(f) in str(err)), files[0])
                original = self.files[files.index(inflated)]
                raise _as_input(self.path, inflated, original, err) from None

    def _scan(self, files: list[Path], select: Select, progress: Progress | None
              ) -> ScanResult:
        if self.storage == "sqlite3":
            counter = TopicCounter()
            for f in files:
                scan_db3(
                    f,
                    self.path,
                    select,
                    counter,
                    message_compression=self.compression_mode == "message",
                    progress=progress,
                )
            return ScanResult("sqlite3", counter.topics(), counter.start, counter.end)
        if self.compression_mode == "message":
            raise ReaderError(self.path, "per-message compression of MCAP storage is not "
                              "supported")
        merged = TopicCounter()
        shared: dict[tuple[str, str, str], Sink | None] = {}

        def select_once(desc: ChannelDesc) -> Sink | None:
            key = (desc.topic, desc.type, desc.encoding)
            if key not in shared:
                shared[key] = select(desc)
            return shared[key]

        for f in files:
            res = McapSource(f).scan(select_once, progress)
            for t in res.topics:
                merged.add(ChannelDesc(t.topic, t.type, t.encoding), t.count)
            merged.span_values(res.start_ns, res.end_ns)
        return ScanResult("mcap", merged.topics(), merged.start, merged.end)
