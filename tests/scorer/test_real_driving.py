"""The scorer on scenes built from real Argoverse 2 motion (skipped without the logs)."""

from __future__ import annotations

import dataclasses
import functools
import itertools

import pytest

from bgrerun.core.criteria import heading
from bgrerun.core.scorer import analyze
from bgrerun.synth.av2 import all_av2_scenes, default_av2_root
from bgrerun.synth.scene import Scene

pytestmark = pytest.mark.skipif(
    default_av2_root() is None,
    reason="Argoverse 2 logs absent: no $BGRERUN_REAL_DATA/av2 nor ../shared/data/real/av2",
)


@functools.cache
def _scenes(seed: int) -> tuple[Scene, ...]:
    return tuple(all_av2_scenes(seed=seed, noise="realistic"))


def test_the_verdict_does_not_depend_on_the_order_of_the_segments() -> None:
    # Seed 11 scene 6: the background, a car and a pedestrian. The pair test for "nearly one
    # body" took its residual in the first segment's units, so listing the car first made
    # every pair "near" and the verdict undecided (as the recording's topic order did).
    scene = _scenes(11)[6]
    segs = scene.recording.segments
    seen = set()
    for order in itertools.permutations(range(len(segs))):
        rec = dataclasses.replace(scene.recording, segments=tuple(segs[i] for i in order))
        v = analyze(rec).verdict
        seen.add((v.background, round(v.confidence, 6)))
    assert len(seen) == 1
    ((background, _),) = seen
    assert background == scene.truth.background


def test_slow_cars_near_the_background_do_not_make_it_undecided() -> None:
    # Seed 10 scene 7: two cars creeping 9 and 15 m, 20-27 m away, that turn with the road.
    # Their paths stay within 0.12-0.16 of the viewing distance of the background's, as
    # drifting estimates of one path would; but the camera obeys heading in the
    # background's frame only (0.0001 against 0.011), so they are three bodies.
    scene = _scenes(10)[7]
    a = analyze(scene.recording)
    assert a.bodies.near, "the scene no longer has near pairs: pick another"
    assert a.verdict.decided
    assert a.verdict.background == scene.truth.background


def test_a_noisy_distant_frame_does_not_make_the_camera_obey_heading() -> None:
    # Seed 11 scene 10 at the hard noise tier: a pedestrian 53 m away, whose reconstruction
    # is so noisy that noise explains the camera's whole heading residual in its frame. That
    # used to read as "obeys heading exactly" (0.0), against 0.004 in the true frame, and
    # the pedestrian was picked at confidence 1.00.
    from bgrerun.core.verdict import CAMERA_DECISIVE

    scene = tuple(all_av2_scenes(seed=11, noise="hard"))[10]
    a = analyze(scene.recording)
    extra = heading.extra_of(a.criteria["heading"])
    assert extra is not None
    cams = extra.camera
    person = "seg-35390e11"
    assert f"pedestrian {person}" in scene.truth.description
    assert cams[person] >= CAMERA_DECISIVE
    assert a.verdict.background in (None, scene.truth.background)
