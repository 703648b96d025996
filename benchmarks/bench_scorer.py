"""Scorer speed: in memory (no I/O), the issue's workload by default (8 segments x 25,000
frames at 20 Hz), with and without the evidence over time.

    python benchmarks/bench_scorer.py [--segments 8] [--frames 25000] [--repeat 3]
                                      [--jobs 1] [--seed 0] [--baseline-src DIR]
                                      [--score-only]
    python benchmarks/bench_scorer.py --cli --baseline-src DIR [--frames 25000] [--repeat 3]

Every measurement is a fresh process that builds the seeded scene, then times
``analyze`` (medians of ``--repeat`` runs in that process, wall and CPU time; scene
making and imports not counted). Printed: the whole-recording scoring (``evidence=False``,
what ``analyze --json`` runs) and the added cost of the evidence over time
(``evidence=True``, what a report runs; skipped with ``--score-only``), and the per-pair
cost.

Baselines named in the same run:

- the same scene at 1,000 frames (how the cost grows with frames);
- with ``--baseline-src DIR`` (a checkout of another revision, e.g. ``git worktree add
  --detach /tmp/base main``), the same measurements with that revision's code, alternating
  with this one's, and the speedups (baseline time / this time).

``--cli`` (with ``--baseline-src``): instead, through the command line as a user runs it,
on ``bench_end_to_end.py``'s recording (8 segments x ``--frames`` frames, ROS 2 MCAP):
``python -m bgrerun.cli.main analyze FILE --json OUT`` of this tree and of the baseline
(each a fresh process in its own checkout) and ``rerun mcap convert FILE``, alternating
``--repeat`` times; medians and the ratios to the convert of the same minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, statistics, sys, time
import numpy as np
from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.synth.generators import Recipe, make_scene
segments, frames, repeat, jobs, seed, score_only = (int(x) for x in sys.argv[1:7])
kinds = ("car", "person", "stairs", "ball", "drone", "car", "person")
bodies = tuple(kinds[i % len(kinds)] for i in range(segments - 1))
recipe = Recipe("bench", "hand-held", bodies, f"benchmark scene, {segments} segments")
scene = make_scene(recipe, rng=np.random.default_rng(seed), noise="realistic", frames=frames,
                   rate_hz=20.0, partial=False)
out = {}
for ev in ((False,) if score_only else (False, True)):
    times, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = analyze(scene.recording, ScoreOptions(evidence=ev, jobs=jobs))
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    out["evidence" if ev else "score"] = statistics.median(times)
    out["evidence_cpu" if ev else "score_cpu"] = statistics.median(cpu)
if score_only:
    out["evidence"], out["evidence_cpu"] = out["score"], out["score_cpu"]
out["pick"] = res.verdict.pick
print(json.dumps(out))
"""


def run(src: Path, segments: int, frames: int, *, repeat: int, jobs: int, seed: int,
        score_only: bool = False) -> dict[str, float]:
    """One fresh process timing the scorer of the source tree ``src``."""
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(segments), str(frames), str(repeat), str(jobs),
         str(seed), str(int(score_only))],
        capture_output=True, text=True, check=True, env=env, cwd=src)
    return dict(json.loads(proc.stdout.strip().splitlines()[-1]))


def run_cli(baseline: Path, frames: int, repeat: int, seed: int) -> int:
    """``--cli``: ``analyze --json`` of both trees and ``rerun mcap convert``, alternating."""
    import statistics
    import tempfile
    import time

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_end_to_end import make_recording

    rerun = str(Path(sys.executable).with_name("rerun"))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        mcap, _, _ = make_recording(folder, frames, seed)
        trees = {"this": ROOT, "baseline": baseline.resolve()}
        walls: dict[str, list[float]] = {k: [] for k in (*trees, "convert")}
        for _ in range(repeat):
            for name, src in trees.items():
                env = dict(os.environ, PYTHONPATH=str(src))
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "bgrerun.cli.main", "analyze", str(mcap),
                                "--json", str(folder / f"{name}.json"), "--quiet"],
                               check=True, env=env, cwd=src)
                walls[name].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            subprocess.run([rerun, "mcap", "convert", str(mcap), "-o", str(folder / "x.rrd")],
                           check=True, capture_output=True)
            walls["convert"].append(time.perf_counter() - t0)
        med = {k: statistics.median(v) for k, v in walls.items()}
    print(f"analyze --json, 8 segments x {frames:,} frames (ROS 2 MCAP), medians of {repeat} "
          f"alternating runs (load average {os.getloadavg()[0]:.1f}):")
    for name, ws in walls.items():
        runs = ", ".join(f"{w:.2f}" for w in ws)
        ratio = "" if name == "convert" else f" ({med[name] / med['convert']:.2f}x convert)"
        print(f"  {name:8s} {med[name]:6.2f} s{ratio}   runs {runs}")
    print(f"speedup (baseline / this): {med['baseline'] / med['this']:.2f}x")
    return 0


