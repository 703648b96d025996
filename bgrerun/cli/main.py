"""The ``bgrerun`` command line.

``main`` only parses; each sub-command lives in :mod:`bgrerun.cli.commands` as a typed ``run``
function taking keyword arguments and returning an exit code, so tests call it directly.
Errors of the readers (:class:`readers.ReaderError`) and of bgrerun
(:class:`bgrerun.errors.BgrerunError`) become one stderr line, ``bgrerun: error: ...``,
and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from bgrerun import __version__
from bgrerun.cli.commands import COMMANDS


def _any_file_name() -> None:
    """Let stdout and stderr print any file name: a name whose bytes are not valid in the
    locale's encoding (held by Python as surrogates) is written back as its own bytes, as
    ``ls`` does, instead of raising ``UnicodeEncodeError`` in the middle of a run."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None and getattr(stream, "errors", "") == "strict":
            reconfigure(errors="surrogateescape")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (every sub-command registered)."""
    parser = argparse.ArgumentParser(
        prog="bgrerun",
        description=(
            "Find which motion segment of a multi-body structure-from-motion recording is "
            "the static background, recover every object's relative scale, and report why "
            "(JSON, Rerun .rrd, annotated MCAP)."
        ),
        epilog="Run 'bgrerun COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"bgrerun {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen sub-command; returns the exit status."""
    _any_file_name()
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = args.handler
    return int(handler(args))


if __name__ == "__main__":
    sys.exit(main())
