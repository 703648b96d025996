"""Fit how the scale criteria's bootstrap spread becomes a 90 % interval; check per object.

    python benchmarks/fit_scale_intervals.py [--seeds 300000-300059] [--av2-seeds 0,1,2]
                                             [--jobs 2] [--cache FILE] [--objects]
                                             [--no-lever] [--lever-estimate] [--sg-order N]
                                             [--noise-off drift,outliers,...]

The defaults are the development scenes :data:`bgrerun.core.scale.SPREAD` was fitted on (never
the seeds ``bench_accuracy.py`` reports: simulated 200000 and up, Argoverse 2 seeds 10-12).

For every scene (simulated ``clean`` / ``realistic`` / ``hard`` at ``--seeds``, Argoverse 2
``av2`` / ``av2-hard`` at ``--av2-seeds``), every object is scored against the true
background in process (the three criteria that can fix ``m``, as the scorer does), and
every criterion that may fix the object's scale gets its bare bootstrap interval (the
5-95 % quantile distances ``q`` of the replicates' minima). Per criterion, ``(f, s)`` of
``sqrt((f q)^2 + (k misfit)^2)`` is chosen on a grid so that the interval covers the truth for 90 %
of the objects in every tier at once (squared deviations weighted by the tier's count; a
small penalty on the median width breaks ties), counting only the estimates whose
interval comes out narrow enough to give a scale: of the grid points that keep every tier
within :data:`BAND`, the narrowest. Argoverse 2 has only four logs: the fit is
repeated without each log and its coverage measured on that log (the figure for driving
the fit has not seen).

Then, with the shipped :data:`~bgrerun.core.scale.SPREAD`, :func:`bgrerun.core.scale.choose_scale`
per object: per tier the share marked unobservable, the coverage, the median error over
the observable objects, by source; ``--objects`` lists every object (which criteria gave
the scale, each one's estimate and interval, how far the object and the camera turn).
``--cache`` keeps the scored pairs (a pickle this script wrote: a few hundred MB at most),
so that the fit and the check can be repeated without scoring again (the heading lever
arm's options below act after the scoring, so the cache serves them too: ``--no-lever``
heading at the centroid alone, ``--lever-estimate`` the joint fit's estimate,
``--sg-order 4`` heading also fitted under an order-4 velocity filter; see
:mod:`bgrerun.core.scale`; ``--use-fit`` checks with the constants just fitted).

``--noise-off`` scores the same scenes with components of every tier's reconstruction noise
switched off (:data:`NOISE_PARTS`: ``drift``, ``rotation``, ``outliers``, ``position``,
``points``): each is set to a negligible size rather than to zero, so the generator still
makes every random draw it makes for the shipped tiers and every other draw is the same
(the scenes are paired with the shipped ones, object by object). It is how the errors were
taken apart by their source (the README's section on relative scales); give it its own
``--cache``.
"""

from __future__ import annotations

import argparse
import copy
import pickle
import sys
from collections import defaultdict
from dataclasses import dataclass, replace
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

from bgrerun.core import scale
from bgrerun.core.criteria import heading, independence, planarity
from bgrerun.core.criteria.base import PairScore
from bgrerun.core.family import PairFamily, log_grid, prepare_track
from bgrerun.core.scorer import ScoreOptions, _family, _pair_rng
from bgrerun.synth.scene import NOISE_TIERS, NoiseModel

SIM_TIERS = ("clean", "realistic", "hard")
AV2_TIERS = {"av2": "realistic", "av2-hard": "hard"}
TIERS = (*SIM_TIERS, *AV2_TIERS)
#: An Argoverse 2 job's seed is ``av2_seed * AV2_STRIDE + scene index`` (as in bench_accuracy).
AV2_STRIDE = 1000
#: The components of a tier's noise ``--noise-off`` can switch off: the name and the
#: :class:`~bgrerun.synth.scene.NoiseModel` field.
NOISE_PARTS = {"drift": "drift_rel", "rotation": "rotation_deg", "outliers": "outlier_rel",
               "position": "position_rel", "points": "points_rel"}
