"""Fit the verdict combiner on simulated scenes and write ``bgrerun/combiner.json``.

    python benchmarks/fit_combiner.py [--train 700] [--valid 300] [--jobs 2] [--write]

The defaults are what the shipped ``combiner.json`` was fitted with.

Scenes: :func:`bgrerun.synth.generators.random_scene` over the noise tiers, seeds
``[0, train)`` for fitting and ``[100000, 100000 + valid)`` for the threshold and the
calibration table (never the scenes the weights were fitted on). The model is the
conditional logit of :mod:`bgrerun.verdict`; weights are constrained to be >= 0 (a
criterion can only count for the hypothesis it favours) and lightly L2-regularised.
The undecided threshold is 0.5: a verdict is given only when its hypothesis is more likely
than all the others together (``--threshold`` to change it); the script prints what other
thresholds would give on the validation scenes.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from bgrerun.scorer import ScoreOptions, analyze
from bgrerun.synth.generators import random_scene
from bgrerun.verdict import CombinerModel, feature_matrix, feature_names, probabilities

TIERS = ("clean", "realistic", "hard")


def scene_features(job: tuple[int, str]) -> tuple[str, int, np.ndarray, int] | None:
    """``(tier, seed, features (H, F), index of the true hypothesis)`` or ``None`` when the
    scene is decided without the combiner (static camera, one body)."""
    seed, tier = job
    scene = random_scene(seed, noise=tier)
    a = analyze(scene.recording, ScoreOptions(seed=seed))
    if a.verdict.method != "combiner":
        return None
    hyps = list(a.hypotheses)
    truth = a.bodies.group_of(scene.truth.background)[0]
    if truth not in hyps:
        return None
    return tier, seed, feature_matrix(a.criteria, hyps), hyps.index(truth)


def collect(seeds: range, jobs: int) -> list[tuple[str, int, np.ndarray, int]]:
    """Features of every scene of every tier."""
    work = [(s, t) for t in TIERS for s in seeds]
    with Pool(jobs) as pool:
        rows = pool.map(scene_features, work, chunksize=4)
    return [r for r in rows if r is not None]


def nll(w: np.ndarray, rows: list[tuple[str, int, np.ndarray, int]], l2: float) -> float:
    """Negative log-likelihood of the true hypotheses, plus ``l2 |w|^2``."""
    total = 0.0
    for _, _, feats, truth in rows:
        logit = -(feats @ w)
        logit -= logit.max()
        total -= logit[truth] - np.log(np.exp(logit).sum())
    return total / len(rows) + l2 * float(w @ w)


def fit(rows: list[tuple[str, int, np.ndarray, int]], *, l2: float) -> np.ndarray:
    """Weights (>= 0) of the conditional logit."""
    n = rows[0][2].shape[1]
    res = minimize(nll, np.full(n, 0.5), args=(rows, l2), method="L-BFGS-B",
                   bounds=[(0.0, 50.0)] * n)
    return np.asarray(res.x)


Row = tuple[str, int, np.ndarray, int]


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
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--l2", type=float, default=1e-3)
    ap.add_argument("--threshold", type=float, default=0.5)
    ap.add_argument("--write", action="store_true", help="write bgrerun/combiner.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    train = collect(range(args.train), args.jobs)
    valid = collect(range(100000, 100000 + args.valid), args.jobs)
    print(f"features of {len(train)} + {len(valid)} scenes in {time.perf_counter() - t0:.0f} s")
    w = fit(train, l2=args.l2)
    for name, v in zip(feature_names(), w, strict=True):
        print(f"  {name:45s} {v:7.3f}")
    ev = evaluate(valid, w)
    threshold = args.threshold
    for tau in (0.5, 0.6, 0.7, 0.8):
        cells = []
        for tier in TIERS:
            sub = [(c, ok) for t, c, ok in ev if t == tier]
            right = sum(1 for c, ok in sub if c >= tau and ok) / max(len(sub), 1)
            wrong = sum(1 for c, ok in sub if c >= tau and not ok) / max(len(sub), 1)
            cells.append(f"{tier} {right:.3f}/{wrong:.3f}")
        print(f"  threshold {tau:.2f}: right/wrong " + ", ".join(cells))
    print(f"threshold {threshold:.3f}")
    for tier in TIERS:
        sub = [(c, ok) for t, c, ok in ev if t == tier]
        right = sum(1 for c, ok in sub if c >= threshold and ok)
        wrong = sum(1 for c, ok in sub if c >= threshold and not ok)
        n = len(sub)
        pick = sum(ok for _, ok in sub) / n
        print(f"  {tier:10s} n={n:4d} right {right / n:.3f} wrong {wrong / n:.3f} "
              f"undecided {(n - right - wrong) / n:.3f} (pick right {pick:.3f})")
    edges = [0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0001]
    table = []
    for lo, hi in itertools.pairwise(edges):
        sub = [ok for _, c, ok in ev if lo <= c < hi]
        if sub:
            table.append((lo, min(hi, 1.0), len(sub), float(np.mean(sub))))
            print(f"  confidence [{lo:.2f}, {min(hi, 1.0):.2f}): n={len(sub):4d} "
                  f"accuracy {np.mean(sub):.3f}")
    if args.write:
        model = CombinerModel(
            weights=tuple(float(x) for x in w), threshold=threshold,
            fitted_on=(f"benchmarks/fit_combiner.py: {len(train)} simulated scenes "
                       f"(tiers {', '.join(TIERS)}, seeds 0-{args.train - 1}); threshold and "
                       f"calibration on {len(valid)} other scenes (seeds 100000-"
                       f"{100000 + args.valid - 1})"),
            calibration=tuple(table),
        )
        path = Path(__file__).resolve().parents[1] / "bgrerun" / "combiner.json"
        path.write_text(json.dumps(model.to_json(), indent=1) + "\n", encoding="utf-8")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
