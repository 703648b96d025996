"""End to end: bgrerun against the viewer's own importer and a plain rosbags pass.

    python benchmarks/bench_end_to_end.py [--frames 25000] [--repeat 3] [--grow 100000] [--seed 0]
                                          [--baseline-src DIR]
    python benchmarks/bench_end_to_end.py --long [--repeat 3] [--minutes 20] [--segments 100]

Generates (seeded) a recording of 8 segments x ``--frames`` frames (8 x 25,000 = 200k
PoseStamped, each segment's PointCloud2 of 2,000 points), written as a ROS 2 MCAP and as a
ROS 1 bag, then in one run, alternating, ``--repeat`` times each (medians printed):

- ``bgrerun analyze FILE --json OUT`` and ``bgrerun analyze FILE --rrd OUT.rrd``;
- ``rerun mcap convert FILE -o X.rrd`` (Rust, the viewer's own importer) on the MCAP;
- rosbags ``AnyReader`` + ``deserialize`` over the pose topics, collecting the poses into
  arrays (what most Python tools do) on both files;
- the peak memory (``/usr/bin/time -v``, maximum resident set size) of each, and of a Python
  that only imports what ``bgrerun analyze`` imports (the interpreter's own floor);
- the viewer plugin ``rerun-importer-bgrerun`` on the ROS 1 bag, its stdout a pipe as the
  viewer gives it: the time to its first byte on stdout, to its first MB (the trajectories
  flowing) and to the end of the stream (targets: first byte < 1 s, complete <= 4.0x
  ``rerun mcap convert`` of the MCAP).

Every command is a fresh process. One line per figure, then the ratios. With
``--baseline-src DIR`` (another checkout) also ``analyze --rrd`` and the importer of both
checkouts, alternating, with the speedups and both profile splits (figures that a busy
machine moves less than the absolute times). With ``--grow N``
also ``analyze --json`` on an N-frame recording, for the growth with frames.

``--long``: instead, a long drive (:func:`bgrerun.synth.long.long_scene`, vehicle camera):
``--minutes`` (20) at 20 Hz with ``--segments`` (100) segments, most of them objects
tracked for 3-120 s, as a ROS 2 MCAP; ``analyze --json``, ``analyze --rrd`` and
``rerun mcap convert`` on it, alternating, with the ratios (targets: ``--json`` under
10 s, ``--rrd`` under 30 s), and how many segment pairs were scored (they overlap in time)
out of all pairs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SEGMENTS = 8
POINTS = 2000

ROSBAGS_PASS = r"""
import sys, numpy as np
from pathlib import Path
from rosbags.highlevel import AnyReader
out = {}
with AnyReader([Path(sys.argv[1])]) as r:
    conns = [c for c in r.connections if c.msgtype == "geometry_msgs/msg/PoseStamped"]
    for conn, ts, raw in r.messages(connections=conns):
        m = r.deserialize(raw, conn.msgtype)
        p, q = m.pose.position, m.pose.orientation
        out.setdefault(conn.topic, []).append(
            (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
             p.x, p.y, p.z, q.x, q.y, q.z, q.w))
arrays = {k: np.asarray(v) for k, v in out.items()}
print(sum(len(a) for a in arrays.values()))
"""

PROFILE_SPLIT = r"""
import sys, time, tempfile
t0 = time.perf_counter()
from bgrerun.options import AnalysisOptions
from bgrerun.api import analyze_recording
from bgrerun.report import write_rrd
from readers.api import open_recording
opts = AnalysisOptions()
t1 = time.perf_counter()
rec = open_recording(sys.argv[1], opts.read_options())
t2 = time.perf_counter()
analyze_recording(rec, score=opts.score_options(evidence=False))
t3 = time.perf_counter()
a = analyze_recording(rec, score=opts.score_options(evidence=True))
t4 = time.perf_counter()
with tempfile.TemporaryDirectory() as d:
    write_rrd(a, d + "/r.rrd")
t5 = time.perf_counter()
print(f"imports {t1 - t0:.2f} s, read {t2 - t1:.2f} s, score {t3 - t2:.2f} s, "
      f"evidence +{max(t4 - t3 - (t3 - t2), 0.0):.2f} s, report {t5 - t4:.2f} s")
