"""Scoring a whole recording: every background hypothesis against every segment.

``analyze(recording)`` is the scorer's entry point (numpy only, no I/O):

1. prepare every segment (normalise, drop gross outlier poses);
2. group segments into bodies (co-moving segments) and find static cameras;
3. for every ordered pair of bodies (hypothesis ``h``, segment ``k``) build the family
   ``x(m) = t_h - m u`` over their common frames and score it under each criterion;
4. aggregate per hypothesis, combine into one verdict with a confidence;
5. choose every object's relative scale under every hypothesis;
6. optionally, the evidence over time (the criteria on the frames seen so far).

Only pairs whose segments are tracked at the same time (at least ``min_common_frames``
common stamps, by an interval test before any family is built) are scored, so the cost
grows with the pairs that overlap in time. A long recording whose segments come and go
(:func:`long_form`: longer than :data:`bgrerun.core.timeline.MIN_WINDOWS` windows, and some
candidate tracked over less than half of it) is judged as a timeline
(:mod:`bgrerun.core.timeline`): per window, the criteria and the combiner on the segments alive
there, chained over time into background spans; its verdict is the longest span's.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import cache
from typing import cast

import numpy as np

from bgrerun.core.analysis import Analysis, Evidence, ScaleChoice, SegmentSummary
from bgrerun.core.bodies import (
    CO_MOVING_ROTATION_DEG,
    Bodies,
    Similarity,
    co_moving_limit,
    find_bodies,
    fit_similarity,
    jitter,
)
from bgrerun.core.criteria import heading, names, registry
from bgrerun.core.criteria.base import CriterionResult, PairContext, PairScore, PrefixScoring
from bgrerun.core.defaults import COMMON_FRAMES
from bgrerun.core.family import (
    OMEGA_LAG,
    PairFamily,
    Track,
    camera_jitter,
    hypothesis_family,
    log_grid,
    pair_family,
    prefix_part,
    prepare_track,
    select_frames,
)
from bgrerun.core.numerics import one_native_thread, row_squares
from bgrerun.core.scale import MAX_LOG_WIDTH, MIN_HALF_WIDTH, choose_scale, scale_evidence
from bgrerun.core.timeline import (
    MIN_WINDOWS,
    SWITCH_PENALTY,
    WINDOW_S,
    Span,
    Timeline,
    build_timeline,
    common_frames_bound,
    lifetimes,
    overlapping_pairs,
)
from bgrerun.core.verdict import (
    CombinerModel,
    Verdict,
    camera_tells_apart,
    combine,
    default_model,
)
from bgrerun.errors import ScoringError, TooFewCommonFrames, TooFewSegments
from readers.heap import release_free_heap
from readers.pairing import (
    PairedFrames,
    median_period_ns,
    nearest,
    pair_tracks,
    tolerance_from_periods,
)
from readers.records import Recording

Progress = Callable[[str, int, int], None]

#: Pairs x common frames above which the pairs are scored in parallel processes.
PARALLEL_WORK = 300_000
#: What a pair costs whatever its frames (the heading fit's sampling, the bootstraps of the
#: scale intervals, the criteria's grids), in common frames' worth: about 20 ms, what
#: 20,000 frames take (8 x 25,000 frames at 20 Hz: 41 ms a pair, 1,000 frames: 21 ms).
#: Without it a long recording of many short pairs (570 pairs of 3-120 s) never reached
#: the pool: 300,000 frames in all, 12 s of one core.
PAIR_WORK = 20_000


@dataclass(frozen=True, slots=True)
class ScoreOptions:
    """Options of the scorer (defaults suit recordings from 10 to 100 Hz).

    Attributes
    ----------
    tolerance_ns:
        Stamp matching tolerance between segments (``None``: a quarter of the shorter
        median period).
    interpolate:
        Resample segments at the hypothesis' stamps (linear + SLERP) instead of matching.
    min_common_frames:
        Fewest common frames for a pair to be scored.
    grid_points:
        Points of the ``log m`` grid over ``[1e-3, 1e3]`` (normalised units).
    heading_grid_points:
        Points of the coarser grid of the heading residual curve.
    heading_samples:
        Two-frame heading candidates per pair.
    seed:
        Seed of the heading sampling (results are deterministic for a seed).
    evidence:
        Also compute the criteria on the frames seen so far (for the report).
    evidence_steps:
        How many prefixes the evidence is computed on.
    drop_outliers:
        Drop gross outlier poses before scoring.
    velocity_window_s:
        Span of the Savitzky-Golay window of the velocities, seconds.
    jobs:
        Worker processes for the pairs (0: one per CPU); the pool is used only for long
        recordings (see :data:`PARALLEL_WORK`, :data:`PAIR_WORK`) and where processes can be
        forked safely.
    window_s:
        Window of the background timeline, seconds (:mod:`bgrerun.core.timeline`).
    switch_penalty:
        Log-odds cost of a change of background between two windows of the timeline.
    """

    tolerance_ns: int | None = None
    interpolate: bool = False
    min_common_frames: int = COMMON_FRAMES
    grid_points: int = 161
    heading_grid_points: int = 61
    heading_samples: int = 400
    seed: int = 0
    evidence: bool = False
    evidence_steps: int = 12
    drop_outliers: bool = True
    velocity_window_s: float = 2.0
    jobs: int = 0
    window_s: float = WINDOW_S
    switch_penalty: float = SWITCH_PENALTY


def _pair_seeds(seed: int, h: str, k: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, *[ord(ch) for ch in f"{h}\x00{k}"]])


def _rng_of(seeds: np.random.SeedSequence) -> np.random.Generator:
    """A fresh generator from ``seeds`` (what ``default_rng`` of its entropy gives, without
    hashing the entropy again)."""
    return np.random.Generator(np.random.PCG64(seeds))


def _pair_rng(seed: int, h: str, k: str) -> np.random.Generator:
    # one generator per pair, so a pair's samples do not depend on the others (or on which
    # process scores it)
    return _rng_of(_pair_seeds(seed, h, k))


def _score_family(fam: PairFamily, opts: ScoreOptions, *, grid: np.ndarray,
                  grid_h: np.ndarray, samples: int, quick: bool = False
                  ) -> dict[str, PairScore]:
    rng = _pair_rng(opts.seed, fam.h, fam.k)
    ctx = PairContext(grid=grid, heading_grid=grid_h, rng=rng, heading_samples=samples,
                      quick=quick)
    # in the registry's order: the criteria that draw from the pair's generator do so in it
    scores = {c.name: c.score(fam, ctx) for c in registry()}
    if not quick:
        # every scale criterion's 90 % interval, from the family (dropped afterwards)
        scale_evidence(fam, scores, rng)
    return scores


#: Frames of a prefix scored for the evidence over time (a uniform subsample; the evidence is
#: what the report draws, the verdict always uses every frame).
EVIDENCE_FRAMES = 300


@dataclass(frozen=True, eq=False)
class _PairResult:
    key: tuple[str, str]
    frames: int
    scores: dict[str, PairScore] | None
    evidence: list[dict[str, PairScore] | None]
    #: The hypothesis' frames the pair's family holds (int32 indices), kept for drawing
    #: (:meth:`Families.pairing`) when the evidence is computed (a report is wanted), else
    #: ``None``.
    common: np.ndarray | None = None


def _family(tracks: dict[str, Track], h: str, k: str, opts: ScoreOptions, *,
            geometry_only: bool = False) -> PairFamily:
    return pair_family(tracks[h], tracks[k], tolerance_ns=opts.tolerance_ns,
                       interpolate=opts.interpolate, window_s=opts.velocity_window_s,
                       geometry_only=geometry_only)


def _work_pair(h: str, k: str, tracks: dict[str, Track], opts: ScoreOptions,
               ends: np.ndarray) -> _PairResult:
    """Everything about one (hypothesis, segment) pair; the family is dropped afterwards."""
    fam = _family(tracks, h, k, opts)
    if fam.frames < opts.min_common_frames:
        return _PairResult((h, k), fam.frames, None, [])
    if fam.frames >= CAMERA_COVER * tracks[h].frames:
        # the camera's side is the hypothesis' own (_hypothesis_camera)
        for key, value in _hypothesis_camera(tracks[h], opts).items():
            fam._shared.setdefault(key, value)
    scores = _score_family(fam, opts, grid=log_grid(opts.grid_points),
                           grid_h=log_grid(opts.heading_grid_points),
                           samples=opts.heading_samples)
    evidence = _prefix_evidence(fam, ends, opts, tracks[h]) if ends.size else []
    common = (np.searchsorted(tracks[h].stamps_ns, fam.stamps_ns).astype(np.int32)
              if opts.evidence and not opts.interpolate else None)
    return _PairResult((h, k), fam.frames, scores, evidence, common)


#: Share of the hypothesis' frames a pair must hold for heading to take what it sees of the
#: camera alone from the hypothesis' own frames (:func:`_hypothesis_camera`,
#: :func:`_camera_prefixes`) instead of from the pair's: a segment's own dropped outliers
#: (a percent at most), one clock.
CAMERA_COVER = 0.98


@contextmanager
def _own_family(th: Track, opts: ScoreOptions) -> Iterator[PairFamily]:
    """:func:`bgrerun.core.family.hypothesis_family` of ``th``, for the time of the ``with``:
    the hypothesis' smoothed velocities it makes over all its frames are let go afterwards
    unless a family holding all of them had made them (they are kept for those)."""
    side = ("side", float(opts.velocity_window_s))
    had = side in th.memo
    try:
        yield hypothesis_family(th, opts.velocity_window_s)
    finally:
        if not had:
            th.memo.pop(side, None)


def _hypothesis_camera(th: Track, opts: ScoreOptions) -> dict[object, object]:
    """What heading computes from the camera alone (its own heading, turn and forwardness,
    :func:`bgrerun.core.criteria.heading.camera_side`, and the jitter of its path) on the
    hypothesis' own frames, as hypothesis-side memo entries, once per hypothesis: the same
    for every pair that holds nearly all of those frames (:data:`CAMERA_COVER`). Each such
    pair computed it on its own frames before (only a family holding every frame shared
    it, which a segment's dropped outliers prevent), a tenth of its scoring time, and the
    numbers differed from pair to pair by what a few frames move them."""
    key = ("hypothesis camera", opts.velocity_window_s)
    if key not in th.memo:
        with _own_family(th, opts) as own:
            camera = heading.camera_side(own)
            entries: dict[object, object] = {"jitter.t": camera_jitter(own)}
        if camera is not None:
            entries["heading.camera"] = camera
        th.memo[key] = entries
    return cast(dict[object, object], th.memo[key])


def _camera_prefixes(th: Track, ends: np.ndarray, opts: ScoreOptions
                     ) -> dict[int, tuple[float, float, float]]:
    """Per end stamp, what heading's evidence sees of the camera alone on the prefix of
    ``th`` up to it (:func:`bgrerun.core.criteria.heading.camera_side` on a uniform
    subsample of :data:`~bgrerun.core.criteria.heading.PREFIX_CAMERA_FRAMES` of its own
    frames; none where the prefix has too few frames). Computed once per hypothesis and
    kept in its track's memo (a few numbers: a worker drops them with the hypothesis, as
    the scorer's own loop does)."""
    key = ("evidence.camera", tuple(int(e) for e in ends), heading.PREFIX_CAMERA_FRAMES,
           opts.velocity_window_s)
    if key in th.memo:
        return cast(dict[int, tuple[float, float, float]], th.memo[key])
    out: dict[int, tuple[float, float, float]] = {}
    with _own_family(th, opts) as own:
        for end in ends:
            n = int(np.searchsorted(th.stamps_ns, end, side="right"))
            if n < opts.min_common_frames:
                continue
            camera = heading.camera_side(prefix_part(own, n, heading.PREFIX_CAMERA_FRAMES))
            if camera is not None:
                out[int(end)] = camera
    th.memo[key] = out
    return out


def _prefix_evidence(fam: PairFamily, ends: np.ndarray, opts: ScoreOptions,
                     th: Track | None = None) -> list[dict[str, PairScore] | None]:
    """The quick scores of the pair on the frames up to every end stamp (``None`` where too
    few): from running sums for the criteria that offer it (every frame of the prefix,
    exactly), else on a uniform subsample of :data:`EVIDENCE_FRAMES` of the prefix
    (:func:`bgrerun.core.family.prefix_part`, whose hypothesis-side quantities the
    hypothesis' pairs share).

    Every criterion of the registry offers running sums (heading's since 2026-12-21:
    :func:`bgrerun.core.criteria.heading.score_prefixes`); the re-scoring of prefixes stays
    for any that would not. With the hypothesis' track ``th``, where the pair holds nearly
    all of its frames (:data:`CAMERA_COVER`: a segment's own dropped outliers, one clock),
    heading's view of the camera on each prefix is the hypothesis' own
    (:func:`_camera_prefixes`), computed once for all its pairs instead of on each pair's
    subsample (a few frames apart)."""
    grid, grid_h = log_grid(81), log_grid(31)
    ns = tuple(int(n) for n in np.searchsorted(fam.stamps_ns, ends, side="right"))
    if th is not None and fam.frames >= CAMERA_COVER * th.frames:
        # heading's camera on each prefix: the hypothesis' own
        for end, cam in _camera_prefixes(th, ends, opts).items():
            n = int(np.searchsorted(fam.stamps_ns, end, side="right"))
            fam._shared.setdefault(heading.prefix_camera_key(n), cam)
    live = tuple(n for n in ns if n >= opts.min_common_frames)
    crits = registry()
    seeds = _pair_seeds(opts.seed, fam.h, fam.k)
    ctx = PairContext(grid=grid, heading_grid=grid_h, rng=_rng_of(seeds),
                      heading_samples=0, quick=True)
    running = {c.name: dict(zip(live, c.score_prefixes(fam, live, ctx), strict=True))
               for c in crits if isinstance(c, PrefixScoring)}
    out: list[dict[str, PairScore] | None] = []
    for n in ns:
        if n < opts.min_common_frames:
            out.append(None)
            continue
        part: tuple[PairFamily, PairContext] | None = None
        scores: dict[str, PairScore] = {}
        for c in crits:
            if c.name in running:
                scores[c.name] = running[c.name][n]
                continue
            if part is None:
                # each prefix its own generator, drawn from in the registry's order
                part = (prefix_part(fam, n, EVIDENCE_FRAMES),
                        PairContext(grid=grid, heading_grid=grid_h, rng=_rng_of(seeds),
                                    heading_samples=0, quick=True))
            scores[c.name] = c.score(*part)
        out.append(scores)
    return out


_FORKED: dict[str, object] = {}


def _forked_pair(key: tuple[str, str]) -> _PairResult:
    tracks = cast(dict[str, Track], _FORKED["tracks"])
    opts = cast(ScoreOptions, _FORKED["opts"])
    ends = cast(np.ndarray, _FORKED["ends"])
    # the pairs come hypothesis by hypothesis: what this worker kept for the previous
    # hypothesis' pairs (its track's memo: angular velocities, derivative plans) is not
    # wanted again here, and the worker's own copy goes (the parent's is untouched)
    _FORKED["hypothesis"] = _move_to(key[0], cast("str | None", _FORKED.get("hypothesis")),
                                     tracks)
    return _work_pair(key[0], key[1], tracks, opts, ends)


def _move_to(h: str, last: str | None, tracks: dict[str, Track]) -> str:
    """Start on hypothesis ``h``'s pairs after ``last``'s: what ``last``'s track kept for
    its pairs (its memo: angular velocities, derivative plans, its camera) goes when the
    pairs move on to another hypothesis. Returns ``h``."""
    if last is not None and last != h:
        tracks[last].memo.clear()
    return h


def _run_pairs(keys: list[tuple[str, str]], tracks: dict[str, Track], opts: ScoreOptions,
               ends: np.ndarray, progress: Progress | None) -> list[_PairResult]:
    """Score every pair, in forked worker processes when that pays."""
    work = sum(min(tracks[h].frames, tracks[k].frames) + PAIR_WORK for h, k in keys)
    jobs = opts.jobs if opts.jobs > 0 else (os.cpu_count() or 1)
    use_pool = (jobs > 1 and len(keys) > 2 and work * (1 + ends.size // 4) > PARALLEL_WORK
                and "fork" in mp.get_all_start_methods() and threading.active_count() == 1)
    results: list[_PairResult] = []
    if use_pool:
        _FORKED.update(tracks=tracks, opts=opts, ends=ends)
        # each worker starts with the parent's resident pages: not with the heap's freed ones
        release_free_heap()
        try:
            with ProcessPoolExecutor(max_workers=min(jobs, len(keys)),
                                     mp_context=mp.get_context("fork"),
                                     initializer=one_native_thread) as pool:
                for i, res in enumerate(pool.map(_forked_pair, keys, chunksize=1), 1):
                    results.append(res)
                    if progress:
                        progress("criteria", i, len(keys))
        finally:
            _FORKED.clear()
        return results
    last: str | None = None
    for i, (h, k) in enumerate(keys, 1):
        last = _move_to(h, last, tracks)  # as a worker does
        results.append(_work_pair(h, k, tracks, opts, ends))
        if progress:
            progress("criteria", i, len(keys))
    return results


class Families(Mapping[tuple[str, str], PairFamily]):
    """The scored pairs' families, rebuilt on demand (the last few kept).

    Holding every family of a long recording would take far more memory than the poses
    (each is about 40 floats per common frame, for every ordered pair of segments), so the
    scorer drops them and the report asks for the ones it draws. The rebuilt families hold
    the geometry only (no velocities), which is what placing things needs.
    """

    def __init__(self, keys: list[tuple[str, str]], tracks: dict[str, Track],
                 opts: ScoreOptions, *, keep: int = 4,
                 common: Mapping[tuple[str, str], np.ndarray] | None = None) -> None:
        self._common = dict(common or {})
        self._keys = list(keys)
        self._set = set(keys)
        self._tracks = tracks
        self._opts = opts
        self._cache: OrderedDict[tuple[str, str], PairFamily] = OrderedDict()
        self._keep = keep
        self._periods: dict[str, int] = {}

    def __getitem__(self, key: tuple[str, str]) -> PairFamily:
        if key not in self._set:
            raise KeyError(key)
        fam = self._cache.get(key)
        if fam is None:
            fam = _family(self._tracks, *key, self._opts, geometry_only=True)
            self._cache[key] = fam
            while len(self._cache) > self._keep:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        return fam

    def pairing(self, key: tuple[str, str], *,
                select: Callable[[np.ndarray], np.ndarray] | None = None) -> PairedFrames:
        """The common frames of ``key``, paired as its family was (no family built: what
        placing things needs, :meth:`~bgrerun.analysis.Analysis.object_poses`).

        ``select`` receives the common stamps and returns the rows wanted (indices,
        ascending): only those are paired and gathered (a kept pairing: the same rows of
        the whole pairing, as each row's match is its own nearest stamp)."""
        if key not in self._set:
            raise KeyError(key)
        h, k = key
        th, tk = self._tracks[h], self._tracks[k]
        held = self._common.get(key)
        if held is not None:
            ia = held.astype(np.int64)
            if select is not None:
                ia = ia[np.asarray(select(th.stamps_ns[ia]), dtype=np.int64)]
            return _held_pairing(th, tk, ia)
        tol = self._opts.tolerance_ns
        if tol is None and not self._opts.interpolate:
            tol = tolerance_from_periods(self._period(h), self._period(k))
        paired = pair_tracks(th.as_segment(), tk.as_segment(), tolerance_ns=tol,
                             interpolate=self._opts.interpolate)
        return paired if select is None else _rows(paired, select(paired.stamps_ns))

    def _period(self, name: str) -> int:
        p = self._periods.get(name)
        if p is None:
            p = self._periods[name] = median_period_ns(self._tracks[name].stamps_ns)
        return p

    def __iter__(self) -> Iterator[tuple[str, str]]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def __contains__(self, key: object) -> bool:
        return key in self._set


def _rows(p: PairedFrames, rows: np.ndarray) -> PairedFrames:
    """``p`` on its rows ``rows``."""
    r = np.asarray(rows, dtype=np.int64)
    return PairedFrames(stamps_ns=p.stamps_ns[r], index_a=p.index_a[r], index_b=p.index_b[r],
                        quat_a=p.quat_a[r], pos_a=p.pos_a[r], quat_b=p.quat_b[r],
                        pos_b=p.pos_b[r], interpolated=p.interpolated)


def _held_pairing(th: Track, tk: Track, ia: np.ndarray) -> PairedFrames:
    """The pairing of ``th``'s frames ``ia`` (those its family with ``tk`` holds) with
    their nearest ``tk`` frames: what :func:`readers.pairing.pair_tracks` gave the family
    (each kept match is the nearest stamp, as :func:`readers.pairing.match_stamps` picks
    it), without matching every frame again."""
    a = th.stamps_ns[ia]
    ib = nearest(a, tk.stamps_ns)[0].astype(np.int64)
    return PairedFrames(stamps_ns=a, index_a=ia, index_b=ib, quat_a=th.quat_xyzw[ia],
                        pos_a=th.pos[ia], quat_b=tk.quat_xyzw[ib], pos_b=tk.pos[ib],
                        interpolated=False)


def _aggregate(
    pairs: dict[str, dict[tuple[str, str], PairScore]], hypotheses: list[str]
) -> dict[str, CriterionResult]:
    return {c.name: c.aggregate(pairs.get(c.name, {}), hypotheses) for c in registry()}


#: Why a co-moving segment's scale is unobservable where the camera drove straight.
STRAIGHT_PATH = "co-moving along a straight path"


def _co_moving_scale(base: ScaleChoice | None, is_hypothesis: bool, sim: Similarity,
                     rep: str) -> ScaleChoice:
    """The scale of a segment moving rigidly with ``rep``: ``rep``'s scale (1 when ``rep``
    is the hypothesis itself) times the similarity between the two, its interval ``rep``'s
    scaled alike and widened by what the camera's path leaves open
    (:func:`bgrerun.core.bodies.straight_path_bound`: a body translating along a straight
    camera path fits a similarity as well as one rigid body does, at another scale);
    unobservable (``co-moving along a straight path``) where that makes the interval wider
    than :data:`bgrerun.core.scale.MAX_LOG_WIDTH`."""
    source = f"co-moving with {rep}"
    bound = max(sim.scale_log_bound, MIN_HALF_WIDTH)
    if is_hypothesis:
        m, lo, hi = sim.scale_raw, bound, bound
    elif base is None or base.m is None:
        return ScaleChoice(m=None, source=source,
                           reason=base.reason if base is not None else "unobservable")
    else:
        m = base.m * sim.scale_raw
        iv = base.interval
        below, above = ((0.0, 0.0) if iv is None else
                        (float(np.log(base.m / iv[0])), float(np.log(iv[1] / base.m))))
        lo, hi = float(np.hypot(below, bound)), float(np.hypot(above, bound))
    if not lo + hi <= MAX_LOG_WIDTH:
        return ScaleChoice(m=None, source=source, reason=STRAIGHT_PATH)
    centre = float(np.log(m))
    return ScaleChoice(m=m, source=source,
                       interval=(float(np.exp(centre - lo)), float(np.exp(centre + hi))))


def _truncate(fam: PairFamily, end_ns: int) -> PairFamily:
    n = int(np.searchsorted(fam.stamps_ns, end_ns, side="right"))
    return select_frames(fam, slice(None, n), slice(None, max(n - OMEGA_LAG, 0)))


def _evidence(results: list[_PairResult], hypotheses: list[str], ends: np.ndarray,
              stamps: np.ndarray, model: CombinerModel) -> Evidence:
    """The criteria (and the combined probabilities) on the frames seen so far."""
    crit_names = names()
    scores: dict[str, dict[str, list[float]]] = {c: {h: [] for h in hypotheses}
                                                 for c in crit_names}
    probs: dict[str, list[float]] = {h: [] for h in hypotheses}
    for j in range(ends.size):
        pairs: dict[str, dict[tuple[str, str], PairScore]] = {c: {} for c in crit_names}
        for res in results:
            if res.evidence and res.evidence[j] is not None:
                for c, p in cast(dict[str, PairScore], res.evidence[j]).items():
                    pairs[c][res.key] = p
        present = sorted({h for d in pairs.values() for h, _ in d} & set(hypotheses),
                         key=hypotheses.index)
        if len(present) >= 2:
            crit = _aggregate(pairs, present)
            v: Verdict | None = combine(crit, present, model)
        else:
            crit, v = {}, None
        for c in crit_names:
            for h in hypotheses:
                val = crit[c].scores.get(h, np.nan) if c in crit else np.nan
                scores[c][h].append(float(val))
        for h in hypotheses:
            probs[h].append(float(v.probabilities.get(h, np.nan)) if v else float("nan"))
    frames = np.searchsorted(stamps, ends, side="right").astype(np.int64)
    return Evidence(
        stamps_ns=ends.astype(np.int64), frames=frames,
        scores={c: {h: np.asarray(v, dtype=np.float64) for h, v in d.items()}
                for c, d in scores.items()},
        probabilities={h: np.asarray(v, dtype=np.float64) for h, v in probs.items()},
    )


def _evidence_ends(tracks: dict[str, Track], opts: ScoreOptions) -> tuple[np.ndarray, np.ndarray]:
    """The end stamps of the evidence prefixes, and every distinct stamp (none without the
    evidence: not made, nor held while the pairs score)."""
    if not opts.evidence:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    stamps = np.unique(np.concatenate([t.stamps_ns for t in tracks.values()]))
    if stamps.size < 2:
        return np.zeros(0, np.int64), stamps
    lo = stamps[min(len(stamps) - 1, max(opts.min_common_frames, len(stamps) // 8))]
    ends = np.unique(np.linspace(float(lo), float(stamps[-1]), opts.evidence_steps)
                     .astype(np.int64))
    ends[-1] = stamps[-1]
    return ends, stamps


def _static_verdict(bodies: Bodies, hypotheses: list[str]) -> Verdict | None:
    static_reps = [h for h in hypotheses if h in bodies.static]
    if len(static_reps) == 1:
        h = static_reps[0]
        return Verdict(
            background=h, decided=True, confidence=0.99, pick=h,
            probabilities={x: (0.99 if x == h else 0.01 / max(len(hypotheses) - 1, 1))
                           for x in hypotheses},
            method="static-camera",
            reasons=(f"the camera does not move in {h!r}: the camera is static and "
                     f"{h!r} is the background (relative scales are unobservable)",),
        )
    return None


def long_form(life: Mapping[str, tuple[int, int]], opts: ScoreOptions) -> bool:
    """Whether a recording is judged as a timeline: it lasts at least
    :data:`~bgrerun.core.timeline.MIN_WINDOWS` windows and some candidate is tracked over less
    than half of it (then that candidate can be the background only part of the time)."""
    if len(life) < 2:
        return False
    lo = min(a for a, _ in life.values())
    hi = max(b for _, b in life.values())
    span = hi - lo
    if span < MIN_WINDOWS * opts.window_s * 1e9:
        return False
    return any((b - a) < 0.5 * span for a, b in life.values())


#: Warnings about more items than this are one summary line (counts, the worst few).
SUMMARY_ITEMS = 3


def _segment_warnings(few: list[tuple[str, int]], dropped: list[tuple[str, int]],
                      pointless: list[str], min_frames: int) -> list[str]:
    """Warnings about segments: one per segment when there are few, else one summary line
    per kind with the worst few."""
    out: list[str] = []
    n = SUMMARY_ITEMS
    if len(few) <= n:
        out += [f"segment {s!r} has only {f} frames and is left out" for s, f in few]
    else:
        worst = sorted(few, key=lambda x: x[1])[:n]
        out.append(f"{len(few)} segments have fewer than {min_frames} frames and are left out ("
                   + ", ".join(f"{s}: {f}" for s, f in worst) + f" and {len(few) - n} more)")
    if len(dropped) <= n:
        out += [f"segment {s!r}: {k} gross outlier poses dropped" for s, k in dropped]
    else:
        worst = sorted(dropped, key=lambda x: -x[1])[:n]
        out.append(f"gross outlier poses dropped in {len(dropped)} segments "
                   f"({sum(k for _, k in dropped)} in all; most: "
                   + ", ".join(f"{s}: {k}" for s, k in worst) + ")")
    if len(pointless) <= n:
        out += [f"segment {s!r} has no points: its frame origin stands in for its centroid"
                for s in pointless]
    else:
        out.append(f"{len(pointless)} segments have no points: their frame origins stand in "
                   "for their centroids (" + ", ".join(pointless[:n])
                   + f" and {len(pointless) - n} more)")
    return out


def _listed(hypotheses: list[str], scored_h: list[str], spans: tuple[Span, ...],
            timeline: Timeline | None) -> tuple[str, ...]:
    """The hypotheses an analysis lists: the scored ones (every one when there is only one
    body), and in a timeline also every span's segment."""
    if len(hypotheses) <= 1:
        return tuple(hypotheses)
    named = {sp.pick for sp in spans} if timeline is not None else set()
    return tuple(h for h in hypotheses if h in scored_h or h in named)


def _views(recording: Recording, tracks: dict[str, Track]) -> Callable[[str], float]:
    """How wide a segment's view is: the RMS spread of its points over its median viewing
    distance (0 without points), computed when first asked (only bodies of several
    segments ask)."""
    @cache
    def view(name: str) -> float:
        tr = tracks[name]
        pts = recording.segment(name).points
        spread = (float(np.sqrt(np.mean(row_squares(pts - tr.centroid))))
                  if pts.shape[0] else 0.0)
        return spread / max(tr.scale, 1e-12)

    return view


def _pairs_left_out(skipped: int, hypotheses: int, short: list[_PairResult],
                    min_frames: int) -> str:
    """One summary line for the pairs that were not scored (counts, the worst few)."""
    total = hypotheses * (hypotheses - 1) // 2
    parts = []
    if skipped:
        parts.append(f"{skipped} of {total} segment pairs are never tracked over "
                     f"{min_frames} common frames and were not compared")
    if short:
        worst = sorted(short, key=lambda r: r.frames)[:3]
        listed = ", ".join(f"{r.key[0]}/{r.key[1]}: {r.frames}" for r in worst)
        more = f" and {len(short) - 3} more" if len(short) > 3 else ""
        parts.append(f"{len(short)} pairs with too few common frames left out ({listed}{more})")
    return "; ".join(parts)


def _timeline(pairs: dict[str, dict[tuple[str, str], PairScore]], hypotheses: list[str],
              life: Mapping[str, tuple[int, int]], model: CombinerModel, opts: ScoreOptions,
              *, start_ns: int, end_ns: int,
              camera: Mapping[str, tuple[np.ndarray, np.ndarray]],
              may_hand_over: Callable[[str, str], bool]) -> Timeline:
    """The background over time: per window, the criteria and the combiner on the pairs
    among the hypotheses alive there."""
    by_h: dict[str, list[tuple[str, str]]] = {}
    crit_names = names()
    # every criterion scores every pair: the first one's keys are the scored pairs
    for key in pairs[crit_names[0]]:
        by_h.setdefault(key[0], []).append(key)

    def judge(alive: frozenset[str]) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        keys = [k for h in hypotheses if h in alive for k in by_h.get(h, []) if k[1] in alive]
        present = [h for h in hypotheses if h in alive and h in {k[0] for k in keys}]
        if len(present) < 2:
            cands = present or sorted(alive, key=hypotheses.index)
            return {h: 1.0 / len(cands) for h in cands}, {}
        sub = {c: {k: pairs[c][k] for k in keys if k in pairs[c]} for c in crit_names}
        crit = _aggregate(sub, present)
        v = combine(crit, present, model)
        return dict(v.probabilities), {c: dict(r.scores) for c, r in crit.items()}

    return build_timeline(hypotheses, {h: life[h] for h in hypotheses}, judge,
                          start_ns=start_ns, end_ns=end_ns, window_s=opts.window_s,
                          switch_penalty=opts.switch_penalty, threshold=model.threshold,
                          criteria=crit_names, camera=camera, may_hand_over=may_hand_over)


def _restart_test(bodies: Bodies, tracks: dict[str, Track], opts: ScoreOptions
                  ) -> Callable[[str, str], bool]:
    """Whether ``b`` may take over from ``a`` as a map restart: nothing over their overlap
    says they move differently. They moved rigidly together (chained), overlap too little
    for the test, or turn together while the camera's translation over the overlap is too
    small to fix a scale (a restart while the camera stands still: the fitted scale is
    noise, often negative, and the paths agree within their noise)."""
    chained = {frozenset((c.a, c.b)) for c in bodies.chained}

    def may(a: str, b: str) -> bool:
        if frozenset((a, b)) in chained:
            return True
        common = common_frames_bound(tracks[a].stamps_ns, tracks[b].stamps_ns)
        if common < opts.min_common_frames:
            return True
        sim = fit_similarity(tracks[a], tracks[b], min_frames=opts.min_common_frames,
                             tolerance_ns=opts.tolerance_ns)
        if sim is None:
            return True
        limit = co_moving_limit(jitter(tracks[a]), jitter(tracks[b]))
        return bool(sim.rotation_dev_deg < CO_MOVING_ROTATION_DEG
                    and not sim.residual_abs >= limit)

    return may


def _timeline_verdict(tl: Timeline, whole: Verdict, model: CombinerModel) -> Verdict:
    """The verdict of a timeline: the longest span's segment (undecided when that span is),
    the posterior averaged over the windows as the probabilities."""
    spans = tl.spans
    main = max(spans, key=lambda s: (s.end_ns - s.start_ns, s.confidence))
    weights = (tl.ends_ns - tl.starts_ns).astype(np.float64)
    probs = {h: float(np.sum(p * weights) / max(weights.sum(), 1.0))
             for h, p in tl.posterior.items()}
    decided_spans = [s for s in spans if s.segment is not None]
    reasons = [f"judged as a timeline of {tl.starts_ns.size} windows: "
               f"{len(spans)} background span{'s' if len(spans) != 1 else ''}, "
               f"{len(decided_spans)} decided"]
    if main.segment is None:
        reasons.append(f"the longest span's confidence {main.confidence:.2f} is below the "
                       f"decision threshold {model.threshold:.2f}")
    if whole.pick != main.pick:
        reasons.append(f"over the whole recording at once the combiner would pick "
                       f"{whole.pick} ({whole.confidence:.2f}), a segment tracked only part of "
                       "the time")
    return Verdict(background=main.segment, decided=main.segment is not None,
                   confidence=main.confidence, pick=main.pick, probabilities=probs,
                   method="timeline", reasons=tuple(reasons))


def _whole_span(verdict: Verdict, life: Mapping[str, tuple[int, int]], lo: int, hi: int
                ) -> Span:
    """The one span of a recording judged as a whole: the pick's life (the recording's
    extent when the pick is unknown)."""
    pick = verdict.pick or ""
    a, b = life.get(pick, (lo, hi))
    return Span(segment=verdict.background, pick=pick, start_ns=a, end_ns=b,
                confidence=float(verdict.confidence), windows=1)


def _timeline_evidence(tl: Timeline, tracks: dict[str, Track]) -> Evidence:
    """The timeline's windows as the evidence over time (each window's own criteria and
    probabilities, not prefixes)."""
    stamps = np.unique(np.concatenate([t.stamps_ns for t in tracks.values()]))
    frames = np.searchsorted(stamps, tl.ends_ns, side="right").astype(np.int64)
    return Evidence(stamps_ns=tl.ends_ns.astype(np.int64), frames=frames,
                    scores={c: {h: np.asarray(v, np.float64) for h, v in d.items()}
                            for c, d in tl.scores.items()},
                    probabilities={h: np.asarray(v, np.float64)
                                   for h, v in tl.probabilities.items()})


def analyze(
    recording: Recording,
    options: ScoreOptions | None = None,
    *,
    model: CombinerModel | None = None,
    progress: Progress | None = None,
) -> Analysis:
    """Score every background hypothesis of a recording and decide.

    Parameters
    ----------
    recording:
        The record from :func:`readers.open_recording` (or a synthetic scene).
    options:
        Scorer options.
    model:
        Combiner weights (default: the shipped, fitted ones).
    progress:
        Called as ``progress(stage, done, total)``.

    Raises
    ------
    ScoringError
        Fewer than two segments, too few common frames, non-finite or zero poses.
    """
    opts = options or ScoreOptions()
    mdl = model or default_model()
    started = time.perf_counter()
    segs = recording.segments
    if len(segs) < 2:
        raise TooFewSegments(len(segs))
    warnings: list[str] = list(recording.warnings)
    tracks: dict[str, Track] = {}
    few: list[tuple[str, int]] = []
    dropped: list[tuple[str, int]] = []
    pointless: list[str] = []
    for seg in segs:
        if seg.frames < opts.min_common_frames:
            few.append((seg.name, seg.frames))
            continue
        tr = prepare_track(seg, drop_outliers=opts.drop_outliers)
        if tr.outliers:
            dropped.append((seg.name, tr.outliers))
        if not tr.has_points:
            pointless.append(seg.name)
        tracks[seg.name] = tr
    release_free_heap()  # the tracks' temporaries (a few MB a segment), not kept resident
    warnings.extend(_segment_warnings(few, dropped, pointless, opts.min_common_frames))
    if len(tracks) < 2:
        msg = (f"fewer than two segments have at least {opts.min_common_frames} frames "
               f"({', '.join(f'{s.name}: {s.frames}' for s in segs)})")
        raise ScoringError(msg)
    seg_life = lifetimes({n: t.stamps_ns for n, t in tracks.items()})
    # in a timeline a body's name is its widest part: a person standing still while
    # tracked moves rigidly with the static scene, and must not give it its name
    timeline_like = long_form(seg_life, opts)
    view = _views(recording, tracks)
    bodies = find_bodies(tracks, min_frames=opts.min_common_frames,
                         tolerance_ns=opts.tolerance_ns,
                         rank=(lambda n: (-view(n),)) if timeline_like else None,
                         together=timeline_like, view=view)
    hypotheses = list(bodies.representatives)
    if progress:
        progress("bodies", 1, 1)
    stamps_of = {h: tracks[h].stamps_ns for h in hypotheses}
    chained = {frozenset((c.a, c.b)) for c in bodies.chained}
    overlapping, skipped = overlapping_pairs(hypotheses, stamps_of,
                                             min_frames=opts.min_common_frames)
    keys = [k for k in overlapping if frozenset(k) not in chained]
    life = lifetimes(stamps_of)
    rec_lo = min(lo for lo, _ in life.values())
    rec_hi = max(hi for _, hi in life.values())
    as_timeline = long_form(life, opts)
    ends, stamps = _evidence_ends(tracks, opts) if not as_timeline else (
        np.zeros(0, np.int64), np.zeros(0, np.int64))
    results = _run_pairs(keys, tracks, opts, ends, progress)
    short_res = [r for r in results if r.scores is None]
    scored = [r for r in results if r.scores is not None]
    short = [f"{r.key[0]}/{r.key[1]}: {r.frames}" for r in short_res]
    if skipped or short_res:
        warnings.append(_pairs_left_out(skipped, len(hypotheses), short_res,
                                        opts.min_common_frames))
    scored_h = sorted({r.key[0] for r in scored}, key=hypotheses.index)
    if len(hypotheses) >= 2 and len(scored_h) < 2:
        raise TooFewCommonFrames(opts.min_common_frames, tuple(short))
    pairs: dict[str, dict[tuple[str, str], PairScore]] = {c: {} for c in names()}
    for r in scored:
        for c, p in cast(dict[str, PairScore], r.scores).items():
            pairs[c][r.key] = p
    families = Families([r.key for r in scored], tracks, opts, keep=len(hypotheses) + 1,
                        common={r.key: r.common for r in scored if r.common is not None})
    criteria = _aggregate(pairs, scored_h) if families else {}
    if len(hypotheses) == 1:
        only = hypotheses[0]
        verdict = Verdict(
            background=only, decided=True, confidence=1.0, pick=only,
            probabilities={only: 1.0}, method="single-body",
            reasons=("every segment moves rigidly with every other: one body, the background "
                     "by elimination",),
        )
    else:
        # in a timeline, a camera static in a short segment (a stop) says nothing about the
        # rest of the recording: the windows judge it against what lives beside it
        static_v = None if as_timeline else _static_verdict(bodies, scored_h)
        verdict = static_v or combine(criteria, scored_h, mdl)
        close = [n for n in bodies.near
                 if not camera_tells_apart(criteria.get(heading.NAME), n.a, n.b)]
        if len(close) <= SUMMARY_ITEMS:
            for n in close:
                warnings.append(
                    f"segments {n.a!r} and {n.b!r} move almost rigidly together (rotation "
                    f"within {n.rotation_dev_deg:.0f} deg, path within {n.residual_abs:.2f} of "
                    "the viewing distance): drifting estimates of one body?")
        else:
            worst = sorted(close, key=lambda n: n.residual_abs)[:SUMMARY_ITEMS]
            warnings.append(
                f"{len(close)} pairs of segments move almost rigidly together (rotation within "
                "25 deg, path within 0.2 of the viewing distance) over the frames they share; "
                "closest: " + ", ".join(f"{n.a}/{n.b} ({n.residual_abs:.2f})" for n in worst)
                + f" and {len(close) - SUMMARY_ITEMS} more")
        near = {frozenset((n.a, n.b)) for n in close}
        if (verdict.decided and verdict.method == "combiner" and len(scored_h) >= 2
                and all(frozenset((x, y)) in near for i, x in enumerate(scored_h)
                        for y in scored_h[i + 1:])):
            verdict = replace(
                verdict, background=None, decided=False,
                reasons=(*verdict.reasons, "every segment moves almost rigidly with every "
                         "other: they may be estimates of one body, not a multi-body scene"))
    timeline: Timeline | None = None
    if as_timeline and len(scored_h) >= 2 and verdict.method == "combiner":
        # every body is a candidate while it lives, also one with nothing beside it to be
        # compared with (then it is the background by elimination)
        timeline = _timeline(pairs, hypotheses, life, mdl, opts, start_ns=rec_lo,
                             end_ns=rec_hi,
                             camera={h: (tracks[h].stamps_ns, tracks[h].pos) for h in hypotheses},
                             may_hand_over=_restart_test(bodies, tracks, opts))
        verdict = _timeline_verdict(timeline, verdict, mdl)
    spans = timeline.spans if timeline is not None else (
        _whole_span(verdict, life, rec_lo, rec_hi),)
    scales: dict[str, dict[str, ScaleChoice]] = {}
    for h in scored_h:
        own: dict[str, ScaleChoice] = {}
        for k in hypotheses:
            if (h, k) in families:
                if h in bodies.static:
                    own[k] = ScaleChoice(m=None, source="unobservable (static camera)",
                                         reason="static camera")
                else:
                    own[k] = choose_scale({c.name: pairs[c.name][(h, k)]
                                           for c in registry() if c.scale})
        scales[h] = own
    for h in hypotheses:
        scales.setdefault(h, {})
        for group in bodies.groups:
            rep = group[0]
            for member in group[1:]:
                sim = bodies.similarities.get(member)
                if sim is None:
                    scales[h][member] = ScaleChoice(m=None, source="co-moving (no overlap)",
                                                    reason="co-moving, no overlap")
                    continue
                scales[h][member] = _co_moving_scale(scales[h].get(rep), rep == h, sim,
                                                     rep)
    evidence = None
    if opts.evidence and timeline is not None:
        evidence = _timeline_evidence(timeline, tracks)
    elif opts.evidence and scored and len(scored_h) >= 2:
        evidence = _evidence(scored, scored_h, ends, stamps, mdl)
    summaries = tuple(
        SegmentSummary(
            name=s.name, pose_topic=s.pose_topic, points_topic=s.points_topic,
            frames=s.frames, points=int(s.points.shape[0]),
            outliers=tracks[s.name].outliers if s.name in tracks else 0,
            static=s.name in bodies.static, scored=s.name in tracks,
        )
        for s in segs
    )
    return Analysis(
        input=recording.provenance.path,
        recording=recording,
        segments=summaries,
        tracks=tracks,
        bodies=bodies,
        hypotheses=_listed(hypotheses, scored_h, spans, timeline),
        families=families,
        pair_frames={r.key: r.frames for r in scored},
        criteria=criteria,
        verdict=verdict,
        scales=scales,
        evidence=evidence,
        model=mdl,
        warnings=tuple(warnings),
        seconds=time.perf_counter() - started,
        spans=spans,
        timeline=timeline,
    )
