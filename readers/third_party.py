"""What a damaged recording raises from the libraries the readers use, and what it means:
:func:`third_party_errors`, :func:`from_third_party` (a library's error, or a bug of ours?)
and :func:`describe_error`. Imports the container libraries (mcap, zstandard, apsw,
protobuf, ruamel.yaml), nothing of the readers but their errors."""

from __future__ import annotations

import json
import os
import sqlite3
import struct
import zlib
from functools import cache
from pathlib import Path

import apsw
import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from ruamel.yaml.error import YAMLError

from readers.errors import CorruptRecord

__all__ = ["GENERIC_ERRORS", "describe_error", "from_third_party", "third_party_errors"]


@cache
def third_party_errors() -> tuple[type[BaseException], ...]:
    """Every exception type a damaged recording can raise from the libraries we use."""
    errors: list[type[BaseException]] = [
        OSError,
        EOFError,
        ValueError,  # includes UnicodeDecodeError, json.JSONDecodeError, CRCValidationError
        KeyError,
        IndexError,
        TypeError,
        OverflowError,
        RuntimeError,  # lz4
        MemoryError,
        struct.error,
        zlib.error,
        sqlite3.Error,
        apsw.Error,
        json.JSONDecodeError,
    ]
    errors += [McapError, zstandard.ZstdError, DecodeError, YAMLError]
    return tuple(errors)


#: Built-in exception types that are a damaged recording's only when a third-party library
#: raised them; raised by our own code, they are a bug and propagate unchanged.
GENERIC_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, KeyError, IndexError, TypeError, OverflowError, RuntimeError, MemoryError,
)

_OURS = str(Path(__file__).resolve().parent) + os.sep


def from_third_party(err: BaseException) -> bool:
    """Whether ``err`` says the recording is damaged: our decoders'
    :class:`~readers.errors.CorruptRecord`, a decoder's own error type (``OSError``,
    ``struct.error``, ``McapError``, ``UnicodeDecodeError``, ...), or a generic built-in one
    (:data:`GENERIC_ERRORS`) raised inside a third-party library (the innermost frame of its
    traceback is not in this package). A ``ValueError`` from our own code is a bug."""
    if not isinstance(err, third_party_errors()):
        return False
    specific = isinstance(err, CorruptRecord | UnicodeDecodeError | json.JSONDecodeError | OSError
                          | EOFError)
    if specific or not isinstance(err, GENERIC_ERRORS):
        return True
    tb = err.__traceback__
    if tb is None:
        return True
    while tb.tb_next is not None:
        tb = tb.tb_next
    return not os.path.abspath(tb.tb_frame.f_code.co_filename).startswith(_OURS)


def describe_error(err: BaseException) -> str:
    """One line saying what a third-party exception means for the recording."""
    text = " ".join(str(err).split()) or type(err).__name__
    if isinstance(err, FileNotFoundError):
        return f"file not found: {err.filename or text}"
    if isinstance(err, PermissionError):
        return "permission denied"
    if isinstance(err, sqlite3.Error | apsw.Error):
        return f"unreadable sqlite3 database ({text})"
    if isinstance(err, MemoryError):
        return "corrupt length field (would need more memory than available)"
    return f"corrupt or unreadable recording ({type(err).__name__}: {text})"
