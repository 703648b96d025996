"""Where a run writes: outputs never touch inputs, and a run's outputs land together or not at all.

- :func:`check_outputs` refuses, before any work, an output that is an input (the same path,
  the same file by inode through a hard or symbolic link), lies inside an input's directory
  (a ROS 2 bag), exists and is not a regular file (a directory, FIFO, socket or device),
  names the same file as another output of the run, or has no directory to live in.
- :class:`Staging` gives every output of a run a temporary file beside it and renames them
  all only when the whole run has succeeded; on any error every temporary file is removed and
  no output of the run is left behind.

Problems raise :class:`OutputError`, which names the path; the CLI prints it as one line.
Nothing here knows about command-line flags.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from bgrerun.errors import BgrerunError

PathLike = str | os.PathLike[str]


class OutputError(BgrerunError):
    """An output path that cannot or must not be written. ``path`` is the output as given,
    ``problem`` what is wrong with it."""

    def __init__(self, path: PathLike, problem: str) -> None:
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def input_directory(source: Path) -> Path | None:
    """The directory that belongs to input ``source``: the input itself when it is a directory
    (a ROS 2 bag), or the bag directory a ``.db3``/``.mcap`` lies in (``metadata.yaml``
    beside it); ``None`` for a plain file."""
    try:
        if source.is_dir():
            return source
        if (source.parent / "metadata.yaml").is_file():
            return source.parent
    except OSError:
        return None
    return None


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def _resolved(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError):  # a symlink loop
        return Path(os.path.abspath(path))


class _Inputs:
    """What the outputs of a run are compared with: the inputs' identities, resolved paths
    and directories."""

    def __init__(self, inputs: Sequence[PathLike]) -> None:
        sources = [Path(os.fspath(i)) for i in inputs]
        self.ids = {ident for s in sources if (ident := _identity(s)) is not None}
        self.real = {_resolved(s) for s in sources}
        self.dirs = [_resolved(d) for s in sources if (d := input_directory(s)) is not None]

    def refuse(self, dst: Path) -> Path:
        """Raise if ``dst`` is an input or lies in an input's directory; its resolved path."""
        real = _resolved(dst)
        ident = _identity(dst)
        if real in self.real or (ident is not None and ident in self.ids):
            raise OutputError(dst, "is the input; choose another output file")
        for d in self.dirs:
            if real == d or real.is_relative_to(d):
                raise OutputError(dst, f"lies inside the input directory {d}; "
                                       "write the output elsewhere")
        return real


def check_not_input(inputs: Sequence[PathLike], output: PathLike) -> None:
    """Refuse an output (a file or a directory to write in) that is an input or lies inside an
    input's directory. Raises :class:`OutputError`."""
    _Inputs(inputs).refuse(Path(os.fspath(output)))


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def check_outputs(inputs: Sequence[PathLike], outputs: Sequence[PathLike | None]) -> None:
    """Refuse outputs that would touch an input or cannot be regular files.

    ``outputs`` may hold ``None`` (an output not asked for) and ``"-"`` (stdout); both are
    skipped. Raises :class:`OutputError` for the first output refused.
    """
    against = _Inputs(inputs)
    seen: dict[Path, str] = {}
    for out in outputs:
        if out is None or os.fspath(out) == "-":
            continue
        dst = Path(os.fspath(out))
        real = against.refuse(dst)
        if real in seen:
            raise OutputError(dst, f"is also the output {seen[real]}; give each output its "
                                   "own file")
        seen[real] = os.fspath(dst)
        try:
            st = os.stat(dst)
        except FileNotFoundError:
            st = None
        except NotADirectoryError:
            raise OutputError(dst, "a part of the path is not a directory") from None
        except OSError as err:
            raise OutputError(dst, f"cannot use it ({err.strerror or err})") from None
        if st is not None and not stat.S_ISREG(st.st_mode):
            raise OutputError(dst, f"exists and is {_kind(st.st_mode)}; outputs are regular "
                                   "files")
        if not real.parent.exists():
            raise OutputError(dst, f"directory {dst.parent} does not exist")
        if not real.parent.is_dir():
            raise OutputError(dst, f"{dst.parent} is not a directory")


