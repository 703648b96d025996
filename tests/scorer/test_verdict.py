"""The verdict: combiner, calibration, undecided, co-moving bodies, static camera."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bgrerun.core.analysis import SCHEMA
from bgrerun.core.criteria import CRITERIA
from bgrerun.core.criteria.base import CriterionResult
from bgrerun.core.criteria.heading import HeadingExtra
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.core.verdict import combine, default_model, feature_matrix, feature_names
from bgrerun.errors import ScoringError
from bgrerun.synth.generators import make_scene, random_scene
from readers.records import Recording, SegmentTrack


def heading_extra(res: CriterionResult) -> HeadingExtra:
    assert isinstance(res.extra, HeadingExtra)
    return res.extra


#: Seeds no combiner fit or validation uses (fit: 0-699, validation: 100000-100299).
SEEDS = range(300000, 300030)


def test_shipped_model_matches_the_features() -> None:
    model = default_model()
    assert len(model.weights) == len(feature_names())
    assert all(w >= 0 for w in model.weights)
    assert 0.3 <= model.threshold <= 0.9
    assert model.calibration, "the shipped model carries its calibration table"


def test_verdicts_on_unseen_scenes() -> None:
    right = wrong = 0
    confidences, hits = [], []
    for seed in SEEDS:
        scene = random_scene(seed, noise="realistic")
        a = analyze(scene.recording)
        truth = set(a.bodies.group_of(scene.truth.background))
        if a.verdict.background is None:
            continue
        if a.verdict.background in truth:
            right += 1
        else:
            wrong += 1
        if a.verdict.method == "combiner":
            confidences.append(a.verdict.confidence)
            hits.append(a.verdict.pick in truth)
    assert right >= 26, (right, wrong)
    assert wrong <= 1, (right, wrong)
    # calibrated: the mean confidence is close to the hit rate
    assert abs(float(np.mean(confidences)) - float(np.mean(hits))) < 0.1


def test_split_background_is_one_body_with_its_scale() -> None:
    found = 0
    for seed in range(400000, 400012):
        rng = np.random.default_rng(seed)
        scene = make_scene("street", rng=rng, noise="realistic", split_background=True)
        a = analyze(scene.recording)
        assert ("background", "background_b") in {tuple(sorted(g)) for g in a.bodies.co_moving}
        rep = a.bodies.group_of("background")[0]
        other = "background_b" if rep == "background" else "background"
        got = a.scales[rep][other].m
        truth = scene.truth.relative_scale["background_b"]
        want = truth if rep == "background" else 1.0 / truth
        assert got is not None
        # realistic noise drifts each reconstruction's scale by 1 % about its own centroid,
        # which moves the camera path by about 5 % of its spread
        assert abs(np.log(got / want)) < 0.1
        found += a.verdict.background in ("background", "background_b")
    assert found >= 10


def test_static_camera_is_the_background() -> None:
    for seed in range(3):
        scene = make_scene("tripod", rng=np.random.default_rng(seed), noise="hard")
        a = analyze(scene.recording)
        assert a.verdict.method == "static-camera"
        assert a.verdict.background == "background"
        assert all(c.m is None for c in a.scales["background"].values())


def test_one_body_by_elimination() -> None:
    scene = make_scene("street", rng=np.random.default_rng(0), noise="clean")
    seg = scene.recording.segment("background")
    copy = SegmentTrack("copy", "/x", None, "copy", seg.stamps_ns, seg.quat_xyzw,
                        2.5 * seg.position + 1.0, 2.5 * seg.points + 1.0)
    rec = Recording(scene.recording.provenance, (seg, copy))
    a = analyze(rec)
    assert a.verdict.method == "single-body"
    assert a.bodies.co_moving == (("background", "copy"),)
    assert abs(a.scales["background"]["copy"].m - 0.4) < 1e-6


def test_undecided_without_informative_criteria() -> None:
    hyps = ["a", "b"]
    crit = {c: CriterionResult(name=c, scores={"a": 0.1, "b": 0.2}, background=None,
                               informative=False, margin=0.5, reasons=("degenerate",), pairs={})
            for c in CRITERIA}
    v = combine(crit, hyps, default_model())
    assert not v.decided
    assert v.background is None
    assert v.pick == "a"
    assert any("no criterion is informative" in r for r in v.reasons)
    assert feature_matrix(crit, hyps).shape == (2, len(feature_names()))


def test_json_contract() -> None:
    scene = make_scene("demo", rng=np.random.default_rng(1), noise="realistic")
    doc = analyze(scene.recording).to_json()
    text = json.dumps(doc, allow_nan=False)
    assert json.loads(text) == doc
    assert doc["schema"] == SCHEMA
    for key in ("input", "segments", "background", "decided", "confidence", "co_moving",
                "criteria", "hypotheses"):
        assert key in doc
    assert isinstance(doc["decided"], bool)
    assert 0.0 <= doc["confidence"] <= 1.0
    assert set(doc["criteria"]) == set(CRITERIA)
    for res in doc["criteria"].values():
        assert {"background", "informative", "margin", "scores"} <= set(res)
    bg = doc["background"]
    assert bg is not None
    objects = doc["hypotheses"][bg]["objects"]
    assert set(objects) == {s.name for s in scene.recording.segments} - {bg}
    for entry in objects.values():
        # a scale is a number with its 90 % interval around it, or null and said why
        if entry["scale_observable"]:
            lo, hi = entry["relative_scale_interval"]
            assert isinstance(entry["relative_scale"], float)
            assert lo <= entry["relative_scale"] <= hi
            assert entry["scale_unobservable_reason"] is None
        else:
            assert entry["relative_scale"] is None
            assert isinstance(entry["scale_unobservable_reason"], str)
    assert any(e["scale_observable"] for e in objects.values())


def test_scoring_errors() -> None:
    scene = make_scene("street", rng=np.random.default_rng(0), noise="clean")
    prov = scene.recording.provenance
    one = Recording(prov, scene.recording.segments[:1])
    with pytest.raises(ScoringError, match="at least two"):
        analyze(one)
    a, b = scene.recording.segments[:2]
    late = SegmentTrack(b.name, b.pose_topic, None, b.frame_id, b.stamps_ns + 10**15,
                        b.quat_xyzw, b.position, b.points)
    with pytest.raises(ScoringError, match="common frames"):
        analyze(Recording(prov, (a, late)))
    bad = SegmentTrack(b.name, b.pose_topic, None, b.frame_id, b.stamps_ns,
                       np.zeros_like(b.quat_xyzw), b.position, b.points)
    with pytest.raises(ScoringError, match="zero quaternions"):
        analyze(Recording(prov, (a, bad)))


def test_evidence_ends_on_the_verdict() -> None:
    scene = make_scene("street", rng=np.random.default_rng(2), noise="realistic")
    a = analyze(scene.recording, ScoreOptions(evidence=True))
    ev = a.evidence
    assert ev is not None
    assert ev.stamps_ns.shape == ev.frames.shape
    assert np.all(np.diff(ev.stamps_ns) > 0)
    for c in CRITERIA:
        assert set(ev.scores[c]) == set(a.hypotheses)
        assert all(v.shape == ev.stamps_ns.shape for v in ev.scores[c].values())
    last = {h: p[-1] for h, p in ev.probabilities.items()}
    assert max(last, key=last.__getitem__) == a.verdict.pick


def test_scene_context_tells_vehicles_orbits_and_hand_held_cameras_apart() -> None:
    from bgrerun.core.verdict import CONTEXTS, scene_context

    want = {"road": "vehicle camera", "driving": "vehicle camera",
            "playground": "sideways heading camera", "street": "free camera"}
    for recipe, context in want.items():
        for seed in range(2):
            scene = make_scene(recipe, rng=np.random.default_rng(seed), noise="realistic")
            crit = analyze(scene.recording).criteria
            assert CONTEXTS[scene_context(crit)] == context, (recipe, seed)
            cams = heading_extra(crit["heading"]).camera
            if context != "free camera":
                # the camera obeys heading in the true background's frame only
                assert min(cams, key=cams.__getitem__) == scene.truth.background


def _camera_criteria(hyps: list[str], **extra: dict[str, float]) -> dict[str, CriterionResult]:
    """Uninformative criteria but for the heading criterion's ``extra`` (the camera's own
    heading residual, its turn), with a forward-looking camera."""
    out = {c: CriterionResult(name=c, scores=dict.fromkeys(hyps, 0.1), background=None,
                              informative=False, margin=0.0, reasons=(), pairs={})
           for c in CRITERIA}
    out["heading"] = CriterionResult(
        name="heading", scores=dict.fromkeys(hyps, 0.1), background=None,
        informative=False, margin=0.0, reasons=(), pairs={},
        extra=HeadingExtra(min={}, camera=extra.get("camera", {}),
                           camera_forward=dict.fromkeys(hyps, 0.99),
                           camera_turn=extra.get("camera_turn", {})))
    return out


def test_camera_heading_counts_as_informative_only_when_it_decides() -> None:
    from bgrerun.core.verdict import CAMERA_DECISIVE, CONTEXTS, camera_decisive

    hyps = ["bg", "car", "person"]
    names = feature_names()
    col = names.index("heading.camera.informative [vehicle camera]")
    deg = names.index("heading.camera.degenerate [vehicle camera]")

    def criteria(camera: dict[str, float]) -> dict[str, CriterionResult]:
        return _camera_criteria(hyps, camera=camera)

    # Argoverse 2-like: the camera obeys heading in the background's frame only
    clear = criteria({"bg": 0.0009, "car": 0.0042, "person": 0.0147})
    assert camera_decisive(clear["heading"])
    f = feature_matrix(clear, hyps)
    assert CONTEXTS[2] == "vehicle camera"
    assert f[0, col] == 0.0
    assert f[1, col] > 0.5
    assert f[2, col] > f[1, col]
    assert not f[:, deg].any()
    # a car driving alongside: the camera obeys heading in both frames, nothing is decided
    tie = criteria({"bg": 0.0011, "car": 0.0002, "person": 0.0008})
    assert not camera_decisive(tie["heading"])
    f = feature_matrix(tie, hyps)
    assert not f[:, col].any()
    assert f[:, deg].any()
    assert all(v < CAMERA_DECISIVE for v in heading_extra(tie["heading"]).camera.values())


def test_the_camera_heading_tells_apart_only_clear_differences() -> None:
    from bgrerun.core.verdict import camera_tells_apart

    def heading(camera: dict[str, float]) -> CriterionResult:
        return CriterionResult(name="heading", scores=dict.fromkeys(camera, 0.1),
                               background=None, informative=False, margin=0.0, reasons=(),
                               pairs={}, extra=HeadingExtra(min={}, camera=camera,
                                                            camera_forward={}, camera_turn={}))

    # Argoverse 2: the background against slow cars that turn with it
    res = heading({"bg": 0.0001, "car": 0.011, "van": 0.0021})
    assert camera_tells_apart(res, "bg", "car")
    assert camera_tells_apart(res, "car", "bg")
    assert not camera_tells_apart(res, "bg", "van")  # obeys heading in both frames
    # evo/ROS_example.bag: ground truth against a drifting SLAM estimate of the same path
    res = heading({"groundtruth": 0.0018, "ORB-SLAM": 0.0054, "S-PTAM": 0.0022})
    assert not camera_tells_apart(res, "groundtruth", "ORB-SLAM")
    assert not camera_tells_apart(res, "groundtruth", "missing")
    assert not camera_tells_apart(None, "groundtruth", "ORB-SLAM")


def test_the_camera_turning_while_it_obeys_heading_supports_a_frame() -> None:
    from bgrerun.core.verdict import CAMERA_DECISIVE

    hyps = ["bg", "car", "person"]
    names = feature_names()
    col = names.index("heading.camera_turn.informative [vehicle camera]")

    def criteria(camera: dict[str, float], turn: dict[str, float]) -> dict[str, CriterionResult]:
        return _camera_criteria(hyps, camera=camera, camera_turn=turn)

    # Argoverse 2 7fab2350: a car seen only while the ego drives straight; the camera obeys
    # heading in its frame as in the background's, but turns 58 degrees in the latter only
    f = feature_matrix(criteria({"bg": 0.0009, "car": 0.0003, "person": 0.012},
                                {"bg": 58.0, "car": 5.0, "person": 50.0}), hyps)
    assert f[0, col] == 0.0
    assert f[1, col] == pytest.approx(np.log(68.0 / 15.0))
    # where the camera breaks heading its turning supports nothing
    assert f[2, col] == pytest.approx(np.log(68.0 / 10.0))
    crit = criteria({"bg": 0.0009, "car": 0.0003, "person": 0.012},
                    {"bg": 58.0, "car": 5.0, "person": 50.0})
    v = combine(crit, hyps, default_model())
    # the camera obeys heading best in the car's frame, but turns there 5 degrees only
    assert v.pick == "bg"
    assert v.reasons[0] == "supported by the camera turning 58 degrees while it obeys heading"
    # nobody obeys heading clearly: the feature says nothing
    f = feature_matrix(criteria(dict.fromkeys(hyps, 2 * CAMERA_DECISIVE),
                                dict.fromkeys(hyps, 40.0)), hyps)
    assert not f[:, col].any()
