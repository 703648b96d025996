"""``bgrerun demo``: the whole job on a built-in example, no data of yours needed.

A documented synthetic scene: a hand-held camera filming a car that turns and a person
walking on a staircase (a tilted plane), with the camera's video (the points and boxes it
sees, JPEG), its intrinsics and a segment mask per frame. Each of the three segments (the
static scene, the car, the person) is reconstructed in its own frame with its own unknown
scale, with realistic pose noise, gross outliers and partial tracking, and the background has fewer
points than one of the objects, so "the largest segment is the background" is wrong.
The scene is written as a ROS 2 MCAP, read back, analysed, and the report and JSON are
written beside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from bgrerun.cli.commands._common import Progress, atomic_output, guarded
from bgrerun.outputs import OutputError

DEFAULT_OUT = "bgrerun-demo"
SEED = 4


def add_parser(sub: Any) -> None:
    """Register ``demo``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "demo",
        help="generate a synthetic scene, analyse it, write the report (no data needed)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"where to write demo.mcap, demo.json, demo.rrd (default: ./{DEFAULT_OUT})")
    p.add_argument("--spawn", action="store_true", help="also open the report in a Rerun viewer")
    p.add_argument("--seed", type=int, default=SEED, help=f"scene seed (default: {SEED})")
    p.add_argument("--noise", default="realistic", choices=["clean", "realistic", "hard"],
                   help="noise tier of the simulated reconstructions (default: realistic)")
    p.set_defaults(handler=lambda a: run(out=a.out, spawn=a.spawn, seed=a.seed, noise=a.noise))


def run(*, out: str = DEFAULT_OUT, spawn: bool = False, seed: int = SEED,
        noise: str = "realistic") -> int:
    """Generate, write, analyse, report. Exit code."""

    def work() -> int:
        import numpy as np

        from bgrerun.api import analyze
        from bgrerun.core.analysis import format_scale
        from bgrerun.core.scorer import ScoreOptions
        from bgrerun.report import emit_report
        from bgrerun.synth.generators import make_scene
        from bgrerun.synth.video import scene_video
        from readers.writers import write_recording

        started = time.perf_counter()
        progress = Progress("demo")
        folder = Path(out)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(folder, f"cannot make the output directory "
                                      f"({err.strerror or err})") from None
        progress("simulating the scene", 0, 4)
        scene = make_scene("demo", rng=np.random.default_rng(seed), noise=noise,
                           largest_is_background=False)
        mcap = folder / "demo.mcap"
        progress("writing demo.mcap", 1, 4)
        # the video too: points and boxes as the true camera saw them, a mask per segment
        write_recording(mcap, scene.recording.segments, layout="mcap-ros2", overwrite=True,
                        video=scene_video(scene))
        points = {s.name: int(s.points.shape[0]) for s in scene.recording.segments}
        truth: dict[str, object] = {
            "description": scene.truth.description,
            "background": scene.truth.background,
            "relative_scale": scene.truth.relative_scale,
            "kinds": scene.truth.kinds,
            "noise": noise,
            "seed": seed,
            "points": points,
        }
        with atomic_output(folder / "truth.json") as fh:
            json.dump(truth, fh, indent=2)
        progress("analysing", 2, 4)
        analysis = analyze(mcap, score=ScoreOptions(evidence=True), progress=progress)
        with atomic_output(folder / "demo.json") as fh:
            json.dump(analysis.to_json(), fh, indent=2, allow_nan=False)
            fh.write("\n")
        progress("writing the report", 3, 4)
        rrd = folder / "demo.rrd"
        emit_report(analysis, rrd=str(rrd), spawn=spawn)
        progress.done()
        print(f"scene: {scene.truth.description} ({noise} noise, seed {seed})")
        largest = max(points, key=lambda k: points[k])
        print(f"segments (points): {', '.join(f'{k} ({v})' for k, v in points.items())}"
              f"; the largest is {largest!r}")
        print(f"true background: {scene.truth.background}")
        print("\n".join(analysis.summary_lines()))
        v = analysis.verdict
        if v.decided:
            verdict = "right" if v.background == scene.truth.background else "WRONG"
            print(f"verdict vs truth: {verdict}")
        for k, m in scene.truth.relative_scale.items():
            got = analysis.scales.get(v.pick or "", {}).get(k)
            if got is None:
                continue
            if got.m is not None and got.interval is not None:
                inside = "inside" if got.interval[0] <= m <= got.interval[1] else "OUTSIDE"
                print(f"  {k}: true relative scale {m:.6g}, recovered {format_scale(got)} "
                      f"(the truth is {inside} the 90 % interval)")
            else:
                print(f"  {k}: true relative scale {m:.6g}, recovered {format_scale(got)}")
        print(f"wrote {mcap}, {folder / 'demo.json'}, {rrd}, {folder / 'truth.json'}")
        print(f"open the report with: rerun {rrd}")
        print(f"done in {time.perf_counter() - started:.1f} s")
        return 0

    return guarded(work, path=out)
