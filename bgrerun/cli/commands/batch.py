"""``bgrerun batch INPUTS... --out DIR``: analyse a fleet of recordings, resumably, on a
process pool or on Ray; a Parquet index, per-recording outputs and a summary."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from bgrerun.cli.commands._common import (
    add_reader_arguments,
    add_scorer_arguments,
    analysis_options,
    error_line,
    guarded,
)
from bgrerun.options import AnalysisOptions

DESCRIPTION = """\
Analyse many recordings (as 'bgrerun analyze' does each) into the directory DIR:

  DIR/index.parquet                     one row per recording: path, content hash,
                                        segments, verdict, confidence, each criterion's
                                        pick, frames, runtime, error, options hash,
                                        bgrerun version, output paths
  DIR/summary.md                        verdicts, undecided and low-confidence (< 0.7)
                                        recordings, failures (also printed)
  DIR/recordings/NAME.analysis.json     the analysis (schema bgrerun.analysis/1)
  DIR/recordings/NAME.rrd               with --rrd: the Rerun report
  DIR/recordings/NAME.annotated.mcap    with --annotate: annotated copy (MCAP input)
  DIR/recordings/NAME.sidecar.mcap      with --annotate: sidecar MCAP (bag input)

INPUTS are files, directories (searched recursively for .mcap and .bag files and ROS 2
bag directories, i.e. directories holding metadata.yaml) and glob patterns (expanded here
too, '**' recursive). NAME is the recording's name plus a hash of its path.

Resumable: a recording already in the index with the same content hash, options and
bgrerun version, and its outputs present, is skipped (recordings that failed on their own
content too; other failures are retried). The index is rewritten atomically after every
recording and every output goes through a temporary file, so an interrupted batch (Ctrl-C,
SIGTERM, even SIGKILL) loses only the recordings in flight: run the same command again.

One bad recording never stops the batch: its error goes into its row and the summary.

Exit status: 0 when the batch ran (also when recordings failed: the summary says so);
2 on bad arguments (no recordings found, unusable DIR, Ray missing); 130 or 143 when
interrupted by Ctrl-C or SIGTERM.
"""


def add_parser(sub: Any) -> None:
    """Register ``batch``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "batch",
        help="analyse many recordings into a Parquet index (process pool or Ray, resumable)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="recording file, directory or glob pattern")
    p.add_argument("--out", required=True, metavar="DIR", help="the batch directory")
    run_group = p.add_argument_group("running")
    run_group.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                           help="workers at a time (default: the number of CPUs)")
    run_group.add_argument("--engine", choices=["local", "ray"], default="local",
                           help="local: a process pool (default); ray: one Ray task per "
                           "recording (pip install 'bgrerun[ray]')")
    run_group.add_argument("--ray-address", metavar="ADDR", default=None,
                           help="Ray cluster to use (e.g. 'auto', 'ray://head:10001'); "
                           "default: a local Ray instance of --jobs CPUs")
    run_group.add_argument("--force", action="store_true",
                           help="analyse every recording again, whatever the index holds")
    out = p.add_argument_group("output")
    out.add_argument("--rrd", action="store_true", help="also write each Rerun report")
    out.add_argument("--annotate", action="store_true",
                     help="also write each annotated MCAP (sidecar MCAP for bags)")
    out.add_argument("--quiet", action="store_true",
                     help="no progress and no summary on the terminal")
    add_reader_arguments(p)
    add_scorer_arguments(p)
    p.set_defaults(handler=lambda a: run(
        inputs=a.inputs, out=a.out, jobs=a.jobs, engine=a.engine, ray_address=a.ray_address,
        force=a.force, rrd=a.rrd, annotate=a.annotate, quiet=a.quiet,
        options=analysis_options(a),
    ))


def run(
    *,
    inputs: Sequence[str],
    out: str,
    jobs: int | None = None,
    engine: str = "local",
    ray_address: str | None = None,
    force: bool = False,
    rrd: bool = False,
    annotate: bool = False,
    quiet: bool = False,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
) -> int:
    """Run the batch; print the summary. Exit code (see the command's description)."""
    from bgrerun.batch.run import BatchInterrupted, main_summary, run_batch

    def work() -> int:
        try:
            result = run_batch(
                inputs, out=out, jobs=jobs, engine=engine, ray_address=ray_address,
                force=force, rrd=rrd, annotate=annotate, options=options,
                progress=None if quiet else sys.stderr,
            )
        except BatchInterrupted as stop:
            r = stop.result
            error_line(f"interrupted: {r.analysed} recordings analysed now, {r.skipped} "
                       f"skipped, {r.total - r.analysed - r.skipped} of {r.total} not done "
                       f"yet ({r.index} holds what finished); run the same command again "
                       "to continue")
            return 128 + stop.signum
        if not quiet:
            main_summary(result)
        return 0

    return guarded(work)
