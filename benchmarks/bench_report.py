"""The report alone: ``write_rrd`` of this checkout against another one, on the same file.

    python benchmarks/bench_report.py FILE --baseline /path/to/other/checkout [--repeat 2]

Each run is a fresh process that analyses ``FILE`` (with the evidence over time) and times
``write_rrd`` only; the two checkouts alternate (the other one imported through
``PYTHONPATH``, with this environment's packages), medians of the wall and CPU times (the
process' own, every thread) printed with their ratios. The
time is what ``bgrerun analyze --rrd`` pays for its report: the first conversion of
pyarrow in the process included (it imports pandas, where installed, unless the checkout's
command line skips that probe: :mod:`bgrerun.cli.arrow`).
Make ``FILE`` with ``bench_end_to_end.py``'s recording (8 segments x 25,000 frames).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

ONE = r"""
import sys, time, tempfile
import bgrerun
from bgrerun.api import analyze
from bgrerun.options import AnalysisOptions
import bgrerun.report as report
try:  # as the command line's processes do (a checkout without it pays pyarrow's probe)
    from bgrerun.cli.arrow import skip_pandas_probe
except ImportError:
    pass
else:
    skip_pandas_probe()
opts = AnalysisOptions()
a = analyze(sys.argv[1], read=opts.read_options(), score=opts.score_options(evidence=True))
with tempfile.TemporaryDirectory() as d:
    t, c = time.perf_counter(), time.process_time()
    report.write_rrd(a, d + "/r.rrd")
    print(time.perf_counter() - t, time.process_time() - c)
"""


def main() -> int:
    """Run and print."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", type=Path)
    ap.add_argument("--baseline", type=Path, required=True)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    runs: dict[str, list[float]] = {"this": [], "baseline": []}
    cpu: dict[str, list[float]] = {"this": [], "baseline": []}
    # each child in its own checkout: ``-c`` puts the working directory before PYTHONPATH
    trees = {"this": ROOT, "baseline": args.baseline.resolve()}
    for _ in range(args.repeat):
        for name, times in runs.items():
            env = dict(os.environ, PYTHONPATH=str(trees[name]))
            out = subprocess.run([sys.executable, "-c", ONE, str(args.file.resolve())],
                                 env=env, cwd=trees[name], capture_output=True, text=True,
                                 check=True)
            wall, used = (float(x) for x in out.stdout.strip().splitlines()[-1].split())
            times.append(wall)
            cpu[name].append(used)
    med = {k: statistics.median(v) for k, v in runs.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    load = os.getloadavg()[0]
    print(f"write_rrd, medians of {args.repeat} alternating runs (load average {load:.1f}); "
          "CPU: the process' own, every thread (what a busy machine moves less):")
    for name, v in med.items():
        print(f"  {name:9s} {v:6.2f} s  ({', '.join(f'{x:.2f}' for x in runs[name])}), "
              f"CPU {med_cpu[name]:.2f} s ({', '.join(f'{x:.2f}' for x in cpu[name])})")
    print(f"  this / baseline: {med['this'] / med['baseline']:.2f}x wall, "
          f"{med_cpu['this'] / med_cpu['baseline']:.2f}x CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
