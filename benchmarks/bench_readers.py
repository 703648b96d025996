"""Readers benchmark: ``open_recording`` against rosbags ``AnyReader`` + ``deserialize``.

Writes (seeded) a ROS 2 MCAP (zstd chunks) and a ROS 2 bag (sqlite3) with 8 segments x
25,000 ``geometry_msgs/PoseStamped`` (200,000 messages, default layout
``/sfm/<seg>/camera_pose``), then times, alternating, several repetitions of

- ``readers.open_recording(path)``: file -> validated :class:`Recording`;
- rosbags: ``AnyReader([path])`` over the same topics, ``deserialize`` every message and
  collect stamps, positions and quaternions into numpy arrays per topic.

Prints messages/s for each (wall and CPU time, medians) and the ratio. Then, for the ROS 1
bag, ROS 2 MCAP and ROS 2 bag of the same segments:

- the decode's peak memory (``tracemalloc``, which sees numpy's buffers) over the decoded
  arrays (stamps, quaternions, positions: what the :class:`Recording` holds), target <= 3x;
- with ``--grow K`` (default 4), the same recordings with K times the frames (25,000 ->
  100,000 per segment), ``open_recording`` timed alternating with the small ones: the time
  ratio, target <= 4.4x for 4x frames.

Usage::

    PYTHONPATH=. python benchmarks/bench_readers.py [--segments 8] [--frames 25000] [--reps 5]
        [--grow 4] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np

from readers import open_recording
from readers.records import SegmentTrack
from readers.writers import write_recording


def make_segments(n_segments: int, frames: int, seed: int) -> list[SegmentTrack]:
    """Random segments sharing one clock (30 Hz, ns jitter)."""
    rng = np.random.default_rng(seed)
    out = []
    base = 1_700_000_000_000_000_000
    for k in range(n_segments):
        q = rng.normal(size=(frames, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        stamps = base + np.arange(frames, dtype=np.int64) * 33_333_333 + k
        out.append(
            SegmentTrack(
                name=f"seg_{k:02d}",
                pose_topic="",
                points_topic=None,
                frame_id=f"seg_{k:02d}",
                stamps_ns=stamps,
                quat_xyzw=q,
                position=rng.normal(size=(frames, 3)),
            )
        )
    return out


def read_ours(path: Path) -> int:
    """Messages read through ``open_recording``."""
    rec = open_recording(path)
    return sum(s.frames for s in rec.segments)


def read_rosbags(path: Path) -> int:
    """Messages read through rosbags ``AnyReader`` + ``deserialize``, collected as arrays."""
    from rosbags.highlevel import AnyReader

    cols: dict[str, list[tuple[int, float, float, float, float, float, float, float]]] = {}
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic.endswith("/camera_pose")]
        for conn, _t, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            p, q = m.pose.position, m.pose.orientation
            cols.setdefault(conn.topic, []).append(
                (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                 p.x, p.y, p.z, q.x, q.y, q.z, q.w)
            )
    total = 0
    for rows in cols.values():
        stamps = np.array([r[0] for r in rows], dtype=np.int64)
        vals = np.array([r[1:] for r in rows], dtype=np.float64)
        assert stamps.shape[0] == vals.shape[0]
        total += int(stamps.shape[0])
    return total


def main() -> None:
    """Run the benchmark."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=8)
    ap.add_argument("--frames", type=int, default=25_000)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grow", type=int, default=4, metavar="K",
                    help="also time K x the frames (0: skip)")
    args = ap.parse_args()
    segs = make_segments(args.segments, args.frames, args.seed)
    n = args.segments * args.frames
    with tempfile.TemporaryDirectory(prefix="bench-readers-") as tmp:
        files = {
            "ROS 2 MCAP (zstd)": write_recording(Path(tmp) / "bench.mcap", segs,
                                                 layout="mcap-ros2", points_type="none"),
            "ROS 2 bag (sqlite3)": write_recording(Path(tmp) / "bench_bag", segs,
                                                   layout="ros2bag-sqlite3",
                                                   points_type="none"),
        }
        print(f"{n} PoseStamped messages ({args.segments} segments x {args.frames}), "
              f"{args.reps} alternating repetitions, median")
        for label, path in files.items():
            ours: list[tuple[float, float]] = []
            theirs: list[tuple[float, float]] = []
            for _ in range(args.reps):
                ours.append(_timed(read_ours, path, n))
                theirs.append(_timed(read_rosbags, path, n))
            a = statistics.median(t[0] for t in ours)
            b = statistics.median(t[0] for t in theirs)
            ca = statistics.median(t[1] for t in ours)
            cb = statistics.median(t[1] for t in theirs)
            print(f"{label}")
            print(f"  open_recording                 {n / a:>10,.0f} msg/s wall ({a:.3f} s), "
                  f"{n / ca:>10,.0f} msg/s CPU ({ca:.3f} s)")
            print(f"  rosbags AnyReader+deserialize  {n / b:>10,.0f} msg/s wall ({b:.3f} s), "
                  f"{n / cb:>10,.0f} msg/s CPU ({cb:.3f} s)")
            print(f"  ratio {b / a:.1f}x wall, {cb / ca:.1f}x CPU")
        memory_and_growth(Path(tmp), segs, args)