def _temporary(target: Path) -> Path:
    """A new empty hidden file ``.<name>.<random>.tmp`` beside ``target`` (mode 0666 less
    the umask, as the output itself would get)."""
    while True:
        tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise OutputError(target, f"cannot write there ({err.strerror or err})") from None
        os.close(fd)
        return tmp


class OutputExists(OutputError):
    """An output staged with ``replace=False`` exists (it appeared while the run worked)."""

    def __init__(self, path: PathLike) -> None:
        super().__init__(path, "exists")


def _place(tmp: Path, dst: Path, *, replace: bool) -> None:
    """Move ``tmp`` onto ``dst``; without ``replace`` never over an existing file (a hard
    link is made, which fails if ``dst`` exists; a rename where links are not possible)."""
    try:
        if replace:
            os.replace(tmp, dst)
            return
        try:
            os.link(tmp, dst)
        except FileExistsError:
            raise OutputExists(dst) from None
        except OSError:  # no hard links on this file system
            if os.path.lexists(dst):
                raise OutputExists(dst) from None
            os.replace(tmp, dst)
            return
        os.unlink(tmp)
    except OutputError:
        raise
    except OSError as err:
        raise OutputError(dst, f"cannot write ({err.strerror or err})") from None


class Staging:
    """The outputs of one run, staged as temporary files and placed together.

    ::

        with Staging() as out:
            tmp = out.path("a.json")      # a temporary file beside a.json, made now
            tmp.write_text(...)
        # here a.json is in place; had anything raised, no output of the run would exist

    Temporary files are made when asked for, so an unwritable directory is found before the
    work starts. On commit each is flushed to disk (fsync) and renamed onto its target;
    ``replace=False`` refuses a target that exists by then (:class:`OutputExists`). This is
    the one atomic-write helper of bgrerun: the CLI's outputs, the batch's index, summary
    and per-recording files, the annotated copies and the ``.rrd`` reports go through it.
    """

    def __init__(self) -> None:
        self._staged: list[tuple[Path, Path, bool]] = []

    def path(self, target: PathLike, *, replace: bool = True) -> Path:
        """A new temporary file beside ``target``, moved onto it when the run succeeds."""
        dst = Path(os.fspath(target))
        tmp = _temporary(dst)
        self._staged.append((tmp, dst, replace))
        return tmp

    @contextlib.contextmanager
    def open(self, target: PathLike, mode: str = "w", *,
             replace: bool = True) -> Iterator[IO[Any]]:
        """Open the temporary file of ``target`` for writing; write errors become
        :class:`OutputError` naming ``target``."""
        tmp = self.path(target, replace=replace)
        try:
            with tmp.open(mode) as handle:
                yield handle
        except OSError as err:
            raise OutputError(target, f"cannot write ({err.strerror or err})") from None

    def discard(self) -> None:
        """Remove every temporary file (nothing is placed)."""
        for tmp, _, _ in self._staged:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
        self._staged.clear()

    def commit(self) -> None:
        """Flush every temporary file to disk, then move each onto its target."""
        try:
            for tmp, dst, _ in self._staged:
                try:
                    fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_BINARY", 0))
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
                except OSError as err:
                    raise OutputError(dst, f"cannot write ({err.strerror or err})") from None
            for tmp, dst, replace in self._staged:
                _place(tmp, dst, replace=replace)
        finally:
            self.discard()

    def __enter__(self) -> Staging:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()


@contextlib.contextmanager
def atomic_output(path: PathLike, mode: str = "w", *, replace: bool = True) -> Iterator[IO[Any]]:
    """Write one output through a temporary file beside ``path``, renamed on success."""
    with Staging() as out, out.open(path, mode, replace=replace) as handle:
        yield handle


def atomic_write(path: PathLike, write: Callable[[IO[bytes]], object], *,
                 replace: bool = True) -> None:
    """Call ``write`` on the binary temporary file of ``path`` (see :class:`Staging`)."""
    with atomic_output(path, "wb", replace=replace) as handle:
        write(handle)
