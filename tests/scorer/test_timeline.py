"""The background as a timeline: pair selection by overlap, the chain, still windows, and
long scenes with short-lived segments and map restarts end to end."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest

from bgrerun.core.analysis import Analysis
from bgrerun.core.bodies import find_bodies
from bgrerun.core.family import prepare_track
from bgrerun.core.scorer import ScoreOptions, _restart_test, analyze, long_form
from bgrerun.core.timeline import (
    SWITCH_PENALTY,
    alive_in,
    chain,
    common_frames_bound,
    overlapping_pairs,
    still_windows,
    unjudged_neutral,
    windows,
)
from bgrerun.synth.generators import random_scene
from bgrerun.synth.long import LongScene, long_scene
from readers.records import SegmentTrack

# ------------------------------------------------------------------ pieces


def test_overlap_bound_and_pairs_skip_what_is_never_tracked_together() -> None:
    s = {"a": np.arange(0, 100), "b": np.arange(90, 200), "c": np.arange(300, 400),
         "d": np.arange(0, 400)}
    assert common_frames_bound(s["a"], s["b"]) == 10
    assert common_frames_bound(s["a"], s["c"]) == 0
    keys, skipped = overlapping_pairs(list(s), s, min_frames=20)
    assert set(keys) == {("a", "d"), ("d", "a"), ("b", "d"), ("d", "b"), ("c", "d"), ("d", "c")}
    assert skipped == 3  # a/b (10 common frames), a/c, b/c


def test_windows_cover_the_recording_and_alive_needs_half_a_window() -> None:
    starts, ends = windows(0, 100_000_000_000, 10.0)
    assert starts.size == 10
    assert starts[0] == 0
    assert ends[-1] == 100_000_000_000
    # alive over 0-14 s: the first window whole, 4 s of the second (less than half)
    alive = alive_in((0, 14_000_000_000), starts, ends)
    assert alive.tolist()[:3] == [True, False, False]
    # a 3 s segment inside one window is alive there
    assert alive_in((31_000_000_000, 34_000_000_000), starts, ends).sum() == 1


def test_chain_needs_strong_evidence_to_change_the_background() -> None:
    w = 20
    # state 0 lives throughout; state 1 lives in windows 8-9 and is favoured there
    loge = np.full((w, 2), -np.inf)
    loge[:, 0] = np.log(0.5)
    loge[8:10, 1] = np.log(0.5)
    loge[8:10, 0] = np.log(0.5)
    path, post = chain(loge, SWITCH_PENALTY)
    assert (path == 0).all()
    assert np.allclose(post.sum(axis=1), 1.0)
    # mildly favoured for two windows: still not worth two changes
    loge[8:10, 1], loge[8:10, 0] = np.log(0.9), np.log(0.1)
    path, _ = chain(loge, SWITCH_PENALTY)
    assert (path == 0).all()
    # favoured overwhelmingly over many windows: the chain follows
    loge[4:16, 1], loge[4:16, 0] = np.log(0.999), np.log(0.001)
    path, post = chain(loge, SWITCH_PENALTY)
    assert (path[5:15] == 1).all()
    assert (path[:3] == 0).all()
    assert post[10, 1] > 0.99


def test_chain_follows_a_forced_change_and_restarts_after_a_gap() -> None:
    loge = np.full((10, 2), -np.inf)
    loge[:5, 0] = 0.0
    loge[5:, 1] = 0.0
    path, post = chain(loge)
    assert path.tolist() == [0] * 5 + [1] * 5
    assert np.allclose(post[:5, 0], 1.0)
    assert np.allclose(post[5:, 1], 1.0)
    loge[4] = -np.inf  # nothing alive there
    path, _ = chain(loge)
    assert path[4] == -1
    assert path[5] == 1


def test_still_windows_find_the_stop() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0, 60, 0.1)
    x = np.where(t < 20, t, np.where(t < 40, 20.0, 20 + (t - 40)))  # stopped 20-40 s
    pos = np.column_stack([x, np.zeros_like(t), np.zeros_like(t)])
    pos += rng.normal(0, 0.01, pos.shape)
    stamps = np.round(t * 1e9).astype(np.int64)
    starts, ends = windows(int(stamps[0]), int(stamps[-1]), 10.0)
    still = still_windows(stamps, pos, starts, ends)
    assert still.tolist() == [False, False, True, True, False, False]


def test_a_segment_the_window_cannot_judge_neither_gains_nor_loses() -> None:
    nan = np.nan
    probs = np.array([[0.6, 0.3, 0.1], [0.2, 0.8, nan], [0.5, 0.5, 0.0], [0.7, 0.3, nan]])
    still = np.array([[False, False, True], [False, False, False], [True, True, False],
                      [True, True, True]])
    out = unjudged_neutral(probs, still)
    # the judged ones keep their ratio, the unjudged one gets their mean
    assert out[0].tolist() == pytest.approx([4 / 9, 2 / 9, 3 / 9])
    assert out[0, 2] < out[0, 0]
    # nothing still: unchanged, not alive stays NaN
    assert out[1, :2].tolist() == [0.2, 0.8]
    assert np.isnan(out[1, 2])
    # the only judged one has probability 0, or none is judged: flat over the alive ones
    assert out[2].tolist() == pytest.approx([1 / 3] * 3)
    assert out[3, :2].tolist() == pytest.approx([0.5, 0.5])
    assert np.isnan(out[3, 2])


# ------------------------------------------------------------------ whole scenes


@pytest.fixture(scope="module")
def split_scene() -> LongScene:
    """Four minutes of driving, 24 short-lived objects, the map restarting twice."""
    return long_scene(7, duration_s=240.0, rate_hz=10.0, objects=24, camera="vehicle",
                      split=True)


@pytest.fixture(scope="module")
def split_analysis(split_scene: LongScene) -> Analysis:
    return analyze(split_scene.recording)


def test_long_scene_motion_and_truth(split_scene: LongScene) -> None:
    rec = split_scene.recording
    bg = [s.segment for s in split_scene.spans]
    assert len(bg) >= 2
    lives = {s.name: (s.stamps_ns[-1] - s.stamps_ns[0]) / 1e9 for s in rec.segments}
    objects = [n for n in lives if n not in bg]
    assert len(objects) == 24
    assert all(2.5 <= lives[n] <= 121 for n in objects)
    # the background segments follow each other (abutting or overlapping by <= 5 s)
    spans = sorted(split_scene.spans, key=lambda s: s.start_ns)
    for a, b in itertools.pairwise(spans):
        assert -5.2e9 <= b.start_ns - a.end_ns <= 0.2e9


def test_every_span_names_the_true_background(split_scene: LongScene,
                                             split_analysis: Analysis) -> None:
    a = split_analysis
    assert a.timeline is not None
    assert a.verdict.method == "timeline"
    truth = {s.segment: s for s in split_scene.spans}
    assert len(a.spans) == len(truth)
    for sp in a.spans:
        assert sp.segment in truth, a.spans
        t = truth[sp.segment]
        assert t.start_ns <= sp.start_ns
        assert sp.end_ns <= t.end_ns
        assert sp.confidence >= 0.5
    # time-disjoint and ordered, covering nearly all of the recording
    for x, y in zip(a.spans, a.spans[1:], strict=False):
        assert x.end_ns < y.start_ns
    covered = sum(sp.end_ns - sp.start_ns for sp in a.spans)
    total = max(t.end_ns for t in truth.values()) - min(t.start_ns for t in truth.values())
    assert covered > 0.97 * total
    assert a.verdict.background == max(a.spans, key=lambda s: s.end_ns - s.start_ns).segment


def test_json_has_spans_and_scales_under_each_span(split_scene: LongScene,
                                                   split_analysis: Analysis) -> None:
    doc = json.loads(json.dumps(split_analysis.to_json()))
    spans = doc["background_spans"]
    assert [s["segment"] for s in spans] == [s.segment for s in split_analysis.spans]
    assert set(spans[0]) >= {"segment", "start_ns", "end_ns", "confidence"}
    assert doc["timeline"]["windows"] == len(split_analysis.timeline.path)  # type: ignore[union-attr]
    # an object's relative scale under the background segment it overlaps
    errors = []
    for sp in split_analysis.spans:
        assert sp.segment is not None
        for k, entry in doc["hypotheses"][sp.segment]["objects"].items():
            if k in {s.segment for s in split_scene.spans} or entry["relative_scale"] is None:
                continue
            errors.append(abs(np.log(entry["relative_scale"]
                                     / split_scene.relative_scale(sp.segment, k))))
    assert len(errors) >= 10
    assert float(np.median(errors)) < 0.3
    # ... and in each span, for the objects tracked during it
    for sp, entry in zip(split_analysis.spans, spans, strict=True):
        objs = entry["objects"]
        assert objs
        for k, m in objs.items():
            seg = split_scene.recording.segment(k)
            assert seg.stamps_ns[0] <= sp.end_ns
            assert seg.stamps_ns[-1] >= sp.start_ns
            assert m == doc["hypotheses"][sp.segment]["objects"][k]["relative_scale"]


def test_warnings_are_summaries(split_analysis: Analysis) -> None:
    assert all(len(w) < 400 for w in split_analysis.warnings), split_analysis.warnings
    assert any("were not compared" in w for w in split_analysis.warnings)
    assert len(split_analysis.warnings) <= 8


def test_a_short_lived_object_is_never_the_background_by_itself() -> None:
    """A whole-recording judgement picks a car tracked for seconds (the failure this was
    built for); the timeline does not."""
    ls = long_scene(2, duration_s=300.0, rate_hz=10.0, objects=30, camera="vehicle",
                    split=False)
    a = analyze(ls.recording)
    assert [sp.segment for sp in a.spans] == ["background"]
    assert a.verdict.background == "background"
    life = {s.name: s.stamps_ns[-1] - s.stamps_ns[0] for s in ls.recording.segments}
    assert a.spans[0].end_ns - a.spans[0].start_ns == life["background"]


@pytest.mark.parametrize("seed", [200001, 200004, 200007])
def test_short_scenes_are_judged_as_a_whole_as_before(seed: int) -> None:
    scene = random_scene(seed, noise="realistic")
    a = analyze(scene.recording, ScoreOptions(evidence=True))
    assert a.timeline is None
    assert a.verdict.method != "timeline"
    assert len(a.spans) == 1
    assert a.spans[0].segment == a.verdict.background
    assert a.spans[0].confidence == pytest.approx(a.verdict.confidence)
    life = {t: (a.tracks[t].stamps_ns[0], a.tracks[t].stamps_ns[-1]) for t in a.tracks}
    assert not long_form(life, ScoreOptions())


def test_warnings_stay_summaries_with_many_short_pairs() -> None:
    """A long recording with 60 short-lived objects (a thousand pairs never tracked
    together, or over too few common frames), a dozen segments too short to score and
    several without points: each kind of warning is one line with counts and the worst
    few, never the list."""
    ls = long_scene(23, duration_s=300.0, rate_hz=10.0, objects=60, camera="vehicle",
                    split=False)
    segs = list(ls.recording.segments)
    objects = [i for i, s in enumerate(segs) if s.name != "background"]
    for i in objects[:12]:  # too short to score
        s = segs[i]
        segs[i] = replace(s, stamps_ns=s.stamps_ns[:12], quat_xyzw=s.quat_xyzw[:12],
                          position=s.position[:12])
    for i in objects[12:18]:  # no points
        segs[i] = replace(segs[i], points=np.zeros((0, 3)))
    rec = replace(ls.recording, segments=tuple(segs))
    a = analyze(rec)
    assert [sp.segment for sp in a.spans] == ["background"]
    assert len(a.warnings) <= 6, a.warnings
    assert all(len(w) < 400 for w in a.warnings), a.warnings
    text = "\n".join(a.warnings)
    # the pairs never tracked over 20 common frames: counted independently here
    kept = [s for s in segs if s.frames >= 20]
    never = sum(np.intersect1d(x.stamps_ns, y.stamps_ns).size < 20
                for x, y in itertools.combinations(kept, 2))
    assert never > 900
    hyps = len(a.bodies.representatives)
    total = hyps * (hyps - 1) // 2
    skipped = [w for w in a.warnings if "were not compared" in w]
    assert len(skipped) == 1
    # co-moving segments are one hypothesis: the count is over the hypotheses' pairs
    assert f"of {total} segment pairs are never tracked over 20 common frames" in skipped[0]
    count = int(skipped[0].split(" of ")[0])
    assert never - (len(kept) - hyps) * len(kept) <= count <= never
    assert "12 segments have fewer than 20 frames and are left out (" in text
    assert "and 9 more)" in text
    assert "6 segments have no points: their frame origins stand in" in text
    assert "and 3 more)" in text


def test_a_person_walking_beside_the_camera_is_never_favoured() -> None:
    """A companion walks beside a hand-held camera through two map restarts: the camera
    stands still in its frame in every window, so no window can judge it. It must get
    what the windows give on average, not the best (the rule that gave a walking person
    a span of a fresh scene)."""
    ls = long_scene(11, duration_s=240.0, rate_hz=10.0, objects=16, camera="hand-held",
                    split=True, companion=True)
    a = analyze(ls.recording)
    tl = a.timeline
    assert tl is not None
    assert [sp.segment for sp in a.spans] == [s.segment for s in ls.spans]
    hyps = list(tl.alive)
    j = hyps.index("companion")
    assert tl.still is not None
    alive = tl.alive["companion"]
    assert alive.sum() >= 12
    assert tl.still[alive, j].all()
    bg = {s.segment for s in ls.spans}
    beaten = 0
    for w in np.flatnonzero(alive):
        row = {h: tl.probabilities[h][w] for h in hyps if np.isfinite(tl.probabilities[h][w])}
        judged = [h for h in row if not tl.still[w, hyps.index(h)]]
        if not judged:
            continue
        assert row["companion"] == pytest.approx(1.0 / len(judged)
                                                 * sum(row[h] for h in judged))
        favourite = max(judged, key=lambda h: row[h])
        if favourite in bg and row[favourite] > 1.5 / len(judged) * sum(row[h] for h in judged):
            assert row["companion"] < row[favourite]
            beaten += 1
    assert beaten >= 3
    assert max(tl.posterior["companion"]) < 0.05


def _seg(name: str, stamps: np.ndarray, pos: np.ndarray, yaw: np.ndarray, *, scale: float,
         rng: np.random.Generator) -> SegmentTrack:
    """A segment from the camera's world path: its similarity (``scale``, a rotation about
    z, an offset) and 1 cm of noise per axis."""
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    p = scale * (pos @ rot.T) + np.array([3.0, -2.0, 0.5]) + rng.normal(0, 0.01 * scale,
                                                                        pos.shape)
    half = (yaw + np.pi / 2) / 2
    quat = np.column_stack([np.zeros_like(half), np.zeros_like(half), np.sin(half),
                            np.cos(half)])
    pts = rng.normal(0, 5.0 * scale, (200, 3))
    return SegmentTrack(name=name, pose_topic=f"/{name}", points_topic=None, frame_id=name,
                        stamps_ns=stamps, quat_xyzw=quat, position=p, points=pts)


def test_a_restart_while_the_camera_stands_still_is_a_handover() -> None:
    """Two maps overlap by 3 s while the camera stands (and looks around): the scale fitted
    over the overlap is noise (negative for some draws, and then the pair is not chained),
    but nothing there says they move differently, so the second may always take over as a
    restart; a car the camera drives away from during the overlap (turning as the camera
    does, so only the translation tells) may not."""
    t = np.arange(0.0, 60.0, 0.1)
    stamps = np.round(t * 1e9).astype(np.int64)
    x = np.where(t < 28, t, np.where(t < 34, 28.0, 28.0 + (t - 34)))
    pos = np.column_stack([x, np.zeros_like(t), np.full_like(t, 1.6)])
    yaw = 0.4 * np.sin(t / 2)
    a = slice(0, 320)  # 0-32 s
    b = slice(290, 600)  # 29-60 s: the overlap 29-32 s, the camera standing
    car = pos.copy()
    car[:, 0] -= 6.0 * np.clip(t - 29.0, 0.0, None)
    unchained = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        segs = [_seg("map_a", stamps[a], pos[a], yaw[a], scale=1.0, rng=rng),
                _seg("map_b", stamps[b], pos[b], yaw[b], scale=0.3, rng=rng),
                _seg("car", stamps[b], car[b], yaw[b], scale=2.0, rng=rng)]
        tracks = {s.name: prepare_track(s) for s in segs}
        bodies = find_bodies({k: tracks[k] for k in ("map_a", "map_b")}, min_frames=20,
                             together=True)
        assert len(bodies.groups) == 2
        unchained += not bodies.chained
        may = _restart_test(bodies, tracks, ScoreOptions())
        assert may("map_a", "map_b"), seed
        assert not may("map_a", "car"), seed
    assert unchained >= 2
