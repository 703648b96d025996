"""Analyse a recording from Python and log the report into your own Rerun recording.

    python examples/analyze_from_python.py [RECORDING] [--save OUT.rrd]

With no RECORDING, a synthetic scene (hand-held camera, a car and a person on stairs) is
written as a ROS 2 MCAP into a temporary folder first, with the camera's video (JPEG),
intrinsics and segment masks, so the report has its camera view. The report goes under the entity
prefix ``bgrerun/`` of *your* ``RecordingStream``, next to whatever else you log there.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import rerun as rr

import bgrerun
from bgrerun.errors import BgrerunError
from bgrerun.report import log_report, report_blueprint
from readers import ReaderError


def main() -> int:
    """Read, score, print, log."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", nargs="?", help="MCAP file, ROS 1 bag or ROS 2 bag directory")
    ap.add_argument("--save", metavar="OUT.rrd", help="where to save the recording "
                    "(default: a temporary file)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.recording
        if path is None:
            from bgrerun.synth.generators import make_scene
            from bgrerun.synth.video import scene_video
            from bgrerun.synth.writers import write_recording

            scene = make_scene("demo", rng=np.random.default_rng(1), noise="realistic")
            path = str(write_recording(Path(tmp) / "scene.mcap", scene.recording.segments,
                                       video=scene_video(scene)))
            print(f"wrote a synthetic scene to {path} (true background: "
                  f"{scene.truth.background})")
        try:  # evidence: the criteria over time, for the report
            analysis = bgrerun.analyze(path, score=bgrerun.ScoreOptions(evidence=True))
        except (ReaderError, BgrerunError) as err:
            print(f"cannot analyse: {err}", file=sys.stderr)
            return 2
        print("\n".join(analysis.summary_lines()))

        # your own recording: log whatever you like beside the report
        rec = rr.RecordingStream("my_app", recording_id="example")
        rec.log("notes", rr.TextDocument(f"analysed {path}"), static=True)
        stats = log_report(analysis, rec, prefix="bgrerun")
        out = args.save or str(Path(tmp) / "example.rrd")
        rec.save(out, default_blueprint=report_blueprint(analysis, prefix="bgrerun"))
        rec.flush()
        print(f"logged {len(stats.entities)} entities under bgrerun/ into {out}")
        if stats.camera is not None:
            print(f"camera view: {stats.camera.frames_shown} of {stats.camera.frames_total} "
                  f"frames of {stats.camera.video_topic}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
