"""The criteria registry: one declaration per criterion that every consumer iterates.

A sixth criterion, declared here in the test and registered with
:func:`bgrerun.core.criteria.extended`, must flow into the analysis JSON, the combiner's
features, the batch index's columns, the annotation schema and the report without any of
those modules naming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import jsonschema
import numpy as np
import pyarrow.parquet as pq
import pytest

from bgrerun.batch.index import IndexRow, criterion_columns, read_index, write_index
from bgrerun.batch.worker import verdict_fields
from bgrerun.core import criteria
from bgrerun.core.analysis import Analysis
from bgrerun.core.criteria.base import (
    CriterionResult,
    Feature,
    JsonValue,
    PairContext,
    PairScore,
    margin_of,
    own_scores,
)
from bgrerun.core.family import PairFamily
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.core.verdict import CombinerModel, default_model, feature_names
from bgrerun.synth.generators import make_scene
from bgrerun.synth.scene import Scene

NAME = "spin"


@dataclass(frozen=True, slots=True)
class SpinDetail:
    """The toy criterion's per-pair number."""

    rate_deg_s: float
    frames: int

    def to_json(self) -> dict[str, JsonValue]:
        return {"spin_rate_deg_s": self.rate_deg_s, "spin_frames": self.frames}


class Spin:
    """A toy but real criterion: how fast the segment turns seen from the hypothesis (RMS,
    degrees per second); the background is the frame in which things turn least."""

    name = NAME
    section = "test"
    description = "RMS angular speed of the segment in the hypothesis' frame"
    needs_scale = False
    scale = False
    features = (Feature("scores", 0.5, own_scores),)

    def score(self, fam: PairFamily, ctx: PairContext) -> PairScore:
        w = fam.omega_o[fam.omega_ok]
        if w.shape[0] < 5:
            return PairScore(value=float("nan"), informative=False, reasons=("too few frames",))
        rate = float(np.rad2deg(np.sqrt(np.mean(np.sum(w * w, axis=1)))))
        return PairScore(value=rate, detail=SpinDetail(rate_deg_s=rate, frames=int(w.shape[0])))

    def aggregate(self, pairs: dict[tuple[str, str], PairScore],
                  hypotheses: list[str]) -> CriterionResult:
        scores = {}
        for h in hypotheses:
            own = [p.value for (hh, _), p in pairs.items() if hh == h and np.isfinite(p.value)]
            scores[h] = float(np.mean(own)) if own else float("nan")
        best, margin = margin_of(scores, floor=0.5)
        return CriterionResult(name=NAME, scores=scores, background=best,
                               informative=best is not None, margin=margin,
                               reasons=(), pairs=pairs)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return make_scene("playground", rng=np.random.default_rng(11), noise="realistic")


@pytest.fixture(scope="module")
def plain(scene: Scene) -> Analysis:
    return analyze(scene.recording, ScoreOptions(evidence=True))


@pytest.fixture(scope="module")
def with_spin(scene: Scene) -> Analysis:
    shipped = default_model()
    named = shipped.named_weights()
    with criteria.extended(Spin()):
        # the combiner's fit is the one other thing a new criterion needs: here its
        # feature gets weight 0, so the verdict must be the shipped model's
        weights = tuple(named.get(n, 0.0) for n in feature_names())
        model = CombinerModel(weights=weights, threshold=shipped.threshold,
                              fitted_on=shipped.fitted_on)
        return analyze(scene.recording, ScoreOptions(evidence=True), model=model)


def test_registry_holds_the_shipped_criteria_once() -> None:
    assert criteria.names() == criteria.CRITERIA == (
        "independence", "heading", "planarity", "rotation_independence", "rank")
    assert criteria.registry() is criteria.REGISTRY
    for c in criteria.REGISTRY:
        assert c.description
        assert c.section
        assert c.features
        assert c.features[0].source == "scores"
    assert [c.name for c in criteria.REGISTRY if c.scale] == [
        "independence", "heading", "planarity"]
    with pytest.raises(ValueError, match="already registered"), \
            criteria.extended(Spin(), Spin()):
        pass
    assert criteria.names() == criteria.CRITERIA