"""


def profile_split(path: Path, repeat: int, env: dict[str, str] | None = None,
                  cwd: Path | None = None) -> str:
    """``analyze --rrd``'s time by stage, in one fresh process (median of ``repeat``):
    imports, read, score (without evidence), evidence (scoring with it, minus without),
    report (``write_rrd``)."""
    runs = []
    for _ in range(repeat):
        proc = subprocess.run([sys.executable, "-c", PROFILE_SPLIT, str(path)], cwd=cwd,
                              capture_output=True, text=True, check=True, env=env)
        runs.append(proc.stdout.strip().splitlines()[-1])
    figures = [[float(x) for x in re.findall(r"[+]?(\d+\.\d+) s", line)] for line in runs]
    med = [statistics.median(col) for col in zip(*figures, strict=True)]
    names = ("imports", "read", "score", "evidence +", "report")
    return ", ".join(f"{n} {v:.2f} s" if not n.endswith("+") else f"{n}{v:.2f} s"
                     for n, v in zip(names, med, strict=True))


IMPORTS_ONLY = (
    "import bgrerun.cli.commands.analyze, bgrerun.core.scorer, readers, readers.api, numpy")


def make_recording(folder: Path, frames: int, seed: int = 0) -> tuple[Path, Path, float]:
    """Write the seeded scene as ROS 2 MCAP and ROS 1 bag; returns both paths and the size
    of the decoded arrays (MB)."""
    from bgrerun.synth.generators import Recipe, make_scene
    from bgrerun.synth.writers import write_recording

    kinds = ("car", "person", "stairs", "ball", "drone", "car", "person")
    recipe = Recipe("bench", "hand-held", kinds[: SEGMENTS - 1], "end-to-end benchmark scene")
    scene = make_scene(
        recipe,
        rng=np.random.default_rng(seed),
        noise="realistic",
        frames=frames,
        rate_hz=20.0,
        partial=False,
    )
    rng = np.random.default_rng(seed + 1)
    segments = []
    for s in scene.recording.segments:
        pick = rng.choice(s.points.shape[0], size=POINTS, replace=s.points.shape[0] < POINTS)
        segments.append(dataclasses.replace(s, points=s.points[pick]))
    mcap = write_recording(
        folder / f"e2e-{frames}.mcap", segments, layout="mcap-ros2", overwrite=True
    )
    bag = write_recording(folder / f"e2e-{frames}.bag", segments, layout="ros1bag", overwrite=True)
    decoded = (
        sum(
            s.stamps_ns.nbytes + s.quat_xyzw.nbytes + s.position.nbytes + s.points.nbytes
            for s in segments
        )
        / 1e6
    )
    return mcap, bag, decoded


def measure(cmd: list[str], env: dict[str, str] | None = None,
            cwd: Path | None = None) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of one fresh process."""
    timer = shutil.which("time") or "/usr/bin/time"
    t0 = time.perf_counter()
    proc = subprocess.run([timer, "-v", *cmd], capture_output=True, text=True, check=False,
                          cwd=cwd,
                          env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        msg = f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}"
        raise RuntimeError(msg)
    match = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
    rss = int(match.group(1)) / 1024 if match else float("nan")
    return wall, rss


def measure_stream(cmd: list[str], env: dict[str, str] | None = None,
                   cwd: Path | None = None) -> tuple[float, float, float, float]:
    """Seconds to the first byte on stdout, to the first MB, to the end of the stream (the
    process gone), and the peak RSS (MB) of one fresh process whose stdout is a pipe."""
    timer = shutil.which("time") or "/usr/bin/time"
    t0 = time.perf_counter()
    proc = subprocess.Popen([timer, "-v", *cmd], stdout=subprocess.PIPE, cwd=cwd,
                            stderr=subprocess.PIPE, env=env)
    assert proc.stdout is not None
    assert proc.stderr is not None
    first: float | None = None
    first_mb: float | None = None
    got = 0
    while chunk := proc.stdout.read1(1 << 16):
        now = time.perf_counter() - t0
        if first is None:
            first = now
        got += len(chunk)
        if got >= 1 << 20 and first_mb is None:
            first_mb = now
    err = proc.stderr.read().decode(errors="replace")
    code = proc.wait()
    done = time.perf_counter() - t0
    if code != 0:
        msg = f"{' '.join(cmd)} failed ({code}): {err[-2000:]}"
        raise RuntimeError(msg)
    match = re.search(r"Maximum resident set size \(kbytes\): (\d+)", err)
    rss = int(match.group(1)) / 1024 if match else float("nan")
    nan = float("nan")
    return (nan if first is None else first), (nan if first_mb is None else first_mb), done, rss