LAYOUTS = {"ROS 1 bag": ("bench.bag", "ros1bag"), "ROS 2 MCAP (zstd)": ("bench.mcap", "mcap-ros2"),
           "ROS 2 bag (sqlite3)": ("bench_bag", "ros2bag-sqlite3")}


def write_all(folder: Path, segs: list[SegmentTrack], tag: str) -> dict[str, Path]:
    """The segments in every layout of :data:`LAYOUTS`."""
    folder.mkdir(exist_ok=True)
    return {label: write_recording(folder / f"{tag}-{name}", segs, layout=layout,
                                   points_type="none", overwrite=True)
            for label, (name, layout) in LAYOUTS.items()}


def decode_peak(path: Path) -> tuple[float, float]:
    """Peak bytes traced while ``open_recording`` reads ``path`` and the bytes of the decoded
    arrays it returns (both MB)."""
    tracemalloc.start()
    try:
        rec = open_recording(path)
        _cur, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    arrays = sum(s.stamps_ns.nbytes + s.quat_xyzw.nbytes + s.position.nbytes + s.points.nbytes
                 for s in rec.segments)
    return peak / 1e6, arrays / 1e6


def memory_and_growth(folder: Path, segs: list[SegmentTrack], args: argparse.Namespace) -> None:
    """Peak memory over the decoded arrays, and the time growth with frames."""
    small = write_all(folder / "small", segs, "small")
    print("decode peak memory (tracemalloc) over the decoded arrays (target <= 3x):")
    for label, path in small.items():
        peak, arrays = decode_peak(path)
        print(f"  {label:22s} peak {peak:7.1f} MB, arrays {arrays:6.1f} MB = {peak / arrays:.2f}x")
    if args.grow <= 1:
        return
    big = write_all(folder / "big", make_segments(args.segments, args.frames * args.grow,
                                                  args.seed), "big")
    n = args.segments * args.frames
    print(f"growth {args.frames:,} -> {args.frames * args.grow:,} frames per segment "
          f"(target <= 4.4x for 4x), medians of {args.reps} alternating runs:")
    for label in LAYOUTS:
        a: list[float] = []
        b: list[float] = []
        for _ in range(args.reps):
            a.append(_timed(read_ours, small[label], n)[0])
            b.append(_timed(read_ours, big[label], n * args.grow)[0])
        ta, tb = statistics.median(a), statistics.median(b)
        peak, arrays = decode_peak(big[label])
        print(f"  {label:22s} {ta:.3f} s -> {tb:.3f} s = {tb / ta:.2f}x; peak at "
              f"{args.grow}x frames {peak / arrays:.2f}x the arrays")


def _timed(read: Callable[[Path], int], path: Path, n: int) -> tuple[float, float]:
    """Wall and CPU seconds of one read (CPU time is less disturbed by other processes)."""
    w0, c0 = time.perf_counter(), time.process_time()
    got = read(path)
    w1, c1 = time.perf_counter(), time.process_time()
    assert got == n, got
    return w1 - w0, c1 - c0


if __name__ == "__main__":
    main()
