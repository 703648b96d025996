"""Hostile and odd inputs, built on the fly (no binary fixtures): decompression bombs for
every codec and container, a zeroed region, special files, symlink loops, an odd file name,
extreme poses, a damaged file-compressed ROS 2 bag, chunks removed behind the index.

Each builder takes a directory and returns the input path. :data:`ROWS` names them with
what every command must do (``error``: exit 2 with one line; ``ok``: exit 0; ``warning``:
exit 0 and a warning naming what is missing), and :data:`IMPORTER` what the viewer plugin
must do (its own exit status: 66 for containers it does not take).
"""

from __future__ import annotations

import bz2
import os
import socket
import sqlite3
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard

from bgrerun.synth.generators import make_scene
from bgrerun.synth.writers import write_recording
from readers.records import SegmentTrack

GiB = 1 << 30
MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_MAGIC = b"#ROSBAG V2.0\n"
_ZEROS = bytes(64 << 20)


def segments(seed: int = 3) -> list[SegmentTrack]:
    """A small valid scene (background, car, person): about 900 poses, 3,000 points."""
    scene = make_scene("street", rng=np.random.default_rng(seed), noise="realistic")
    return list(scene.recording.segments)


# ------------------------------------------------------------------ compressed zeros


def zstd_zeros(size: int, *, content_size: bool = True) -> bytes:
    """One zstd frame inflating to ``size`` zero bytes (about 98 KB for 3 GiB)."""
    params = zstandard.ZstdCompressor(level=1, write_content_size=content_size)
    obj = params.compressobj(size=size if content_size else -1)
    out = []
    left = size
    while left > 0:
        n = min(left, len(_ZEROS))
        out.append(obj.compress(memoryview(_ZEROS)[:n]))
        left -= n
    out.append(obj.flush())
    return b"".join(out)


def lz4_zeros(size: int) -> bytes:
    """One lz4 frame inflating to ``size`` zero bytes (about 11 MB for 2.5 GiB)."""
    comp = lz4.frame.LZ4FrameCompressor()
    out = [comp.begin()]
    left = size
    while left > 0:
        n = min(left, len(_ZEROS))
        out.append(comp.compress(memoryview(_ZEROS)[:n]))
        left -= n
    out.append(comp.flush())
    return b"".join(out)


def bz2_zeros(size: int) -> bytes:
    """bz2 streams inflating to ``size`` zero bytes (a few KB for 3 GiB)."""
    block = 64 << 20
    one = bz2.compress(_ZEROS[:block])
    n, rest = divmod(size, block)
    return one * n + (bz2.compress(bytes(rest)) if rest else b"")


# ------------------------------------------------------------------ raw containers


def _bag_record(fields: dict[bytes, bytes], data: bytes) -> bytes:
    header = b"".join(
        struct.pack("<I", len(k) + 1 + len(v)) + k + b"=" + v for k, v in fields.items()
    )
    return struct.pack("<I", len(header)) + header + struct.pack("<I", len(data)) + data


def _bag_header(index_pos: int = 0) -> bytes:
    return _bag_record(
        {b"op": b"\x03", b"index_pos": struct.pack("<Q", index_pos),
         b"conn_count": struct.pack("<I", 0), b"chunk_count": struct.pack("<I", 1)},
        b" " * 64,
    )


def bag_bomb(d: Path, codec: str, size: int) -> Path:
    """A ROS 1 bag: header, one ``codec`` chunk declaring and inflating to ``size`` bytes."""
    data = bz2_zeros(size) if codec == "bz2" else lz4_zeros(size)
    chunk = _bag_record({b"op": b"\x05", b"compression": codec.encode(),
                         b"size": struct.pack("<I", size)}, data)
    p = d / f"bomb-{codec}.bag"
    p.write_bytes(BAG_MAGIC + _bag_header() + chunk)
    return p


def _mcap_record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _mcap_str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _mcap_file(*records: bytes) -> bytes:
    head = _mcap_record(0x01, _mcap_str("ros2") + _mcap_str("hostile"))
    tail = _mcap_record(0x0F, struct.pack("<I", 0)) + _mcap_record(
        0x02, struct.pack("<QQI", 0, 0, 0))
    return MCAP_MAGIC + head + b"".join(records) + tail + MCAP_MAGIC


def mcap_bomb(d: Path, codec: str, size: int, *, declared: int | None = None) -> Path:
    """An MCAP file with one ``codec`` chunk inflating to ``size`` zero bytes; the chunk
    header says ``declared`` (default: ``size``)."""
    data = zstd_zeros(size) if codec == "zstd" else lz4_zeros(size)
    usize = size if declared is None else declared
    body = (struct.pack("<QQQI", 0, 0, usize, 0) + _mcap_str(codec)
            + struct.pack("<Q", len(data)) + data)
    p = d / f"bomb-{codec}-{usize}.mcap"
    p.write_bytes(_mcap_file(_mcap_record(0x06, body)))
    return p


