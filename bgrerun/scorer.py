"""Scoring a whole recording: every background hypothesis against every segment.

``analyze(recording)`` is the scorer's entry point (numpy only, no I/O):

1. prepare every segment (normalise, drop gross outlier poses);
2. group segments into bodies (co-moving segments) and find static cameras;
3. for every ordered pair of bodies (hypothesis ``h``, segment ``k``) build the family
   ``x(m) = t_h - m u`` over their common frames and score it under each criterion;
4. aggregate per hypothesis, combine into one verdict with a confidence;
5. choose every object's relative scale under every hypothesis;
6. optionally, the evidence over time (the criteria on the frames seen so far).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from bgrerun.analysis import Analysis, Evidence, ScaleChoice, SegmentSummary
from bgrerun.bodies import Bodies, find_bodies
from bgrerun.criteria import CRITERIA, heading, independence, planarity, rank, rotation
from bgrerun.criteria.base import CriterionResult, PairScore
from bgrerun.errors import ScoringError
from bgrerun.family import OMEGA_LAG, PairFamily, Track, log_grid, pair_family, prepare_track
from bgrerun.verdict import CombinerModel, Verdict, combine, default_model
from readers.records import Recording

Progress = Callable[[str, int, int], None]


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
    """

    tolerance_ns: int | None = None
    interpolate: bool = False
    min_common_frames: int = 20
    grid_points: int = 161
    heading_grid_points: int = 61
    heading_samples: int = 400
    seed: int = 0
    evidence: bool = False
    evidence_steps: int = 16
    drop_outliers: bool = True
    velocity_window_s: float = 2.0


def _score_pairs(
    families: dict[tuple[str, str], PairFamily], options: ScoreOptions
) -> dict[str, dict[tuple[str, str], PairScore]]:
    grid = log_grid(options.grid_points)
    grid_h = log_grid(options.heading_grid_points)
    out: dict[str, dict[tuple[str, str], PairScore]] = {c: {} for c in CRITERIA}
    for key in sorted(families):
        fam = families[key]
        # one generator per pair, so a pair's samples do not depend on the others
        rng = np.random.default_rng([options.seed, *[ord(ch) for ch in f"{key[0]}\x00{key[1]}"]])
        out["independence"][key] = independence.score_pair(fam, grid)
        out["heading"][key] = heading.score_pair(fam, grid_h, rng,
                                                 samples=options.heading_samples)
        out["planarity"][key] = planarity.score_pair(fam, grid)
        out["rotation_independence"][key] = rotation.score_pair(fam)
        out["rank"][key] = rank.score_pair(fam, grid)
    return out


def _aggregate(
    pairs: dict[str, dict[tuple[str, str], PairScore]], hypotheses: list[str]
) -> dict[str, CriterionResult]:
    return {
        "independence": independence.aggregate(pairs["independence"], hypotheses),
        "heading": heading.aggregate(pairs["heading"], hypotheses),
        "planarity": planarity.aggregate(pairs["planarity"], hypotheses),
        "rotation_independence": rotation.aggregate(pairs["rotation_independence"], hypotheses),
        "rank": rank.aggregate(pairs["rank"], hypotheses),
    }


