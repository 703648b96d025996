"""``bgrerun analyze PATH``: which segment is the background, each object's relative scale,
how sure we are; JSON (``bgrerun.analysis/1``) and a Rerun report."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from bgrerun.cli.commands._common import (
    INPUTS_HELP,
    Progress,
    add_reader_arguments,
    add_scorer_arguments,
    analysis_options,
    guarded,
    import_while_scoring,
)
from bgrerun.options import AnalysisOptions

#: What a report needs, imported while the scorer's workers score (rerun: half a second).
REPORT_MODULES = ("rerun", "rerun.blueprint", "bgrerun.report")


def _skip_pandas_probe() -> None:
    from bgrerun.cli.arrow import skip_pandas_probe

    skip_pandas_probe()

DESCRIPTION = """\
Decide which motion segment of a multi-body SfM recording is the static background.

For every background hypothesis, each other segment's relative scale is solved under five
motion criteria (independence from the camera, heading, planarity, rotation independence,
rank); a combiner fitted on simulated scenes turns them into one verdict with a calibrated
confidence, or 'undecided' when the evidence is weak or contradictory.

Long recordings (40 s or more, with segments that come and go) are judged as a timeline:
per 10 s window on the segments tracked there, chained over time, so the answer is which
segment is the background when (a map that restarts gives several), each span with its
own confidence; the summary prints the spans and the JSON lists them as
'background_spans'. Only segments tracked at the same time are compared.

Each object's relative scale is printed with its 90 % interval, '2.35 [2.1, 2.6]', or as
'unobservable (reason)' when the motion cannot fix it (no turn, straight co-driving, too
few frames, criteria disagree, flat minimum, as fast as the camera, static camera,
co-moving along a straight path: a segment that moves rigidly with another while the camera
drives straight may be a body moving along with it); in the JSON:
relative_scale (null when unobservable), relative_scale_interval, scale_observable and
scale_unobservable_reason.

Exit status: 0 whether decided or not; 2 on bad input (one line on stderr, nothing written).
"""


def add_parser(sub: Any) -> None:
    """Register ``analyze``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "analyze",
        help="find the background segment, relative scales and confidence",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("path", nargs="+", metavar="INPUT", help=INPUTS_HELP)
    out = p.add_argument_group("output")
    out.add_argument("--json", metavar="OUT", help="write the analysis JSON to OUT ('-': stdout)")
    out.add_argument("--rrd", metavar="OUT.rrd",
                     help="write the Rerun report to OUT.rrd (with a camera view of the "
                     "recording's video when it has images and CameraInfo; the images are "
                     "read from the recording again, a frame at a time)")
    out.add_argument("--spawn", action="store_true", help="open the report in a Rerun viewer")
    out.add_argument("--connect", metavar="URL", nargs="?", const="",
                     help="send the report to a running viewer (default URL: Rerun's)")
    out.add_argument("--quiet", action="store_true", help="print no summary")
    add_reader_arguments(p)
    add_scorer_arguments(p)
    p.set_defaults(handler=lambda a: run(
        path=a.path, json_out=a.json, rrd=a.rrd, spawn=a.spawn, connect=a.connect,
        quiet=a.quiet, options=analysis_options(a),
    ))


def run(
    *,
    path: str | Sequence[str],
    json_out: str | None = None,
    rrd: str | None = None,
    spawn: bool = False,
    connect: str | None = None,
    quiet: bool = False,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
) -> int:
    """Analyse ``path`` (one input or several segment files); write the JSON and/or the
    report; print a summary. Exit code."""
    paths = [path] if isinstance(path, str) else list(path)

    def work() -> int:
        from bgrerun.api import analyze
        from bgrerun.outputs import Staging, check_outputs
        from readers import input_files

        check_outputs(input_files(paths), [json_out, rrd])
        progress = Progress("analyze")
        want_report = bool(rrd or spawn or connect is not None)
        with Staging() as staged:
            # every output is a temporary file until the whole run has succeeded
            json_tmp = staged.path(json_out) if json_out and json_out != "-" else None
            rrd_tmp = staged.path(rrd) if rrd else None
            try:
                analysis = analyze(paths[0] if len(paths) == 1 else paths,
                                   read=options.read_options(),
                                   score=options.score_options(evidence=want_report),
                                   progress=(import_while_scoring(
                                       REPORT_MODULES, progress, then=_skip_pandas_probe)
                                             if want_report else progress))
            finally:
                progress.done()
            doc = analysis.to_json()
            if json_out == "-":
                json.dump(doc, sys.stdout, indent=2, allow_nan=False)
                sys.stdout.write("\n")
            elif json_tmp is not None:
                with json_tmp.open("w") as fh:
                    json.dump(doc, fh, indent=2, allow_nan=False)
                    fh.write("\n")
            if want_report:
                from bgrerun.cli.arrow import skip_pandas_probe
                from bgrerun.report import emit_report

                skip_pandas_probe()
                emit_report(analysis, rrd=rrd_tmp, spawn=spawn, connect=connect, atomic=False)
        if not quiet and json_out != "-":
            print("\n".join(analysis.summary_lines()))
            for target in (json_out, rrd):
                if target:
                    print(f"wrote {target}")
        return 0

    return guarded(work, path=", ".join(paths))
