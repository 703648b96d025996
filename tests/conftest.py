"""Shared by every test: the ``benchmarks/`` folder is importable (its dataset loader,
``av2_scenes``, builds the Argoverse 2 scenes the scorer tests use; it is not runtime
code)."""

from __future__ import annotations

import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))
