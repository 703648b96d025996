"""Fit and check the timeline's chain on long scenes (development seeds only).

    python benchmarks/fit_timeline.py collect --seeds 500000-500119 --cache DIR [--jobs 2]
    python benchmarks/fit_timeline.py fit --cache DIR [--seeds A-B]

``collect`` scores every long scene of :mod:`bgrerun.synth.long` in-process (as
``bgrerun analyze`` does) and keeps, per scene, what the chain of :mod:`bgrerun.core.timeline`
is built from: the windows, every hypothesis' life, its per-window combiner probability
(before the still-camera rule), where the camera stands still in its frame, the cheap
handovers, and the truth (which segments are static scene, and when). ``fit`` then
re-chains those windows for other constants without scoring anything again: the chain's
path depends only on the ratios ``switch / weight`` and ``handover / weight`` (Viterbi is
invariant to a common scale of the log emissions and the costs), its posterior also on the
evidence weight itself (the temperature of the window log probabilities). It prints, for
a grid of constants, right / wrong / undecided per scene and the reliability of the spans'
confidence, and the log loss of the per-window posterior of the truth that the weight is
fitted by.

Never run it on the seeds a figure is reported for.
"""

from __future__ import annotations

import argparse
import itertools
import pickle
import sys
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

import bgrerun.core.timeline as tlm
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.synth.long import long_scene


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def collect_one(job: tuple[int, str, str]) -> str:
    """Score one long scene and pickle what its chain is built from."""
    seed, cache, noise = job
    path = Path(cache) / f"{seed}.pkl"
    if path.exists():
        return f"{seed} cached"
    ls = long_scene(seed, noise=noise)
    got: dict[str, Any] = {}
    real_build = tlm.build_timeline
    real_hand = tlm._handovers

    def hand(hyps: Any, life: Any, mat: Any, may: Any) -> Any:
        out = real_hand(hyps, life, mat, may)
        got["handovers"] = out
        return out

    def build(hypotheses: Any, life: Any, judge: Any, **kw: Any) -> Any:
        seen: dict[frozenset[str], Any] = {}

        def spy(alive: frozenset[str]) -> Any:
            seen[alive] = judge(alive)
            return seen[alive]

        tl = real_build(hypotheses, life, spy, **kw)
        hyps = list(hypotheses)
        raw = np.full((tl.starts_ns.size, len(hyps)), np.nan)
        mat = np.stack([tl.alive[h] for h in hyps], axis=1)
        for w in range(raw.shape[0]):
            here = frozenset(h for h, j in zip(hyps, mat[w], strict=True) if j)
            if here:
                p = seen[here][0]
                for j, h in enumerate(hyps):
                    if h in p:
                        raw[w, j] = p[h]
        got.update(hyps=hyps, life=dict(life), starts=tl.starts_ns, ends=tl.ends_ns, mat=mat,
                   still=tl.still, raw=raw)
        return tl

    tlm.build_timeline = build  # type: ignore[assignment]
    tlm._handovers = hand  # type: ignore[assignment]
    import bgrerun.core.scorer as sc
    sc.build_timeline = build  # type: ignore[assignment]
    try:
        a = analyze(ls.recording, ScoreOptions(jobs=1))
    finally:
        tlm.build_timeline = real_build
        tlm._handovers = real_hand
        sc.build_timeline = real_build
    kinds = dict(ls.truth.kinds)
    seg_life = {s.name: (int(s.stamps_ns[0]), int(s.stamps_ns[-1]))
                for s in ls.recording.segments}
    got.update(seed=seed, noise=noise, description=ls.truth.description, camera=ls.camera_kind,
               truth_spans=[(s.segment, s.start_ns, s.end_ns) for s in ls.spans],
               static=sorted(ls.static_names), kinds=kinds, seg_life=seg_life,
               members={g[0]: list(g) for g in a.bodies.groups},
               shipped=[(s.segment, s.pick, s.start_ns, s.end_ns, s.confidence, s.windows)
                        for s in a.spans], method=a.verdict.method)
    path.write_bytes(pickle.dumps(got))
    return f"{seed} {a.verdict.method} {[(s.segment, round(s.confidence, 2)) for s in a.spans]}"


