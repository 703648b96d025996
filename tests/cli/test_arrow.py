"""The command line's own processes keep pyarrow from importing pandas for its first
conversion (:mod:`bgrerun.cli.arrow`), and pandas still works through pyarrow after it."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bgrerun.synth.generators import make_scene
from bgrerun.synth.writers import write_recording

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}

needs_pandas = pytest.mark.skipif(importlib.util.find_spec("pandas") is None,
                                  reason="pandas is not installed: pyarrow cannot import it")


def _python(code: str) -> str:
    res = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True,
                         timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip().splitlines()[-1]


@needs_pandas
def test_pyarrow_imports_pandas_unless_told() -> None:
    """What the skip is for: pyarrow's first list conversion imports pandas."""
    assert _python("import sys, pyarrow as pa; pa.array([1]); "
                   "print('pandas' in sys.modules)") == "True"


@needs_pandas
def test_report_processes_import_no_pandas(tmp_path: Path) -> None:
    scene = make_scene("street", rng=np.random.default_rng(5), noise="realistic", frames=150)
    bag = write_recording(tmp_path / "street.bag", scene.recording.segments, layout="ros1bag")
    rrd = tmp_path / "r.rrd"
    code = ("import sys; from bgrerun.cli.main import main; "
            f"rc = main(['analyze', {str(bag)!r}, '--rrd', {str(rrd)!r}, '--quiet']); "
            "print(rc, 'pandas' in sys.modules)")
    assert _python(code) == "0 False"
    assert rrd.stat().st_size > 0
    # the importer: RRD on stdout, the check on stderr
    stream = tmp_path / "stream.rrd"
    code = ("import sys; from bgrerun.cli.importer import main; "
            f"rc = main([{str(bag)!r}]); "
            "print(rc, 'rerun' in sys.modules, 'pandas' in sys.modules, file=sys.stderr)")
    with stream.open("wb") as out:
        res = subprocess.run([sys.executable, "-c", code], env=ENV, stdout=out,
                             stderr=subprocess.PIPE, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip().splitlines()[-1] == "0 True False"
    assert stream.read_bytes().startswith(b"RRF2")


@needs_pandas
def test_pandas_still_converts_after_the_skip() -> None:
    code = ("import sys; from bgrerun.cli.arrow import skip_pandas_probe; skip_pandas_probe(); "
            "import pyarrow as pa; had = 'pandas' in sys.modules; pa.array(['x']); "
            "import pandas as pd; df = pa.table({'x': [1, 2]}).to_pandas(); "
            "s = pa.array(pd.Series([3, 4])).to_pylist(); "
            "back = pa.Table.from_pandas(pd.DataFrame({'y': [5]})).column('y').to_pylist(); "
            "print(had, list(df['x']), s, back)")
    assert _python(code) == "False [1, 2] [3, 4] [5]"
