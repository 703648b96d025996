"""The library's entry point: ``bgrerun.analyze`` / ``bgrerun.analyze_recording``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bgrerun
from bgrerun.cli.main import main
from bgrerun.errors import ScoringError
from bgrerun.synth.generators import make_scene
from readers import ReaderError, SegmentSpec, open_recording
from readers.writers import write_recording


def _strip(doc: object) -> object:
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k != "seconds"}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


@pytest.fixture(scope="module")
def street(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    scene = make_scene("street", rng=np.random.default_rng(11), noise="realistic")
    path = tmp_path_factory.mktemp("api") / "street.bag"
    write_recording(path, scene.recording.segments, layout="ros1bag")
    return path, scene


def test_analyze_is_what_the_cli_writes(street, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path, scene = street
    analysis = bgrerun.analyze(path)
    assert isinstance(analysis, bgrerun.Analysis)
    assert analysis.verdict.background == scene.truth.background
    out = tmp_path / "cli.json"
    assert main(["analyze", str(path), "--json", str(out), "--quiet"]) == 0
    assert _strip(json.loads(out.read_text())) == _strip(analysis.to_json())
    again = bgrerun.analyze_recording(open_recording(str(path)))
    assert _strip(again.to_json()) == _strip(analysis.to_json())


def test_options_reach_the_readers_and_the_scorer(street) -> None:  # type: ignore[no-untyped-def]
    path, _ = street
    evidence = bgrerun.analyze(str(path), score=bgrerun.ScoreOptions(evidence=True))
    assert evidence.evidence is not None
    assert bgrerun.analyze(path).evidence is None
    with pytest.raises(ReaderError, match="nothing"):
        # topics the recording does not have
        bgrerun.analyze(path, read=bgrerun.ReadOptions(segments=(
            SegmentSpec(name="a", pose_topic="/nothing"),
            SegmentSpec(name="b", pose_topic="/nothing2"))))
    with pytest.raises(ScoringError, match="at least 3"):
        bgrerun.analyze(path, score=bgrerun.ScoreOptions(min_common_frames=2))


def test_import_bgrerun_loads_nothing_heavy() -> None:
    code = ("import sys, bgrerun; heavy = {'numpy', 'scipy', 'rerun', 'mcap', 'readers'};"
            "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


@pytest.mark.parametrize("module", ["readers.records", "readers.containers", "bgrerun.core.scorer"])
def test_the_core_loads_no_container_library(module: str) -> None:
    containers = ("mcap", "apsw", "rosbags", "zstandard", "lz4", "google.protobuf", "ruamel",
                  "foxglove_schemas_protobuf", "sqlite3", "readers.sources.mcap",
                  "readers.sources.rosbag", "rerun")
    code = (f"import sys, {module}; "
            f"print(sorted(m for m in sys.modules if m.startswith({containers!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_lower_layers_raise_typed_errors_the_cli_words(street, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The library's errors carry fields and no flag names; the CLI's line names the flag."""
    from bgrerun.errors import ScoreOptionError, TooFewCommonFrames, TooFewSegments
    from bgrerun.messages import error_message
    from readers.errors import OptionError
    from readers.options import build_options

    path, _ = street
    with pytest.raises(ScoreOptionError) as low:
        bgrerun.analyze(path, score=bgrerun.ScoreOptions(min_common_frames=2))
    assert low.value.option == "min_common_frames"
    assert "--" not in str(low.value)
    assert main(["analyze", str(path), "--min-frames", "2"]) == 2
    assert capsys.readouterr().err == (f"bgrerun: error: {path}: --min-frames must be at "
                                       "least 3\n")

    for kwargs, option, flag in (({"pose_direction": "up"}, "pose_direction",
                                  "--pose-direction"),
                                 ({"segments": ["no-equals-sign"]}, "segments", "--segment"),
                                 ({"fps": -1.0}, "fps", "--fps"),
                                 ({"max_inflate_bytes": 0}, "max_inflate_bytes",
                                  "--max-inflate-size")):
        with pytest.raises(OptionError) as err:
            build_options(**kwargs)  # type: ignore[arg-type]
        assert err.value.option == option
        assert "--" not in str(err.value)
        assert error_message(err.value).startswith(f"{flag}: ")

    few = TooFewCommonFrames(20, ("a/b: 3",))
    assert "--" not in str(few)
    assert error_message(few).endswith("try --interpolate or a larger --tolerance")
    one = TooFewSegments(1, detail="found a from /a")
    assert "--" not in str(one)
    assert "bgrerun inspect" not in str(one)
    assert error_message(one, path="x.bag") == (
        "x.bag: 1 segment found, at least two are needed (found a from /a); map topics to "
        "segments with --segment NAME=POSE_TOPIC (see 'bgrerun inspect')")


def test_help_loads_no_reader_and_no_numpy() -> None:
    code = ("import sys, io, contextlib; from bgrerun.cli.main import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try: main(['--help'])\n"
            "    except SystemExit: pass\n"
            "print(sorted(m for m in sys.modules if m.startswith(('numpy', 'scipy', 'rerun', "
            "'mcap', 'apsw', 'readers.api', 'readers.sources'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