#: What a switched-off component is set to: negligible, but above zero, so that the generator
#: still draws the random numbers it draws for it (its draws are conditional on a size above
#: zero) and every other draw of the scene stays the same.
NEGLIGIBLE = 1e-12


@dataclass
class Pair:
    """One object under the true background: its family, its scores, the true ``log m``
    (recording units)."""

    tier: str
    seed: int
    name: str
    kind: str | None
    source: str
    log_m_true: float
    fam: PairFamily
    scores: dict[str, PairScore]


def noise_model(name: str, off: tuple[str, ...] = ()) -> NoiseModel:
    """The noise tier ``name`` with the components ``off`` (:data:`NOISE_PARTS`) negligible."""
    nm = NOISE_TIERS[name]
    for part in off:
        field = NOISE_PARTS[part]
        if getattr(nm, field) > 0:
            nm = replace(nm, **{field: NEGLIGIBLE})
    return nm


def _scene(tier: str, seed: int, off: tuple[str, ...] = ()) -> Any:
    if tier in AV2_TIERS:
        from av2_scenes import all_av2_scenes

        return all_av2_scenes(seed=seed // AV2_STRIDE,
                              noise=noise_model(AV2_TIERS[tier], off))[seed % AV2_STRIDE]
    from bgrerun.synth.generators import random_scene

    return random_scene(seed, noise=noise_model(tier, off))


def harvest(job: tuple[str, int, tuple[str, ...]]) -> list[Pair]:
    """Every object of one scene under the true background, scored as the scorer does."""
    tier, seed, off = job
    sc = _scene(tier, seed, off)
    opts = ScoreOptions()
    truth = sc.truth
    group = {truth.background}
    for g in truth.co_moving:
        if truth.background in g:
            group |= set(g)
    tracks = {s.name: prepare_track(s) for s in sc.recording.segments
              if s.frames >= opts.min_common_frames}
    h = truth.background
    out = []
    for k in tracks:
        if k in group or k not in truth.relative_scale:
            continue
        fam = _family(tracks, h, k, opts)
        if fam.frames < opts.min_common_frames:
            continue
        rng = _pair_rng(opts.seed, h, k)
        scores = {
            "independence": independence.score_pair(fam, log_grid(opts.grid_points)),
            "heading": heading.score_pair(fam, log_grid(opts.heading_grid_points), rng,
                                          samples=opts.heading_samples),
            "planarity": planarity.score_pair(fam, log_grid(opts.grid_points)),
        }
        out.append(Pair(tier=tier, seed=seed, name=k, kind=truth.kinds.get(k),
                        source=sc.recording.provenance.path,
                        log_m_true=float(np.log(truth.relative_scale[k])), fam=fam,
                        scores=scores))
    return out


