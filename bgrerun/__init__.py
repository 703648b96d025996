"""bgrerun: which moving part of a scene is the static background, and why.

    import bgrerun

    analysis = bgrerun.analyze("drive.mcap")            # read and score a recording
    analysis = bgrerun.analyze_recording(recording)     # score one already read

``analyze``, ``analyze_recording``, ``Analysis``, ``ReadOptions`` and ``ScoreOptions`` are
imported on first use (:mod:`bgrerun.api`): ``import bgrerun`` itself loads nothing, so the
CLI's ``--help`` and the Rerun importer's refusals stay fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from bgrerun.api import analyze, analyze_recording
    from bgrerun.core.analysis import Analysis
    from bgrerun.core.scorer import ScoreOptions
    from readers.records import ReadOptions

#: The lazily re-exported names and the module each comes from.
_LAZY = {
    "analyze": "bgrerun.api",
    "analyze_recording": "bgrerun.api",
    "Analysis": "bgrerun.core.analysis",
    "ScoreOptions": "bgrerun.core.scorer",
    "ReadOptions": "readers.records",
}

__all__ = ["Analysis", "ReadOptions", "ScoreOptions", "__version__", "analyze",
           "analyze_recording"]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        msg = f"module 'bgrerun' has no attribute {name!r}"
        raise AttributeError(msg)
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
