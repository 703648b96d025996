"""Analyse segments kept as files: one TUM trajectory (+ points) or COLMAP model per segment.

    python examples/segment_files.py [FILE_OR_DIR ...] [--fps N]

With no inputs, a synthetic scene (a hand-held camera, a car and a person) is written first,
as TUM files with ``.xyz`` points and as binary COLMAP models (``<seg>/sparse/0/``, image
names ``frame_000123.png``), into a temporary folder; both are analysed (the models with
``--fps``) and converted into one MCAP each, which ``bgrerun analyze`` reads with no
options. The verdicts agree.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from bgrerun.core.scorer import ScoreOptions, analyze
from readers import ReaderError, ReadOptions, open_recording
from readers.writers import write_recording


def verdict(inputs: list[Path], fps: float | None) -> str | None:
    """Read the inputs, score them, print what was read and decided; the background."""
    rec = open_recording(inputs, ReadOptions(fps=fps))
    for d in rec.detections:
        print(f"  {d.name}: {d.frames} poses, {d.points} points -- {d.reason}")
    result = analyze(rec, ScoreOptions())
    v = result.verdict
    print(f"  background: {v.background} (confidence {v.confidence:.2f})")
    return v.background


def main() -> int:
    """Write the example files if none are given, analyse, convert, analyse again."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="*", help="trajectory files, COLMAP models or directories")
    ap.add_argument("--fps", type=float, default=None, help="frame rate (COLMAP, KITTI)")
    args = ap.parse_args()
    try:
        if args.inputs:
            verdict([Path(p) for p in args.inputs], args.fps)
            return 0
        with tempfile.TemporaryDirectory() as tmp:
            from bgrerun.synth.generators import make_scene
            from readers.file_writers import write_colmap_model, write_points, write_trajectory

            scene = make_scene("street", rng=np.random.default_rng(3), noise="realistic",
                               rate_hz=15.0)
            segs = scene.recording.segments
            t0 = min(int(s.stamps_ns[0]) for s in segs)
            tum, models = Path(tmp) / "tum", Path(tmp) / "colmap"
            tum.mkdir()
            for s in segs:
                write_trajectory(tum / f"{s.name}.tum", s, "tum")
                write_points(tum / f"{s.name}.xyz", s.points)
                index = np.round((s.stamps_ns - t0) * 15.0 / 1e9).astype(int)
                write_colmap_model(models / s.name / "sparse" / "0", s,
                                   [f"frame_{k:06d}.png" for k in index], binary=True)
            print(f"truth: background {scene.truth.background}")
            print("TUM files:")
            a = verdict([tum], None)
            print("COLMAP models (--fps 15):")
            b = verdict([models], 15.0)
            out = Path(tmp) / "converted.mcap"
            rec = open_recording(models, ReadOptions(fps=15.0))
            write_recording(out, list(rec.segments), cloud_layout="xyz64")
            print(f"converted to {out.name} (what 'bgrerun convert' writes):")
            c = verdict([out], None)
            if not a == b == c == scene.truth.background:
                print("the verdicts differ", file=sys.stderr)
                return 1
    except ReaderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
