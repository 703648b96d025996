"""Annotate a recording with bgrerun's analysis, then show what was written.

    python examples/annotate_bag.py                    # a demo ROS 1 bag in a temp dir
    python examples/annotate_bag.py IN.bag [OUT.mcap]  # your recording (MCAP or ROS bag)

An MCAP input is copied whole, with /bgrerun/analysis and /bgrerun/evidence added; a ROS 1
bag or ROS 2 bag directory gets a sidecar MCAP holding only those channels. The input is
only read. OUT defaults to IN with the suffix ``.bgrerun.mcap`` (beside a bag directory).
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from bgrerun.annotate.annotation import ANALYSIS_TOPIC, EVIDENCE_TOPIC, annotate
from bgrerun.synth.generators import make_scene
from readers.writers import write_recording


def demo_bag(directory: Path) -> Path:
    """A short simulated street scene (background, car, person) as a ROS 1 bag."""
    scene = make_scene("street", rng=np.random.default_rng(1), noise="realistic", frames=90)
    print(f"simulated scene: {scene.truth.description} (true background: "
          f"{scene.truth.background})")
    return write_recording(directory / "street.bag", scene.recording.segments, layout="ros1bag")


def show(out: Path) -> None:
    """Print the channels, message counts and the verdict found in ``out``."""
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            print("  (no summary section)")
            return
        counts = summary.statistics.channel_message_counts
        for cid, channel in summary.channels.items():
            print(f"  {channel.topic:<24} {counts.get(cid, 0):>6} messages "
                  f"({channel.message_encoding})")
        for meta in reader.iter_metadata():
            print(f"  metadata {meta.name}: {meta.metadata['name']} "
                  f"sha256 {meta.metadata['sha256'][:16]}...")
        for _, _, message in reader.iter_messages(topics=[ANALYSIS_TOPIC]):
            doc = json.loads(message.data)
            print(f"  {ANALYSIS_TOPIC}: background {doc['background']}, "
                  f"confidence {doc['confidence']:.2f}, decided {doc['decided']}")
        last = None
        for _, _, message in reader.iter_messages(topics=[EVIDENCE_TOPIC]):
            last = json.loads(message.data)
        if last is not None:
            print(f"  {EVIDENCE_TOPIC}: last step {last['step']} at {last['frames']} frames, "
                  f"leader {last['leader']}")


def main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        if argv:
            source = Path(argv[0])
            out = Path(argv[1]) if len(argv) > 1 else source.with_name(
                source.name.removesuffix(".mcap") + ".bgrerun.mcap")
        else:
            source = demo_bag(Path(tmp))
            out = Path(tmp) / "street.bgrerun.mcap"
            print(f"wrote a demo bag: {source}")
        result = annotate(source, out)  # add force=True to replace an existing OUT
        print(f"wrote {result.path} ({result.kind}, {result.bytes} bytes, "
              f"{result.seconds:.1f} s):")
        show(result.path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