def mcap_zeros(d: Path, size: int = 200_000_000, *, fill: bytes = b"\0") -> Path:
    """Header, ``size`` bytes of ``fill`` repeated (zeros; or e.g. empty records of a
    reserved opcode), DataEnd, footer, magic."""
    p = d / f"fill-{fill[0]:02x}.mcap"
    block = _ZEROS if fill == b"\0" else fill * (len(_ZEROS) // len(fill))
    with p.open("wb") as f:
        f.write(MCAP_MAGIC + _mcap_record(0x01, _mcap_str("ros2") + _mcap_str("hostile")))
        left = size - size % len(fill)
        while left > 0:
            n = min(left, len(block))
            f.write(memoryview(block)[:n])
            left -= n
        f.write(_mcap_record(0x0F, struct.pack("<I", 0))
                + _mcap_record(0x02, struct.pack("<QQI", 0, 0, 0)) + MCAP_MAGIC)
    return p


def bag_zeros(d: Path, size: int = 200_000_000) -> Path:
    """A ROS 1 bag header followed by ``size`` zero bytes."""
    p = d / "zeros.bag"
    with p.open("wb") as f:
        f.write(BAG_MAGIC + _bag_header())
        left = size
        while left > 0:
            n = min(left, len(_ZEROS))
            f.write(memoryview(_ZEROS)[:n])
            left -= n
    return p


def yaml_laughs(d: Path) -> Path:
    """A ROS 2 bag whose metadata.yaml nests aliases ten deep (a billion laughs)."""
    bag = write_recording(d / "laughs", segments(), layout="ros2bag-sqlite3")
    meta = bag / "metadata.yaml"
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    text = meta.read_text()
    text = text.replace("compression_mode: ''", "compression_mode: *a9")
    meta.write_text("\n".join(lines) + "\n" + text)
    return bag


def ros2_message_bomb(d: Path, size: int, *, content_size: bool = True) -> Path:
    """A valid per-message zstd ROS 2 sqlite3 bag whose first message inflates to ``size``."""
    bag = write_recording(d / f"bomb-ros2-{int(content_size)}", segments(),
                          layout="ros2bag-sqlite3", compression="zstd")
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    first = con.execute("SELECT MIN(id) FROM messages").fetchone()[0]
    con.execute("UPDATE messages SET data = ? WHERE id = ?",
                (zstd_zeros(size, content_size=content_size), first))
    con.commit()
    con.close()
    return bag


def ros2_many_small(d: Path, size: int = 1 << 20) -> Path:
    """A per-message zstd ROS 2 bag whose every message (921) inflates to ``size`` zero
    bytes, each within the 1 MiB per-unit floor: about 1 GB from a small file."""
    bag = write_recording(d / "many-small", segments(), layout="ros2bag-sqlite3",
                          compression="zstd")
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("UPDATE messages SET data = ?", (zstd_zeros(size),))
    con.commit()
    con.execute("VACUUM")
    con.close()
    return bag


def ros2_file_compressed(d: Path, *, damage: str, storage: str = "sqlite3") -> Path:
    """A ROS 2 bag (``storage`` sqlite3 or mcap) with ``compression_mode: file``, damaged:
    ``truncate`` cuts the zstd file in half; ``inner`` damages the storage file before
    compressing it (zeroes in the sqlite header and middle; the MCAP cut in half)."""
    bag = write_recording(d / f"filecomp-{damage}-{storage}", segments(),
                          layout=f"ros2bag-{storage}")
    db = next(bag.glob("*.db3" if storage == "sqlite3" else "*.mcap"))
    raw = bytearray(db.read_bytes())
    if damage == "inner" and storage == "mcap":
        raw = raw[: len(raw) // 2]
    elif damage == "inner":
        mid = len(raw) // 2
        raw[mid - 2048 : mid + 2048] = bytes(4096)
        raw[0:100] = raw[0:16] + bytes(84)
    packed = zstandard.ZstdCompressor().compress(bytes(raw))
    if damage == "truncate":
        packed = packed[: len(packed) // 2]
    (bag / (db.name + ".zstd")).write_bytes(packed)
    db.unlink()
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    text = text.replace(f"- {db.name}", f"- {db.name}.zstd")
    text = text.replace("compression_format: ''", "compression_format: zstd")
    text = text.replace("compression_mode: ''", "compression_mode: FILE")
    meta.write_text(text)
    return bag


# ------------------------------------------------------------------ chunks removed


def _mcap_top(data: bytes) -> list[tuple[int, int, int]]:
    """``(opcode, start, end)`` of every top-level record."""
    out = []
    pos = len(MCAP_MAGIC)
    while pos + 9 <= len(data) - len(MCAP_MAGIC):
        op, ln = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, pos + 9 + ln))
        pos += 9 + ln
    return out


def mcap_chunk_removed(d: Path) -> Path:
    """A valid chunked MCAP with its second chunk (and message indexes) cut out; offsets
    and CRCs fixed up so that only the summary's chunk indexes still list it."""
    src = write_recording(d / "chunked.mcap", segments(), layout="mcap-ros2", chunk_size=4096)
    data = src.read_bytes()
    recs = _mcap_top(data)
    chunks = [i for i, r in enumerate(recs) if r[0] == 0x06]
    i = chunks[1]
    j = i + 1
    while recs[j][0] == 0x07:
        j += 1
    cut0, cut1 = recs[i][1], recs[j][1]
    out = bytearray(data[:cut0] + data[cut1:])
    removed = cut1 - cut0
    recs = _mcap_top(bytes(out))
    footer = next(r for r in recs if r[0] == 0x02)
    data_end = next(r for r in recs if r[0] == 0x0F)
    struct.pack_into("<I", out, data_end[1] + 9, 0)
    s_start, s_off, _crc = struct.unpack_from("<QQI", out, footer[1] + 9)
    s_start -= removed
    s_off = s_off - removed if s_off else 0
    struct.pack_into("<QQ", out, footer[1] + 9, s_start, s_off)
    crc = zlib.crc32(bytes(out[s_start : footer[1] + 9 + 16]))
    struct.pack_into("<I", out, footer[1] + 9 + 16, crc)
    p = d / "chunk-removed.mcap"
    p.write_bytes(bytes(out))
    src.unlink()
    return p


def _bag_top(data: bytes) -> list[tuple[int, int, int]]:
    out = []
    pos = len(BAG_MAGIC)
    while pos + 8 <= len(data):
        (hl,) = struct.unpack_from("<I", data, pos)
        header = data[pos + 4 : pos + 4 + hl]
        op = -1
        q = 0
        while q < hl:
            (n,) = struct.unpack_from("<I", header, q)
            name, _, value = header[q + 4 : q + 4 + n].partition(b"=")
            if name == b"op":
                op = value[0]
            q += 4 + n
        (dl,) = struct.unpack_from("<I", data, pos + 4 + hl)
        out.append((op, pos, pos + 8 + hl + dl))
        pos += 8 + hl + dl
    return out


def bag_chunk_removed(d: Path) -> Path:
    """A valid ROS 1 bag with its second chunk (and its index records) cut out; the bag
    header's index position fixed up, the chunk infos still listing the chunk."""
    src = write_recording(d / "chunked.bag", segments(), layout="ros1bag", chunk_size=4096)
    data = src.read_bytes()
    recs = _bag_top(data)
    chunks = [i for i, r in enumerate(recs) if r[0] == 5]
    i = chunks[1]
    j = i + 1
    while recs[j][0] == 4:
        j += 1
    cut0, cut1 = recs[i][1], recs[j][1]
    removed = cut1 - cut0
    out = bytearray(data[:cut0] + data[cut1:])
    head = recs[0]
    key = b"index_pos="
    at = out.index(key, head[1], head[2]) + len(key)
    (index_pos,) = struct.unpack_from("<Q", out, at)
    struct.pack_into("<Q", out, at, index_pos - removed)
    p = d / "chunk-removed.bag"
    p.write_bytes(bytes(out))
    src.unlink()
    return p


# ------------------------------------------------------------------ odd files


def fifo(d: Path, suffix: str) -> Path:
    p = d / f"fifo{suffix}"
    os.mkfifo(p)
    return p


def unix_socket(d: Path) -> Path:
    p = d / "sock.mcap"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(p))
    s.close()  # the socket file stays
    return p


