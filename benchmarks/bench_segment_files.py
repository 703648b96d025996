"""Segment-file readers against named baselines, timed in the same run.

Writes (seeded) ``--segments`` segments of ``--frames`` poses and ``--points`` points each as

- TUM files (+ ``.xyz`` points), read by ``open_recording`` against ``numpy.loadtxt`` of the
  same files (parsing only: no checks, no stamps in nanoseconds, no points);
- binary COLMAP models (2D points per image: ``--obs``), read by ``open_recording``
  against ``pycolmap.Reconstruction`` (COLMAP's C++ reader; skipped when pycolmap is not
  installed);

and a ROS 2 bag whose poses are a four-level TF tree (``tests/readers/tfbag.py``), read
by ``open_recording`` (composition included) against the same poses written directly as
``<seg> -> camera`` TF edges (the default layout: no composition).

Prints wall-time medians and the ratios. Usage::

    PYTHONPATH=. python benchmarks/bench_segment_files.py [--segments 4] [--frames 20000]
        [--points 50000] [--obs 200] [--reps 3]
"""

from __future__ import annotations

import argparse
import statistics
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bgrerun.synth.writers import write_recording
from bgrerun.synth.writers.files import write_colmap_model, write_points, write_trajectory
from readers import open_recording
from readers.records import SegmentTrack


def make_segments(n: int, frames: int, points: int, seed: int) -> list[SegmentTrack]:
    """Random segments on one 30 Hz clock."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        q = rng.normal(size=(frames, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        out.append(SegmentTrack(
            name=f"seg_{k:02d}", pose_topic="", points_topic=None, frame_id=f"seg_{k:02d}",
            stamps_ns=1_700_000_000_000_000_000 + np.arange(frames, dtype=np.int64) * 33_333_333,
            quat_xyzw=q, position=rng.normal(size=(frames, 3)),
            points=rng.normal(size=(points, 3))))
    return out


def median_time(fn: Callable[[], object], reps: int) -> float:
    """Median wall time of ``reps`` calls."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def add_observations(model: Path, per_image: int) -> None:
    """Give every image of a binary model ``per_image`` 2D points (what real models carry and
    the reader must skip)."""
    f = model / "images.bin"
    raw = f.read_bytes()
    (n,) = struct.unpack_from("<Q", raw, 0)
    out = [raw[:8]]
    at = 8
    obs = struct.pack("<ddq", 1.0, 2.0, -1) * per_image
    for _ in range(n):
        head = raw[at: at + 64]
        end = raw.index(b"\x00", at + 64)
        name = raw[at + 64: end + 1]
        at = end + 1 + 8
        out += [head, name, struct.pack("<Q", per_image), obs]
    f.write_bytes(b"".join(out))


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--segments", type=int, default=4)
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--points", type=int, default=50000)
    ap.add_argument("--obs", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    segs = make_segments(args.segments, args.frames, args.points, 0)
    poses = args.segments * args.frames
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "tum").mkdir()
        tum = [write_trajectory(d / "tum" / f"{s.name}.tum", s, "tum") for s in segs]
        for s in segs:
            write_points(d / "tum" / f"{s.name}.xyz", s.points)
        ours = median_time(lambda: open_recording(tum), args.reps)
        base = median_time(lambda: [(np.loadtxt(p), np.loadtxt(p.with_suffix(".xyz")))
                                    for p in tum], args.reps)
        print(f"TUM + .xyz, {args.segments} x {args.frames} poses, {args.points} points each")
        print(f"  open_recording      {ours:7.3f} s  ({poses / ours / 1e3:7.1f}k poses/s)")
        print(f"  numpy.loadtxt       {base:7.3f} s  ratio {ours / base:5.2f}x")

        names = [f"{k:06d}.png" for k in range(args.frames)]
        for s in segs:
            m = write_colmap_model(d / "colmap" / s.name, s, names, binary=True)
            add_observations(m, args.obs)
        ours = median_time(lambda: open_recording(d / "colmap", _fps()), args.reps)
        print(f"COLMAP binary, {args.segments} models x {args.frames} images "
              f"({args.obs} 2D points each), {args.points} 3D points each")
        print(f"  open_recording      {ours:7.3f} s  ({poses / ours / 1e3:7.1f}k images/s)")
        try:
            import pycolmap
        except ImportError:
            print("  pycolmap            not installed (pip install pycolmap)")
        else:
            base = median_time(lambda: [pycolmap.Reconstruction(str(d / "colmap" / s.name))
                                        for s in segs], args.reps)
            print(f"  pycolmap (C++)      {base:7.3f} s  ratio {ours / base:5.2f}x")

        from tests.readers.tfbag import write_tf_tree_bag

        small = [SegmentTrack(s.name, "", None, s.frame_id, s.stamps_ns, s.quat_xyzw,
                              s.position) for s in segs]
        tree = write_tf_tree_bag(d / "tree", small, seed=1)
        flat = write_recording(d / "flat", small, layout="ros2bag-sqlite3",
                               pose_type="TFMessage", points_type="none",
                               tf_group_by_stamp=False)
        ours = median_time(lambda: open_recording(tree), args.reps)
        decode = median_time(lambda: open_recording(tree, _camera("absent")), args.reps)
        base = median_time(lambda: open_recording(flat), args.reps)
        print(f"TF tree (4 levels, 2 dynamic), {args.segments} x {args.frames} camera stamps, "
              "ROS 2 bag, one transform per message")
        print(f"  composed chains     {ours:7.3f} s")
        print(f"  same bag, no chain  {decode:7.3f} s  ratio {ours / decode:5.2f}x (decoding "
              "only: no camera frame)")
        print(f"  direct edges        {base:7.3f} s  ratio {ours / base:5.2f}x (half the "
              "messages: one dynamic edge per segment)")


def _camera(frame: str) -> object:
    from readers import ReadOptions

    return ReadOptions(camera_frame=frame)


def _fps() -> object:
    from readers import ReadOptions

    return ReadOptions(fps=30.0)


if __name__ == "__main__":
    main()
