"""Helpers of the annotate tests: a hand-built MCAP "zoo" of awkward records, raw dumps read
with ``mcap``'s own reader, the real data."""

from __future__ import annotations

import hashlib
import os
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.frame
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

ROOT = Path(__file__).resolve().parents[2]
MAGIC = b"\x89MCAP0\r\n"
ANNOTATION_TOPICS = ("/bgrerun/analysis", "/bgrerun/evidence")


def real_data() -> Path | None:
    """``$BGRERUN_REAL_DATA`` or ``<project root>/../shared/data/real``, if present."""
    env = os.environ.get("BGRERUN_REAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data" / "real"
    return base if base.is_dir() else None


def real_file(rel: str) -> Path:
    """A file of the real data, or skip with the reason."""
    base = real_data()
    if base is None:
        pytest.skip("real data absent: set BGRERUN_REAL_DATA or provide ../shared/data/real")
    path = base / rel
    if not path.exists():
        pytest.skip(f"real data file {rel} absent from {base}")
    return path


# --------------------------------------------------------------------------------------
# Raw dumps through mcap's reader (no decoding).

SchemaKey = tuple[str, str, bytes]
ChannelKey = tuple[str, str, tuple[tuple[str, str], ...], SchemaKey | None]


@dataclass
class Dump:
    """Everything a recording holds, without ids (channels and schemas by content)."""

    profile: str
    library: str
    schemas: list[SchemaKey]  # first appearance order, one per schema id
    channels: list[ChannelKey]  # first appearance order, one per channel id
    channel_ids: list[int]
    schema_ids: list[int]
    messages: list[tuple[ChannelKey, int, int, int, bytes]]  # file order
    messages_by_time: list[tuple[ChannelKey, int, int, int, bytes]]
    attachments: list[tuple[str, str, bytes, int, int]]
    metadata: list[tuple[str, dict[str, str]]]

    def without(self, topics: tuple[str, ...]) -> Dump:
        """The dump with the channels (and their schemas, messages) of ``topics`` left out."""
        keep = [c for c in self.channels if c[0] not in topics]
        used = {c[3] for c in self.channels if c[0] in topics} - {c[3] for c in keep}
        return Dump(
            profile=self.profile,
            library=self.library,
            schemas=[s for s in self.schemas if s not in used],
            channels=keep,
            channel_ids=[],
            schema_ids=[],
            messages=[m for m in self.messages if m[0][0] not in topics],
            messages_by_time=[m for m in self.messages_by_time if m[0][0] not in topics],
            attachments=self.attachments,
            metadata=self.metadata,
        )


def _schema_key(s: Schema | None) -> SchemaKey | None:
    return None if s is None else (s.name, s.encoding, bytes(s.data))


def dump(path: Path) -> Dump:
    """Read ``path`` raw with ``mcap`` (CRCs validated)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with path.open("rb") as f:
        for rec in StreamReader(f, validate_crcs=True).records:
            if isinstance(rec, Schema):
                schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                channels.setdefault(rec.id, rec)

    def ckey(ch: Channel) -> ChannelKey:
        schema = schemas.get(ch.schema_id) if ch.schema_id else None
        return (ch.topic, ch.message_encoding, tuple(sorted(ch.metadata.items())),
                _schema_key(schema))

    def messages(order: bool) -> list[tuple[ChannelKey, int, int, int, bytes]]:
        with path.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            return [
                (ckey(ch), m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _, ch, m in reader.iter_messages(log_time_order=order)
            ]

    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        attachments = [(a.name, a.media_type, bytes(a.data), a.create_time, a.log_time)
                       for a in reader.iter_attachments()]
    with path.open("rb") as f:
        metadata = [(m.name, dict(m.metadata)) for m in make_reader(f).iter_metadata()]
    return Dump(
        profile=header.profile,
        library=header.library,
        schemas=[(s.name, s.encoding, bytes(s.data)) for s in schemas.values()],
        channels=[ckey(c) for c in channels.values()],
        channel_ids=list(channels),
        schema_ids=list(schemas),
        messages=messages(False),
        messages_by_time=messages(True),
        attachments=attachments,
        metadata=metadata,
    )


def chunk_compressions(path: Path) -> tuple[set[str], int]:
    """The compressions of the file's chunks, and how many top-level messages it has."""
    seen: set[str] = set()
    top = 0
    with path.open("rb") as f:
        for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
            if isinstance(rec, Chunk):
                seen.add(rec.compression)
            elif isinstance(rec, Message):
                top += 1
    return seen, top


def tree_state(path: Path) -> list[tuple[str, str, int, int]]:
    """(relative path, sha256, size, mtime_ns) of a file or of every file under a directory."""
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    out = []
    for q in files:
        if q.is_file():
            st = q.stat()
            rel = q.relative_to(path).as_posix() if path.is_dir() else q.name
            out.append((rel, hashlib.sha256(q.read_bytes()).hexdigest(), st.st_size,
                        st.st_mtime_ns))
    return out


def leftovers(directory: Path) -> list[str]:
    """Temporary files left in ``directory``."""
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


# --------------------------------------------------------------------------------------
# A hand-built MCAP with awkward records (ids not 1..n, channel id 0, two channels on one
# topic, schemaless channel, attachments and metadata between chunks, messages out of
# log-time order, extreme sequence numbers, empty and binary payloads).


def _record(rec: Any) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return bytes(b.end())


def _chunk(records: list[Any], compression: str) -> bytes:
    inner = b"".join(_record(r) for r in records)
    if compression == "zstd":
        data = zstandard.ZstdCompressor().compress(inner)
    elif compression == "lz4":
        data = lz4.frame.compress(inner)
    else:
        data = inner
    times = [r.log_time for r in records if isinstance(r, Message)]
    return _record(Chunk(
        compression=compression, data=data,
        message_start_time=min(times, default=0), message_end_time=max(times, default=0),
        uncompressed_crc=zlib.crc32(inner), uncompressed_size=len(inner),
    ))


def write_zoo(path: Path, *, compression: str = "zstd", chunked: bool = True) -> Path:
    """Write the zoo MCAP (no summary section; data section CRC set)."""
    blob = bytes(range(256)) * 3
    thing = Schema(id=7, name="zoo.Thing", encoding="jsonschema", data=b'{"type":"object"}')
    other = Schema(id=3, name="zoo.Blob", encoding="ros2msg", data=b"uint8[] data")
    twin = Schema(id=9, name="zoo.Thing", encoding="jsonschema", data=b'{"type":"object"}')
    ch_a = Channel(id=0, topic="/a", message_encoding="json", schema_id=7,
                   metadata={"k": "v", "empty": ""})
    ch_b = Channel(id=42, topic="/a", message_encoding="cdr", schema_id=3, metadata={})
    ch_raw = Channel(id=5, topic="/raw", message_encoding="json", schema_id=0,
                     metadata={"latching": "1"})
    ch_twin = Channel(id=6, topic="/twin", message_encoding="json", schema_id=9, metadata={})

    def msg(ch: Channel, log: int, pub: int, seq: int, data: bytes) -> Message:
        return Message(channel_id=ch.id, log_time=log, publish_time=pub, sequence=seq,
                       data=data)

    first = [other, ch_a, ch_b, ch_raw,
             msg(ch_a, 1_000, 990, 0, b'{"x":1}'),
             msg(ch_b, 500, 2_000, 2**32 - 1, blob),
             msg(ch_raw, 1_000, 1_000, 7, b""),
             msg(ch_a, 1_000, 0, 1, b'{"x":2}')]
    second = [twin, ch_twin,
              msg(ch_twin, 0, 0, 0, b"{}"),
              msg(ch_b, 3_000_000_000, 3, 12, blob[::-1]),
              msg(ch_a, 2_000, 2_000, 2, b'{"x":3}'),
              msg(ch_raw, 1_500, 1_400, 8, b"\x00\xff")]
    att1 = Attachment(create_time=5, log_time=10, name="calib.yaml",
                      media_type="application/yaml", data=b"fx: 500\nfy: 500\n")
    att2 = Attachment(create_time=0, log_time=2**40, name="blob.bin",
                      media_type="application/octet-stream", data=blob)
    att3 = Attachment(create_time=1, log_time=1, name="", media_type="", data=b"")
    meta1 = Metadata(name="robot", metadata={"name": "r2", "empty": ""})
    meta2 = Metadata(name="robot", metadata={})
    meta3 = Metadata(name="notes", metadata={"text": "héllo\nworld"})

    body = MAGIC + _record(Header(profile="zoo", library="hand-written zoo 1.0"))
    body += _record(thing) + _record(att1) + _record(meta1)
    if chunked:
        body += _chunk(first, compression) + _record(att2) + _record(meta2)
        body += _chunk(second, compression)
    else:
        body += b"".join(_record(r) for r in first) + _record(att2) + _record(meta2)
        body += b"".join(_record(r) for r in second)
    body += _record(att3) + _record(meta3)
    body += _record(DataEnd(data_section_crc=zlib.crc32(body)))
    body += _record(Footer(summary_start=0, summary_offset_start=0, summary_crc=0)) + MAGIC
    path.write_bytes(body)
    return path


# --------------------------------------------------------------------------------------
# Synthetic SfM recordings and one analysis of them.


@dataclass
class Base:
    """A 60-frame street scene, written as MCAP ROS 2, and its analysis with evidence."""

    segments: Any
    mcap: Path
    analysis: Any


# --------------------------------------------------------------------------------------
# JSON Schema validation: the ``jsonschema`` package (a dev dependency) when installed, else
# a small validator of the keywords the bgrerun schemas use, so the checks always run.

_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,), "array": (list,), "string": (str,), "boolean": (bool,),
    "integer": (int,), "number": (int, float), "null": (type(None),),
}
_KNOWN = {"$schema", "$id", "$defs", "$ref", "title", "description", "type", "const",
          "required", "properties", "additionalProperties", "items", "minimum", "maximum"}


