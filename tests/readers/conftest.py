"""Shared fixtures of the reader tests: seeded segments, a place to write recordings, the
real recordings folder."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from readers.records import SegmentTrack

PROJECT_ROOT = Path(__file__).resolve().parents[2]
BASE_NS = 1_700_000_000_123_456_789
PERIOD_NS = 33_366_667


def real_data_dir() -> Path | None:
    """``$BGRERUN_REAL_DATA`` or ``<project root>/../shared/data/real`` if it exists."""
    env = os.environ.get("BGRERUN_REAL_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(PROJECT_ROOT / ".." / "shared" / "data" / "real")
    for c in candidates:
        if (c / "README.md").is_file():
            return c.resolve()
    return None


@pytest.fixture(scope="session")
def real() -> Path:
    """The real recordings folder (tests skip when it is absent)."""
    found = real_data_dir()
    if found is None:
        pytest.skip(
            "real recordings not found: set BGRERUN_REAL_DATA or put them in "
            "../shared/data/real beside the project"
        )
    return found


def make_segment(
    rng: np.random.Generator,
    name: str,
    n: int,
    *,
    start_ns: int = BASE_NS,
    npoints: int = 0,
    jitter: bool = True,
) -> SegmentTrack:
    """A random segment: unit quaternions, positions, float32-exact points."""
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    stamps = start_ns + np.arange(n, dtype=np.int64) * PERIOD_NS
    if jitter:
        stamps = stamps + rng.integers(0, 1000, size=n)
    points = rng.normal(size=(npoints, 3)).astype(np.float32).astype(np.float64) * 4.0
    return SegmentTrack(
        name=name,
        pose_topic="",
        points_topic=None,
        frame_id=name,
        stamps_ns=stamps.astype(np.int64),
        quat_xyzw=quat,
        position=rng.normal(size=(n, 3)) * 3.0,
        points=points,
    )


@pytest.fixture
def segments() -> list[SegmentTrack]:
    """Three segments over different, partly overlapping frames; one without points."""
    rng = np.random.default_rng(7)
    return [
        make_segment(rng, "world", 40, npoints=120),
        make_segment(rng, "car_1", 25, start_ns=BASE_NS + 10 * PERIOD_NS + 77, npoints=60),
        make_segment(rng, "ped-2", 30, start_ns=BASE_NS + 3 * PERIOD_NS + 5),
    ]


def target(tmp_path: Path, layout: str, stem: str = "rec") -> Path:
    """A path with the usual extension for a layout."""
    if layout.startswith("mcap"):
        return tmp_path / f"{stem}.mcap"
    if layout == "ros1bag":
        return tmp_path / f"{stem}.bag"
    return tmp_path / stem


Writer = Callable[..., Path]
