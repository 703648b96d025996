"""A recording with a video: ``analyze --rrd`` time and peak memory against the same
recording without its images.

    python benchmarks/bench_images.py [--frames 10000] [--repeat 1] [--keep DIR]

Generates (seeded) the demo's scene (a hand-held camera, a car, a person on stairs) over
``--frames`` frames, and writes it twice as a ROS 2 MCAP: with the camera's video (640x480
JPEG, ``sensor_msgs/CompressedImage``), its ``CameraInfo`` and a ``mono8`` segment mask per
frame, and without any of them (the baseline: the same segments). Then, in one run,
alternating, ``--repeat`` times each (medians printed), each a fresh process:

- ``bgrerun analyze FILE --rrd OUT.rrd`` on both (the one with images streams them into the
  report's camera view: JPEG passed on as recorded, masks at the drawing's decimation);
- its peak memory (``os.wait4``: maximum resident set size of that process).

Prints both, the difference in MB, the ratio, the file sizes and the frames shown.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def run_measured(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of one fresh process."""
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - started
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.stderr:
        proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {err[-2000:]}")
    return seconds, usage.ru_maxrss / 1024.0  # Linux: kilobytes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--keep", type=Path, default=None, help="write the files here and keep them")
    args = ap.parse_args()

    from bgrerun.synth.generators import make_scene
    from bgrerun.synth.video import scene_video
    from bgrerun.synth.writers import write_recording

    folder = args.keep or Path(tempfile.mkdtemp(prefix="bench-images-"))
    folder.mkdir(parents=True, exist_ok=True)
    bgrerun = str(Path(sys.executable).parent / "bgrerun")
    try:
        t0 = time.perf_counter()
        scene = make_scene("demo", rng=np.random.default_rng(args.seed), noise="realistic",
                           frames=args.frames, largest_is_background=False)
        plain = write_recording(folder / "plain.mcap", scene.recording.segments,
                                overwrite=True)
        t1 = time.perf_counter()
        video = write_recording(folder / "video.mcap", scene.recording.segments,
                                overwrite=True, video=scene_video(scene))
        t2 = time.perf_counter()
        mb = 1 << 20
        print(f"scene: demo, {args.frames} frames, seed {args.seed}; 640x480 JPEG + mono8 mask "
              f"+ CameraInfo per frame")
        print(f"written: without images {plain.stat().st_size / mb:.1f} MB "
              f"({t1 - t0:.1f} s incl. the scene), with images "
              f"{video.stat().st_size / mb:.1f} MB (rendered and written in {t2 - t1:.1f} s)")
        times: dict[str, list[float]] = {"plain": [], "video": []}
        peaks: dict[str, list[float]] = {"plain": [], "video": []}
        for _ in range(args.repeat):
            for name, path in (("plain", plain), ("video", video)):
                out = folder / f"{name}.rrd"
                s, peak = run_measured([bgrerun, "analyze", str(path), "--rrd", str(out),
                                        "--json", str(folder / f"{name}.json")])
                times[name].append(s)
                peaks[name].append(peak)
        med = {k: statistics.median(v) for k, v in times.items()}
        top = {k: statistics.median(v) for k, v in peaks.items()}
        print(f"analyze --rrd, without images (baseline): {med['plain']:.2f} s, peak "
              f"{top['plain']:.0f} MB, report {(folder / 'plain.rrd').stat().st_size / mb:.1f} MB")
        print(f"analyze --rrd, with images:               {med['video']:.2f} s, peak "
              f"{top['video']:.0f} MB, report {(folder / 'video.rrd').stat().st_size / mb:.1f} MB")
        print(f"with / without: time {med['video'] / med['plain']:.2f}x, peak memory "
              f"+{top['video'] - top['plain']:.0f} MB ({top['video'] / top['plain']:.2f}x)")
        doc = json.loads((folder / "video.json").read_text())
        print(f"warnings in the JSON: {len(doc.get('warnings', []))}")
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
