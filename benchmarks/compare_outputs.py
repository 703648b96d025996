"""Does a change keep ``bgrerun analyze --json`` identical? Record one run, compare two.

    python benchmarks/compare_outputs.py record DIR [--per-tier 20] [--jobs 2] [--no-av2]
                                                    [--real ../shared/data/real]
    python benchmarks/compare_outputs.py compare DIR_A DIR_B

``record`` writes the scenes of ``bench_accuracy.py --per-tier N`` (the same seeds, the same
rotating layouts, the same Argoverse 2 scenes, through the same writer) and runs
``bgrerun analyze FILE --json OUT --quiet`` on each, and on every recording under the real
data folder (``$BGRERUN_REAL_DATA``, else ``../shared/data/real``, as for the Argoverse 2
logs: every file, and every folder holding a ROS 2 bag's ``metadata.yaml``). Each
result is stored in DIR as ``NAME.json``: the analysis JSON with its ``seconds`` key dropped
(the only key that changes from run to run), or, for an input that does not analyse, the
exit status and the stderr line. Paths inside the JSON are made relative to the scene
folder so that two runs compare whatever temporary folder they used.

``compare`` prints every result that differs between two recorded folders (and the ones
only one of them has) and exits 1 when any does, 0 when all are identical.
"""

from __future__ import annotations

import argparse
import difflib
import itertools
import json
import os
import subprocess
import sys
import tempfile
from multiprocessing import Pool
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_accuracy import AV2_STRIDE, AV2_TIERS, TIERS, scene_of, write_in_rotation

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_REAL = (Path(os.environ["BGRERUN_REAL_DATA"]) if os.environ.get("BGRERUN_REAL_DATA")
                else ROOT.parent / "shared" / "data" / "real")
SKIP_REAL = {"README.md", "MANIFEST.tsv"}


def _strip(doc: Any, prefixes: tuple[str, ...]) -> Any:
    """``doc`` without any ``seconds`` key, with every path under ``prefixes`` relative."""
    if isinstance(doc, dict):
        return {k: _strip(v, prefixes) for k, v in doc.items() if k != "seconds"}
    if isinstance(doc, list):
        return [_strip(v, prefixes) for v in doc]
    if isinstance(doc, str):
        for p in prefixes:
            doc = doc.replace(p, "<DIR>")
    return doc


def analyse(job: tuple[str, str, str]) -> tuple[str, dict[str, Any]]:
    """Run the CLI on one input; the stored result."""
    name, path, tmp = job
    out = Path(tmp) / f"{name.replace('/', '__')}.out.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bgrerun.cli.main", "analyze", path, "--json", str(out), "--quiet"],
        capture_output=True, text=True, check=False,
    )
    prefixes = (str(Path(path).parent) + os.sep, tmp + os.sep)
    if proc.returncode != 0 or not out.exists():
        return name, {"rc": proc.returncode,
                      "stderr": _strip(proc.stderr.strip().splitlines()[-1:], prefixes)}
    return name, {"rc": 0, "json": _strip(json.loads(out.read_text()), prefixes)}


def write_scene(job: tuple[str, int, int, str]) -> tuple[str, str]:
    """Write one scene of the accuracy benchmark exactly as it does; (name, path)."""
    kind, seed, index, tmp = job
    _, path = write_in_rotation(scene_of(kind, seed).recording.segments, tmp,
                                f"{kind}-{seed}", index)
    return f"{kind}-{seed}", str(path)


def real_inputs(root: Path) -> list[tuple[str, str]]:
    """Every recording under ``root``: each file, and each ROS 2 bag folder as one input
    (not the Argoverse 2 logs: they are no recordings, the ``av2`` scenes are made from them).
    """
    bags = {p.parent for p in root.rglob("metadata.yaml")}
    found: list[tuple[str, str]] = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if rel.parts[0] == "av2" or p.name in SKIP_REAL or any(b in p.parents for b in bags):
            continue
        if p in bags or p.is_file():
            found.append(("real/" + str(rel), str(p)))
    return found


def record(args: argparse.Namespace) -> int:
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(t, args.seed_base + i, i, tmp) for t in TIERS for i in range(args.per_tier)]
        if not args.no_av2:
            from bgrerun.synth.av2 import all_av2_scenes, default_av2_root

            if default_av2_root() is not None:
                for av2_seed, tier in itertools.product(
                        (int(x) for x in args.av2_seeds.split(",") if x), ["av2"]):
                    n = len(all_av2_scenes(seed=av2_seed, noise=AV2_TIERS[tier]))
                    jobs += [(tier, av2_seed * AV2_STRIDE + i, len(jobs) + i, tmp)
                             for i in range(n)]
        with Pool(args.jobs) as pool:
            scenes = pool.map(write_scene, jobs)
            real = real_inputs(Path(args.real)) if Path(args.real).is_dir() else []
            todo = [(n, p, tmp) for n, p in [*scenes, *real]]
            results = pool.map(analyse, todo)
    for name, res in results:
        (out / f"{name.replace('/', '__')}.json").write_text(
            json.dumps(res, indent=1, sort_keys=True) + "\n")
    ok = sum(r["rc"] == 0 for _, r in results)
    print(f"recorded {len(results)} inputs in {out} ({len(scenes)} scenes, {len(real)} real; "
          f"{ok} analysed, {len(results) - ok} refused)")
    return 0


def compare(args: argparse.Namespace) -> int:
    a, b = Path(args.a), Path(args.b)
    names_a = {p.name for p in a.glob("*.json")}
    names_b = {p.name for p in b.glob("*.json")}
    differ = 0
    for n in sorted(names_a ^ names_b):
        print(f"only in {a if n in names_a else b}: {n}")
        differ += 1
    for n in sorted(names_a & names_b):
        ta, tb = (a / n).read_text(), (b / n).read_text()
        if ta != tb:
            differ += 1
            print(f"differs: {n}")
            sys.stdout.writelines(itertools.islice(difflib.unified_diff(
                ta.splitlines(True), tb.splitlines(True), str(a / n), str(b / n)), 40))
    same = len(names_a & names_b) - sum(1 for n in names_a & names_b
                                        if (a / n).read_text() != (b / n).read_text())
    print(f"{same} identical, {differ} different or missing")
    return 1 if differ else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="analyse every scene and real file, store the JSONs")
    r.add_argument("dir")
    r.add_argument("--per-tier", type=int, default=20)
    r.add_argument("--seed-base", type=int, default=200000)
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--no-av2", action="store_true")
    r.add_argument("--av2-seeds", default="10,11,12")
    r.add_argument("--real", default=str(DEFAULT_REAL))
    c = sub.add_parser("compare", help="print the results that differ; exit 1 if any")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    return record(args) if args.cmd == "record" else compare(args)


if __name__ == "__main__":
    sys.exit(main())