def run_long(minutes: float, segments: int, repeat: int) -> int:
    """The long-recording benchmark."""
    import json

    from bgrerun.synth.long import long_scene
    from bgrerun.synth.writers import write_recording

    py = sys.executable
    rerun = str(Path(py).with_name("rerun"))
    bgrerun = [py, "-m", "bgrerun.cli.main"]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        ls = long_scene(0, duration_s=60.0 * minutes, rate_hz=20.0, objects=segments - 1,
                        camera="vehicle", split=False)
        mcap = write_recording(folder / "long.mcap", ls.recording.segments, layout="mcap-ros2",
                               overwrite=True)
        poses = sum(s.frames for s in ls.recording.segments)
        print(f"recording: {ls.truth.description}; {len(ls.recording.segments)} segments, "
              f"{poses:,} PoseStamped, MCAP {mcap.stat().st_size / 1e6:.1f} MB "
              f"(made in {time.perf_counter() - t0:.0f} s)")
        jobs = {
            "analyze --json": [*bgrerun, "analyze", str(mcap), "--json",
                               str(folder / "a.json"), "--quiet"],
            "analyze --rrd": [*bgrerun, "analyze", str(mcap), "--rrd", str(folder / "a.rrd"),
                              "--quiet"],
            "rerun mcap convert": [rerun, "mcap", "convert", str(mcap), "-o",
                                   str(folder / "x.rrd")],
        }
        walls: dict[str, list[float]] = {k: [] for k in jobs}
        rss: dict[str, float] = {}
        for _ in range(repeat):
            for name, cmd in jobs.items():
                w, m = measure(cmd)
                walls[name].append(w)
                rss[name] = max(rss.get(name, 0.0), m)
        med = {k: statistics.median(v) for k, v in walls.items()}
        doc = json.loads((folder / "a.json").read_text())
        n = len(doc["segments"])
        pairs = sum(len(h["objects"]) for h in doc["hypotheses"].values())
        print(f"medians of {repeat} alternating runs (load average {os.getloadavg()[0]:.1f}):")
        for name in jobs:
            print(f"  {name:22s} {med[name]:7.2f} s   peak RSS {rss[name]:7.0f} MB")
        conv = med["rerun mcap convert"]
        print("ratios:")
        print(f"  analyze --json / rerun mcap convert: {med['analyze --json'] / conv:.2f}x   "
              f"({med['analyze --json']:.2f} s, target < 10 s)")
        print(f"  analyze --rrd  / rerun mcap convert: {med['analyze --rrd'] / conv:.2f}x   "
              f"({med['analyze --rrd']:.2f} s, target < 30 s)")
        print(f"  profile split of analyze --rrd (one process, median of {repeat}): "
              f"{profile_split(mcap, repeat)}")
        spans = [(s["segment"], round(s["confidence"], 3)) for s in doc["background_spans"]]
        print(f"  scored {pairs:,} of {n * (n - 1):,} ordered segment pairs (those tracked "
              f"together); background spans {spans}; truth {ls.truth.background}")
    return 0


