"""Descriptor 1 stays clean while a recording is read and scored: text that C code writes
to fd 1 itself (LAPACK's xerbla does) lands on stderr, so ``analyze --json -`` still
prints valid JSON and the importer's stdout holds nothing but its RRD stream."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.hostile import corpus

# the scorer, patched to write to descriptor 1 directly (as LAPACK does) mid-analysis
_PATCH = """
import os, sys
import bgrerun.core.scorer as scorer
real = scorer.analyze
def noisy(*a, **k):
    os.write(1, b"** On entry to DLASCL parameter number 4 had an illegal value\\n")
    print("a stray print")
    return real(*a, **k)
scorer.analyze = noisy
"""


def _run(code: str, *args: str) -> subprocess.CompletedProcess[bytes]:
    env = dict(os.environ, RERUN_ANALYTICS="0")
    return subprocess.run([sys.executable, "-c", _PATCH + code, *args], capture_output=True,
                          timeout=120, env=env, check=False)


def test_analyze_json_to_stdout_stays_json(tmp_path: Path) -> None:
    rec = corpus.valid(tmp_path, "mcap-ros2")
    res = _run("from bgrerun.cli.main import main; sys.exit(main(sys.argv[1:]))",
               "analyze", str(rec), "--json", "-")
    assert res.returncode == 0, res.stderr.decode()[-2000:]
    doc = json.loads(res.stdout)
    assert doc["schema"] == "bgrerun.analysis/1"
    assert b"DLASCL" in res.stderr
    assert b"a stray print" in res.stderr


def test_importer_stream_holds_only_rrd(tmp_path: Path) -> None:
    rec = corpus.valid(tmp_path, "ros1bag")
    res = _run("from bgrerun.cli.importer import main; sys.exit(main(sys.argv[1:]))", str(rec))
    assert res.returncode == 0, res.stderr.decode()[-2000:]
    assert b"DLASCL" not in res.stdout
    assert b"a stray print" not in res.stdout
    assert b"DLASCL" in res.stderr
    assert res.stdout[:4] == b"RRF2"  # the RRD stream's magic
    out = tmp_path / "stdout.rrd"
    out.write_bytes(res.stdout)
    from rerun.chunk import RrdReader

    reader = RrdReader(out)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) >= 1  # the report's default blueprint rides along
