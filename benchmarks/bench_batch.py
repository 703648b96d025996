"""Batch benchmark: ``bgrerun batch`` over 40 generated recordings with ``--jobs 1``,
``--jobs 2`` and ``--engine ray`` (``--jobs 2``), in one run, a fresh output directory each.

Writes (seeded) 40 recordings (``--frames``, 5,000 to 10,000 by default; the eight recipes
in turn; MCAP ROS 2,
MCAP ROS 1, ROS 1 bag, ROS 2 bag sqlite3 and MCAP storage in turn), then runs each
configuration as a user does, ``python -m bgrerun.cli.main batch DIR --out OUT --quiet ...`` in
a new process, so the wall times include start-up (imports, the pool's fork server, Ray's
local instance). Prints wall time, recordings per second, the speed-up over ``--jobs 1``,
Ray's overhead per recording ((ray wall - jobs-2 wall) / 40), the load of the machine
(other processes may be running: each run waits for idle CPUs first, ``--wait-idle``) and
whether the three indexes agree (minus runtimes). The sum of the per-recording runtimes
(from the index) shows contention: it grows when the workers do not get a core each.

Usage::

    PYTHONPATH=. python benchmarks/bench_batch.py [--recordings 40] [--repeat 1] [--no-ray]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bgrerun.batch.index import read_index
from bgrerun.core.numerics import one_native_thread
from bgrerun.synth.generators import RECIPES, make_scene
from readers.writers import write_recording

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = ("mcap-ros2", "mcap-ros1", "ros1bag", "ros2bag-sqlite3", "ros2bag-mcap")
SUFFIX = {"mcap-ros2": ".mcap", "mcap-ros1": ".mcap", "ros1bag": ".bag"}


def write_fleet(directory: Path, n: int, seed: int,
                frames_range: tuple[int, int] = (150, 300)) -> list[Path]:
    """``n`` seeded recordings of ``frames_range`` frames, mixed recipes and layouts."""
    rng = np.random.default_rng(seed)
    recipes = list(RECIPES)
    out = []
    for i in range(n):
        recipe, layout = recipes[i % len(recipes)], LAYOUTS[i % len(LAYOUTS)]
        frames = int(rng.integers(frames_range[0], frames_range[1] + 1))
        scene = make_scene(recipe, rng=np.random.default_rng(seed * 1000 + i),
                           noise="realistic", frames=frames)
        target = directory / f"part{i % 4}" / f"{i:02d}_{recipe}{SUFFIX.get(layout, '')}"
        target.parent.mkdir(parents=True, exist_ok=True)
        out.append(write_recording(target, scene.recording.segments, layout=layout))
    return out


def run_cli(inputs: Path, out: Path, *args: str) -> tuple[float, float]:
    """Wall seconds of one ``bgrerun batch``, and the sum of its per-recording runtimes
    (the workers' seconds, from the index)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "bgrerun.cli.main", "batch", str(inputs), "--out", str(out),
         "--quiet", *args],
        env=env, cwd=ROOT, capture_output=True, text=True, check=False,
    )
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        msg = f"bgrerun batch {' '.join(args)} failed ({done.returncode}): {done.stderr}"
        raise SystemExit(msg)
    work = sum(r.runtime_s for r in read_index(out / "index.parquet").values())
    return wall, work


def cpu_idle(seconds: float = 2.0) -> float | None:
    """Idle fraction of all CPUs over ``seconds`` (Linux ``/proc/stat``), else ``None``."""
    def sample() -> tuple[int, int]:
        with open("/proc/stat") as fh:
            values = [int(v) for v in fh.readline().split()[1:]]
        return values[3] + values[4], sum(values)

    try:
        idle0, total0 = sample()
        time.sleep(seconds)
        idle1, total1 = sample()
    except OSError:
        return None
    return (idle1 - idle0) / max(1, total1 - total0)


def wait_idle(limit: float) -> str:
    """Wait (at most ``limit`` s) until the CPUs are at least 90 % idle; say how idle."""
    deadline = time.monotonic() + limit
    idle = cpu_idle()
    while idle is not None and idle < 0.9 and time.monotonic() < deadline:
        idle = cpu_idle()
    return "n/a" if idle is None else f"{idle:.0%} idle before"


