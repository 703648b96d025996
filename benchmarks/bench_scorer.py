"""Scorer speed: 8 segments x 10,000 frames, in memory (no I/O).

    python benchmarks/bench_scorer.py [--segments 8] [--frames 10000] [--repeat 3]

Baseline named in the same run: the same scene at 1,000 frames (so the ratio shows how the
cost grows with frames). Target (issue "Scorer"): under 2 s for 8 x 10,000.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from bgrerun.core.scorer import ScoreOptions, analyze
from bgrerun.synth.generators import Recipe, make_scene


def scene(segments: int, frames: int, seed: int = 0):  # type: ignore[no-untyped-def]
    """A scene with ``segments`` bodies (the background and ``segments - 1`` objects)."""
    kinds = ("car", "person", "stairs", "ball", "drone")
    bodies = tuple(kinds[i % len(kinds)] for i in range(segments - 1))
    recipe = Recipe("bench", "hand-held", bodies, f"benchmark scene, {segments} segments")
    return make_scene(recipe, rng=np.random.default_rng(seed), noise="realistic",
                      frames=frames, partial=False)


def timed(rec, repeat: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    """Median wall time of ``analyze`` over ``repeat`` runs."""
    times = []
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = analyze(rec, ScoreOptions())
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def main() -> int:
    """Run and print."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--segments", type=int, default=8)
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    small = scene(args.segments, 1_000)
    big = scene(args.segments, args.frames)
    t_small, _ = timed(small.recording, args.repeat)
    t_big, res = timed(big.recording, args.repeat)
    pairs = args.segments * (args.segments - 1)
    print(f"scorer, {args.segments} segments ({pairs} hypothesis x object pairs)")
    print(f"  baseline   1,000 frames: {t_small:7.3f} s")
    print(f"  {args.frames:>8,} frames:       {t_big:7.3f} s   (target < 2 s)")
    print(f"  ratio {args.frames // 1000}x frames -> {t_big / t_small:.2f}x time")
    print(f"  per pair: {1e3 * t_big / pairs:.1f} ms; verdict {res.verdict.background} "  # type: ignore[attr-defined]
          f"(confidence {res.verdict.confidence:.2f})")  # type: ignore[attr-defined]
    return 0


if __name__ == "__main__":
    sys.exit(main())
