"""Analyse a fleet of recordings with bgrerun's batch API, then query the index.

    python examples/batch_analyze.py                       # demo recordings in a temp dir
    python examples/batch_analyze.py INPUT... --out DIR    # your files, folders or globs

What ``bgrerun batch INPUT... --out DIR`` does, from Python: every recording is analysed on
a process pool (``engine="ray"`` for Ray), ``DIR/index.parquet`` gets one row per recording
and ``DIR/summary.md`` the overview. Run it twice: the second run skips everything the index
already answers. A broken recording becomes a row with an error, not a stopped batch.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from bgrerun.batch.run import BatchResult, run_batch
from bgrerun.synth.generators import make_scene
from readers.writers import write_recording


def demo_recordings(directory: Path) -> list[Path]:
    """Three short simulated scenes (an MCAP, a ROS 1 bag, a ROS 2 bag directory) and a
    truncated MCAP, in two sub-folders."""
    written: list[Path] = []
    for sub, recipe, layout, name in [("day1", "street", "mcap-ros2", "street.mcap"),
                                      ("day1", "tripod", "ros1bag", "tripod.bag"),
                                      ("day2", "stairs", "ros2bag-sqlite3", "stairs")]:
        scene = make_scene(recipe, rng=np.random.default_rng(len(written)),
                           noise="realistic", frames=100)
        (directory / sub).mkdir(parents=True, exist_ok=True)
        written.append(write_recording(directory / sub / name, scene.recording.segments,
                                       layout=layout))
    broken = directory / "day2" / "broken.mcap"
    broken.write_bytes(written[0].read_bytes()[:4000])
    return [*written, broken]


def show_index(result: BatchResult) -> None:
    """A few columns of the index, read back with pyarrow (pandas and DuckDB read it too)."""
    table = pq.read_table(result.index, columns=[
        "path", "container", "segments", "background", "confidence", "error"])
    print(f"{result.index}:")
    for row in table.to_pylist():
        verdict = (f"error: {row['error'][:60]}..." if row["error"] else
                   f"background {row['background'] or 'undecided'} "
                   f"(confidence {row['confidence']:.2f}), segments {row['segments']}")
        print(f"  {Path(row['path']).name:<14} {row['container']:<8} {verdict}")


def analyse(inputs: list[str], out: Path) -> None:
    result = run_batch(inputs, out=out, jobs=2, progress=sys.stderr)
    print(result.summary_text)
    show_index(result)
    again = run_batch(inputs, out=out, jobs=2)
    print(f"\nsecond run: {again.analysed} analysed, {again.skipped} skipped "
          f"({again.seconds:.2f} s)")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="*", help="recordings, folders or globs")
    parser.add_argument("--out", type=Path, help="batch directory (default: a temp dir)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        inputs = args.inputs
        if not inputs:
            inputs = [str(Path(tmp) / "recordings")]
            demo_recordings(Path(inputs[0]))
            print(f"wrote demo recordings into {inputs[0]}")
        analyse(inputs, args.out or Path(tmp) / "batch")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
