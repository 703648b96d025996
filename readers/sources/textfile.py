"""Small helpers shared by the text-file readers (trajectories, COLMAP text models, points):
reading a file whole with a size limit, numeric tables with line numbers in their errors,
exact decimal stamps.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from readers.errors import ReaderError
from readers.records import F64, I64

MAX_TEXT_BYTES = 2 << 30
"""Text inputs larger than this (2 GiB) are refused rather than read into memory."""

_DECIMAL = re.compile(r"^([+]?)(\d+)(?:\.(\d*))?$")


def read_text(path: Path, *, what: str) -> str:
    """The whole file as text (UTF-8, undecodable bytes refused)."""
    try:
        size = path.stat().st_size
        if size > MAX_TEXT_BYTES:
            raise ReaderError(path, f"{what} is {size} bytes; larger than {MAX_TEXT_BYTES}")
        data = path.read_bytes()
    except FileNotFoundError as err:
        raise ReaderError(path, "no such file or directory") from err
    except IsADirectoryError as err:
        raise ReaderError(path, f"{what} is a directory") from err
    except OSError as err:
        raise ReaderError(path, f"cannot read {what}: {err.strerror or err}") from err
    if b"\x00" in data:
        raise ReaderError(path, f"{what} holds NUL bytes (a binary file, not text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ReaderError(path, f"{what} is not UTF-8 text (byte {err.start})") from err


def data_lines(text: str, *, comment: str = "#") -> list[tuple[int, str]]:
    """``(line number, stripped line)`` of every non-empty, non-comment line."""
    out = []
    for i, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith(comment):
            out.append((i, line))
    return out


def number_table(
    path: Path,
    rows: list[tuple[int, list[str]]],
    *,
    columns: int,
    what: str,
    at_least: bool = False,
) -> F64:
    """``(N, columns)`` float64 from tokenised rows; wrong counts, words, non-finite values
    raise naming the line."""
    for lineno, toks in rows:
        n = len(toks)
        if n != columns and not (at_least and n > columns):
            want = f"at least {columns}" if at_least else f"{columns}"
            raise ReaderError(path, f"line {lineno}: expected {want} numbers for {what}, "
                              f"got {n}")
    try:
        table = np.array([toks[:columns] for _l, toks in rows], dtype=np.float64)
    except ValueError:
        for lineno, toks in rows:
            for tok in toks[:columns]:
                try:
                    float(tok)
                except ValueError:
                    raise ReaderError(path, f"line {lineno}: {tok[:40]!r} is not a number"
                                      ) from None
        raise
    table = table.reshape(len(rows), columns)
    bad = ~np.isfinite(table)
    if bool(bad.any()):
        r, c = np.argwhere(bad)[0]
        lineno, toks = rows[int(r)]
        raise ReaderError(path, f"line {lineno}: non-finite value {toks[int(c)]!r} "
                          f"(column {int(c) + 1})")
    return table


def stamps_from_seconds(path: Path, rows: list[tuple[int, str]]) -> I64:
    """Integer nanoseconds from decimal seconds written as text, exactly where the text is
    a plain decimal (``1305031098.6659`` -> ``1305031098665900000``), else rounded."""
    out = np.empty(len(rows), dtype=np.int64)
    for k, (lineno, tok) in enumerate(rows):
        m = _DECIMAL.match(tok)
        if m is not None and len(m.group(2)) <= 10:
            frac = (m.group(3) or "")[:9].ljust(9, "0")
            out[k] = int(m.group(2)) * 1_000_000_000 + int(frac)
            continue
        try:
            value = float(tok)
        except ValueError:
            raise ReaderError(path, f"line {lineno}: stamp {tok[:40]!r} is not a number"
                              ) from None
        if not np.isfinite(value) or value < 0 or value > 9.2e9:
            raise ReaderError(path, f"line {lineno}: stamp {tok[:40]!r} is not a time in "
                              "seconds (finite, 0 to 9.2e9)")
        out[k] = round(value * 1e9)
    return out


def stamps_from_nanoseconds(path: Path, rows: list[tuple[int, str]]) -> I64:
    """Integer nanoseconds from integer text."""
    out = np.empty(len(rows), dtype=np.int64)
    for k, (lineno, tok) in enumerate(rows):
        if not tok.isdigit() or len(tok) > 19 or int(tok) >= 2**63:
            raise ReaderError(path, f"line {lineno}: stamp {tok[:40]!r} is not an integer "
                              "number of nanoseconds")
        out[k] = int(tok)
    return out