def _range(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += range(int(a), int(b) + 1)
        elif part:
            out.append(int(part))
    return out


def _parts(text: str) -> list[str]:
    parts = [p for p in text.split(",") if p]
    bad = [p for p in parts if p not in NOISE_PARTS]
    if bad:
        msg = f"unknown noise part(s) {', '.join(bad)}: choose from {', '.join(NOISE_PARTS)}"
        raise argparse.ArgumentTypeError(msg)
    return parts


def collect(args: argparse.Namespace) -> list[Pair]:
    """Score the scenes (or read them from ``--cache``)."""
    if args.cache and Path(args.cache).is_file():
        with open(args.cache, "rb") as f:
            return list(pickle.load(f))
    off = tuple(args.noise_off)
    jobs = [(t, s, off) for t in SIM_TIERS for s in _range(args.seeds)]
    if args.av2_seeds:
        from av2_scenes import all_av2_scenes, default_av2_root

        if default_av2_root() is None:
            print("Argoverse 2 logs not found: simulated scenes only", file=sys.stderr)
        else:
            for av2_seed in _range(args.av2_seeds):
                for tier, noise in AV2_TIERS.items():
                    n = len(all_av2_scenes(seed=av2_seed, noise=noise))
                    jobs += [(tier, av2_seed * AV2_STRIDE + i, off) for i in range(n)]
    with Pool(args.jobs) as pool:
        pairs = [p for ps in pool.imap_unordered(harvest, jobs, chunksize=2) for p in ps]
    pairs.sort(key=lambda p: (TIERS.index(p.tier), p.seed, p.name))
    if args.cache:
        with open(args.cache, "wb") as f:
            pickle.dump(pairs, f)
    return pairs


def _rng(p: Pair) -> np.random.Generator:
    return np.random.default_rng([p.seed, *[ord(c) for c in p.name]])


@dataclass(frozen=True)
class Bare:
    """A criterion's estimate with what its interval is made of (:class:`~bgrerun.core.scale.
    Interval`: the bootstrap quantile distances and the minimum's width at its own level)."""

    tier: str
    source: str
    error: float  # truth minus estimate, log m
    q_lo: float
    q_hi: float
    misfit: float


def bare_intervals(pairs: list[Pair]) -> dict[str, list[Bare]]:
    """Per criterion, the bare bootstrap interval of every object it may fix."""
    out: dict[str, list[Bare]] = defaultdict(list)
    for p in pairs:
        scores = {c: copy.deepcopy(s) for c, s in p.scores.items()}
        scale.scale_evidence(p.fam, scores, _rng(p))
        for c, s in scores.items():
            if s.scale is None or s.scale.spread is None:
                continue
            if scale.too_fast(s.scale):
                continue  # never used for the scale (choose_scale)
            q_lo, q_hi, misfit = s.scale.spread
            out[c].append(Bare(tier=p.tier, source=p.source,
                               error=p.log_m_true - float(np.log(s.scale.scale_m)),
                               q_lo=q_lo, q_hi=q_hi, misfit=misfit))
    return out


def _covered(rows: list[Bare], f: float, k: float) -> tuple[np.ndarray, np.ndarray]:
    e = np.array([r.error for r in rows])
    mis = k * np.array([r.misfit for r in rows])
    lo = np.maximum(np.hypot(f * np.array([r.q_lo for r in rows]), mis), scale.MIN_HALF_WIDTH)
    hi = np.maximum(np.hypot(f * np.array([r.q_hi for r in rows]), mis), scale.MIN_HALF_WIDTH)
    return (e >= -lo) & (e <= hi), lo + hi


def _loss(rows: list[Bare], f: float, k: float) -> float:
    """Squared deviations from 90 % coverage per tier (weighted by the tier's count), over
    the estimates whose interval is narrow enough to give a scale
    (:data:`bgrerun.core.scale.MAX_LOG_WIDTH`): the others are never reported, and a wide
    interval covers easily. A small penalty on the median width breaks ties."""
    tiers = np.array([r.tier for r in rows])
    cov, width = _covered(rows, f, k)
    kept = width <= scale.MAX_LOG_WIDTH
    loss = 0.0
    for t in TIERS:
        sel = kept & (tiers == t)
        if np.any(sel):
            loss += float((cov[sel].mean() - 0.9) ** 2 * np.sum(sel))
    return loss + (1e-4 * float(np.median(width[kept])) * len(rows) if kept.any() else 0.0)


#: Every tier's coverage (among the estimates narrow enough to give a scale, tiers with at
#: least 10 of them) must lie in this band; of the grid points that manage it, the one with
#: the narrowest intervals wins.
BAND = (0.85, 0.96)
#: Fewer estimates than this (narrow enough with the bare bootstrap spread) fit ``f`` alone.
MIN_FOR_MISFIT = 60


def fit_spread(rows: list[Bare]) -> tuple[float, float]:
    """``(f, k)`` on a grid: the narrowest intervals (median width of the estimates kept)
    that cover the truth within :data:`BAND` in every tier; if no grid point does, the one
    closest to 90 % everywhere (:func:`_loss`). (Fitting only the squared deviations is
    ill-posed: more of ``f`` and less of ``k`` cover about as well.)"""
    tiers = np.array([r.tier for r in rows])
    best = (np.inf, 1.0, 0.0)
    closest = (np.inf, 1.0, 0.0)
    _, width = _covered(rows, 1.0, 0.0)
    # too few estimates to fit two constants: the factor alone
    ks = np.arange(0.0, 3.001, 0.1) if np.sum(width <= scale.MAX_LOG_WIDTH) >= MIN_FOR_MISFIT \
        else np.zeros(1)
    for f in np.arange(0.8, 4.001, 0.1):
        for k in ks:
            cov, width = _covered(rows, float(f), float(k))
            kept = width <= scale.MAX_LOG_WIDTH
            per = [cov[kept & (tiers == t)].mean() for t in TIERS
                   if np.sum(kept & (tiers == t)) >= 10]
            if per and all(BAND[0] <= c <= BAND[1] for c in per):
                med = float(np.median(width[kept]))
                if med < best[0]:
                    best = (med, float(f), float(k))
            loss = _loss(rows, float(f), float(k))
            if loss < closest[0]:
                closest = (loss, float(f), float(k))
    return (best[1], best[2]) if np.isfinite(best[0]) else (closest[1], closest[2])


def report_fit(bare: dict[str, list[Bare]]) -> dict[str, tuple[float, float]]:
    """Print the fitted ``(f, s)`` per criterion, coverage per tier, leave-one-log-out;
    return the fitted constants."""
    print("Fitted spread per criterion: interval side = sqrt((f q)^2 + (k misfit)^2)\n")
    fitted = {}
    for c, rows in bare.items():
        f, s = fit_spread(rows)
        fitted[c] = (f, s)
        cov, width = _covered(rows, f, s)
        tiers = np.array([r.tier for r in rows])
        kept = width <= scale.MAX_LOG_WIDTH
        per = ", ".join(f"{t} {cov[kept & (tiers == t)].mean():.2f} "
                        f"({np.sum(kept & (tiers == t))})"
                        for t in TIERS if np.any(kept & (tiers == t)))
        shipped = scale.SPREAD[c]
        cov_s, width_s = _covered(rows, *shipped)
        cov_s = cov_s[width_s <= scale.MAX_LOG_WIDTH]
        print(f"- {c}: f={f:.1f} k={s:.2f} (shipped {shipped[0]:.1f}, {shipped[1]:.2f}: "
              f"coverage {cov_s.mean():.2f}); coverage {per}")
        logs = sorted({r.source for r in rows if r.tier in AV2_TIERS})
        for lg in logs:
            train = [r for r in rows if r.source != lg]
            test = [r for r in rows if r.source == lg]
            f2, s2 = fit_spread(train)
            c2, w2 = _covered(test, f2, s2)
            c2 = c2[w2 <= scale.MAX_LOG_WIDTH]
            if not c2.size:
                continue
            print(f"    without log {lg.split(':')[-1][:8]}: f={f2:.1f} k={s2:.2f}, coverage on "
                  f"it {c2.mean():.2f} ({c2.size} estimates narrow enough)")
    return fitted


def check(pairs: list[Pair], *, objects: bool) -> None:
    """Per tier, what :func:`bgrerun.core.scale.choose_scale` gives with the shipped constants."""
    by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for p in pairs:
        scores = {c: copy.deepcopy(s) for c, s in p.scores.items()}
        scale.scale_evidence(p.fam, scores, _rng(p))
        ch = scale.choose_scale(scores)
        row: dict[str, Any] = {"pair": p, "choice": ch, "scores": scores}
        if ch.m is not None and ch.interval is not None:
            row["error"] = abs(float(np.log(ch.m)) - p.log_m_true)
            row["covered"] = ch.interval[0] <= np.exp(p.log_m_true) <= ch.interval[1]
        by[p.tier].append(row)
    print("\n| tier | objects | unobservable | 90 % interval covers | median error "
          "(observable) | share < 0.05 | why unobservable |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for t in TIERS:
        rows = by.get(t, [])
        if not rows:
            continue
        obs = [r for r in rows if "error" in r]
        errs = np.array([r["error"] for r in obs])
        why: dict[str, int] = defaultdict(int)
        for r in rows:
            if "error" not in r:
                why[str(r["choice"].reason)] += 1
        print(f"| {t} | {len(rows)} | {1 - len(obs) / len(rows):.2f} | "
              f"{np.mean([r['covered'] for r in obs]):.2f} | {np.median(errs):.4f} | "
              f"{np.mean(errs < 0.05):.2f} | "
              + ", ".join(f"{k} {v}" for k, v in sorted(why.items(), key=lambda kv: -kv[1]))
              + " |")
    print("\nBy source (objects, median error, coverage):")
    src: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for t, rows in by.items():
        for r in rows:
            if "error" in r:
                src[(t, r["choice"].source)].append(r)
    for (t, s), rows in sorted(src.items(), key=lambda kv: (TIERS.index(kv[0][0]), kv[0][1])):
        print(f"- {t} {s}: {len(rows)}, {np.median([r['error'] for r in rows]):.4f}, "
              f"{np.mean([r['covered'] for r in rows]):.2f}")
    if objects:
        print("\nEvery object (log errors of each criterion's estimate and interval):")
        for t in TIERS:
            for r in by.get(t, []):
                print(_object_line(r))


def _object_line(r: dict[str, Any]) -> str:
    p: Pair = r["pair"]

    def est(c: str) -> str:
        ev = r["scores"][c].scale
        if ev is None:
            return f"{c[:3]} -"
        lo, hi = ev.m_interval

        def rel(v: float) -> str:
            return f"{np.log(v) - p.log_m_true:+.2f}" if 0 < v < np.inf else "inf"

        return f"{c[:3]} {rel(ev.scale_m)} [{rel(lo)}, {rel(hi)}]"

    hd = r["scores"]["heading"].detail
    turn = getattr(hd, "turn_deg", 0.0)
    camera_turn = getattr(hd, "camera_turn_deg", 0.0)
    err = f"{r['error']:.3f}" if "error" in r else "-"
    return (f"- {p.tier} {p.seed} {p.name} ({p.kind}): {r['choice'].source}, error {err}, "
            f"covered {r.get('covered', '-')}; " + "; ".join(est(c) for c in
                                                              ("heading", "planarity",
                                                               "independence"))
            + f"; turn {turn:.0f}, camera turn {camera_turn:.0f}")


def main() -> int:
    """Score, fit, check."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="300000-300059")
    ap.add_argument("--av2-seeds", default="0,1,2")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache", help="pickle of the scored pairs (read if present, else written)")
    ap.add_argument("--objects", action="store_true", help="list every object")
    ap.add_argument("--no-fit", action="store_true", help="only check the shipped constants")
    ap.add_argument("--use-fit", action="store_true",
                    help="check with the constants just fitted, not the shipped ones")
    ap.add_argument("--no-lever", action="store_true",
                    help="heading at the centroid alone (scale.LEVER off)")
    ap.add_argument("--lever-estimate", action="store_true",
                    help="heading's estimate from the joint fit with the lever arm")
    ap.add_argument("--sg-order", type=int, default=scale.SCALE_SG_ORDER,
                    help="a second velocity filter order heading may be fitted under")
    ap.add_argument("--noise-off", type=_parts, default=[], metavar="PART,PART,...",
                    help="score the same scenes with these parts of the noise negligible "
                    f"({', '.join(NOISE_PARTS)}; paired draws)")
    args = ap.parse_args()
    if args.noise_off:
        print(f"noise off: {', '.join(args.noise_off)} (every tier)")
    scale.LEVER = not args.no_lever
    scale.LEVER_ESTIMATE = bool(args.lever_estimate)
    scale.SCALE_SG_ORDER = int(args.sg_order)
    pairs = collect(args)
    print(f"{len(pairs)} objects")
    if not args.no_fit:
        fitted = report_fit(bare_intervals(pairs))
        if args.use_fit:
            scale.SPREAD.update(fitted)
    check(pairs, objects=args.objects)
    return 0


if __name__ == "__main__":
    sys.exit(main())
