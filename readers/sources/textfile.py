"""Small helpers shared by the text-file readers (trajectories, COLMAP text models, points):
reading a file whole with a size limit, numeric tables with line numbers in their errors,
exact decimal stamps.
"""

from __future__ import annotations

import io
import re
import stat
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from readers.errors import ReaderError
from readers.records import F64, I64

MAX_TEXT_BYTES = 2 << 30
"""Text inputs larger than this (2 GiB) are refused rather than read into memory."""

_DECIMAL = re.compile(r"^([+]?)(\d+)(?:\.(\d*))?$")


def read_bytes(path: Path, *, what: str) -> bytes:
    """The whole of a regular file (FIFOs, devices and oversized files refused)."""
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            raise ReaderError(path, f"{what} is not a regular file")
        if st.st_size > MAX_TEXT_BYTES:
            raise ReaderError(path, f"{what} is {st.st_size} bytes; larger than "
                              f"{MAX_TEXT_BYTES}")
        with path.open("rb") as f:
            return f.read(MAX_TEXT_BYTES + 1)
    except FileNotFoundError as err:
        raise ReaderError(path, "no such file or directory") from err
    except OSError as err:
        raise ReaderError(path, f"cannot read {what}: {err.strerror or err}") from err


def read_text(path: Path, *, what: str) -> str:
    """The whole file as text (UTF-8, undecodable bytes refused)."""
    data = read_bytes(path, what=what)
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


def fast_table(
    path: Path,
    text: str,
    *,
    columns: int,
    what: str,
    delimiter: str | None = None,
    usecols: tuple[int, ...] | None = None,
    at_least: bool = False,
) -> F64:
    """``(N, columns)`` float64 of every non-comment line, parsed by numpy's C reader; on
    anything odd (wrong counts, words, non-finite values) the slow line-by-line parser
    (:func:`number_table`) runs to name the line."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = np.loadtxt(io.StringIO(text), comments="#", delimiter=delimiter,
                               usecols=usecols, ndmin=2, dtype=np.float64)
        if table.shape[1] == columns and bool(np.isfinite(table).all()):
            return np.ascontiguousarray(table)
    except ValueError:
        pass
    rows = data_lines(text)
    toks = [(n, _split(ln, delimiter)) for n, ln in rows]
    if usecols is not None:
        width = max(usecols) + 1
        for n, t in toks:
            if len(t) < width:
                raise ReaderError(path, f"line {n}: expected at least {width} values for "
                                  f"{what}, got {len(t)}")
        toks = [(n, [t[c] for c in usecols]) for n, t in toks]
    return number_table(path, toks, columns=columns, what=what, at_least=at_least)


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None:
        return line.split()
    return [t.strip() for t in line.split(delimiter)]


def data_line_numbers(text: str, *, comment: str = "#") -> list[int]:
    """Line numbers of the data lines (for naming a sample in an error)."""
    return [n for n, _ln in data_lines(text, comment=comment)]


def first_tokens(text: str, delimiter: str | None = None) -> list[str]:
    """The first token of every data line."""
    out = []
    for raw in text.splitlines():
        line = raw.strip()
        if line and not line.startswith("#"):
            out.append(line.split(delimiter, 1)[0].strip())
    return out


LineOf = Callable[[int], int]
"""Line number of data row ``k`` (computed only when an error needs it)."""


def line_finder(text: str) -> LineOf:
    """A :data:`LineOf` for ``text`` (data lines: non-empty, not comments)."""
    cache: list[list[int]] = []

    def line_of(k: int) -> int:
        if not cache:
            cache.append(data_line_numbers(text))
        return cache[0][k]

    return line_of


def stamps_from_seconds(path: Path, toks: list[str], line_of: LineOf) -> I64:
    """Integer nanoseconds from decimal seconds written as text, exactly where the text is
    a plain decimal (``1305031098.6659`` -> ``1305031098665900000``), else rounded."""
    out = np.empty(len(toks), dtype=np.int64)
    for k, tok in enumerate(toks):
        whole, _dot, frac = tok.partition(".")
        if whole.isdigit() and len(whole) <= 10 and (not frac or frac.isdigit()):
            out[k] = int(whole) * 1_000_000_000 + int(frac[:9].ljust(9, "0"))
            continue
        m = _DECIMAL.match(tok)
        if m is not None and len(m.group(2)) <= 10:
            frac = (m.group(3) or "")[:9].ljust(9, "0")
            out[k] = int(m.group(2)) * 1_000_000_000 + int(frac)
            continue
        try:
            value = float(tok)
        except ValueError:
            raise ReaderError(path, f"line {line_of(k)}: stamp {tok[:40]!r} is not a number"
                              ) from None
        if not np.isfinite(value) or value < 0 or value > 9.2e9:
            raise ReaderError(path, f"line {line_of(k)}: stamp {tok[:40]!r} is not a time in "
                              "seconds (finite, 0 to 9.2e9)")
        out[k] = round(value * 1e9)
    return out


def stamps_from_nanoseconds(path: Path, toks: list[str], line_of: LineOf) -> I64:
    """Integer nanoseconds from integer text."""
    out = np.empty(len(toks), dtype=np.int64)
    for k, tok in enumerate(toks):
        if not tok.isdigit() or len(tok) > 19 or int(tok) >= 2**63:
            raise ReaderError(path, f"line {line_of(k)}: stamp {tok[:40]!r} is not an integer "
                              "number of nanoseconds")
        out[k] = int(tok)
    return out
