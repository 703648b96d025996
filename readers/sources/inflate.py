"""Bounded decompression: the one place every source inflates data (MCAP chunks, ROS 1
bag chunks, ROS 2 per-message blobs and compressed files), for every codec.

A compressed unit is inflated incrementally and never past what it may hold:

- the size the container declares for it (MCAP chunk header, ROS 1 chunk ``size``, a zstd
  frame's content size), when there is one: inflating stops one byte past it, and a unit
  that holds more or less than it declares is refused;
- a declared size is itself refused, before anything is inflated, when it is implausible
  for the file: more than :attr:`InflateLimits.ratio` times the compressed size (with a
  floor of :data:`FLOOR` bytes, so tiny messages are never refused) or more than the
  absolute cap :attr:`InflateLimits.max_bytes`; a unit with no declared size is inflated
  up to that same bound and refused past it;
- within one read (:func:`limits`, which :func:`readers.open_recording` enters), the ratio
  holds for the recording as a whole too (everything inflated so far against everything
  compressed so far, plus one floor), so that many small units cannot add up.

Memory is therefore at most one unit of the allowed size at a time (plus what the decoders
keep), never what a unit claims. The defaults (ratio 1000, cap 1 GiB per unit) are far
above what honest recordings show (zstd and lz4 chunks of poses and clouds compress 2-20
times; chunks and messages are megabytes); :func:`limits` overrides them for one read, for
the rare honest case (a chunk of blank images).
"""

from __future__ import annotations

import bz2
import contextlib
import contextvars
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import BinaryIO

import lz4.frame
import zstandard

from readers.decode.vector import Buffer

FLOOR = 1 << 20
"""Bytes any unit may inflate to whatever its compressed size (1 MiB)."""
_STEP = 1 << 22


@dataclass(frozen=True, slots=True)
class InflateLimits:
    """How far one compressed unit may inflate.

    Attributes
    ----------
    ratio:
        Largest plausible inflated / compressed size ratio (default 1000).
    max_bytes:
        Largest inflated size of one unit, whatever its compressed size (default 1 GiB).
    """

    ratio: float = 1000.0
    max_bytes: int = 1 << 30

    def allowed(self, compressed: int) -> int:
        """The most bytes a unit of ``compressed`` bytes may inflate to."""
        return int(min(self.max_bytes, max(FLOOR, self.ratio * compressed)))


DEFAULT_LIMITS = InflateLimits()
_LIMITS: contextvars.ContextVar[InflateLimits] = contextvars.ContextVar(
    "bgrerun_inflate_limits", default=DEFAULT_LIMITS
)


@dataclass(slots=True)
class _Budget:
    """What one read has inflated so far: the ratio holds for the recording as a whole
    too, so that many small units (each within the 1 MiB floor) cannot add up to more
    than ``ratio`` times what the file holds."""

    compressed: int = 0
    inflated: int = 0
    units: int = 0


_BUDGET: contextvars.ContextVar[_Budget | None] = contextvars.ContextVar(
    "bgrerun_inflate_budget", default=None
)


class InflateError(ValueError):
    """A compressed unit is refused; the message says why (no file name)."""


def current() -> InflateLimits:
    """The limits in force."""
    return _LIMITS.get()


@contextlib.contextmanager
def limits(value: InflateLimits) -> Iterator[InflateLimits]:
    """Use ``value`` for the reads inside the ``with`` block (this thread / task only),
    which count as one recording for the whole-recording ratio."""
    token = _LIMITS.set(value)
    budget = _BUDGET.set(_Budget())
    try:
        yield value
    finally:
        _BUDGET.reset(budget)
        _LIMITS.reset(token)


_LOCAL = threading.local()


def _dctx() -> zstandard.ZstdDecompressor:
    """This thread's zstd decompressor (making one costs more than inflating a small
    message: reused, 100,000 ROS 2 blobs inflate 60 times faster)."""
    d: zstandard.ZstdDecompressor | None = getattr(_LOCAL, "dctx", None)
    if d is None:
        d = _LOCAL.dctx = zstandard.ZstdDecompressor()
    return d


def _fmt(n: int) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} bytes"


def _bound(what: str, compressed: int, declared: int | None) -> int:
    lim = current()
    allowed = lim.allowed(compressed)
    if declared is not None and declared > allowed:
        ratio = declared / max(compressed, 1)
        why = (f"{ratio:.0f} times its compressed size, over the ratio limit {lim.ratio:g}"
               if declared > max(FLOOR, lim.ratio * compressed) else
               f"over the {_fmt(lim.max_bytes)} cap")
        raise InflateError(f"{what} declares {declared} bytes uncompressed from {compressed} "
                           f"compressed ({why}; a decompression bomb or corrupt size)")
    budget = _BUDGET.get()
    if budget is not None:
        room = int(lim.ratio * (budget.compressed + compressed)) + FLOOR - budget.inflated
        if (declared if declared is not None else 1) > room:
            raise InflateError(
                f"{what}: the recording inflates to more than {lim.ratio:g} times its "
                f"compressed bytes ({budget.inflated} from {budget.compressed} in "
                f"{budget.units} units before this one): a decompression bomb")
        allowed = min(allowed, room)
    return allowed