def run_baseline(folder: Path, mcap: Path, bag: Path, baseline: Path, repeat: int) -> None:
    """``analyze --rrd`` on the MCAP, the importer on the bag and ``rerun mcap convert``,
    this checkout and ``baseline`` (another checkout, imported through ``PYTHONPATH`` with
    this environment's packages) alternating, ``repeat`` times each; medians, the speedups
    (baseline / this) and each checkout's profile split (a busy machine slows both alike).
    Each child runs in its own checkout: ``python -m`` and ``-c`` put the working directory
    before ``PYTHONPATH``, so a child started in this tree would import this tree's code."""
    py = sys.executable
    trees = {"this": ROOT, "baseline": baseline.resolve()}
    envs = {k: {**os.environ, "PYTHONPATH": str(v)} for k, v in trees.items()}
    rrd = [py, "-m", "bgrerun.cli.main", "analyze", str(mcap), "--rrd", str(folder / "c.rrd"),
           "--quiet"]
    importer = [py, "-m", "bgrerun.cli.importer", str(bag)]
    convert = [str(Path(py).with_name("rerun")), "mcap", "convert", str(mcap), "-o",
               str(folder / "y.rrd")]
    walls: dict[str, list[float]] = {k: [] for k in trees}
    streams: dict[str, list[tuple[float, float, float, float]]] = {k: [] for k in trees}
    conv: list[float] = []
    for _ in range(repeat):
        conv.append(measure(convert)[0])
        for name, env in envs.items():
            walls[name].append(measure(rrd, env, cwd=trees[name])[0])
            streams[name].append(measure_stream(importer, env, cwd=trees[name]))
    load = os.getloadavg()[0]
    c = statistics.median(conv)
    print(f"against {baseline} ({repeat} alternating runs, load average {load:.1f}; "
          f"rerun mcap convert {c:.2f} s):")
    med: dict[str, tuple[float, float, float]] = {}
    for name, tree in trees.items():
        w = statistics.median(walls[name])
        first, done = (statistics.median(s[i] for s in streams[name]) for i in (0, 2))
        med[name] = (w, first, done)
        print(f"  {name:9s} analyze --rrd {w:6.2f} s ({w / c:.2f}x convert); importer first "
              f"byte {first:.2f} s, complete {done:.2f} s ({done / c:.2f}x convert); split: "
              f"{profile_split(mcap, 1, envs[name], cwd=tree)}")
    (w0, f0, d0), (w1, f1, d1) = med["baseline"], med["this"]
    print(f"  speedups (baseline / this): analyze --rrd {w0 / w1:.2f}x, importer first byte "
          f"{f0 / f1:.2f}x, importer complete {d0 / d1:.2f}x")


