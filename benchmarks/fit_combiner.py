"""Fit the verdict combiner on simulated and real-motion scenes.

Writes ``bgrerun/core/combiner.json``.

    python benchmarks/fit_combiner.py [--train 700] [--valid 300] [--av2-seeds 0-9]
                                      [--av2-valid-seeds 10-12] [--av2-noise realistic,hard]
                                      [--jobs 2] [--write]

The defaults are what the shipped ``combiner.json`` was fitted with.

Scenes: :func:`bgrerun.synth.generators.random_scene` over the noise tiers, seeds
``[0, train)`` for fitting and ``[100000, 100000 + valid)`` for the threshold and the
calibration table (never the scenes the weights were fitted on); and, where the Argoverse 2
logs are present (``../shared/data/real/av2`` or ``$BGRERUN_REAL_DATA/av2``), the
real-motion scenes of :func:`bgrerun.synth.av2.all_av2_scenes` for ``--av2-seeds`` at the
``--av2-noise`` tiers (analysed as ``bgrerun analyze`` does), fitted alongside.

There are only four logs, so the real-motion check is **leave one log out**: for each log,
the weights are fitted again without that log's scenes and scored on its scenes of
``--av2-valid-seeds`` (other objects, scales and noise, same real motion; the seeds
``bench_accuracy.py`` uses). That figure is the one to quote for driving data the model
has not seen; the shipped model's own figure on those seeds is printed too, but its logs
were fitted on.

The model is the conditional logit of :mod:`bgrerun.core.verdict`; weights are constrained to
be >= 0 (a criterion can only count for the hypothesis it favours) and lightly
L2-regularised. The undecided threshold is 0.5: a verdict is given only when its
hypothesis is more likely than all the others together (``--threshold`` to change it); the
script prints what other thresholds would give on the validation scenes.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize

from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.core.verdict import CombinerModel, feature_matrix, feature_names, probabilities
from bgrerun.synth.generators import random_scene

TIERS = ("clean", "realistic", "hard")


Row = tuple[str, int, np.ndarray, int]


def _row(tier: str, seed: int, scene: Any, options: ScoreOptions) -> Row | None:
    """``(tier, seed, features (H, F), index of the true hypothesis)`` of one scene, or
    ``None`` when it is decided without the combiner (static camera, one body)."""
    a = analyze(scene.recording, options)
    if a.verdict.method != "combiner":
        return None
    hyps = list(a.hypotheses)
    truth = a.bodies.group_of(scene.truth.background)[0]
    if truth not in hyps:
        return None
    return tier, seed, feature_matrix(a.criteria, hyps), hyps.index(truth)


def scene_features(job: tuple[int, str]) -> Row | None:
    """:func:`_row` of simulated scene ``seed`` at noise tier ``tier``."""
    seed, tier = job
    return _row(tier, seed, random_scene(seed, noise=tier), ScoreOptions(seed=seed))


_AV2_CACHE: dict[tuple[int, str], list[Any]] = {}


def av2_features(job: tuple[int, int, str]) -> Row | None:
    """:func:`_row` of scene ``index`` of the Argoverse 2 scenes of ``seed`` at noise tier
    ``noise`` (analysed as ``bgrerun analyze`` does); the tier is ``av2:<log id>``."""
    from bgrerun.synth.av2 import all_av2_scenes

    seed, index, noise = job
    key = (seed, noise)
    if key not in _AV2_CACHE:
        _AV2_CACHE.clear()
        _AV2_CACHE[key] = all_av2_scenes(seed=seed, noise=noise)
    scene = _AV2_CACHE[key][index]
    return _row(scene.recording.provenance.path, seed, scene, ScoreOptions())


def collect(seeds: range, jobs: int) -> list[Row]:
    """Features of every scene of every tier."""
    work = [(s, t) for t in TIERS for s in seeds]
    with Pool(jobs) as pool:
        rows = pool.map(scene_features, work, chunksize=4)
    return [r for r in rows if r is not None]


def collect_av2(seeds: list[int], noise: str, jobs: int) -> list[Row]:
    """Features of the Argoverse 2 scenes of ``seeds`` at one noise tier (empty without the
    logs)."""
    from bgrerun.synth.av2 import all_av2_scenes, default_av2_root

    if not seeds or default_av2_root() is None:
        return []
    work = [(s, i, noise) for s in seeds
            for i in range(len(all_av2_scenes(seed=s, noise=noise)))]
    with Pool(jobs) as pool:
        rows = pool.map(av2_features, work, chunksize=16)
    return [r for r in rows if r is not None]


def seed_list(text: str) -> list[int]:
    """``"0-9"`` or ``"10,11,12"`` (or empty) as a list of seeds."""
    out: list[int] = []
    for part in (p for p in text.split(",") if p.strip()):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def nll(w: np.ndarray, rows: list[Row], l2: float) -> float:
    """Negative log-likelihood of the true hypotheses, plus ``l2 |w|^2``."""
    total = 0.0
    for _, _, feats, truth in rows:
        logit = -(feats @ w)
        logit -= logit.max()
        total -= logit[truth] - np.log(np.exp(logit).sum())
    return total / len(rows) + l2 * float(w @ w)


def fit(rows: list[Row], *, l2: float) -> np.ndarray:
    """Weights (>= 0) of the conditional logit."""
    n = rows[0][2].shape[1]
    res = minimize(nll, np.full(n, 0.5), args=(rows, l2), method="L-BFGS-B",
                   bounds=[(0.0, 50.0)] * n)
    return np.asarray(res.x)


def rates(outcomes: list[tuple[float, bool]], threshold: float) -> tuple[float, float]:
    """Right and wrong fractions of ``(confidence, right)`` outcomes decided at
    ``threshold`` (the rest is undecided)."""
    n = max(len(outcomes), 1)
    right = sum(1 for c, ok in outcomes if c >= threshold and ok)
    wrong = sum(1 for c, ok in outcomes if c >= threshold and not ok)
    return right / n, wrong / n


def evaluate(rows: list[Row], w: np.ndarray) -> list[tuple[str, float, bool]]:
    """Per scene: tier, confidence, right."""
    out = []
    for tier, _, feats, truth in rows:
        p = probabilities(feats, w)
        out.append((tier, float(p.max()), int(np.argmax(p)) == truth))
    return out


def main() -> int:
    """Fit, validate, print, optionally write."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=int, default=700)
    ap.add_argument("--valid", type=int, default=300)
    ap.add_argument("--av2-seeds", default="0-9", metavar="SEEDS",
                    help="Argoverse 2 scene seeds fitted alongside (default 0-9; '' for none)")
    ap.add_argument("--av2-valid-seeds", default="10-12", metavar="SEEDS",
                    help="Argoverse 2 seeds of the leave-one-log-out check (default 10-12)")
    ap.add_argument("--av2-noise", default="realistic,hard", metavar="TIERS",
                    help="noise tiers of the Argoverse 2 scenes (default realistic,hard)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--l2", type=float, default=1e-3)
    ap.add_argument("--threshold", type=float, default=0.5)
    ap.add_argument("--write", action="store_true", help="write bgrerun/core/combiner.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    train = collect(range(args.train), args.jobs)
    valid = collect(range(100000, 100000 + args.valid), args.jobs)
    av2_seeds = seed_list(args.av2_seeds)
    av2_tiers = [t for t in args.av2_noise.split(",") if t]
    av2 = [r for t in av2_tiers for r in collect_av2(av2_seeds, t, args.jobs)]
    av2_valid = {t: collect_av2(seed_list(args.av2_valid_seeds), t, args.jobs)
                 for t in av2_tiers} if av2 else {}
    if av2_seeds and not av2:
        print("Argoverse 2 logs not found: fitting on simulated scenes only", file=sys.stderr)
    print(f"features of {len(train)} + {len(av2)} real-motion scenes (fit), {len(valid)} + "
          f"{sum(map(len, av2_valid.values()))} (check) in {time.perf_counter() - t0:.0f} s")
    w = fit(train + av2, l2=args.l2)
    for name, v in zip(feature_names(), w, strict=True):
        print(f"  {name:45s} {v:7.3f}")
    ev = evaluate(valid, w)
    threshold = args.threshold
    for tau in (0.5, 0.6, 0.7, 0.8):
        cells = []
        for tier in TIERS:
            right, wrong = rates([(c, ok) for t, c, ok in ev if t == tier], tau)
            cells.append(f"{tier} {right:.3f}/{wrong:.3f}")
        print(f"  threshold {tau:.2f}: right/wrong " + ", ".join(cells))
    print(f"threshold {threshold:.3f}")
    for tier in TIERS:
        sub = [(c, ok) for t, c, ok in ev if t == tier]
        right, wrong = rates(sub, threshold)
        pick = sum(ok for _, ok in sub) / len(sub)
        print(f"  {tier:10s} n={len(sub):4d} right {right:.3f} wrong {wrong:.3f} "
              f"undecided {1 - right - wrong:.3f} (pick right {pick:.3f})")
    edges = [0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0001]
    table = []
    for lo, hi in itertools.pairwise(edges):
        sub = [ok for _, c, ok in ev if lo <= c < hi]
        if sub:
            table.append((lo, min(hi, 1.0), len(sub), float(np.mean(sub))))
            print(f"  confidence [{lo:.2f}, {min(hi, 1.0):.2f}): n={len(sub):4d} "
                  f"accuracy {np.mean(sub):.3f}")
    # the weights without each log, fitted once for every noise tier's check
    logs = sorted({r[0] for rows in av2_valid.values() for r in rows})
    w_without = {log: fit(train + [r for r in av2 if r[0] != log], l2=args.l2)
                 for log in logs}
    for tier, rows in av2_valid.items():
        held = [(log, c, ok) for log in logs
                for _, c, ok in evaluate([r for r in rows if r[0] == log], w_without[log])]
        print(f"real motion, {tier} noise, leave one log out (seeds {args.av2_valid_seeds}; "
              "right / wrong / undecided at the threshold):")
        for name, sub in [(log, [x for x in held if x[0] == log]) for log in logs] + [
                ("all logs", held), ("shipped model", [("", c, ok) for _, c, ok in
                                                       evaluate(rows, w)])]:
            right, wrong = rates([(c, ok) for _, c, ok in sub], threshold)
            print(f"  {name:40s} n={len(sub):3d} {right:.3f} / {wrong:.3f} / "
                  f"{1 - right - wrong:.3f}")
    if args.write:
        real = (f"; and {len(av2)} real-motion scenes from {len({r[0] for r in av2})} "
                f"Argoverse 2 logs (bgrerun.synth.av2, seeds {args.av2_seeds}, noise "
                f"{args.av2_noise})") if av2 else ""
        model = CombinerModel(
            weights=tuple(float(x) for x in w), threshold=threshold,
            fitted_on=(f"benchmarks/fit_combiner.py: {len(train)} simulated scenes "
                       f"(tiers {', '.join(TIERS)}, seeds 0-{args.train - 1}){real}; "
                       f"threshold and calibration on {len(valid)} other simulated scenes "
                       f"(seeds 100000-{100000 + args.valid - 1})"),
            calibration=tuple(table),
        )
        path = Path(__file__).resolve().parents[1] / "bgrerun" / "combiner.json"
        path.write_text(json.dumps(model.to_json(), indent=1) + "\n", encoding="utf-8")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
