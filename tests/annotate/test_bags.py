"""ROS 1 bags and ROS 2 bag directories get a sidecar MCAP; the bag is only read."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from annotate_helpers import ANNOTATION_TOPICS, Base, dump, leftovers, tree_state

from bgrerun.annotate.annotation import SOURCE_METADATA, annotate, content_sha256


def _manifest_sha256(directory: Path) -> str:
    lines = "".join(
        f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {p.relative_to(directory).as_posix()}\n"
        for p in sorted(directory.rglob("*"), key=lambda q: q.relative_to(directory).as_posix())
        if p.is_file()
    )
    return hashlib.sha256(lines.encode()).hexdigest()


def assert_sidecar(out: Path, src: Path, *, evidence: int) -> None:
    d = dump(out)
    assert d.profile == ""
    assert d.library.startswith("bgrerun ")
    assert [c[0] for c in d.channels] == list(ANNOTATION_TOPICS)
    assert [c[1] for c in d.channels] == ["json", "json"]
    assert [s[1] for s in d.schemas] == ["jsonschema", "jsonschema"]
    topics = [m[0][0] for m in d.messages]
    assert topics.count(ANNOTATION_TOPICS[0]) == 1
    assert topics.count(ANNOTATION_TOPICS[1]) == evidence
    assert d.attachments == []
    names = [name for name, _ in d.metadata]
    assert names == [SOURCE_METADATA]
    meta = d.metadata[0][1]
    assert meta["path"] == str(src)
    assert meta["name"] == src.name
    want = _manifest_sha256(src) if src.is_dir() else hashlib.sha256(src.read_bytes()).hexdigest()
    assert meta["sha256"] == want == content_sha256(src)
    assert meta["sha256_of"] == ("directory manifest" if src.is_dir() else "file")


def test_ros1_bag_through_the_cli(tmp_path: Path, base: Base,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    from bgrerun.cli.commands.annotate import run
    from readers.writers import write_recording

    bag = write_recording(tmp_path / "in.bag", base.segments, layout="ros1bag")
    before = tree_state(bag)
    out = tmp_path / "sidecar.mcap"
    assert run(path=str(bag), out=str(out)) == 0
    printed = capsys.readouterr().out
    assert "sidecar" in printed
    assert str(out) in printed
    assert tree_state(bag) == before
    ev = json.loads(next(m for m in dump(out).messages if m[0][0] == ANNOTATION_TOPICS[0])[4])
    assert ev["input"] == str(bag)
    assert_sidecar(out, bag, evidence=len([m for m in dump(out).messages
                                           if m[0][0] == ANNOTATION_TOPICS[1]]))
    assert dump(out).metadata[0][1]["container"] == "ros1bag"
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("layout", ["ros2bag-sqlite3", "ros2bag-mcap"])
def test_ros2_bag_directory(tmp_path: Path, base: Base, layout: str) -> None:
    from readers.writers import write_recording

    bag = write_recording(tmp_path / "bagdir", base.segments, layout=layout)
    assert bag.is_dir()
    before = tree_state(bag)
    out = tmp_path / "sidecar.mcap"
    result = annotate(bag, out, analysis=base.analysis)
    assert result.kind == "sidecar"
    assert result.copied is None
    assert tree_state(bag) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bagdir", "sidecar.mcap"]
    ev = base.analysis.evidence
    assert_sidecar(out, bag, evidence=ev.stamps_ns.shape[0])
    assert dump(out).metadata[0][1]["container"] == "ros2bag"
    start = base.analysis.recording.provenance.start_ns
    analysis_msg = next(m for m in dump(out).messages if m[0][0] == ANNOTATION_TOPICS[0])
    assert analysis_msg[1] == start == result.analysis_time_ns


def test_ros2_db3_inside_its_directory(tmp_path: Path, base: Base) -> None:
    """A ``.db3`` given directly: the sidecar hashes that file."""
    from readers.writers import write_recording

    bag = write_recording(tmp_path / "bagdir", base.segments, layout="ros2bag-sqlite3")
    db3 = next(bag.glob("*.db3"))
    before = tree_state(bag)
    out = tmp_path / "db3.mcap"
    annotate(db3, out, analysis=base.analysis)
    assert tree_state(bag) == before
    assert_sidecar(out, db3, evidence=base.analysis.evidence.stamps_ns.shape[0])