def main() -> int:
    """Run and print."""
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=25_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--grow",
        type=int,
        default=0,
        metavar="N",
        help="also time analyze --json on an N-frame recording",
    )
    ap.add_argument("--seed", type=int, default=0, help="the generated recording's seed")
    ap.add_argument("--long", action="store_true",
                    help="the long-recording benchmark instead (see above)")
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--segments", type=int, default=100)
    ap.add_argument("--baseline-src", type=Path, default=None, metavar="DIR",
                    help="also time analyze --rrd and the importer of another checkout "
                         "(e.g. git worktree add --detach /tmp/base main), alternating")
    args = ap.parse_args()
    if args.long:
        return run_long(args.minutes, args.segments, args.repeat)
    py = sys.executable
    rerun = str(Path(py).with_name("rerun"))
    bgrerun = [py, "-m", "bgrerun.cli.main"]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        mcap, bag, decoded = make_recording(folder, args.frames, args.seed)
        msgs = SEGMENTS * args.frames
        print(
            f"recording: {SEGMENTS} segments x {args.frames:,} frames = {msgs:,} PoseStamped "
            f"+ {SEGMENTS} PointCloud2 x {POINTS:,} points; "
            f"MCAP {mcap.stat().st_size / 1e6:.1f} MB, "
            f"bag {bag.stat().st_size / 1e6:.1f} MB; decoded arrays {decoded:.1f} MB "
            f"(written in {time.perf_counter() - t0:.0f} s)"
        )
        jobs = {
            "analyze --json (MCAP)": [
                *bgrerun,
                "analyze",
                str(mcap),
                "--json",
                str(folder / "a.json"),
                "--quiet",
            ],
            "analyze --rrd (MCAP)": [
                *bgrerun,
                "analyze",
                str(mcap),
                "--rrd",
                str(folder / "a.rrd"),
                "--quiet",
            ],
            "rerun mcap convert (MCAP)": [
                rerun,
                "mcap",
                "convert",
                str(mcap),
                "-o",
                str(folder / "x.rrd"),
            ],
            "rosbags AnyReader+deserialize (MCAP)": [py, "-c", ROSBAGS_PASS, str(mcap)],
            "analyze --json (bag)": [
                *bgrerun,
                "analyze",
                str(bag),
                "--json",
                str(folder / "b.json"),
                "--quiet",
            ],
            "analyze --rrd (bag)": [
                *bgrerun,
                "analyze",
                str(bag),
                "--rrd",
                str(folder / "b.rrd"),
                "--quiet",
            ],
            "rosbags AnyReader+deserialize (bag)": [py, "-c", ROSBAGS_PASS, str(bag)],
            "python + bgrerun imports only": [py, "-c", IMPORTS_ONLY],
        }
        importer = [py, "-m", "bgrerun.cli.importer", str(bag)]
        walls: dict[str, list[float]] = {k: [] for k in jobs}
        rss: dict[str, float] = {}
        streams: list[tuple[float, float, float, float]] = []
        for _ in range(args.repeat):
            for name, cmd in jobs.items():
                w, m = measure(cmd)
                walls[name].append(w)
                rss[name] = max(rss.get(name, 0.0), m)
            streams.append(measure_stream(importer))
        med = {k: statistics.median(v) for k, v in walls.items()}
        first, first_mb, done = (statistics.median(s[i] for s in streams) for i in range(3))
        rss["importer (bag)"] = max(s[3] for s in streams)
        load = os.getloadavg()[0]
        print(f"medians of {args.repeat} alternating runs (load average {load:.1f}):")
        for name in jobs:
            print(f"  {name:40s} {med[name]:7.2f} s   peak RSS {rss[name]:7.0f} MB")
        print(f"  {'rerun-importer-bgrerun (bag), piped':40s} first byte {first:.2f} s, "
              f"first MB {first_mb:.2f} s, complete {done:.2f} s   peak RSS "
              f"{rss['importer (bag)']:7.0f} MB")
        conv = med["rerun mcap convert (MCAP)"]
        base = rss["python + bgrerun imports only"]
        print("ratios:")
        for kind in ("MCAP", "bag"):
            rb = med[f"rosbags AnyReader+deserialize ({kind})"]
            print(
                f"  analyze --json / rerun mcap convert ({kind}): "
                f"{med[f'analyze --json ({kind})'] / conv:.2f}x   (target <= 1.0x)"
            )
            print(
                f"  analyze --rrd  / rerun mcap convert ({kind}): "
                f"{med[f'analyze --rrd ({kind})'] / conv:.2f}x   (target <= 4.0x)"
            )
            print(
                f"  analyze --json / rosbags pass ({kind}):       "
                f"{med[f'analyze --json ({kind})'] / rb:.2f}x   (target <= 0.5x)"
            )
            growth = rss[f"analyze --json ({kind})"] - base
            print(
                f"  analyze --json peak memory above the import floor ({kind}): "
                f"{growth:.0f} MB = {growth / decoded:.1f}x the decoded arrays (target <= 3x)"
            )
        floor = med["python + bgrerun imports only"]
        print(f"  importer (bag): first byte on stdout {first:.2f} s (target < 1 s; "
              f"{first / floor:.2f}x a bare python + bgrerun imports, which the load slows "
              f"alike), first MB {first_mb:.2f} s; complete / rerun mcap convert (MCAP): "
              f"{done / conv:.2f}x (target <= 4.0x); complete / analyze --rrd (bag): "
              f"{done / med['analyze --rrd (bag)']:.2f}x")
        print(f"  profile split of analyze --rrd (MCAP, one process, median of "
              f"{args.repeat}): {profile_split(mcap, args.repeat)}")
        if args.grow:
            mcap2, _, _ = make_recording(folder, args.grow, args.seed)
            cmd = [*bgrerun, "analyze", str(mcap2), "--json", str(folder / "g.json"), "--quiet"]
            w2 = statistics.median(measure(cmd)[0] for _ in range(args.repeat))
            print(
                f"  growth: analyze --json {args.frames:,} -> {args.grow:,} frames: "
                f"{med['analyze --json (MCAP)']:.2f} s -> {w2:.2f} s = "
                f"{w2 / med['analyze --json (MCAP)']:.2f}x "
                f"for {args.grow / args.frames:.0f}x frames "
                f"(target <= 4.4x); {SEGMENTS * (SEGMENTS - 1)} hypothesis x object pairs"
            )
        if args.baseline_src is not None:
            run_baseline(folder, mcap, bag, args.baseline_src, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
