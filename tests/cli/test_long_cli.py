"""``bgrerun analyze`` on a long recording: the spans in the summary and the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bgrerun.cli.main import main
from bgrerun.synth.long import long_scene
from bgrerun.synth.writers import write_recording


def test_analyze_prints_and_writes_the_spans(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    ls = long_scene(11, duration_s=180.0, rate_hz=10.0, objects=16, camera="hand-held",
                    split=True)
    path = write_recording(tmp_path / "long.mcap", ls.recording.segments, layout="mcap-ros2")
    out = tmp_path / "a.json"
    assert main(["analyze", str(path), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    spans = doc["background_spans"]
    truth = {s.segment for s in ls.spans}
    assert [s["segment"] for s in spans] == sorted(truth)
    assert doc["method"] == "timeline"
    assert doc["background"] in truth
    assert "background over time:" in text
    lines = text.splitlines()
    at = lines.index("background over time:")
    for sp, line in zip(spans, lines[at + 1:at + 1 + len(spans)], strict=True):
        assert sp["segment"] in line
        assert f"confidence {sp['confidence']:.2f}" in line
    # warnings are summaries: no line runs on
    assert all(len(x) < 400 for x in lines)


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three minutes of walking with 16 short-lived objects, the map restarting."""
    ls = long_scene(11, duration_s=180.0, rate_hz=10.0, objects=16, camera="hand-held",
                    split=True)
    return write_recording(tmp_path_factory.mktemp("walk") / "long.mcap", ls.recording.segments,
                           layout="mcap-ros2")


def test_window_and_switch_penalty_flags_reach_the_timeline(walk: Path, tmp_path: Path) -> None:
    out = tmp_path / "a.json"
    assert main(["analyze", str(walk), "--json", str(out), "--quiet", "--window-s", "30",
                 "--switch-penalty", "5.5"]) == 0
    doc = json.loads(out.read_text())
    assert doc["method"] == "timeline"
    # 180 s in 30 s windows (10 s windows give 18)
    assert doc["timeline"]["windows"] == 6
    assert doc["timeline"]["window_s"] == pytest.approx(30.0, abs=0.5)
    assert doc["timeline"]["switch_penalty"] == 5.5
    # windows of 50 s make the recording shorter than four windows: judged as a whole
    assert main(["analyze", str(walk), "--json", str(out), "--quiet", "--window-s", "50"]) == 0
    doc = json.loads(out.read_text())
    assert doc["method"] != "timeline"
    assert "timeline" not in doc


@pytest.mark.parametrize(("args", "why"), [
    (("--window-s", "0"), "--window-s must be a number of seconds of at least 1, not 0"),
    (("--window-s", "0.5"), "--window-s must be a number of seconds of at least 1, not 0.5"),
    (("--window-s", "nan"), "--window-s must be a number of seconds of at least 1, not nan"),
    (("--window-s", "inf"), "--window-s must be a number of seconds of at least 1, not inf"),
    (("--switch-penalty", "-1"), "--switch-penalty must be a finite number of at least 0, not -1"),
    (("--switch-penalty", "nan"),
     "--switch-penalty must be a finite number of at least 0, not nan"),
])
def test_bad_timeline_values_are_one_line_and_exit_2(
        walk: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        args: tuple[str, str], why: str) -> None:
    out = tmp_path / "a.json"
    assert main(["analyze", str(walk), "--json", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err == f"bgrerun: error: {walk}: {why}\n"
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_timeline_value_that_is_no_number(walk: Path, capsys: pytest.CaptureFixture[str]
                                              ) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["analyze", str(walk), "--window-s", "ten"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("argument --window-s: invalid float value: 'ten'")


def test_help_documents_the_timeline_flags(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["analyze", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--window-s S window of the background timeline" in text
    assert "--switch-penalty LOGODDS cost of a change of background" in text