def still_emission(raw: np.ndarray, still: np.ndarray | None, rule: str) -> np.ndarray:
    """The windows' probabilities with another still-camera rule, for comparison with the
    shipped one (:func:`bgrerun.core.timeline.unjudged_neutral`, ``mean``): ``best`` (a
    hypothesis whose frame the camera stands still in gets the window's best probability,
    the rule before), ``flat`` (a window with any such hypothesis is flat), ``none``."""
    probs = raw.copy()
    if still is None or rule == "none":
        return probs
    for w in np.flatnonzero(still.any(axis=1)):
        row, st = raw[w], still[w]
        alive = np.isfinite(row)
        judged = alive & ~st
        if rule == "best":
            probs[w, st & alive] = np.nanmax(row)
        elif rule == "flat" or not judged.any():
            probs[w, alive] = 1.0
        probs[w] = probs[w] / np.nansum(probs[w])
    return probs


def rechain(d: dict[str, Any], *, weight: float, switch: float, handover: float,
            still_rule: str = "mean") -> tuple[list[tlm.Span], np.ndarray, np.ndarray]:
    """The spans, the path and the posterior of a collected scene under other constants
    (``still_rule``: as :func:`still_emission`; ``mean`` is the shipped one)."""
    probs = (tlm.unjudged_neutral(d["raw"], d["still"]) if still_rule == "mean"
             else still_emission(d["raw"], d["still"], still_rule))
    with np.errstate(divide="ignore"):
        loge = weight * np.where(np.isfinite(probs),
                                 np.log(np.clip(np.nan_to_num(probs), 1e-12, 1.0)), -np.inf)
    path, post = tlm.chain(loge, switch, handovers=d.get("handovers"),
                           handover_penalty=handover)
    spans = tlm._spans(path, post, d["hyps"], d["life"], starts=d["starts"], threshold=0.5)
    return list(spans), path, post


def outcome(d: dict[str, Any], spans: list[tlm.Span]) -> str:
    """right / wrong / undecided, as ``bench_accuracy.py`` counts a long scene."""
    static = set(d["static"])
    v = [None if s.segment is None else s.segment in static for s in spans]
    if any(x is False for x in v):
        return "wrong"
    if v and all(v):
        return "right"
    return "undecided"


def truth_at(d: dict[str, Any]) -> np.ndarray:
    """``(W, S)`` whether each hypothesis is static scene at each window's middle."""
    static = set(d["static"])
    mid = (d["starts"] + d["ends"]) // 2
    out = np.zeros(d["mat"].shape, dtype=bool)
    for j, h in enumerate(d["hyps"]):
        if h in static:
            lo, hi = d["seg_life"].get(h, d["life"][h])
            out[:, j] = (mid >= lo) & (mid <= hi)
    return out & d["mat"]


def evaluate(data: list[dict[str, Any]], **kw: Any) -> dict[str, Any]:
    """Right / wrong / undecided, the spans' reliability, the windows' log loss."""
    res: dict[str, int] = {"right": 0, "wrong": 0, "undecided": 0}
    spans_conf: list[tuple[float, bool]] = []
    ll = 0.0
    nw = 0
    wrong_seeds = []
    for d in data:
        spans, _path, post = rechain(d, **kw)
        o = outcome(d, spans)
        res[o] += 1
        if o == "wrong":
            wrong_seeds.append(d["seed"])
        static = set(d["static"])
        for s in spans:
            spans_conf.append((s.confidence, s.pick in static))
        t = truth_at(d)
        ok = t.any(axis=1)
        if ok.any():
            pt = np.clip(np.sum(post * t, axis=1)[ok], 1e-9, 1.0)
            ll -= float(np.sum(np.log(pt)))
            nw += int(ok.sum())
    return {**res, "wrong_seeds": wrong_seeds, "spans": spans_conf,
            "logloss": ll / max(nw, 1)}


def reliability(spans: list[tuple[float, bool]],
                edges: tuple[float, ...] = (0.0, 0.5, 0.7, 0.9, 1.0001)) -> list[str]:
    """Markdown rows: spans per confidence bin and the share naming the truth."""
    rows = []
    for lo, hi in itertools.pairwise(edges):
        sub = [ok for c, ok in spans if lo <= c < hi]
        rows.append(f"| [{lo:.1f}, {min(hi, 1.0):.1f}{']' if hi > 1 else ')'} | "
                    f"{len(sub)} | " + (f"{np.mean(sub):.3f}" if sub else "-") + " |")
    return rows


