"""``bgrerun inspect PATH``: what a recording holds and which segments were detected (placeholder
until the readers land; owned by the readers work)."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(sub: Any) -> None:
    """Register ``inspect``."""
    p: argparse.ArgumentParser = sub.add_parser("inspect", help="list topics and detected segments")
    p.add_argument("path")
    p.set_defaults(handler=lambda a: run(path=a.path))


def run(*, path: str) -> int:
    """Not implemented yet."""
    raise NotImplementedError(path)
