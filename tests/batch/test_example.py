"""``examples/batch_analyze.py`` runs standalone with no arguments, quickly, as CI runs it."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from tests.batch.helpers import ROOT


def test_example_runs_without_arguments() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "batch_analyze.py")],
        capture_output=True, text=True, timeout=60, env=env, cwd=ROOT, check=False,
    )
    took = time.monotonic() - t0
    assert done.returncode == 0, done.stderr
    assert took < 30, f"the example took {took:.1f} s"
    assert "# bgrerun batch: 4 recordings" in done.stdout
    assert "## Failures (1)" in done.stdout
    assert "broken.mcap" in done.stdout
    assert "second run: 0 analysed, 4 skipped" in done.stdout
    assert "rec/s" in done.stderr
