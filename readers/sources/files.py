"""What may be opened as a recording: only regular files and directories.

A FIFO with no writer would block ``open`` for ever, a device or socket is not a
recording, and a symbolic link loop is not "no such file": each is said in one line before
anything is opened.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from readers.errors import ReaderError

_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def kind_of(mode: int) -> str:
    """What a non-regular, non-directory file is, in words."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def check_openable(path: Path) -> os.stat_result:
    """``os.stat(path)`` if ``path`` is a regular file or a directory.

    Raises
    ------
    ReaderError
        Missing, a dangling link, a symbolic link loop, unreadable metadata, or a FIFO,
        socket or device.
    """
    try:
        st = os.stat(path)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise ReaderError(path, "symbolic link loop (too many levels of links)") from None
        if err.errno == errno.ENOENT:
            if os.path.islink(path):
                target = os.fsdecode(os.readlink(path))
                raise ReaderError(path, f"dangling symbolic link (to {target!r})") from None
            raise ReaderError(path, "no such file or directory") from None
        if err.errno == errno.ENAMETOOLONG:
            raise ReaderError(path, "file name too long") from None
        raise ReaderError(path, f"cannot read: {err.strerror or err}") from None
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        raise ReaderError(path, f"{kind_of(st.st_mode)}, not a recording: only regular files "
                          "and directories are read")
    return st