def self_link(d: Path) -> Path:
    p = d / "loop.mcap"
    p.symlink_to(p.name)
    return p


def link_pair(d: Path) -> Path:
    a, b = d / "a.mcap", d / "b.mcap"
    a.symlink_to(b.name)
    b.symlink_to(a.name)
    return a


def odd_name(d: Path, layout: str = "mcap-ros2") -> Path:
    """A valid recording whose file name holds a byte that is not UTF-8."""
    suffix = ".bag" if layout == "ros1bag" else ".mcap"
    name = os.fsdecode(b"rec-\xff\xfe" + suffix.encode())
    return write_recording(d / name, segments(), layout=layout)


def extreme(d: Path, factor: float, layout: str = "mcap-ros2") -> Path:
    """A valid recording with every position and point multiplied by ``factor``."""
    segs = []
    for s in segments():
        segs.append(SegmentTrack(name=s.name, pose_topic=s.pose_topic,
                                 points_topic=s.points_topic, frame_id=s.frame_id,
                                 stamps_ns=s.stamps_ns, quat_xyzw=s.quat_xyzw,
                                 position=s.position * factor, points=s.points * factor))
    suffix = {"mcap-ros2": ".mcap", "ros1bag": ".bag"}[layout]
    return write_recording(d / f"extreme-{factor:g}{suffix}", segs, layout=layout,
                           cloud_layout="xyz64")


