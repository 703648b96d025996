"""``bgrerun convert INPUT... OUT.mcap``: any input the readers accept, written as an MCAP
in the default layout, so that viewers, ``annotate`` and other MCAP tools work on it."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from bgrerun.cli.commands._common import INPUTS_HELP, add_reader_arguments, guarded, reader_options
from bgrerun.errors import BgrerunError
from bgrerun.options import AnalysisOptions

DESCRIPTION = """\
Read the inputs as 'bgrerun analyze' does (the same reading options) and write the segments
found into OUT, an MCAP file in bgrerun's default layout (docs/input-layout.md):

  /sfm/<seg>/camera_pose  geometry_msgs/msg/PoseStamped   camera pose in the segment's
                          frame (header.frame_id = the segment's frame), one message per
                          frame, stamped with the input's stamps (integer nanoseconds)
  /sfm/<seg>/points       sensor_msgs/msg/PointCloud2     the segment's points, once, at
                          the segment's last stamp (float64 x, y, z: no rounding)

ROS 2 profile, CDR payloads, ros2msg schemas (ROS 2 Humble definitions), zstd chunks. Poses
are written camera-in-segment whatever the input's convention (COLMAP's world-to-camera
poses are already inverted), so 'bgrerun analyze OUT.mcap' needs no options and gives the
verdict 'bgrerun analyze INPUT...' gives. The input is never changed; OUT is written to a
temporary file and renamed.

Exit status: 0 written; 2 on bad input or a refused output (one line on stderr, nothing
written).
"""


def add_parser(sub: Any) -> None:
    """Register ``convert``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "convert",
        help="write any input as an MCAP in the default layout",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help=INPUTS_HELP)
    p.add_argument("out", metavar="OUT.mcap", help="the MCAP file to write")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    add_reader_arguments(p)
    p.set_defaults(handler=lambda a: run(
        inputs=a.inputs, out=a.out, quiet=a.quiet, options=reader_options(a),
    ))


def run(
    *,
    inputs: Sequence[str],
    out: str,
    quiet: bool = False,
    options: AnalysisOptions = AnalysisOptions(),  # noqa: B008 - frozen, immutable
) -> int:
    """Convert ``inputs`` into the MCAP ``out``, read with the reader half of ``options``.
    Exit code."""
    paths = list(inputs)

    def work() -> int:
        from bgrerun.outputs import Staging, check_outputs
        from readers import input_files, open_recording
        from readers.writers import write_recording

        if not paths:
            msg = f"{out}: give the inputs, then the MCAP file to write (INPUT... OUT.mcap)"
            raise BgrerunError(msg)
        from bgrerun.fdguard import stdout_to_stderr

        read = options.read_options()
        check_outputs(input_files(paths), [out])
        with stdout_to_stderr():  # no library text ever reaches descriptor 1 (fdguard)
            rec = open_recording(paths[0] if len(paths) == 1 else paths, read)
        if not rec.segments:
            why = "; ".join(d.reason for d in rec.detections if not d.taken) or \
                "; ".join(rec.warnings) or "no pose data"
            msg = f"{rec.provenance.path}: no segment to convert ({why})"
            raise BgrerunError(msg)
        with Staging() as staged:
            tmp = staged.path(out)
            write_recording(tmp, list(rec.segments), layout="mcap-ros2",
                            pose_type="PoseStamped", points_type="PointCloud2",
                            cloud_layout="xyz64", overwrite=True)
        if not quiet:
            for w in rec.warnings:
                print(f"warning: {w}")
            for s in rec.segments:
                pts = f", {s.points.shape[0]} points" if s.points.shape[0] else ""
                print(f"  {s.name}: {s.frames} poses{pts} (from {s.pose_topic})")
            print(f"wrote {out} ({len(rec.segments)} segments, default layout, ROS 2 MCAP)")
        return 0

    return guarded(work)
