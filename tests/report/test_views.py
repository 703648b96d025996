"""What a person sees: the report rendered headless by the real viewer, view by view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun.blueprint as rrb

from bgrerun.analysis import Analysis
from bgrerun.commands import demo as demo_command
from bgrerun.commands.analyze import analyze_path
from bgrerun.report.blueprint import replay_view
from bgrerun.report.log import hypotheses_in_order
from bgrerun.report.paths import Paths

from .conftest import component_values, headless_render


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What ``bgrerun demo`` writes, exactly as a new user gets it."""
    out = tmp_path_factory.mktemp("views") / "demo"
    assert demo_command.run(out=str(out)) == 0
    return out


@pytest.fixture(scope="module")
def demo_rrd(demo_out: Path) -> Path:
    return demo_out / "demo.rrd"


@pytest.fixture(scope="module")
def demo(demo_out: Path) -> Analysis:
    """The analysis the demo's report was written from (read back from its recording)."""
    return analyze_path(str(demo_out / "demo.mcap"), evidence=True)


def _only(view: rrb.View, where: Path) -> Path:
    """A blueprint showing ``view`` alone, to append to a report (the last one wins)."""
    path = where / "only.rbl"
    rrb.Blueprint(view, collapse_panels=True).save("bgrerun", path)
    return path


def test_camera_frustum_lines_are_ui_points(demo: Analysis, demo_rrd: Path) -> None:
    """A Pinhole's line width is a radius: positive in scene units (1.5 of them drew a
    filled disc over a scene a few units wide), negative in UI points."""
    paths = Paths()
    for h in demo.hypotheses:
        widths = component_values(demo_rrd, paths.camera(h), "Pinhole:line_width")
        assert widths, h
        assert all(w is not None and w[0] < 0 for w in widths), (h, widths)


@pytest.mark.parametrize("rank", [0, 1, 2])
def test_replay_is_unobstructed(demo: Analysis, demo_rrd: Path, tmp_path: Path,
                                rank: int) -> None:
    """Every hypothesis' 3D replay at the last frame: no filled blob over the scene. The
    scene is dark with light-grey points, thin lines and labels; a disc of near-white
    covered a tenth of the view."""
    hyps = hypotheses_in_order(demo)
    h = hyps[rank]
    rgb = headless_render([demo_rrd, _only(replay_view(demo, h, Paths(), h), tmp_path)],
                          tmp_path / "replay.png")
    body = rgb[rgb.shape[0] // 10 : rgb.shape[0] * 19 // 20]
    white = np.all(body >= 235, axis=2)
    assert float(white.mean()) < 0.01, f"{h}: {white.mean():.3f} of the view is near-white"
    # and the scene is there: the background's grey points and the objects' colours
    quant = {tuple(int(c) for c in px) for px in (body.reshape(-1, 3) // 32)[::7]}
    assert len(quant) >= 6