def _spent(compressed: int, out: Buffer) -> Buffer:
    budget = _BUDGET.get()
    if budget is not None:
        budget.compressed += compressed
        budget.inflated += len(out)
        budget.units += 1
    return out


def _too_big(what: str, compressed: int, allowed: int) -> InflateError:
    lim = current()
    per_unit = lim.allowed(compressed)
    why = (f"the {_fmt(lim.max_bytes)} cap" if allowed >= lim.max_bytes else
           f"{lim.ratio:g} times its {compressed} compressed bytes" if allowed >= per_unit
           else f"the recording as a whole past {lim.ratio:g} times its compressed bytes")
    return InflateError(f"{what} inflates past {allowed} bytes ({why}): a decompression bomb "
                        "or corrupt data")


def _check(what: str, out: Buffer, declared: int | None, compressed: int, allowed: int
           ) -> Buffer:
    n = len(out)
    if declared is not None:
        if n > declared:
            raise InflateError(f"{what} inflates to more than the {declared} bytes it declares")
        if n < declared:
            raise InflateError(f"{what} inflates to {n} bytes, it declares {declared}")
    elif n > allowed:
        raise _too_big(what, compressed, allowed)
    return out


def _zstd(data: Buffer, declared: int | None, allowed: int, what: str) -> Buffer:
    raw = data if isinstance(data, bytes) else bytes(data)
    compressed = len(raw)
    try:
        frame = zstandard.frame_content_size(raw)
    except zstandard.ZstdError as err:
        raise InflateError(f"{what}: not a zstd frame ({err})") from err
    if frame >= 0:
        if declared is not None and frame != declared:
            raise InflateError(f"{what}: its zstd frame holds {frame} bytes, it declares "
                               f"{declared}")
        _bound(what, compressed, frame)
        # the frame says its size (checked above): one allocation of exactly that size
        out_b: bytes = _dctx().decompress(raw)
        return _check(what, out_b, frame, compressed, frame)
    limit = allowed if declared is None else declared
    out = bytearray()
    with _dctx().stream_reader(raw, read_across_frames=True) as reader:
        while len(out) <= limit:
            piece = reader.read(min(_STEP, limit + 1 - len(out)))
            if not piece:
                break
            out += piece
    return _check(what, out, declared, compressed, limit)


def _pieces(first: bytes, pieces: list[bytes]) -> Buffer:
    if not pieces:
        return first
    out = bytearray(first)
    for p in pieces:
        out += p
    return out


def _streams(codec: str, data: Buffer, declared: int | None, allowed: int,
             what: str) -> Buffer:
    """lz4 frames / bz2 streams, one after the other, inflated in steps up to the bound."""
    compressed = len(data)
    limit = allowed if declared is None else declared
    # declared: one step of the declared size (one allocation); otherwise steps of 4 MiB
    step = limit + 1 if declared is not None else _STEP
    first = b""
    pieces: list[bytes] = []
    total = 0
    rest = data if isinstance(data, bytes) else bytes(data)
    name = "lz4 frame" if codec == "lz4" else "bz2 stream"
    while rest and total <= limit:
        dec: lz4.frame.LZ4FrameDecompressor | bz2.BZ2Decompressor = (
            lz4.frame.LZ4FrameDecompressor() if codec == "lz4" else bz2.BZ2Decompressor()
        )
        src = rest
        while not dec.eof and total <= limit:
            piece = dec.decompress(src, max_length=min(step, limit + 1 - total))
            src = b""
            if piece:
                if not first and not pieces:
                    first = piece
                else:
                    pieces.append(piece)
                total += len(piece)
            elif dec.needs_input:
                break
        if total > limit:
            break
        if not dec.eof:
            raise InflateError(f"{what}: {name} cut off")
        rest = dec.unused_data
    if total > limit:
        if declared is not None:
            raise InflateError(f"{what} inflates to more than the {declared} bytes it declares")
        raise _too_big(what, compressed, allowed)
    return _check(what, _pieces(first, pieces), declared, compressed, limit)


