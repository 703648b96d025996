"""Every record of an MCAP input survives ``annotate`` unchanged (read raw with ``mcap``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from annotate_helpers import (
    ANNOTATION_TOPICS,
    Base,
    chunk_compressions,
    dump,
    real_file,
    write_zoo,
)

from bgrerun import __version__
from bgrerun.annotate.annotation import SOURCE_METADATA, annotate, content_sha256, copy_mcap

SUFFIX = f" + bgrerun {__version__}"

# (id, write_recording keyword arguments)
VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("ros2-cdr-zstd", {"layout": "mcap-ros2"}),
    ("ros2-lz4", {"layout": "mcap-ros2", "compression": "lz4"}),
    ("ros2-uncompressed", {"layout": "mcap-ros2", "compression": "none"}),
    ("ros2-no-summary", {"layout": "mcap-ros2", "mcap_summary": False}),
    ("ros2-small-chunks-tf", {"layout": "mcap-ros2", "chunk_size": 4096,
                              "pose_type": "TFMessage", "distractors": True}),
    ("ros1-profile", {"layout": "mcap-ros1"}),
    ("json", {"layout": "mcap-json", "pose_type": "PoseInFrame", "points_type": "PointCloud"}),
    ("protobuf", {"layout": "mcap-protobuf", "pose_type": "PoseInFrame",
                  "points_type": "PointCloud", "compression": "lz4"}),
]


def assert_preserved(src: Path, out: Path, *, extra_metadata: int = 1,
                     annotated: bool = True) -> None:
    """``out`` holds every record of ``src``, unchanged, plus only the annotation."""
    a, b = dump(src), dump(out)
    rest = b.without(ANNOTATION_TOPICS)
    assert rest.profile == a.profile
    assert rest.library == (a.library + SUFFIX if a.library else f"bgrerun {__version__}")
    assert rest.schemas == a.schemas
    assert rest.channels == a.channels
    assert rest.messages == a.messages
    assert rest.messages_by_time == a.messages_by_time
    assert rest.attachments == a.attachments
    assert rest.metadata[: len(a.metadata)] == a.metadata
    assert len(rest.metadata) == len(a.metadata) + extra_metadata
    if annotated:
        assert [c[0] for c in b.channels[len(a.channels):]] == list(ANNOTATION_TOPICS)
        assert len(b.schemas) == len(a.schemas) + 2


@pytest.mark.parametrize(("name", "kwargs"), VARIANTS, ids=[v[0] for v in VARIANTS])
def test_writer_variants_survive(tmp_path: Path, base: Base, name: str,
                                 kwargs: dict[str, Any]) -> None:
    from readers.writers import write_recording

    src = write_recording(tmp_path / f"{name}.mcap", base.segments, **kwargs)
    before = src.read_bytes()
    out = tmp_path / "out.mcap"
    result = annotate(src, out, analysis=base.analysis)
    assert src.read_bytes() == before
    assert result.kind == "copy"
    assert_preserved(src, out)
    a, b = dump(src), dump(out)
    # Inputs numbered 1..n in order keep their ids.
    assert b.channel_ids[: len(a.channel_ids)] == a.channel_ids
    assert b.schema_ids[: len(a.schema_ids)] == a.schema_ids
    # Compression is preserved, CRCs are on, the summary is complete.
    in_comp, _ = chunk_compressions(src)
    out_comp, top = chunk_compressions(out)
    assert out_comp == in_comp
    assert top == 0
    assert result.copied is not None
    assert result.copied.messages == len(a.messages)
    from mcap.reader import make_reader

    with out.open("rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary is not None
    assert summary.statistics is not None
    assert summary.statistics.message_count == len(b.messages)
    assert summary.chunk_indexes
    meta = dict(b.metadata)[SOURCE_METADATA]
    assert meta["sha256"] == content_sha256(src)
    assert meta["name"] == src.name
    assert meta["size"] == str(src.stat().st_size)


@pytest.mark.parametrize(("compression", "chunked"),
                         [("zstd", True), ("lz4", True), ("", True), ("", False)],
                         ids=["zstd", "lz4", "none", "unchunked"])
def test_zoo_survives(tmp_path: Path, compression: str, chunked: bool) -> None:
    """Odd ids (channel 0), twin channels and schemas, schemaless channels, attachments and
    metadata between chunks, messages out of log-time order, extreme sequence numbers."""
    src = write_zoo(tmp_path / "zoo.mcap", compression=compression, chunked=chunked)
    out = tmp_path / "out.mcap"
    stats = copy_mcap(src, out, library_suffix=True)
    assert_preserved(src, out, extra_metadata=0, annotated=False)
    a = dump(src)
    assert len(a.messages) == 8
    assert len(a.channels) == 4
    assert len(a.attachments) == 3
    assert len(a.metadata) == 3
    assert stats.start_ns == 0
    assert stats.end_ns == 3_000_000_000
    assert (stats.messages, stats.channels, stats.schemas) == (8, 4, 3)
    in_comp, in_top = chunk_compressions(src)
    out_comp, out_top = chunk_compressions(out)
    assert out_comp == in_comp
    assert (out_top > 0) == (in_top > 0)


def test_library_kept_on_request(tmp_path: Path) -> None:
    src = write_zoo(tmp_path / "zoo.mcap")
    out = tmp_path / "out.mcap"
    copy_mcap(src, out, library_suffix=False)
    assert dump(out).library == "hand-written zoo 1.0"


def test_annotated_output_reads_back_the_same(tmp_path: Path, base: Base) -> None:
    """The readers ignore the annotation channels: the copy analyses like the original."""
    from bgrerun import analyze

    out = tmp_path / "out.mcap"
    annotate(base.mcap, out, analysis=base.analysis)
    again = analyze(out)
    first = base.analysis.to_json()
    second = again.to_json()
    for key in ("background", "decided", "confidence", "probabilities", "segments"):
        assert second[key] == first[key], key


def test_real_nav2_turtlebot(tmp_path: Path) -> None:
    """A real ROS 2 MCAP (Go writer: ids 6, 9, 13, 24), annotated through the CLI."""
    from bgrerun.cli.commands.annotate import run

    src = real_file("evo/nav2_turtlebot.mcap")
    out = tmp_path / "nav2.mcap"
    assert run(path=str(src), out=str(out), quiet=True) == 0
    assert_preserved(src, out)
    assert dump(src).channel_ids == [6, 9, 13, 24]
    assert dump(out).channel_ids[:4] == [1, 2, 3, 4]
    assert chunk_compressions(out)[0] == {"zstd"}


def test_real_pointcloudset_copy_layer(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A real ROS 1-profile MCAP with channel id 0 and two /rosout channels: it holds no SfM
    segments, so annotate refuses it (exit 2) and the copy layer is tested directly."""
    from bgrerun.cli.commands.annotate import run

    src = real_file("pointcloudset/test.mcap")
    out = tmp_path / "pcs.mcap"
    assert run(path=str(src), out=str(out), quiet=True) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"bgrerun: error: {src}: ")
    assert not out.exists()
    stats = copy_mcap(src, out)
    assert_preserved(src, out, extra_metadata=0, annotated=False)
    assert 0 in dump(src).channel_ids
    assert stats.profile == "ros1"
    assert stats.channels == 11
