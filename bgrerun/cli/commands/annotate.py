"""``bgrerun annotate IN OUT``: write the analysis into a copy of an MCAP recording (or a
sidecar MCAP for a ROS bag), never changing a byte of what was there."""

from __future__ import annotations

import argparse
from typing import Any

from bgrerun.cli.commands._common import (
    Progress,
    add_reader_arguments,
    add_scorer_arguments,
    analysis_options,
    error_line,
    guarded,
)
from bgrerun.options import AnalysisOptions

DESCRIPTION = """\
Analyse a multi-body SfM recording (as 'bgrerun analyze' does) and write the result into a
new MCAP file OUT. The input is only read, never changed.

MCAP input: OUT is a copy holding every record of IN unchanged (profile, schemas, channels
with their metadata, every message with its data, log time, publish time and sequence, in
file order; attachments; metadata records) plus
  /bgrerun/analysis   one JSON message (schema 'bgrerun.analysis/1', a JSON Schema), the
                      document of 'bgrerun analyze --json', at the recording's start time so
                      players show it over the whole playback;
  /bgrerun/evidence   one JSON message per evidence step (schema 'bgrerun.evidence/1'), at
                      the step's stamp: every criterion's score per hypothesis on the frames
                      seen so far and the combiner's probabilities;
  metadata 'bgrerun.source' naming IN, its size and SHA-256.
What may differ from IN: schema/channel ids (renumbered 1, 2, ... in order of appearance),
chunk boundaries (same compression, zstd/lz4/none, the input's largest chunk size as the
threshold; unchunked stays unchunked), the summary and indexes (always written, CRCs on),
and the header's library, which gets ' + bgrerun <version>' appended.

ROS 1 bag, ROS 2 bag directory or .db3 input: OUT is a sidecar MCAP (empty profile) with
the two channels and the 'bgrerun.source' metadata only.

Safety: OUT may not be IN (also through another path, a symlink or a hard link) nor lie
inside IN's bag directory; an existing OUT is refused unless --force. OUT is written to a
temporary file beside it and renamed when complete; on any error nothing is left behind.
A recording that already holds /bgrerun/* channels is refused (annotate the original).

Exit status: 0 when written (decided or not); 2 on bad input or a refused/unwritable OUT
(one line on stderr, nothing written).
"""


def add_parser(sub: Any) -> None:
    """Register ``annotate``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "annotate",
        help="write the analysis into a copy of an MCAP (or a sidecar MCAP for a ROS bag)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("path", metavar="IN", help="MCAP file, ROS 1 bag, ROS 2 bag directory or .db3")
    p.add_argument("out", metavar="OUT", help="the MCAP file to write (a new file)")
    out = p.add_argument_group("output")
    out.add_argument("--force", action="store_true",
                     help="replace OUT if it exists (never IN, whatever the path)")
    out.add_argument("--quiet", action="store_true", help="print nothing on success")
    add_reader_arguments(p)
    add_scorer_arguments(p)
    p.set_defaults(handler=lambda a: run(
        path=a.path, out=a.out, force=a.force, quiet=a.quiet,
        options=analysis_options(a),
    ))


def run(
    *,
    path: str,
    out: str,
    force: bool = False,
    quiet: bool = False,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
) -> int:
    """Analyse ``path`` and write the annotated MCAP ``out``; print what was written.

    Returns the exit code: 0 on success, 2 on bad input or a refused output.
    """
    # Imported on use, like analyze's scorer, so that the CLI starts fast.
    from bgrerun.annotate.annotation import (
        ANALYSIS_TOPIC,
        EVIDENCE_TOPIC,
        AnnotateError,
        annotate,
        check_output,
    )
    from bgrerun.api import analyze

    def work() -> int:
        try:
            check_output(path, out, force=force)
            progress = Progress("annotate")
            try:
                analysis = analyze(path, read=options.read_options(),
                                   score=options.score_options(evidence=True),
                                   progress=progress)
                result = annotate(path, out, analysis=analysis, force=force,
                                  progress=progress)
            finally:
                progress.done()
        except AnnotateError as err:
            error_line(str(err))
            return 2
        if not quiet:
            print(analysis.summary_lines()[0])
            if result.copied is not None:
                c = result.copied
                what = (f"copy of {path}: {c.messages} messages on {c.channels} channels, "
                        f"{c.attachments} attachments, {c.metadata} metadata records")
            else:
                what = f"sidecar for {path}"
            print(f"wrote {out} ({what}; + {ANALYSIS_TOPIC}, "
                  f"{result.evidence_messages} {EVIDENCE_TOPIC} messages)")
        return 0

    return guarded(work, path=path)