def choose_scale(per_criterion: dict[str, PairScore], *, planarity_informative: bool = True
                 ) -> ScaleChoice:
    """The relative scale of one object under one hypothesis, from the criteria's picks.

    In order of preference:

    1. heading, when the object complies (residual below 0.02), turns, and the histogram
       has at least 20 candidates;
    2. planarity, when the scene's planarity is informative and the object's path is
       planar (below 0.01) at a deep dip of the curve (rising five-fold on both sides: a
       ground object under a level camera is planar at every scale);
    3. heading below 0.02 even without turns or candidates (a body driving straight still
       fixes ``m`` when the camera does not move parallel to it);
    4. independence, at a real dip of the velocity correlation;
    5. planarity at any dip, then heading below 0.05;
    6. the independence minimum on the edge of the range (said so).
    """
    hd = per_criterion.get("heading")
    pl = per_criterion.get("planarity")
    ind = per_criterion.get("independence")

    def ok(p: PairScore | None) -> bool:
        return p is not None and p.m is not None and np.isfinite(p.value)

    if (ok(hd) and hd is not None and hd.informative and hd.value < 0.02
            and hd.detail.get("samples", 0) >= 20):
        return ScaleChoice(m=hd.m, source="heading")
    if (ok(pl) and pl is not None and planarity_informative and pl.informative
            and pl.value < 0.01 and pl.detail.get("dip_ratio", 1.0) >= 5.0):
        return ScaleChoice(m=pl.m, source="planarity")
    if ok(hd) and hd is not None and hd.value < 0.02:
        return ScaleChoice(m=hd.m, source="heading (few turns)")
    if ok(ind) and ind is not None and ind.informative:
        return ScaleChoice(m=ind.m, source="independence")
    if ok(pl) and pl is not None and pl.informative:
        return ScaleChoice(m=pl.m, source="planarity (weak)")
    if ok(hd) and hd is not None and hd.value < 0.05:
        return ScaleChoice(m=hd.m, source="heading (weak)")
    if ok(ind) and ind is not None:
        return ScaleChoice(m=ind.m, source="independence (on the edge of the range)")
    return ScaleChoice(m=None, source="unobservable")


def _truncate(fam: PairFamily, end_ns: int) -> PairFamily:
    n = int(np.searchsorted(fam.stamps_ns, end_ns, side="right"))
    nw = max(n - OMEGA_LAG, 0)
    return replace(
        fam, stamps_ns=fam.stamps_ns[:n], t=fam.t[:n], u=fam.u[:n], r_o=fam.r_o[:n],
        r_h=fam.r_h[:n], a=fam.a[:n], b=fam.b[:n], vel_ok=fam.vel_ok[:n],
        omega_h=fam.omega_h[:nw], omega_o=fam.omega_o[:nw], omega_ok=fam.omega_ok[:nw],
    )