def loadavg() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=1,
                        help="runs per configuration; the median is reported")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--frames", default="5000,10000", metavar="LO,HI",
                        help="frames per recording, drawn uniformly (default: 5000,10000, "
                        "4 to 8 minutes at 20 Hz, as a data-collection day records; with "
                        "short recordings the batch's fixed start-up of about 2 s dominates)")
    parser.add_argument("--no-ray", action="store_true", help="skip --engine ray")
    parser.add_argument("--wait-idle", type=float, default=120.0, metavar="S",
                        help="before each run, wait up to S seconds for idle CPUs (other "
                        "processes may share the machine; 0: do not wait)")
    args = parser.parse_args()
    try:
        import ray  # noqa: F401
        have_ray = not args.no_ray
    except ImportError:
        have_ray = False
        print("ray is not installed: --engine ray skipped (pip install 'bgrerun[ray]')")

    configs: list[tuple[str, list[str]]] = [("--jobs 1", ["--jobs", "1"]),
                                            ("--jobs 2", ["--jobs", "2"])]
    if have_ray:
        configs.append(("--engine ray --jobs 2", ["--engine", "ray", "--jobs", "2"]))

    with tempfile.TemporaryDirectory(prefix="bench_batch.") as tmp:
        base = Path(tmp)
        t0 = time.perf_counter()
        lo, hi = (int(x) for x in args.frames.split(","))
        paths = write_fleet(base / "in", args.recordings, args.seed, (lo, hi))
        n = len(paths)
        print(f"wrote {n} recordings in {time.perf_counter() - t0:.1f} s "
              f"({sum(_size(p) for p in paths) / 1e6:.1f} MB)")
        print(f"CPUs: {os.cpu_count()}; load average before: {loadavg()}")
        single = run_cli(paths[0], base / "out-startup", "--jobs", "1")[0]
        print(f"start-up: a batch of one recording takes {single:.2f} s")
        walls: dict[str, list[float]] = {name: [] for name, _ in configs}
        ceilings: list[float] = []
        for rep in range(args.repeat):
            for name, extra in configs:
                out = base / f"out-{rep}-{len(walls[name])}-{name.replace(' ', '')}"
                idle = wait_idle(args.wait_idle) if args.wait_idle > 0 else "no wait"
                wall, work = run_cli(base / "in", out, *extra)
                walls[name].append(wall)
                print(f"  {name:<22} run {rep + 1}: {wall:6.2f} s wall, {work:6.2f} s in "
                      f"recordings ({idle}; load {loadavg()})")
            ceilings.append(ceiling(paths, args.wait_idle))
            print(f"  the machine's ceiling, run {rep + 1}: two processes analyse "
                  f"{ceilings[-1]:.2f}x as fast as one (pools of bgrerun.analyze, no batch; "
                  "2 x the ratio of summed per-recording times)")
        print(f"load average after: {loadavg()}")

        median = {name: statistics.median(w) for name, w in walls.items()}
        best = {name: min(w) for name, w in walls.items()}
        one = median["--jobs 1"]
        print(f"\n{'configuration':<22} {'median s':>9} {'rec/s':>7} {'speed-up':>9}"
              f" {'best s':>8} {'speed-up':>9}")
        for name, wall in median.items():
            print(f"{name:<22} {wall:9.2f} {n / wall:7.2f} {one / wall:8.2f}x"
                  f" {best[name]:8.2f} {best['--jobs 1'] / best[name]:8.2f}x")
        ratios = [a / b for a, b in zip(walls["--jobs 1"], walls["--jobs 2"], strict=True)]
        print(f"\n--jobs 2 speed-up over --jobs 1: {one / median['--jobs 2']:.2f}x median, "
              f"{best['--jobs 1'] / best['--jobs 2']:.2f}x best of {args.repeat} "
              "(target >= 1.7x on 2 cores)")
        print(f"per run: {', '.join(f'{r:.2f}x' for r in ratios)}; the machine's ceiling "
              f"in the same runs: {', '.join(f'{c:.2f}x' for c in ceilings)} (median "
              f"{statistics.median(ceilings):.2f}x); the batch reaches "
              f"{statistics.median(r / c for r, c in zip(ratios, ceilings, strict=True)):.0%} "
              "of it (median)")
        if have_ray:
            ray_wall = median["--engine ray --jobs 2"]
            print(f"Ray overhead: {(ray_wall - median['--jobs 2']) / n * 1000:.0f} ms per "
                  f"recording ((ray wall - jobs-2 wall) / {n}; includes starting the local "
                  "Ray instance)")

        warm = warm_runs(base, paths, ray=have_ray, wait=args.wait_idle)
        print("\nwarm, in one process (start-up paid: the pool's fork server, Ray's instance "
              "and workers up):")
        for name, wall in warm.items():
            print(f"  {name:<22} {wall:6.2f} s  {n / wall:6.2f} rec/s  "
                  f"{warm['--jobs 1'] / wall:5.2f}x")
        if have_ray:
            print(f"  Ray's per-task overhead: "
                  f"{(warm['ray --jobs 2'] - warm['--jobs 2']) / n * 1000:.0f} ms per recording")


        indexes = []
        for name in median:
            out = next(base.glob(f"out-0-0-{name.replace(' ', '')}"))
            rows = read_index(out / "index.parquet")
            indexes.append({p: dataclasses.replace(r, runtime_s=0.0) for p, r in rows.items()})
        same = all(ix == indexes[0] for ix in indexes)
        failed = sum(1 for r in indexes[0].values() if r.error is not None)
        print(f"indexes identical across configurations (minus runtime): {same}; "
              f"{len(indexes[0])} rows, {failed} failed")
        shutil.rmtree(base, ignore_errors=True)


