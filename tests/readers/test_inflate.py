"""Bounded decompression (readers/sources/inflate.py): every codec round-trips, a unit that
holds more or fewer bytes than it declares is refused, a bomb is refused before it costs
memory, the limits are overridable per read and from the command line."""

from __future__ import annotations

import bz2
import resource
from functools import cache
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
import zstandard
from hypothesis import given, settings
from hypothesis import strategies as st

from bgrerun.cli.main import main
from readers import ReaderError, ReadOptions, open_recording
from readers.sources.inflate import InflateError, InflateLimits, inflate, limits
from readers.writers import write_recording
from tests.hostile import corpus

GiB = 1 << 30
DATA = np.random.default_rng(0).integers(0, 4, size=300_000, dtype=np.uint8).tobytes()
CODECS = {
    "zstd": zstandard.ZstdCompressor().compress,
    "lz4": lz4.frame.compress,
    "bz2": bz2.compress,
}


@pytest.mark.parametrize("codec", sorted(CODECS))
def test_round_trip_with_and_without_a_declared_size(codec: str) -> None:
    packed = CODECS[codec](DATA)
    assert bytes(inflate(codec, packed, declared=len(DATA), what="x")) == DATA
    assert bytes(inflate(codec, packed, declared=None, what="x")) == DATA


@pytest.mark.parametrize("codec", ["lz4", "bz2"])
def test_concatenated_frames(codec: str) -> None:
    packed = CODECS[codec](DATA)
    assert bytes(inflate(codec, packed + packed, declared=2 * len(DATA), what="x")) == DATA * 2


@pytest.mark.parametrize("codec", sorted(CODECS))
@pytest.mark.parametrize("delta", [-1, 1])
def test_declared_size_must_match(codec: str, delta: int) -> None:
    with pytest.raises(InflateError, match="declares"):
        inflate(codec, CODECS[codec](DATA), declared=len(DATA) + delta, what="chunk at 7")


@pytest.mark.parametrize("codec", sorted(CODECS))
def test_cut_off_stream(codec: str) -> None:
    packed = CODECS[codec](DATA)
    with pytest.raises(InflateError):
        inflate(codec, packed[: len(packed) // 2], declared=len(DATA), what="x")


BOMBS = {
    "zstd": cache(lambda: corpus.zstd_zeros(3 * GiB)),
    "zstd-no-size": cache(lambda: corpus.zstd_zeros(3 * GiB, content_size=False)),
    "lz4": cache(lambda: corpus.lz4_zeros(5 * GiB // 2)),
    "bz2": cache(lambda: corpus.bz2_zeros(3 * GiB)),
}


@pytest.mark.parametrize("name", sorted(BOMBS))
@pytest.mark.parametrize("declared", [None, 3 * GiB, 1 << 20])
def test_bombs_are_refused_small(name: str, declared: int | None) -> None:
    """Refused before much is inflated: the process grows by far less than the bomb's size
    (the time it takes is benchmarks/bench_hostile.py's business)."""
    bomb = BOMBS[name]()
    codec = name.split("-", maxsplit=1)[0]
    if codec != "zstd" and declared is None:
        declared = 1 << 22  # ROS 1 and MCAP chunks always declare their size
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(InflateError, match=r"bomb|declares"):
        inflate(codec, bomb, declared=declared, what="chunk")
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 150


def test_limits_are_overridable() -> None:
    packed = zstandard.ZstdCompressor().compress(bytes(8 << 20))  # 8 MiB of zeros: ~1000x
    with limits(InflateLimits(ratio=10.0)), pytest.raises(InflateError, match="ratio"):
        inflate("zstd", packed, declared=8 << 20, what="x")
    with limits(InflateLimits(ratio=1e9, max_bytes=1 << 22)), pytest.raises(
        InflateError, match="cap"
    ):
        inflate("zstd", packed, declared=8 << 20, what="x")
    with limits(InflateLimits(ratio=1e9)):
        assert len(inflate("zstd", packed, declared=8 << 20, what="x")) == 8 << 20


@pytest.fixture(scope="module")
def zstd_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("inflate")
    return write_recording(d / "z.mcap", corpus.segments(), layout="mcap-ros2",
                           compression="zstd", chunk_size=1 << 22)


def test_read_options_carry_the_limits(zstd_mcap: Path) -> None:
    assert open_recording(zstd_mcap).segments
    with pytest.raises(ReaderError, match=r"64\.0 KiB cap"):
        open_recording(zstd_mcap, ReadOptions(max_inflate_bytes=1 << 16))


def test_cli_flags(zstd_mcap: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(zstd_mcap), "--max-inflate-size", "64K"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "cap" in err[0]
    assert str(zstd_mcap) in err[0]
    assert main(["inspect", str(zstd_mcap), "--max-inflate-ratio", "1e6",
                 "--max-inflate-size", "2G"]) == 0
    with pytest.raises(SystemExit):
        main(["inspect", str(zstd_mcap), "--max-inflate-size", "lots"])


def test_many_blobs_fast_path_and_pieces() -> None:
    """ROS 2 per-message blobs: sized and unsized frames inflate alike, at most about
    ``max_total`` bytes at a time (at least one blob), and a bomb among them is refused,
    naming it."""
    from readers.sources.inflate import inflate_zstd_blobs

    msgs = [bytes([i]) * (1000 + i) for i in range(50)]
    sized = zstandard.ZstdCompressor()
    unsized = zstandard.ZstdCompressor(write_content_size=False)
    blobs = [(sized if i % 2 else unsized).compress(m) for i, m in enumerate(msgs)]
    with limits(InflateLimits()):
        got = inflate_zstd_blobs(blobs, str, max_total=1 << 30)
        assert [bytes(g) for g in got] == msgs
        first = inflate_zstd_blobs(blobs, str, max_total=2500)
        assert [bytes(g) for g in first] == msgs[:3]  # 1000 + 1001 < 2500 <= + 1002
        assert len(inflate_zstd_blobs(blobs, str, max_total=1)) == 1
        bomb = corpus.zstd_zeros(64 << 20)
        with pytest.raises(InflateError, match="blob 3"):
            inflate_zstd_blobs([*blobs[:3], bomb], lambda i: f"blob {i}", max_total=1 << 30)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(codec=st.sampled_from(["zstd", "lz4", "bz2"]),
       data=st.binary(max_size=300),
       declared=st.one_of(st.none(), st.integers(0, 1 << 40)),
       cut=st.integers(0, 400))
def test_garbage_only_ever_raises_inflate_error(codec: str, data: bytes,
                                                declared: int | None, cut: int) -> None:
    """Random bytes, or a real stream cut short or with garbage appended, under any
    declared size: the result is the right bytes or an InflateError, nothing else."""
    real = CODECS[codec](DATA[:5000])
    for blob in (data, real[:cut], real + data):
        with limits(InflateLimits()):
            try:
                out = inflate(codec, blob, declared=declared, what="x")
            except InflateError:
                continue
        assert declared is None or len(out) == declared
