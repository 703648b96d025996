"""The report's own Arrow builders match the SDK's, and drawing rebuilds no family."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from scipy.spatial.transform import Rotation

from bgrerun.core.analysis import Analysis
from bgrerun.core.scorer import Families
from bgrerun.report import geometry, write_rrd
from bgrerun.report.log import _Bars, _Logger, _segments_column, quaternions

from .conftest import component_values


def test_quaternions_match_scipy_also_at_half_turns() -> None:
    rng = np.random.default_rng(7)
    rots = Rotation.random(5000, random_state=rng)
    half = Rotation.from_rotvec(np.pi * np.array(
        [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0] / np.sqrt(2), [0, 0, 0]]))
    m = np.concatenate([rots.as_matrix(), half.as_matrix()])
    q = quaternions(m)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.abs(Rotation.from_quat(q).as_matrix() - m).max() < 1e-12


def test_batched_bars_equal_the_sdk_bar_chart(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    charts = []
    for n in (1, 5, 241):
        x = np.sort(rng.normal(size=n))
        y = rng.random(n)
        y[0] = np.nan if n > 1 else y[0]
        charts.append((x, y, float(rng.random()), [int(v) for v in rng.integers(0, 256, 4)]))
    ours, sdk = tmp_path / "ours.rrd", tmp_path / "sdk.rrd"
    rec = rr.RecordingStream("t", recording_id="a")
    rec.save(ours)
    lg = _Logger(rec, ())
    bars = _Bars()
    for i, (x, y, w, c) in enumerate(charts):
        assert bars.add(f"/bars/{i}", x, y, width=w, color=c)
    assert not bars.add("/bars/none", np.array([np.nan]), np.array([1.0]), width=1.0,
                        color=[0, 0, 0, 255])
    bars.send(lg)
    rec.flush()
    rec.disconnect()
    ref = rr.RecordingStream("t", recording_id="b")
    ref.save(sdk)
    for i, (x, y, w, c) in enumerate(charts):
        ok = np.isfinite(x) & np.isfinite(y)
        ref.log(f"/bars/{i}", rr.BarChart(y[ok], abscissa=x[ok],
                                          widths=np.full(int(ok.sum()), w, np.float32),
                                          color=c), static=True)
    ref.flush()
    ref.disconnect()
    for i in range(len(charts)):
        for comp in ("BarChart:values", "BarChart:abscissa", "BarChart:widths",
                     "BarChart:color"):
            got = component_values(ours, f"/bars/{i}", comp)
            want = component_values(sdk, f"/bars/{i}", comp)
            assert got == want, (i, comp)
    assert component_values(ours, "/bars/none", "BarChart:values") == []


def test_segments_column_equals_the_sdk(tmp_path: Path) -> None:
    pts = np.random.default_rng(4).normal(size=(50, 2, 3))
    frames = np.arange(50, dtype=np.int64)
    out = {}
    for name, cols in (("ours", _segments_column(pts)),
                       ("sdk", rr.LineStrips3D.columns(strips=pts.astype(np.float32)))):
        path = tmp_path / f"{name}.rrd"
        rec = rr.RecordingStream("t", recording_id=name)
        rec.save(path)
        rec.send_columns("/trail", indexes=[rr.TimeColumn("frame", sequence=frames)],
                         columns=cols)
        rec.flush()
        rec.disconnect()
        out[name] = component_values(path, "/trail", "LineStrips3D:strips")
    assert out["ours"] == out["sdk"]
    assert len(out["ours"]) == 50


def test_drawing_rebuilds_no_family(demo: Analysis, tmp_path: Path,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The replay places every object from the scorer's pairing at the drawn frames only;
    a family rebuilt for drawing (a full pairing plus every pose's rotations, twice per pair)
    was most of the report's time."""
    assert isinstance(demo.families, Families)

    def refuse(self: Families, key: tuple[str, str]) -> None:
        raise AssertionError(f"family {key} rebuilt for drawing")

    monkeypatch.setattr(Families, "__getitem__", refuse)
    # a fresh analysis object, so nothing is cached from other tests
    fresh = dataclasses.replace(demo)
    geometry._PLACEMENTS.pop(fresh, None)
    write_rrd(fresh, tmp_path / "r.rrd")
    assert (tmp_path / "r.rrd").stat().st_size > 0