def _analyse_one(path: Path) -> float:
    """Seconds of ``bgrerun.analyze`` on one recording, as a batch worker runs it (one
    process, one BLAS thread)."""
    from bgrerun import analyze
    from bgrerun.core.scorer import ScoreOptions

    t0 = time.perf_counter()
    analyze(path, score=ScoreOptions(jobs=1))
    return time.perf_counter() - t0


def ceiling(paths: list[Path], wait: float) -> float:
    """How much faster two processes analyse than one, with no batch machinery at all:
    every recording analysed by a pool of one process, then by a pool of two (each taking
    the next recording), ``2 x`` the ratio of the summed per-recording times. It measures
    how much two analyses slow each other down on this machine (shared caches, memory
    bandwidth, the host's other tenants), not the order or the tail of the work."""
    import multiprocessing

    ctx = multiprocessing.get_context("forkserver")
    sums: dict[int, float] = {}
    for n in (1, 2):
        with ctx.Pool(n, initializer=one_native_thread) as pool:
            pool.map(_analyse_one, paths[:n])  # imports paid
            if wait > 0:
                wait_idle(wait)
            sums[n] = sum(pool.map(_analyse_one, paths, chunksize=1))
    return 2 * sums[1] / sums[2]


def warm_runs(base: Path, paths: list[Path], *, ray: bool, wait: float) -> dict[str, float]:
    """Wall seconds of ``run_batch`` over the fleet once start-up is paid (a batch of two
    recordings first, each): ``--jobs 1``, ``--jobs 2`` and, with ``ray``, Ray."""
    import logging

    from bgrerun.batch.run import run_batch

    configs = [("--jobs 1", "local", 1), ("--jobs 2", "local", 2)]
    if ray:
        import ray as ray_module

        ray_module.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                        logging_level=logging.ERROR)
        configs.append(("ray --jobs 2", "ray", 2))
    walls: dict[str, float] = {}
    try:
        for name, engine, jobs in configs:
            tag = name.replace(" ", "")
            run_batch(paths[:2], out=base / f"warm{tag}", jobs=jobs, engine=engine)
            if wait > 0:
                wait_idle(wait)
            t0 = time.perf_counter()
            run_batch([base / "in"], out=base / f"hot{tag}", jobs=jobs, engine=engine)
            walls[name] = time.perf_counter() - t0
    finally:
        if ray:
            ray_module.shutdown()
    return walls


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


if __name__ == "__main__":
    main()