def test_a_registered_criterion_is_scored_and_combined(plain: Analysis,
                                                       with_spin: Analysis) -> None:
    assert criteria.names() == criteria.CRITERIA  # the registry is restored afterwards
    assert list(with_spin.criteria) == [*criteria.CRITERIA, NAME]
    res = with_spin.criteria[NAME]
    assert res.pairs.keys() == plain.criteria["independence"].pairs.keys()
    assert all(isinstance(p.detail, SpinDetail) for p in res.pairs.values()
               if np.isfinite(p.value))
    finite = {h: v for h, v in res.scores.items() if np.isfinite(v)}
    assert finite.keys() == set(with_spin.hypotheses)
    assert res.background == min(finite, key=finite.__getitem__)
    # the other criteria and the verdict are untouched (the new feature has weight 0)
    for c in criteria.CRITERIA:
        ours, theirs = with_spin.criteria[c].scores, plain.criteria[c].scores
        assert ours.keys() == theirs.keys()
        assert np.array_equal(list(ours.values()), list(theirs.values()), equal_nan=True)
    assert with_spin.verdict.pick == plain.verdict.pick
    for h, p in plain.verdict.probabilities.items():
        assert with_spin.verdict.probabilities[h] == pytest.approx(p, rel=1e-9, abs=1e-12)
    assert with_spin.evidence is not None
    assert NAME in with_spin.evidence.scores


def test_a_registered_criterion_needs_the_combiner_refitted(scene: Scene) -> None:
    shipped = default_model()
    with criteria.extended(Spin()):
        with pytest.raises(ValueError, match="other features"):
            default_model()
        with pytest.raises(ValueError, match="other features"):
            analyze(scene.recording, model=shipped)


def test_a_registered_criterion_reaches_the_json_index_schema_and_report(
        with_spin: Analysis, tmp_path: Path) -> None:
    from bgrerun.annotate.annotation import analysis_json_schema
    from bgrerun.report.geometry import recording_frames, segment_colors
    from bgrerun.report.text import Drawing, hypothesis_note, pair_note, summary

    res = with_spin.criteria[NAME]
    doc = with_spin.to_json()
    with criteria.extended(Spin()):
        assert f"{NAME}.scores.informative [free camera]" in feature_names()
        # the analysis JSON
        assert doc["criteria"][NAME]["background"] == res.background
        h, k = next(iter(res.pairs))
        assert doc["hypotheses"][h]["objects"][k][NAME]["spin_rate_deg_s"] == \
            pytest.approx(res.pairs[(h, k)].value)
        # the annotation schema names it, and the document validates
        schema = analysis_json_schema()
        assert NAME in schema["properties"]["criteria"]["properties"]
        jsonschema.validate(doc, schema)
        # the batch index: a criterion_spin column, read back
        assert criterion_columns()[-1] == f"criterion_{NAME}"
        row = IndexRow(path="/data/r.mcap", name="r", container="mcap", options_sha256="o",
                       bgrerun_version="v", **verdict_fields(doc))
        index = tmp_path / "index.parquet"
        write_index(index, [row])
        table = pq.read_table(index)
        assert table.column(f"criterion_{NAME}").to_pylist() == [res.background]
        back = read_index(index)["/data/r.mcap"]
        assert back.criteria()[NAME] == res.background
        assert back.criteria()["heading"] == doc["criteria"]["heading"]["background"]
        # the report's documents list it
        frames = recording_frames(with_spin, 1000)
        drawing = Drawing(frames=frames.count, stride=1, drawn_frames=frames.count,
                          points_total=0, points_drawn=0, max_points=0)
        text = summary(with_spin, frames, segment_colors(with_spin), drawing)
        assert f"| {NAME} | {res.background} |" in text
        assert f"| {NAME} | " in hypothesis_note(with_spin, h)
        assert f"| {NAME} | " in pair_note(with_spin, h, k)
    # without it, the index has its five columns again
    assert criterion_columns() == tuple(f"criterion_{c}" for c in criteria.CRITERIA)
