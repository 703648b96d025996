"""The ``demo`` extra: without rosbags and foxglove-schemas-protobuf, ``bgrerun demo`` says
what to install (one line, exit 2, nothing written) and ``bgrerun convert`` still works."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bgrerun.synth.generators import make_scene
from bgrerun.synth.writers import write_recording

#: Runs ``bgrerun.cli.main.main(argv)`` with the demo extra's modules unimportable.
BLOCKED = """
import sys
from importlib.abc import MetaPathFinder

class Block(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("rosbags", "foxglove_schemas_protobuf"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, Block())
from bgrerun.cli.main import main
code = main(sys.argv[1:])
extra = ("rosbags", "foxglove_schemas_protobuf")
loaded = sorted(m for m in sys.modules if m.split(".")[0] in extra)
assert not loaded, loaded
sys.exit(code)
"""


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", BLOCKED, *args], capture_output=True,
                          text=True, timeout=300, check=False)


def test_demo_without_the_extra_says_what_to_install(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    done = _run("demo", "--out", str(out))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "pip install 'bgrerun[demo]'" in lines[0]
    assert "is not installed" in lines[0]
    assert done.stdout == ""
    assert not out.exists()


def test_convert_needs_no_extra(tmp_path: Path) -> None:
    scene = make_scene("demo", rng=np.random.default_rng(21), noise="realistic",
                       largest_is_background=False)
    src = write_recording(tmp_path / "in.mcap", scene.recording.segments,
                          layout="mcap-ros1", pose_type="TFMessage")
    out = tmp_path / "out.mcap"
    done = _run("convert", str(src), str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    # and what it wrote is analysed as the input is
    a = _run("analyze", str(src), "--json", str(tmp_path / "a.json"))
    b = _run("analyze", str(out), "--json", str(tmp_path / "b.json"))
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    ja, jb = (json.loads((tmp_path / f"{k}.json").read_text()) for k in "ab")
    assert (ja["background"], ja["decided"]) == (jb["background"], jb["decided"])
    # the TF input's poses are composed from transforms: equal to a few ulps
    assert ja["confidence"] == pytest.approx(jb["confidence"], rel=1e-9)
