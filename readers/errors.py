"""The readers' one error type.

Every exception raised by a third-party library while reading (mcap, rosbags, zstandard,
lz4, struct, protobuf, json, sqlite3, ...) is wrapped into :class:`ReaderError` with
``raise ReaderError(...) from err``. The message names the file and, where known, the
topic and the offending value; the CLI prints it as one line and exits 2.
"""

from __future__ import annotations

from pathlib import Path


class ReaderError(Exception):
    """A recording could not be read, or does not hold what the reader needs.

    Parameters
    ----------
    path:
        The file or directory being read.
    what:
        What is wrong, in a few words (no trailing period).
    topic:
        The topic concerned, if any.
    """

    def __init__(self, path: str | Path, what: str, *, topic: str | None = None) -> None:
        self.path = str(path)
        self.what = what
        self.topic = topic
        where = f"{self.path}: {topic}: " if topic else f"{self.path}: "
        super().__init__(f"{where}{what}")


class OptionError(ReaderError):
    """A reader option's value is refused. ``option`` names the
    :class:`~readers.records.ReadOptions` field (``segments``, ``pose_direction``, ...),
    ``what`` the problem; the front end words it (a CLI names its flag)."""

    def __init__(self, option: str, what: str) -> None:
        self.option = option
        super().__init__(option, what)


class OptionHint(ReaderError):
    """A reader error whose remedy is a reader option. ``template`` is the problem worded
    with ``{option}`` where the option is named and ``option`` names the
    :class:`~readers.records.ReadOptions` field; the message (``what``) names the field
    (``ReadOptions.fps``), and a front end words it with :meth:`worded` (a CLI: its
    flag)."""

    def __init__(self, path: str | Path, template: str, *, option: str,
                 topic: str | None = None) -> None:
        self.option = option
        self.template = template
        super().__init__(path, template.replace("{option}", f"ReadOptions.{option}"),
                         topic=topic)

    def worded(self, name: str) -> str:
        """The message with the option called ``name``."""
        where = f"{self.path}: {self.topic}: " if self.topic else f"{self.path}: "
        return where + self.template.replace("{option}", name)


class CorruptRecord(ValueError):
    """Our own decoders' signal that the bytes of a record are damaged (a length past its
    end, a missing field). :func:`readers.open_recording` turns it into a
    :class:`ReaderError`, as it does the third-party decoders' errors; any other
    ``ValueError`` from this package is a bug and propagates."""