def evidence_over_time(
    families: dict[tuple[str, str], PairFamily],
    hypotheses: list[str],
    *,
    options: ScoreOptions,
    model: CombinerModel,
    progress: Progress | None = None,
) -> Evidence:
    """The criteria (and the combined probabilities) on the frames seen so far."""
    stamps = np.unique(np.concatenate([f.stamps_ns for f in families.values()]))
    if stamps.size < 2:
        return Evidence(stamps_ns=np.zeros(0, np.int64), frames=np.zeros(0, np.int64),
                        scores={}, probabilities={})
    lo = stamps[min(len(stamps) - 1, max(options.min_common_frames, len(stamps) // 8))]
    ends = np.unique(np.linspace(float(lo), float(stamps[-1]), options.evidence_steps)
                     .astype(np.int64))
    quick = replace(options, grid_points=121, heading_grid_points=41,
                    heading_samples=min(options.heading_samples, 200))
    scores: dict[str, dict[str, list[float]]] = {c: {h: [] for h in hypotheses} for c in CRITERIA}
    probs: dict[str, list[float]] = {h: [] for h in hypotheses}
    for j, end in enumerate(ends):
        fams = {k: _truncate(f, int(end)) for k, f in families.items()}
        fams = {k: f for k, f in fams.items() if f.frames >= options.min_common_frames}
        present = sorted({h for h, _ in fams} & set(hypotheses), key=hypotheses.index)
        if len(present) >= 2:
            crit = _aggregate(_score_pairs(fams, quick), present)
            v = combine(crit, present, model)
        else:
            crit, v = {}, None
        for c in CRITERIA:
            for h in hypotheses:
                val = crit[c].scores.get(h, np.nan) if c in crit else np.nan
                scores[c][h].append(float(val))
        for h in hypotheses:
            probs[h].append(float(v.probabilities.get(h, np.nan)) if v else float("nan"))
        if progress:
            progress("evidence", j + 1, len(ends))
    frames = np.searchsorted(stamps, ends, side="right").astype(np.int64)
    return Evidence(
        stamps_ns=ends.astype(np.int64), frames=frames,
        scores={c: {h: np.asarray(v, dtype=np.float64) for h, v in d.items()}
                for c, d in scores.items()},
        probabilities={h: np.asarray(v, dtype=np.float64) for h, v in probs.items()},
    )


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
        msg = (f"{len(segs)} segment{'s' if len(segs) != 1 else ''} found; at least two are "
               "needed to tell the background (see 'bgrerun inspect')")
        raise ScoringError(msg)
    warnings: list[str] = list(recording.warnings)
    tracks: dict[str, Track] = {}
    for seg in segs:
        if seg.frames < opts.min_common_frames:
            warnings.append(f"segment {seg.name!r} has only {seg.frames} frames and is "
                            "left out")
            continue
        tr = prepare_track(seg, drop_outliers=opts.drop_outliers)
        if tr.outliers:
            warnings.append(f"segment {seg.name!r}: {tr.outliers} gross outlier poses dropped")
        if not tr.has_points:
            warnings.append(f"segment {seg.name!r} has no points: its frame origin stands in "
                            "for its centroid")
        tracks[seg.name] = tr
    if len(tracks) < 2:
        msg = (f"fewer than two segments have at least {opts.min_common_frames} frames "
               f"({', '.join(f'{s.name}: {s.frames}' for s in segs)})")
        raise ScoringError(msg)
    bodies = find_bodies(tracks, min_frames=opts.min_common_frames,
                         tolerance_ns=opts.tolerance_ns)
    hypotheses = list(bodies.representatives)
    if progress:
        progress("bodies", 1, 1)
    families: dict[tuple[str, str], PairFamily] = {}
    short: list[str] = []
    for h in hypotheses:
        for k in hypotheses:
            if h == k:
                continue
            fam = pair_family(tracks[h], tracks[k], tolerance_ns=opts.tolerance_ns,
                              interpolate=opts.interpolate, window_s=opts.velocity_window_s)
            if fam.frames < opts.min_common_frames:
                short.append(f"{h}/{k}: {fam.frames}")
                continue
            families[(h, k)] = fam
    if short:
        warnings.append("pairs with too few common frames left out (" + ", ".join(short) + ")")
    scored_h = sorted({h for h, _ in families}, key=hypotheses.index)
    if len(hypotheses) >= 2 and len(scored_h) < 2:
        msg = (f"too few common frames between segments (fewer than "
               f"{opts.min_common_frames}: {', '.join(short)}); try --interpolate or a "
               "larger --tolerance")
        raise ScoringError(msg)
    pairs = _score_pairs(families, opts) if families else {c: {} for c in CRITERIA}
    if progress:
        progress("criteria", 1, 1)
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
        verdict = _static_verdict(bodies, scored_h) or combine(criteria, scored_h, mdl)
    scales: dict[str, dict[str, ScaleChoice]] = {}
    for h in scored_h:
        own: dict[str, ScaleChoice] = {}
        for k in hypotheses:
            if (h, k) in families:
                if h in bodies.static:
                    own[k] = ScaleChoice(m=None, source="unobservable (static camera)")
                else:
                    own[k] = choose_scale(
                        {c: pairs[c][(h, k)] for c in CRITERIA},
                        planarity_informative=criteria["planarity"].informative,
                    )
        scales[h] = own
    for h in hypotheses:
        scales.setdefault(h, {})
        for group in bodies.groups:
            rep = group[0]
            for member in group[1:]:
                sim = bodies.similarities.get(member)
                if sim is None:
                    scales[h][member] = ScaleChoice(m=None, source="co-moving (no overlap)")
                    continue
                base = 1.0 if rep == h else (scales[h].get(rep, ScaleChoice(None, "")).m)
                m = None if base is None else base * sim.scale_raw
                scales[h][member] = ScaleChoice(m=m, source=f"co-moving with {rep}")
    evidence = None
    if opts.evidence and families and len(scored_h) >= 2:
        evidence = evidence_over_time(families, scored_h, options=opts, model=mdl,
                                      progress=progress)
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
        hypotheses=tuple(scored_h) if len(hypotheses) > 1 else tuple(hypotheses),
        families=families,
        criteria=criteria,
        verdict=verdict,
        scales=scales,
        evidence=evidence,
        model=mdl,
        warnings=tuple(warnings),
        seconds=time.perf_counter() - started,
    )
