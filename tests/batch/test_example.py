"""``examples/batch_analyze.py`` runs standalone with no arguments, as CI runs it (its
time is bench_batch's business, not a test's)."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.batch.helpers import ROOT


def test_example_runs_without_arguments() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "batch_analyze.py")],
        capture_output=True, text=True, timeout=60, env=env, cwd=ROOT, check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "# bgrerun batch: 4 recordings" in done.stdout
    assert "## Failures (1)" in done.stdout
    assert "broken.mcap" in done.stdout
    assert "second run: 0 analysed, 4 skipped" in done.stdout
    assert "rec/s" in done.stderr