def main() -> int:
    """Run and print."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--segments", type=int, default=8)
    ap.add_argument("--frames", type=int, default=25_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=1, help="the scorer's worker processes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baseline-src", type=Path, default=None,
                    help="another revision's source tree to compare with")
    ap.add_argument("--score-only", action="store_true",
                    help="time the scoring alone (no evidence over time)")
    ap.add_argument("--cli", action="store_true",
                    help="through the command line on bench_end_to_end.py's MCAP, against "
                         "--baseline-src and rerun mcap convert")
    args = ap.parse_args()
    if args.cli:
        if args.baseline_src is None:
            ap.error("--cli needs --baseline-src")
        return run_cli(args.baseline_src, args.frames, args.repeat, args.seed)
    trees = {"this": ROOT}
    if args.baseline_src is not None:
        trees["baseline"] = args.baseline_src.resolve()
    pairs = args.segments * (args.segments - 1)
    res: dict[str, dict[int, dict[str, float]]] = {name: {} for name in trees}
    for frames in (1_000, args.frames):
        for name, src in trees.items():  # alternating
            res[name][frames] = run(src, args.segments, frames, repeat=args.repeat,
                                    jobs=args.jobs, seed=args.seed,
                                    score_only=args.score_only)
    print(f"scorer, {args.segments} segments ({pairs} hypothesis x object pairs), "
          f"jobs {args.jobs}, seed {args.seed}, medians of {args.repeat} "
          f"(load average {os.getloadavg()[0]:.1f})")
    for name, by in res.items():
        small, big = by[1_000], by[args.frames]
        ev_small = ("" if args.score_only else
                    f", +evidence {small['evidence'] - small['score']:6.3f} s")
        print(f"  {name:8s} 1,000 frames: score {small['score']:6.3f} s{ev_small}")
        ev_big = ("" if args.score_only else
                  f", +evidence {big['evidence'] - big['score']:6.3f} s")
        print(f"  {name:8s} {args.frames:,} frames: score {big['score']:6.3f} s "
              f"({1e3 * big['score'] / pairs:.1f} ms per pair){ev_big}; growth "
              f"{args.frames // 1000}x frames -> {big['score'] / small['score']:.2f}x time; "
              f"pick {big['pick']}")
    if "baseline" in res:
        b, t = res["baseline"][args.frames], res["this"][args.frames]
        print("speedups (baseline / this):")
        print(f"  scoring (analyze --json's work): {b['score'] / t['score']:.2f}x")
        if not args.score_only:
            print(f"  evidence over time (added):      "
                  f"{(b['evidence'] - b['score']) / max(t['evidence'] - t['score'], 1e-9):.2f}x")
            print(f"  scoring with evidence (report):  {b['evidence'] / t['evidence']:.2f}x")
        print("speedups in CPU time (this process only; steadier on a shared machine):")
        ev_b = b["evidence_cpu"] - b["score_cpu"]
        ev_t = t["evidence_cpu"] - t["score_cpu"]
        ev_cpu = ("" if args.score_only else
                  f"; evidence (added): {ev_b / max(ev_t, 1e-9):.2f}x "
                  f"({ev_b:.2f} s -> {ev_t:.2f} s)")
        print(f"  scoring: {b['score_cpu'] / t['score_cpu']:.2f}x "
              f"({b['score_cpu']:.2f} s -> {t['score_cpu']:.2f} s){ev_cpu}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
