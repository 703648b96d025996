"""Sub-commands of the ``bgrerun`` CLI, one module each.

Every module exposes ``add_parser(subparsers)``, which registers the sub-command and sets
``handler`` (a function of the parsed namespace returning an exit code) as its default,
and a typed ``run(...)`` function with keyword arguments that does the work.
"""

from __future__ import annotations

from types import ModuleType

from bgrerun.cli.commands import analyze, annotate, batch, convert, demo, inspect

COMMANDS: tuple[ModuleType, ...] = (inspect, analyze, convert, annotate, batch, demo)