def inflate(codec: str, data: Buffer, *, declared: int | None, what: str) -> Buffer:
    """``data`` inflated with ``codec`` (``zstd``, ``lz4``, ``bz2``; ``""`` / ``none``: as
    is), bounded as the module docstring says.

    Parameters
    ----------
    declared:
        The size the container declares, or ``None``.
    what:
        Names the unit in messages (``"chunk at offset 1234"``).

    Raises
    ------
    InflateError
        Implausible declared size, more or fewer bytes than declared, past the bound,
        corrupt stream, unknown codec.
    """
    if codec in ("", "none"):
        if declared is not None and len(data) != declared:
            raise InflateError(f"{what} holds {len(data)} bytes, it declares {declared}")
        return data
    allowed = _bound(what, len(data), declared)
    try:
        if codec == "zstd":
            return _spent(len(data), _zstd(data, declared, allowed, what))
        if codec in ("lz4", "bz2"):
            return _spent(len(data), _streams(codec, data, declared, allowed, what))
    except (zstandard.ZstdError, RuntimeError, OSError, EOFError) as err:
        text = " ".join(str(err).split()) or type(err).__name__
        raise InflateError(f"{what}: corrupt {codec} data ({text})") from err
    raise InflateError(f"{what}: unsupported compression {codec!r}")


def inflate_zstd_blobs(blobs: Sequence[Buffer], what: Callable[[int], str], *,
                       max_total: int) -> list[Buffer]:
    """The first of many small zstd units (ROS 2 per-message blobs), inflated, each bounded
    as by :func:`inflate` (``what(i)`` names blob ``i``): as many as fit in ``max_total``
    inflated bytes, and at least one. The common blob, whose frame states a plausible
    size, takes a fast path (one shared decompressor, the checks inlined); any other goes
    through :func:`inflate`, which inflates it incrementally or says why not."""
    lim = current()
    budget = _BUDGET.get()
    ratio, cap = lim.ratio, lim.max_bytes
    dctx = _dctx()
    fcs = zstandard.frame_content_size
    out: list[Buffer] = []
    append = out.append
    comp = budget.compressed if budget is not None else 0
    infl = budget.inflated if budget is not None else 0
    total = 0
    floor = FLOOR
    free = budget is None
    for i, blob in enumerate(blobs):
        if total >= max_total and out:
            break
        raw = blob if type(blob) is bytes else bytes(blob)
        n = len(raw)
        try:
            size = fcs(raw)
        except zstandard.ZstdError:
            size = -1
        if 0 <= size <= cap and (size <= floor or size <= ratio * n) and (
            free or infl + size <= ratio * (comp + n) + floor
        ):
            data: bytes | None
            try:
                data = dctx.decompress(raw)
            except zstandard.ZstdError:
                data = None
            if data is not None and len(data) == size:
                append(data)
                comp += n
                infl += size
                total += size
                continue
        if budget is not None:
            budget.compressed, budget.inflated = comp, infl
        slow = inflate("zstd", raw, declared=None, what=what(i))
        append(slow)
        total += len(slow)
        if budget is not None:
            comp, infl = budget.compressed, budget.inflated
    if budget is not None:
        budget.compressed, budget.inflated = comp, infl
        budget.units += len(out)
    return out


def inflate_file(codec: str, src: BinaryIO, dst: BinaryIO, *, compressed: int,
                 what: str) -> int:
    """Stream-inflate the file ``src`` into ``dst`` (zstd), bounded like :func:`inflate`
    by the compressed size ``compressed`` (and the frame's content size, when it has one).
    Returns the bytes written."""
    if codec != "zstd":
        raise InflateError(f"{what}: unsupported compression {codec!r}")
    head = src.read(18)
    src.seek(0)
    frame = -1
    with contextlib.suppress(zstandard.ZstdError):
        frame = zstandard.frame_content_size(head)
    allowed = _bound(what, compressed, frame if frame >= 0 else None)
    limit = frame if frame >= 0 else allowed
    written = 0
    try:
        with zstandard.ZstdDecompressor().stream_reader(src, read_across_frames=True) as r:
            while written <= limit:
                piece = r.read(min(_STEP, limit + 1 - written))
                if not piece:
                    break
                dst.write(piece)
                written += len(piece)
    except zstandard.ZstdError as err:
        text = " ".join(str(err).split())
        raise InflateError(f"{what}: corrupt zstd data ({text})") from err
    if written > limit:
        if frame >= 0:
            raise InflateError(f"{what} inflates to more than the {frame} bytes it declares")
        raise _too_big(what, compressed, allowed)
    if frame >= 0 and written != frame:
        raise InflateError(f"{what} inflates to {written} bytes, it declares {frame}")
    return written


__all__ = ["DEFAULT_LIMITS", "FLOOR", "InflateError", "InflateLimits", "current", "inflate",
           "inflate_file", "inflate_zstd_blobs", "limits"]
