"""``bgrerun analyze`` on a long recording: the spans in the summary and the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bgrerun.cli.main import main
from bgrerun.synth.long import long_scene
from readers.writers import write_recording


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