def valid(d: Path, layout: str) -> Path:
    suffix = {"mcap-ros2": ".mcap", "ros1bag": ".bag"}.get(layout, "")
    return write_recording(d / f"valid-{layout}{suffix}", segments(), layout=layout)


# ------------------------------------------------------------------ the table


@dataclass(frozen=True)
class Row:
    """One input of the issue's table and what every command must do with it."""

    name: str
    build: Callable[[Path], Path]
    expect: str  # "error", "ok" or "warning"
    importer: int  # the importer's exit status
    warning: str = ""  # a word the warning must hold
    says: str = ""  # text the error line must hold


ROWS: tuple[Row, ...] = (
    Row("ros1 bz2 chunk -> 3 GiB", lambda d: bag_bomb(d, "bz2", 3 * GiB), "error", 2),
    Row("ros1 lz4 chunk -> 2.5 GiB", lambda d: bag_bomb(d, "lz4", 5 * GiB // 2), "error", 2),
    Row("ros2 per-message zstd -> 3 GiB",
        lambda d: ros2_message_bomb(d, 3 * GiB), "error", 2),
    Row("ros2 per-message zstd, no size -> 3 GiB",
        lambda d: ros2_message_bomb(d, 3 * GiB, content_size=False), "error", 2),
    Row("ros2 921 messages of 1 MiB zeros each", ros2_many_small, "error", 2),
    Row("mcap zstd chunk -> 3 GiB", lambda d: mcap_bomb(d, "zstd", 3 * GiB), "error", 66),
    Row("mcap zstd chunk -> 3 GiB, says 1 MB",
        lambda d: mcap_bomb(d, "zstd", 3 * GiB, declared=1 << 20), "error", 66),
    Row("mcap lz4 chunk -> 2.5 GiB", lambda d: mcap_bomb(d, "lz4", 5 * GiB // 2), "error", 66),
    Row("mcap 200 MB of zeros", mcap_zeros, "error", 66),
    Row("mcap 200 MB of empty 0x10 records",
        lambda d: mcap_zeros(d, fill=b"\x10" + bytes(8)), "error", 66),
    Row("ros1 bag header + 200 MB of zeros", bag_zeros, "error", 2),
    Row("ros2 metadata.yaml billion laughs", yaml_laughs, "error", 2),
    Row("fifo .mcap", lambda d: fifo(d, ".mcap"), "error", 66),
    Row("fifo .bag", lambda d: fifo(d, ".bag"), "error", 66),
    Row("socket .mcap", unix_socket, "error", 66),
    Row("symlink to itself", self_link, "error", 66),
    Row("two symlinks in a loop", link_pair, "error", 66),
    Row("non-UTF-8 name, mcap", odd_name, "ok", 66),
    Row("non-UTF-8 name, ros1 bag", lambda d: odd_name(d, "ros1bag"), "ok", 0),
    Row("positions x 1e154", lambda d: extreme(d, 1e154), "error", 66),
    Row("positions x 1e-200", lambda d: extreme(d, 1e-200), "error", 66),
    Row("positions x 1e154, ros1 bag", lambda d: extreme(d, 1e154, "ros1bag"), "error", 2),
    Row("ros2 file compression, truncated",
        lambda d: ros2_file_compressed(d, damage="truncate"), "error", 2),
    Row("ros2 file compression, damaged inside",
        lambda d: ros2_file_compressed(d, damage="inner"), "error", 2),
    Row("ros2 mcap file compression, damaged inside",
        lambda d: ros2_file_compressed(d, damage="inner", storage="mcap"), "error", 2,
        says=".mcap.zstd (inflated from zstd): truncated"),
    Row("mcap chunk removed", mcap_chunk_removed, "warning", 66, "chunk"),
    Row("ros1 bag chunk removed", bag_chunk_removed, "warning", 0, "chunk"),
)
