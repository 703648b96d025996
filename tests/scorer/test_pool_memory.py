"""The scorer's forked workers keep what they computed for a hypothesis (its track's memo)
only while they score that hypothesis' pairs: the results are those of one process."""

from __future__ import annotations

import numpy as np

from bgrerun.core import scorer
from bgrerun.core.family import prepare_track
from bgrerun.synth.generators import Recipe, make_scene


def test_a_worker_drops_the_previous_hypothesis_memo() -> None:
    recipe = Recipe("memo", "hand-held", ("car", "person"), "worker memo scene")
    scene = make_scene(recipe, rng=np.random.default_rng(91), noise="realistic", frames=400,
                       rate_hz=20.0, partial=False)
    opts = scorer.ScoreOptions(jobs=1)
    ends = np.zeros(0, np.int64)

    def tracks() -> dict[str, scorer.Track]:
        return {s.name: prepare_track(s) for s in scene.recording.segments}

    names = list(tracks())
    keys = [(h, k) for h in names for k in names if k != h]
    alone = tracks()
    expected = [scorer._work_pair(h, k, alone, opts, ends) for h, k in keys]
    # what a track keeps when it is only ever the other segment of a pair
    fresh = tracks()
    scorer._work_pair(names[0], names[1], fresh, opts, ends)
    as_other = set(fresh[names[1]].memo)
    assert set(fresh[names[0]].memo) - as_other  # a hypothesis keeps more
    shared = tracks()
    saved = dict(scorer._FORKED)
    scorer._FORKED.clear()
    scorer._FORKED.update(tracks=shared, opts=opts, ends=ends)
    try:
        got = []
        done: list[str] = []
        for h, k in keys:
            got.append(scorer._forked_pair((h, k)))
            # this hypothesis' shared sides are kept for its next pairs; every earlier
            # hypothesis keeps only what a pair's other segment keeps
            assert set(shared[h].memo) - as_other, (h, k)
            assert all(set(shared[p].memo) <= as_other for p in done if p != h), (h, k)
            if h not in done:
                done.append(h)
    finally:
        scorer._FORKED.clear()
        scorer._FORKED.update(saved)
    for a, b in zip(expected, got, strict=True):
        assert a.key == b.key
        assert a.frames == b.frames
        assert repr(a.scores) == repr(b.scores)