def _errors(doc: Any, schema: dict[str, Any], root: dict[str, Any], at: str) -> list[str]:
    unknown = set(schema) - _KNOWN
    if unknown:
        return [f"{at}: keyword(s) {sorted(unknown)} not supported by the fallback validator"]
    if "$ref" in schema:
        ref = schema["$ref"]
        assert ref.startswith("#/$defs/"), ref
        return _errors(doc, root["$defs"][ref.split("/")[-1]], root, at)
    out: list[str] = []
    if "type" in schema:
        kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        ok = any(isinstance(doc, _JSON_TYPES[k]) and not (
            isinstance(doc, bool) and k in ("integer", "number")) for k in kinds)
        if not ok:
            return [f"{at}: {doc!r} is not of type {kinds}"]
    if "const" in schema and doc != schema["const"]:
        out.append(f"{at}: {doc!r} != {schema['const']!r}")
    is_num = isinstance(doc, int | float) and not isinstance(doc, bool)
    if "minimum" in schema and is_num and doc < schema["minimum"]:
        out.append(f"{at}: {doc} < {schema['minimum']}")
    if "maximum" in schema and is_num and doc > schema["maximum"]:
        out.append(f"{at}: {doc} > {schema['maximum']}")
    if isinstance(doc, dict):
        out += [f"{at}: missing {k!r}" for k in schema.get("required", []) if k not in doc]
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties", True)
        for k, v in doc.items():
            if k in props:
                out += _errors(v, props[k], root, f"{at}/{k}")
            elif extra is False:
                out.append(f"{at}: unexpected {k!r}")
            elif isinstance(extra, dict):
                out += _errors(v, extra, root, f"{at}/{k}")
    if isinstance(doc, list) and "items" in schema:
        for i, v in enumerate(doc):
            out += _errors(v, schema["items"], root, f"{at}/{i}")
    return out


def schema_errors(doc: Any, schema: dict[str, Any]) -> list[str]:
    """Why ``doc`` does not validate against ``schema`` (empty: valid)."""
    try:
        import jsonschema
    except ImportError:
        return _errors(doc, schema, schema, "")
    validator = jsonschema.Draft202012Validator(schema)
    return [e.message for e in validator.iter_errors(doc)]


def check_schema(schema: dict[str, Any]) -> None:
    """Raise if ``schema`` is not a valid draft 2020-12 JSON Schema (fallback: the keywords
    are known and every ``$ref`` resolves)."""
    try:
        import jsonschema
    except ImportError:
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"

        def walk(node: Any) -> None:
            if isinstance(node, dict):
                if "$ref" in node:
                    assert node["$ref"].split("/")[-1] in schema["$defs"], node["$ref"]
                for key, value in node.items():
                    if key in ("properties", "$defs"):
                        for sub in value.values():
                            walk(sub)
                    elif key in ("items", "additionalProperties"):
                        walk(value)
                    else:
                        assert key in _KNOWN, key
        walk(schema)
        return
    jsonschema.Draft202012Validator.check_schema(schema)
