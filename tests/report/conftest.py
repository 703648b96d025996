"""Analyses of synthetic scenes for the report tests, and a deterministic RRD summary."""

from __future__ import annotations

import dataclasses
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bgrerun.core.analysis import Analysis
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.synth.generators import make_scene

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.executable).parent
RERUN = VENV_BIN / "rerun"


@pytest.fixture(scope="session")
def demo_scene() -> Any:
    return make_scene("demo", rng=np.random.default_rng(1), noise="realistic", frames=200)


@pytest.fixture(scope="session")
def demo(demo_scene: Any) -> Analysis:
    """A decided analysis with evidence (a car and a person on stairs)."""
    return analyze(demo_scene.recording, ScoreOptions(evidence=True))


@pytest.fixture(scope="session")
def undecided(demo: Analysis) -> Analysis:
    """The same analysis with the verdict made undecided (the scorer is tuned elsewhere, so
    the undecided case is built rather than searched for)."""
    v = demo.verdict
    runner_up = sorted(v.probabilities, key=lambda h: -v.probabilities[h])[1]
    verdict = dataclasses.replace(v, background=None, decided=False, pick=runner_up,
                                  confidence=0.41, reasons=("built undecided for a test",))
    return dataclasses.replace(demo, verdict=verdict)


@pytest.fixture(scope="session")
def tripod() -> Analysis:
    """A static camera: relative scales unobservable."""
    scene = make_scene("tripod", rng=np.random.default_rng(2), noise="realistic", frames=150)
    return analyze(scene.recording, ScoreOptions(evidence=True))


@dataclass
class EntitySummary:
    """What one entity holds in an RRD."""

    components: set[str] = field(default_factory=set)
    rows: dict[str, int] = field(default_factory=lambda: defaultdict(int))  # per component
    timelines: set[str] = field(default_factory=set)
    static: bool = False


def rrd_summary(path: Path) -> dict[str, EntitySummary]:
    """Entity path -> components, rows per component, timelines (recording store only)."""
    from rerun.chunk import RrdReader

    out: dict[str, EntitySummary] = defaultdict(EntitySummary)
    for chunk in RrdReader(path).stream():
        e = out[chunk.entity_path]
        e.timelines |= set(chunk.timeline_names)
        e.static |= chunk.is_static
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if name == "RowId" or name.startswith("rerun.controls") or name in chunk.timeline_names:
                continue
            col = rb.column(name)
            e.components.add(name)
            e.rows[name] += int(len(col) - col.null_count)
    return dict(out)


def component_values(path: Path, entity: str, component: str) -> list[Any]:
    """Every row of ``component`` at ``entity``, as Python values, in file order."""
    from rerun.chunk import RrdReader

    vals: list[Any] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity:
            continue
        rb = chunk.to_record_batch()
        if component in rb.schema.names:
            vals.extend(rb.column(component).to_pylist())
    return vals


def headless_render(parts: list[Path], out: Path, size: str = "1600x900") -> Any:
    """Render the concatenation of ``parts`` (e.g. a blueprint ``.rbl``, then an ``.rrd``)
    with the real viewer, headless; ``(H, W, 3)`` uint8, or a skip when the
    viewer cannot render here (it needs Vulkan, e.g. Debian ``mesa-vulkan-drivers``)."""
    import os
    import subprocess
    import tempfile

    from PIL import Image

    data = b"".join(p.read_bytes() for p in parts)
    runtime = tempfile.mkdtemp(prefix="xdg-")
    os.chmod(runtime, 0o700)
    env = {**os.environ, "XDG_RUNTIME_DIR": runtime}
    try:
        res = subprocess.run(
            # its own port: another headless viewer may hold the default one, and the data
            # would go there
            [str(RERUN), "-", "--headless", "--port", "auto", "--renderer", "vulkan",
             "--screenshot-to", str(out), "--window-size", size],
            input=data, capture_output=True, timeout=180, check=False, env=env)
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"the Rerun viewer could not run headless here: {err}")
    if res.returncode != 0 or not out.exists():
        pytest.skip("the Rerun viewer could not render headless here (needs Vulkan, e.g. "
                    f"Debian mesa-vulkan-drivers): {res.stderr.decode(errors='replace')[-300:]}")
    with Image.open(out) as im:
        return np.asarray(im.convert("RGB"))
