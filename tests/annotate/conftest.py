"""Fixtures of the annotate tests: one synthetic scene, written as MCAP, and its analysis."""

from __future__ import annotations

import numpy as np
import pytest
from annotate_helpers import Base


@pytest.fixture(scope="session")
def base(tmp_path_factory: pytest.TempPathFactory) -> Base:
    from bgrerun import analyze
    from bgrerun.core.scorer import ScoreOptions
    from bgrerun.synth.generators import make_scene
    from readers.writers import write_recording

    scene = make_scene("street", rng=np.random.default_rng(0), noise="realistic", frames=60)
    d = tmp_path_factory.mktemp("base")
    path = write_recording(d / "street.mcap", scene.recording.segments, layout="mcap-ros2")
    analysis = analyze(path, score=ScoreOptions(evidence=True))
    assert analysis.evidence is not None
    return Base(scene.recording.segments, path, analysis)
