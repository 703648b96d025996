"""The ``/bgrerun/analysis`` and ``/bgrerun/evidence`` channels: schemas, content, timing."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest
from annotate_helpers import Base, check_schema, dump, schema_errors
from mcap.reader import make_reader

from bgrerun.annotate.annotation import (
    ANALYSIS_SCHEMA_NAME,
    ANALYSIS_TOPIC,
    EVIDENCE_JSON_SCHEMA,
    EVIDENCE_SCHEMA_NAME,
    EVIDENCE_TOPIC,
    analysis_json_schema,
    annotate,
    evidence_documents,
)


def read_channel(path: Path, topic: str) -> tuple[Any, Any, list[Any]]:
    """(schema, channel, messages) of ``topic``, in file order."""
    with path.open("rb") as f:
        found = list(make_reader(f, validate_crcs=True).iter_messages(
            topics=[topic], log_time_order=False))
    assert found, f"no messages on {topic}"
    return found[0][0], found[0][1], [m for _, _, m in found]


@pytest.fixture(scope="module")
def annotated(base: Base, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("channels") / "annotated.mcap"
    annotate(base.mcap, out, analysis=base.analysis)
    return out


def test_schemas_are_valid_json_schemas() -> None:
    check_schema(analysis_json_schema())
    check_schema(EVIDENCE_JSON_SCHEMA)


def test_analysis_message(annotated: Path, base: Base) -> None:
    schema, channel, messages = read_channel(annotated, ANALYSIS_TOPIC)
    assert len(messages) == 1
    assert channel.message_encoding == "json"
    assert schema.encoding == "jsonschema"
    assert schema.name == ANALYSIS_SCHEMA_NAME
    stored = json.loads(schema.data)
    assert stored == analysis_json_schema()
    doc = json.loads(messages[0].data)
    assert schema_errors(doc, stored) == []
    assert doc == base.analysis.to_json()
    # At the recording's start: the earliest log time of the input's messages.
    start = min(m[1] for m in dump(base.mcap).messages)
    assert messages[0].log_time == start
    assert messages[0].publish_time == start


def test_analysis_schema_rejects_broken_documents(base: Base) -> None:
    good = base.analysis.to_json()
    def valid(doc: Any) -> bool:
        return not schema_errors(doc, analysis_json_schema())

    assert valid(good)
    for key in analysis_json_schema()["required"]:
        bad = copy.deepcopy(good)
        del bad[key]
        assert not valid(bad), key
    mangled: list[tuple[str, Any]] = [
        ("schema", "bgrerun.analysis/2"), ("decided", "yes"), ("confidence", 1.5),
        ("background", 3), ("co_moving", [["a", 1]]), ("segments", [{"name": "a"}]),
    ]
    for key, value in mangled:
        bad = copy.deepcopy(good)
        bad[key] = value
        assert not valid(bad), key
    bad = copy.deepcopy(good)
    del bad["criteria"]["heading"]["informative"]
    assert not valid(bad)
    bad = copy.deepcopy(good)
    first = next(iter(bad["hypotheses"].values()))
    next(iter(first["objects"].values()))["relative_scale"] = "big"
    assert not valid(bad)


def test_evidence_messages(annotated: Path, base: Base) -> None:
    schema, channel, messages = read_channel(annotated, EVIDENCE_TOPIC)
    ev = base.analysis.evidence
    assert ev is not None
    assert len(messages) == ev.stamps_ns.shape[0]
    assert channel.message_encoding == "json"
    assert schema.encoding == "jsonschema"
    assert schema.name == EVIDENCE_SCHEMA_NAME
    stored = json.loads(schema.data)
    assert stored == EVIDENCE_JSON_SCHEMA
    times = [m.log_time for m in messages]
    assert times == sorted(times)
    assert times == sorted(int(t) for t in ev.stamps_ns)
    for step, m in enumerate(messages):
        doc = json.loads(m.data)
        assert schema_errors(doc, stored) == []
        assert doc["step"] == step == m.sequence
        assert doc["steps"] == len(messages)
        assert doc["stamp_ns"] == m.log_time == m.publish_time
        assert doc["frames"] == int(ev.frames[step])
        assert set(doc["scores"]) == set(ev.scores)
        for crit, per_h in ev.scores.items():
            for h, values in per_h.items():
                want = float(values[step])
                got = doc["scores"][crit][h]
                assert got == (want if math.isfinite(want) else None)
        for h, values in ev.probabilities.items():
            want = float(values[step])
            assert doc["probabilities"][h] == (want if math.isfinite(want) else None)
        finite = {h: p for h, p in doc["probabilities"].items() if p is not None}
        assert doc["leader"] == (max(finite, key=finite.__getitem__) if finite else None)


def test_evidence_documents_without_evidence(base: Base) -> None:
    import dataclasses

    bare = dataclasses.replace(base.analysis, evidence=None)
    assert evidence_documents(bare) == []


def test_no_evidence_gives_an_empty_channel(tmp_path: Path, base: Base) -> None:
    import dataclasses

    bare = dataclasses.replace(base.analysis, evidence=None)
    out = tmp_path / "out.mcap"
    result = annotate(base.mcap, out, analysis=bare)
    assert result.evidence_messages == 0
    d = dump(out)
    assert EVIDENCE_TOPIC in [c[0] for c in d.channels]
    assert not [m for m in d.messages if m[0][0] == EVIDENCE_TOPIC]


def test_already_annotated_is_refused(annotated: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from bgrerun.cli.commands.annotate import run

    out = tmp_path / "twice.mcap"
    assert run(path=str(annotated), out=str(out), quiet=True) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "already annotated" in err
    assert not out.exists()
    assert not list(tmp_path.iterdir())
