"""``bgrerun analyze`` and ``bgrerun demo`` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bgrerun.cli.main import main
from bgrerun.synth.generators import make_scene
from bgrerun.synth.writers import write_recording


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    scene = make_scene("street", rng=np.random.default_rng(11), noise="realistic")
    path = tmp_path_factory.mktemp("rec") / "street.mcap"
    write_recording(path, scene.recording.segments, layout="mcap-ros2")
    return path, scene


def test_analyze_writes_json_and_summary(recording, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    path, scene = recording
    out = tmp_path / "a.json"
    assert main(["analyze", str(path), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == "bgrerun.analysis/1"
    assert doc["input"] == str(path)
    assert doc["background"] == scene.truth.background
    text = capsys.readouterr().out
    assert f"background: {scene.truth.background}" in text
    assert f"wrote {out}" in text
    assert not list(out.parent.glob(".*.tmp"))


def test_json_to_stdout_is_only_json(recording) -> None:  # type: ignore[no-untyped-def]
    path, _ = recording
    proc = subprocess.run([sys.executable, "-m", "bgrerun.cli.main", "analyze", str(path), "--json",
                           "-"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["schema"] == "bgrerun.analysis/1"


def test_reader_options_reach_the_reader(recording, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path, scene = recording
    names = [s.name for s in scene.recording.segments]
    args = ["analyze", str(path), "--json", str(tmp_path / "m.json"), "--quiet"]
    for n in names[:2]:
        args += ["--segment", f"{n}=/sfm/{n}/camera_pose,/sfm/{n}/points"]
    assert main(args) == 0
    doc = json.loads((tmp_path / "m.json").read_text())
    assert [s["name"] for s in doc["segments"]] == names[:2]


def _one_error_line(capsys) -> str:  # type: ignore[no-untyped-def]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("bgrerun: error: ")
    return err[0]


@pytest.mark.parametrize("kind", ["missing", "empty", "truncated", "text"])
def test_bad_input_is_one_line_and_exit_2(kind, recording, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    src, _ = recording
    path = tmp_path / "bad.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    elif kind == "text":
        path.write_text("not a recording\n")
    out = tmp_path / "never.json"
    assert main(["analyze", str(path), "--json", str(out)]) == 2
    line = _one_error_line(capsys)
    assert str(path) in line
    assert not out.exists()
    assert not list(tmp_path.glob(".never.json.*"))


def test_one_segment_is_bad_input(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene("street", rng=np.random.default_rng(0), noise="clean")
    path = write_recording(tmp_path / "one.mcap", scene.recording.segments[:1])
    assert main(["analyze", str(path)]) == 2
    assert "at least two are needed" in _one_error_line(capsys)


@pytest.mark.parametrize("command", ["inspect", "analyze", "annotate", "demo"])
def test_help_explains(command, capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert len(capsys.readouterr().out) > 300


def test_demo_writes_everything(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    for name in ("demo.mcap", "demo.json", "demo.rrd", "truth.json"):
        assert (out / name).stat().st_size > 0
    text = capsys.readouterr().out
    truth = json.loads((out / "truth.json").read_text())
    points = truth["points"]
    assert max(points, key=points.__getitem__) != truth["background"]
    assert "verdict vs truth: right" in text
    assert f"rerun {out / 'demo.rrd'}" in text


def test_a_closed_pipe_is_not_a_traceback(recording) -> None:  # type: ignore[no-untyped-def]
    path, _ = recording
    proc = subprocess.Popen([sys.executable, "-m", "bgrerun.cli.main", "analyze", str(path),
                             "--json", "-"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.read(10)
    proc.stdout.close()
    _, err = proc.communicate()
    assert b"Traceback" not in err
    assert proc.returncode in (0, 141)


def test_report_modules_are_imported_while_pairs_are_scored() -> None:
    """``import_while_scoring`` imports once, at the first pair's result while others are
    outstanding (never at the last one, nor at another stage), and passes every call on."""
    from bgrerun.cli.commands._common import import_while_scoring

    sys.modules.pop("colorsys", None)
    seen: list[tuple[str, int, int]] = []
    after: list[bool] = []
    call = import_while_scoring(("colorsys",), lambda *a: seen.append(a),
                                then=lambda: after.append("colorsys" in sys.modules))
    call("bodies", 1, 1)
    call("criteria", 4, 4)
    assert "colorsys" not in sys.modules
    call("criteria", 1, 4)
    assert "colorsys" in sys.modules
    assert after == [True]
    call("criteria", 2, 4)
    assert after == [True]  # once
    assert seen == [("bodies", 1, 1), ("criteria", 4, 4), ("criteria", 1, 4), ("criteria", 2, 4)]


def test_analyze_rrd_imports_the_report_while_scoring(recording, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``analyze --rrd`` has rerun imported before the scorer is done (while the pairs are
    scored), and ``--json`` never imports it."""
    path, _ = recording
    code = (
        "import sys\n"
        "import bgrerun.core.scorer as s\n"
        "seen = []\n"
        "orig = s._aggregate\n"
        "def spy(*a, **k):\n"
        "    seen.append('rerun' in sys.modules)\n"
        "    return orig(*a, **k)\n"
        "s._aggregate = spy\n"
        "from bgrerun.cli.main import main\n"
        "rc = main(sys.argv[1:])\n"
        "print(rc, seen[:1], 'rerun' in sys.modules)\n"
    )
    rrd = [sys.executable, "-c", code, "analyze", str(path), "--rrd", str(tmp_path / "r.rrd"),
           "--quiet"]
    res = subprocess.run(rrd, capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[-2] == "0 [True] True", res.stdout
    js = [sys.executable, "-c", code, "analyze", str(path), "--json", str(tmp_path / "a.json"),
          "--quiet"]
    res = subprocess.run(js, capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[-2] == "0 [False] False", res.stdout