def load(cache: str, seeds: list[int] | None) -> list[dict[str, Any]]:
    out = []
    for p in sorted(Path(cache).glob("*.pkl")):
        if seeds is not None and int(p.stem) not in seeds:
            continue
        d = pickle.loads(p.read_bytes())
        if "raw" in d:
            out.append(d)
    return out


def shipped_report(cache: str) -> list[str]:
    """The collected scenes as the shipped code scored them (counted as
    ``bench_accuracy.py`` counts a long scene), and their spans by confidence."""
    docs = [pickle.loads(p.read_bytes()) for p in sorted(Path(cache).glob("*.pkl"))]
    tally: dict[str, list[int]] = {"right": [], "wrong": [], "undecided": []}
    split = {"right": 0, "all": 0}
    spans: list[tuple[float, bool]] = []
    lines = []
    for d in docs:
        static = set(d["static"])
        got = [tlm.Span(segment=s[0], pick=s[1], start_ns=s[2], end_ns=s[3],
                        confidence=s[4], windows=s[5]) for s in d["shipped"]]
        o = outcome(d, got)
        tally[o].append(d["seed"])
        if len(d["truth_spans"]) > 1:
            split["all"] += 1
            split["right"] += o == "right"
        spans += [(s.confidence, s.pick in static) for s in got]
        if o != "right":
            lines.append(f"- {d['seed']} {o}: {d['description']}; spans "
                         + "; ".join(f"{s.segment or 'undecided'} ({s.pick}, {s.confidence:.2f})"
                                     for s in got))
    n = max(len(docs), 1)
    return [f"{len(docs)} scenes (seeds {docs[0]['seed']}-{docs[-1]['seed']})" if docs
            else "no scenes",
            f"right {len(tally['right']) / n:.3f}, wrong {len(tally['wrong']) / n:.3f}, "
            f"undecided {len(tally['undecided']) / n:.3f}; split backgrounds right "
            f"{split['right']} of {split['all']}", *lines,
            "", "| confidence | spans | names the true segment |", "| --- | --- | --- |",
            *reliability(spans, (0.0, 0.5, 0.7, 0.9, 1.0001))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--seeds", required=True)
    c.add_argument("--cache", required=True)
    c.add_argument("--jobs", type=int, default=2)
    c.add_argument("--noise", default="realistic", help="noise tier (default: realistic, "
                   "as the long tier of bench_accuracy.py)")
    rp = sub.add_parser("report", help="right / wrong / undecided and the spans' reliability "
                        "of the collected scenes as the shipped code scored them")
    rp.add_argument("--cache", required=True)
    f = sub.add_parser("fit")
    f.add_argument("--cache", required=True)
    f.add_argument("--seeds")
    args = ap.parse_args()
    if args.cmd == "collect":
        Path(args.cache).mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        jobs = [(s, args.cache, args.noise) for s in _seeds(args.seeds)]
        with Pool(args.jobs) as pool:
            for line in pool.imap_unordered(collect_one, jobs):
                print(line, flush=True)
        print(f"{len(jobs)} scenes in {time.perf_counter() - t0:.0f} s")
        return 0
    if args.cmd == "report":
        print("\n".join(shipped_report(args.cache)))
        return 0
    data: list[dict[str, Any]] = []
    for cache in args.cache.split(","):
        data += load(cache, _seeds(args.seeds) if args.seeds else None)
    print(f"{len(data)} timeline scenes")
    tau, ll = window_temperature(data)
    rho = autocorrelation(data)
    iat = 1.0 + 2.0 * sum(itertools.takewhile(lambda r: r > 0, rho))
    weight = tau / iat
    print(f"window temperature (per-window log loss of the truth): {tau:.2f} "
          f"(log loss {ll:.4f})")
    print("autocorrelation of consecutive windows' evidence (lags 1-10): "
          + ", ".join(f"{r:.3f}" for r in rho))
    print(f"integrated autocorrelation time {iat:.2f}: chain weight {weight:.3f} "
          f"(shipped {tlm.EVIDENCE_WEIGHT})")
    ratio, hratio = (tlm.SWITCH_PENALTY / tlm.EVIDENCE_WEIGHT,
                     tlm.HANDOVER_PENALTY / tlm.EVIDENCE_WEIGHT)
    print("\n| chain weight | switch | handover | right | wrong | undecided | window log loss |"
          " wrong seeds |\n| --- | --- | --- | --- | --- | --- | --- | --- |")
    for w in sorted({tlm.EVIDENCE_WEIGHT, round(weight, 2), 0.25, 1.0}):
        for k in (0.5, 1.0, 2.0):
            r = evaluate(data, weight=w, switch=k * ratio * w, handover=hratio * w)
            print(f"| {w:.2f} | {k * ratio * w:.2f} | {hratio * w:.2f} | {r['right']} | "
                  f"{r['wrong']} | {r['undecided']} | {r['logloss']:.5f} | "
                  f"{r['wrong_seeds']} |")
    print("\nthe still-camera rule, shipped constants and half the switch penalty:")
    for rule in ("mean", "best", "flat"):
        for k in (0.5, 1.0):
            r = evaluate(data, weight=tlm.EVIDENCE_WEIGHT, switch=k * tlm.SWITCH_PENALTY,
                         handover=tlm.HANDOVER_PENALTY, still_rule=rule)
            print(f"- {rule}, switch {k * tlm.SWITCH_PENALTY:g}: {r['right']} / {r['wrong']} / "
                  f"{r['undecided']} {r['wrong_seeds']}")
    r = evaluate(data, weight=tlm.EVIDENCE_WEIGHT, switch=tlm.SWITCH_PENALTY,
                 handover=tlm.HANDOVER_PENALTY)
    print("\nshipped constants, spans' reliability:\n\n| confidence | spans | names the truth |"
          "\n| --- | --- | --- |")
    print("\n".join(reliability(r["spans"])))
    return 0


def _window_rows(data: list[dict[str, Any]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per window with two candidates or more and a true one: their log probabilities (the
    still-camera rule applied) and which are static scene."""
    rows = []
    for d in data:
        probs = tlm.unjudged_neutral(d["raw"], d["still"])
        t = truth_at(d)
        for w in range(probs.shape[0]):
            alive = np.isfinite(probs[w])
            if alive.sum() >= 2 and t[w].any():
                rows.append((np.log(np.clip(probs[w][alive], 1e-12, 1.0)), t[w][alive]))
    return rows


def window_temperature(data: list[dict[str, Any]]) -> tuple[float, float]:
    """The temperature ``tau`` minimising the windows' log loss of the truth under
    ``softmax(tau log p)``, and that loss."""
    rows = _window_rows(data)

    def loss(tau: float) -> float:
        total = 0.0
        for lp, truth in rows:
            z = tau * lp
            z = np.exp(z - z.max())
            total -= float(np.log(z[truth].sum() / z.sum()))
        return total / max(len(rows), 1)

    grid = np.round(np.arange(0.1, 3.01, 0.05), 2)
    losses = [loss(float(t)) for t in grid]
    best = int(np.argmin(losses))
    return float(grid[best]), float(losses[best])


def autocorrelation(data: list[dict[str, Any]], lags: int = 10) -> list[float]:
    """Pooled autocorrelation, lags ``1..lags``, of each window's evidence for the truth:
    the log probability of the best true candidate minus that of the best other one."""
    series = []
    for d in data:
        probs = tlm.unjudged_neutral(d["raw"], d["still"])
        t = truth_at(d)
        lp = np.log(np.clip(np.nan_to_num(probs, nan=0.0), 1e-12, 1.0))
        alive = np.isfinite(probs)
        good = np.where(alive & t, lp, -np.inf).max(axis=1)
        bad = np.where(alive & ~t, lp, -np.inf).max(axis=1)
        series.append(np.where(np.isfinite(good) & np.isfinite(bad), good - bad, np.nan))
    allv = np.concatenate(series)
    mu, var = np.nanmean(allv), np.nanvar(allv)
    out = []
    for k in range(1, lags + 1):
        prods = [((x[:-k] - mu) * (x[k:] - mu)) for x in series if x.shape[0] > k]
        v = np.concatenate(prods) if prods else np.zeros(0)
        out.append(float(np.nanmean(v) / var) if np.isfinite(v).any() else 0.0)
    return out


if __name__ == "__main__":
    sys.exit(main())
