"""``examples/annotate_bag.py`` runs standalone with no arguments, as CI runs it."""

from __future__ import annotations

import os
import subprocess
import sys

from annotate_helpers import ROOT


def test_example_runs_without_arguments() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "annotate_bag.py")],
        capture_output=True, text=True, timeout=60, env=env, cwd=ROOT, check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "/bgrerun/analysis             1 messages" in done.stdout
    assert "/bgrerun/evidence" in done.stdout
    assert "metadata bgrerun.source: street.bag" in done.stdout
