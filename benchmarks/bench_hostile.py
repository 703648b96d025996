"""Every row of issue 17's table, run as a user would: each hostile or odd input
(``tests/hostile/corpus.py``, built on the fly) through ``inspect``, ``analyze``,
``annotate`` and the viewer plugin, each in a fresh process; prints the exit status, the
number of stderr lines and the last one, wall time, peak resident memory, whether an output
was left behind on error and whether the input changed.

    python benchmarks/bench_hostile.py [--rows SUBSTRING] [--timeout 30] [--max-mb 1500]

The baseline is the valid recording of the same scene (first row, always run): ``x valid``
is a run's wall time over the baseline's for the same command in the same run. A hostile
input should cost about what a valid one does: an error must take under 2 s (or, on a
loaded machine, no more than 1.5x the baseline) and 200 MB.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.hostile import corpus
from tests.hostile.probe import COMMANDS, argv, digest, run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="", help="only rows whose name holds this text")
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--max-mb", type=float, default=1500.0)
    ap.add_argument("--commands", default=",".join(COMMANDS))
    args = ap.parse_args()
    baseline = corpus.Row("valid mcap (baseline)", lambda d: corpus.valid(d, "mcap-ros2"),
                          "ok", 66)
    rows = [baseline, *[r for r in corpus.ROWS if args.rows in r.name]]
    base_s: dict[str, float] = {}
    commands = args.commands.split(",")
    bad = 0
    print(f"{'input':42s} {'command':9s} {'exit':>4s} {'lines':>5s} {'s':>6s} {'x valid':>7s} "
          f"{'MB':>7s}  verdict / last stderr line")
    for row in rows:
        work = Path(tempfile.mkdtemp(prefix="bgrerun-hostile-"))
        try:
            src = work / "in"
            src.mkdir()
            path = row.build(src)
            before = digest(path)
            for command in commands:
                out = work / f"out-{command}"
                out.mkdir()
                res = run(argv(command, path, out), timeout=args.timeout, max_mb=args.max_mb)
                left = sorted(p.name for p in out.iterdir())
                want_code = row.importer if command == "importer" else (
                    2 if row.expect == "error" else 0)
                ok = res.code == want_code and not res.killed
                if row is baseline:
                    base_s[command] = res.seconds
                ratio = res.seconds / base_s[command] if base_s.get(command) else float("nan")
                if res.code not in (0,) and command != "importer":
                    ok = ok and len(res.stderr) == 1 and not left
                if command == "importer" and res.code not in (0, 66):
                    ok = ok and len(res.stderr) == 1
                if row.expect == "error":  # under 2 s (or, on a loaded machine, no slower
                    # than the valid recording), under 200 MB
                    ok = ok and (res.seconds < 2.0 or ratio <= 1.5) and res.peak_mb < 200
                if row.expect == "warning" and command in ("inspect", "analyze"):
                    ok = ok and any(row.warning in ln and "missing" in ln
                                   for ln in res.stderr + res.stdout_head.splitlines())
                changed = digest(path) != before
                ok = ok and not changed
                bad += not ok
                verdict = "ok  " if ok else "FAIL"
                extra = f" [killed: {res.killed}]" if res.killed else ""
                extra += " [left: " + ",".join(left) + "]" if left and res.code else ""
                extra += " [INPUT CHANGED]" if changed else ""
                print(f"{row.name[:42]:42s} {command:9s} {res.code:4d} {len(res.stderr):5d} "
                      f"{res.seconds:6.2f} {ratio:7.2f} {res.peak_mb:7.1f}  {verdict} "
                      f"{res.line()[:150]}{extra}", flush=True)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    print(f"{bad} failing runs")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
