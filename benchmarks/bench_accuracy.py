"""Accuracy of the verdict, per noise tier and per criterion, through the CLI.

    python benchmarks/bench_accuracy.py [--per-tier 100] [--jobs 2] [--no-av2] [--av2-hard]
                                        [--long N] [--out DIR]

Every scene is written as a recording (the layouts rotate: ROS 2 / ROS 1 / JSON / protobuf
MCAP, ROS 1 bag, ROS 2 sqlite3 and MCAP bags) and analysed by ``bgrerun analyze FILE --json
OUT`` in a subprocess, exactly as a user would run it; the JSON is compared with the
scene's ground truth.

Scenes: ``--per-tier`` simulated scenes per noise tier (seeds from 200000: never the
seeds the combiner was fitted or validated on), plus the Argoverse 2 derived scenes (real
ego and object motion from ``../shared/data/real/av2``; only each segment's similarity and
the noise are simulated; ``--av2-seeds`` draws other object subsets, scales and noise;
``--av2-hard`` adds them at the hard noise tier as ``av2-hard``). The combiner was fitted
on Argoverse 2 scenes of seeds 0-9 from the same four logs: ``fit_combiner.py``'s
leave-one-log-out check is the figure for logs it has not seen.

``--long N`` adds the ``long`` tier (:mod:`bgrerun.synth.long`): N scenes of 5-20 minutes
at 10-30 Hz with 20-200 objects that appear and leave (lifetimes 3-120 s), vehicle and
hand-held cameras, the map restarting (background in 2-4 segments) in a third of them;
seeds from ``--long-seed-base`` (900000). Seeds used while developing the timeline, never
for a reported figure: below 1000, 500000-500062, 510000-510021 (hard noise,
``fit_timeline.py``), 600000-600039, 700000-700039 and 800000-800039 (each measured, then a
failure among them mended); 900000-900099 gave the README's figures. A long scene is
right when every span of ``background_spans`` names a true background segment (or an
object that did not move at all while tracked: a person standing throughout is static
scene, one body with it), wrong when any decided span names another segment, undecided
otherwise; its scale error is each object's under the background segment it overlaps
most.

Printed: right / wrong / undecided of the verdict per tier; the same per criterion (a
criterion that is not informative counts as undecided); the median ``|log(m_est/m_true)|``
of every observable object's relative scale under the true background; per tier, how often
the scale's 90 % interval covers the truth, the share of objects marked unobservable and
why; the calibration table; and
the baselines, which always decide: "most points", "largest extent" (the widest point
cloud in the units the recording gives, which is what a tool that ignores the unknown
scales sees) and "widest view" (the widest point cloud relative to its distance from the
camera: the segment that covers the most of the image).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

from bgrerun.core.criteria import CRITERIA
from bgrerun.synth.generators import random_scene
from bgrerun.synth.scene import Scene

TIERS = ("clean", "realistic", "hard")
LAYOUTS = (
    ("mcap-ros2", "PoseStamped", "PointCloud2"),
    ("ros1bag", "PoseStamped", "PointCloud2"),
    ("ros2bag-sqlite3", "PoseStamped", "PointCloud2"),
    ("mcap-json", "PoseInFrame", "PointCloud"),
    ("mcap-protobuf", "PoseInFrame", "PointCloud"),
    ("mcap-ros1", "Odometry", "PointCloud2"),
    ("ros2bag-mcap", "TFMessage", "PointCloud2"),
)
SUFFIX = {"mcap-ros2": ".mcap", "mcap-ros1": ".mcap", "mcap-json": ".mcap",
          "mcap-protobuf": ".mcap", "ros1bag": ".bag", "ros2bag-sqlite3": "",
          "ros2bag-mcap": ""}


def _extent(scene: Scene, name: str, *, angular: bool) -> float:
    """RMS spread of a segment's points: in the recording's units, or divided by the median
    camera distance (the angle the segment covers as seen from the camera)."""
    seg = scene.recording.segment(name)
    if seg.points.shape[0] == 0:
        return 0.0
    c = seg.points.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((seg.points - c) ** 2, axis=1))))
    if not angular:
        return spread
    depth = float(np.median(np.linalg.norm(seg.position - c, axis=1)))
    return spread / max(depth, 1e-12)


#: An Argoverse 2 job's seed is ``av2_seed * AV2_STRIDE + scene index``.
AV2_STRIDE = 1000


#: The Argoverse 2 tiers: the tier's name and its reconstruction noise.
AV2_TIERS = {"av2": "realistic", "av2-hard": "hard"}


@functools.lru_cache(maxsize=2)
def _av2_scenes(seed: int, noise: str = "realistic") -> list[Scene]:
    from av2_scenes import all_av2_scenes

    return all_av2_scenes(seed=seed, noise=noise)


def scene_of(kind: str, seed: int) -> Scene:
    """The scene of a tier (``clean``, ``realistic``, ``hard``, ``av2``, ``av2-hard``) and
    seed, as this benchmark draws it."""
    if kind in AV2_TIERS:
        return _av2_scenes(seed // AV2_STRIDE, AV2_TIERS[kind])[seed % AV2_STRIDE]
    return random_scene(seed, noise=kind)


def write_in_rotation(segments: Any, tmp: str, stem: str, index: int) -> tuple[str, Path]:
    """Write ``segments`` as ``tmp/<stem><suffix>`` in the ``index``-th layout of the rotation
    (ROS 2 / ROS 1 / JSON / protobuf MCAP, ROS 1 bag, ROS 2 bags); the layout and the path."""
    from bgrerun.synth.writers import write_recording

    layout, pose_type, points_type = LAYOUTS[index % len(LAYOUTS)]
    path = Path(tmp) / f"{stem}{SUFFIX[layout]}"
    write_recording(path, segments, layout=layout, pose_type=pose_type,
                    points_type=points_type)
    return layout, path


def _write_and_analyze(segments: Any, tmp: str, stem: str, index: int
                       ) -> tuple[str, subprocess.CompletedProcess[str], Path, float]:
    """Write ``segments`` in the ``index``-th layout of the rotation and run
    ``bgrerun analyze FILE --json OUT`` on it, as a user would: the layout, the finished
    process, the JSON's path and the seconds it took."""
    layout, path = write_in_rotation(segments, tmp, stem, index)
    out = Path(tmp) / f"{stem}.json"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "bgrerun.cli.main", "analyze", str(path), "--json", str(out),
         "--quiet"],
        capture_output=True, text=True, check=False,
    )
    return layout, proc, out, time.perf_counter() - t0


def run_one(job: tuple[str, int, int, str]) -> dict[str, Any]:
    """Write one scene, analyse it through the CLI, compare with the truth."""
    tier, seed, index, tmp = job
    scene = scene_of(tier, seed)
    layout, proc, out, seconds = _write_and_analyze(scene.recording.segments, tmp,
                                                    f"{tier}-{seed}", index)
    row: dict[str, Any] = {"tier": tier, "seed": seed, "layout": layout, "seconds": seconds,
                           "recipe": scene.recording.provenance.path,
                           "description": scene.truth.description, "rc": proc.returncode}
    if proc.returncode != 0:
        row["error"] = proc.stderr.strip()
        return row
    doc = json.loads(out.read_text())
    truth_group = {scene.truth.background}
    for g in scene.truth.co_moving:
        if scene.truth.background in g:
            truth_group |= set(g)
    row["truth"] = sorted(truth_group)
    row["background"] = doc["background"]
    row["pick"] = doc.get("pick")
    row["confidence"] = doc["confidence"]
    row["decided"] = doc["decided"]
    row["method"] = doc.get("method")
    row["criteria"] = {c: (doc["criteria"][c]["background"] if c in doc["criteria"] else None)
                       for c in CRITERIA}
    # relative scales under the true background's representative hypothesis
    truth_m = {scene.truth.background: 1.0, **scene.truth.relative_scale}
    errors = []
    objects = []
    rep = next((h for h in doc["hypotheses"] if h in truth_group), None)
    if rep is not None:
        for k, entry in doc["hypotheses"][rep]["objects"].items():
            if k in truth_group:
                continue
            want = truth_m[k] / truth_m[rep]
            iv = entry.get("relative_scale_interval")
            obj: dict[str, Any] = {"name": k, "observable": entry.get("relative_scale") is not None,
                                   "reason": entry.get("scale_unobservable_reason"),
                                   "from": entry.get("scale_from"), "interval": iv}
            if obj["observable"]:
                err = abs(float(np.log(entry["relative_scale"] / want)))
                errors.append(err)
                obj["error"] = err
                obj["covered"] = None if iv is None else bool(iv[0] <= want <= iv[1])
            objects.append(obj)
    row["scale_errors"] = errors
    row["scale_objects"] = objects
    points = {s["name"]: s["points"] for s in doc["segments"]}
    row["most_points"] = max(points, key=lambda n: points[n])
    for key, angular in (("largest_extent", False), ("widest_view", True)):
        ext = {s.name: _extent(scene, s.name, angular=angular) for s in scene.recording.segments}
        row[key] = max(ext, key=lambda n: ext[n])
    return row


def run_long(job: tuple[str, int, int, str]) -> dict[str, Any]:
    """Write one long scene, analyse it through the CLI, compare every span with the truth."""
    from bgrerun.synth.long import long_scene
    _, seed, index, tmp = job
    ls = long_scene(seed, noise="realistic")
    layout, proc, out, seconds = _write_and_analyze(ls.recording.segments, tmp,
                                                    f"long-{seed}", index)
    row: dict[str, Any] = {"tier": "long", "seed": seed, "layout": layout, "seconds": seconds,
                           "recipe": f"long:{ls.camera_kind}"
                                     + (" split" if len(ls.spans) > 1 else ""),
                           "description": ls.truth.description, "rc": proc.returncode}
    if proc.returncode != 0:
        row["error"] = proc.stderr.strip()
        return row
    doc = json.loads(out.read_text())
    truth = {s.segment: (s.start_ns, s.end_ns) for s in ls.spans}
    # objects that never moved while tracked are static scene too (rightly one body with it)
    static = ls.static_names
    spans = doc.get("background_spans") or []
    verdicts = []
    right_ns = total_ns = 0
    for sp in spans:
        name = sp["segment"]
        verdicts.append(None if name is None else name in static)
        total_ns += sp["end_ns"] - sp["start_ns"]
        if name in static:
            seg = ls.recording.segment(name)
            lo, hi = truth.get(name, (int(seg.stamps_ns[0]), int(seg.stamps_ns[-1])))
            right_ns += max(0, min(hi, sp["end_ns"]) - max(lo, sp["start_ns"]))
    if any(v is False for v in verdicts):
        outcome = "wrong"
    elif verdicts and all(verdicts) and len(spans) >= 1:
        outcome = "right"
    else:
        outcome = "undecided"
    row["truth"] = sorted(truth)
    # the shared tables read "background": the truth when right, a wrong name when wrong
    row["background"] = ({"right": sorted(truth)[0], "undecided": None}.get(outcome)
                         if outcome != "wrong" else "<wrong span>")
    row["spans"] = [(sp["segment"], sp["pick"], sp["confidence"]) for sp in spans]
    # whether each span's best guess is static scene (the spans' reliability table)
    row["span_right"] = [sp["pick"] in static for sp in spans]
    row["truth_spans"] = len(ls.spans)
    row["time_right"] = right_ns / max(total_ns, 1)
    row["pick"] = doc.get("pick")
    row["confidence"] = doc["confidence"]
    row["decided"] = doc["decided"]
    row["method"] = doc.get("method")
    row["criteria"] = {c: (doc["criteria"][c]["background"] if c in doc["criteria"] else None)
                       for c in CRITERIA}
    errors = []
    for k, kind in ls.truth.kinds.items():
        if kind == "background":
            continue
        seg = ls.recording.segment(k)
        lo, hi = int(seg.stamps_ns[0]), int(seg.stamps_ns[-1])
        bg = max(truth, key=lambda b: min(hi, truth[b][1]) - max(lo, truth[b][0]))
        entry = doc["hypotheses"].get(bg, {}).get("objects", {}).get(k)
        m = (entry or {}).get("relative_scale")
        if m is not None and m > 0:
            errors.append(abs(float(np.log(m / ls.relative_scale(bg, k)))))
    row["scale_errors"] = errors
    points = {s["name"]: s["points"] for s in doc["segments"]}
    row["most_points"] = max(points, key=lambda n: points[n])
    for key, angular in (("largest_extent", False), ("widest_view", True)):
        ext = {s.name: _extent(ls.scene, s.name, angular=angular)
               for s in ls.recording.segments}
        row[key] = max(ext, key=lambda n: ext[n])
    return row


def _run(job: tuple[str, int, int, str]) -> dict[str, Any]:
    return run_long(job) if job[0] == "long" else run_one(job)


def _rate(rows: Sequence[dict[str, Any]], pick: Any) -> tuple[float, float, float]:
    right = wrong = undecided = 0
    for r in rows:
        p = pick(r)
        if p is None:
            undecided += 1
        elif p in r["truth"]:
            right += 1
        else:
            wrong += 1
    n = max(len(rows), 1)
    return right / n, wrong / n, undecided / n


def scale_report(ok: list[dict[str, Any]], tiers: list[str]) -> list[str]:
    """The relative scales under the true background, per tier: how often the 90 % interval
    covers the truth, the error over the objects marked observable, the share marked
    unobservable (and why), and any number given without its interval."""
    lines = ["", "Relative scales under the true background (every object of every scene; "
             "error = |log(m_est / m_true)|):", "",
             "| tier | objects | unobservable | 90 % interval covers | median error "
             "(observable) | share < 0.05 | median interval width (log) | without interval "
             "| why unobservable |", "| --- |" + " --- |" * 8]
    for t in tiers:
        objs = [o for r in ok if r["tier"] == t for o in r.get("scale_objects", [])]
        if not objs:
            continue
        obs = [o for o in objs if o["observable"]]
        covered = [o["covered"] for o in obs if o["covered"] is not None]
        errs = np.array([o["error"] for o in obs])
        widths = [float(np.log(o["interval"][1] / o["interval"][0])) for o in obs
                  if o["interval"] is not None and o["interval"][0]]
        why: dict[str, int] = defaultdict(int)
        for o in objs:
            if not o["observable"]:
                why[str(o["reason"])] += 1
        lines.append(
            f"| {t} | {len(objs)} | {1 - len(obs) / len(objs):.2f} | "
            f"{np.mean(covered) if covered else float('nan'):.2f} | "
            f"{np.median(errs) if errs.size else float('nan'):.4f} | "
            f"{np.mean(errs < 0.05) if errs.size else float('nan'):.2f} | "
            f"{np.median(widths) if widths else float('nan'):.3f} | "
            f"{sum(o['interval'] is None for o in obs)} | "
            + ", ".join(f"{k} {v}" for k, v in sorted(why.items(), key=lambda kv: -kv[1]))
            + " |")
    return lines


def span_reliability(longs: list[dict[str, Any]]) -> list[str]:
    """The long tier's spans by confidence: how many, and the share whose best guess is
    static scene (a span below 0.5 is undecided and names nobody)."""
    pairs = [(c, ok) for r in longs
             for (_, _, c), ok in zip(r["spans"], r.get("span_right", []), strict=False)]
    lines = ["", "Spans of the long tier by confidence (best guess names static scene):", "",
             "| confidence | spans | right |", "| --- | --- | --- |"]
    for lo, hi in ((0.0, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.0001)):
        sub = [ok for c, ok in pairs if lo <= c < hi]
        close = "]" if hi > 1 else ")"
        lines.append(f"| [{lo:.1f}, {min(hi, 1.0):.1f}{close} | {len(sub)} | "
                     + (f"{np.mean(sub):.3f}" if sub else "-") + " |")
    return lines


def report(rows: list[dict[str, Any]]) -> list[str]:
    """The tables, as lines of markdown."""
    ok = [r for r in rows if r["rc"] == 0]
    failed = [r for r in rows if r["rc"] != 0]
    lines = ["| tier | scenes | right | wrong | undecided | most points right | largest extent "
             "right | widest view right | median scale error | seconds/scene |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    tiers = [t for t in (*TIERS, *AV2_TIERS, "long") if any(r["tier"] == t for r in ok)]
    for t in tiers:
        sub = [r for r in ok if r["tier"] == t]
        right, wrong, und = _rate(sub, lambda r: r["background"])
        mp = _rate(sub, lambda r: r["most_points"])[0]
        le = _rate(sub, lambda r: r["largest_extent"])[0]
        wv = _rate(sub, lambda r: r["widest_view"])[0]
        errs = [e for r in sub for e in r["scale_errors"]]
        med = float(np.median(errs)) if errs else float("nan")
        sec = float(np.median([r["seconds"] for r in sub]))
        lines.append(f"| {t} | {len(sub)} | {right:.3f} | {wrong:.3f} | {und:.3f} | {mp:.3f} | "
                     f"{le:.3f} | {wv:.3f} | {med:.4f} | {sec:.2f} |")
    every = [e for r in ok for e in r["scale_errors"]]
    if every:
        lines += ["", f"Median scale error over all {len(every)} observable objects of every "
                  f"tier: {float(np.median(every)):.4f}"]
    lines += scale_report(ok, tiers)
    lines += ["", "Per criterion (right / wrong / not informative):", "",
              "| tier | " + " | ".join(CRITERIA) + " |",
              "| --- |" + " --- |" * len(CRITERIA)]
    for t in tiers:
        sub = [r for r in ok if r["tier"] == t]
        cells = []
        for c in CRITERIA:
            right, wrong, und = _rate(sub, lambda r, c=c: r["criteria"][c])
            cells.append(f"{right:.2f} / {wrong:.2f} / {und:.2f}")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    lines += ["", "Calibration (every scene decided by the combiner, all tiers):", "",
              "| confidence | scenes | pick right |", "| --- | --- | --- |"]
    comb = [r for r in ok if r["method"] == "combiner"]
    edges = [0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0001]
    for lo, hi in itertools.pairwise(edges):
        sub = [r for r in comb if lo <= r["confidence"] < hi]
        if sub:
            acc = np.mean([r["pick"] in r["truth"] for r in sub])
            lines.append(f"| [{lo:.2f}, {min(hi, 1.0):.2f}) | {len(sub)} | {acc:.3f} |")
    by_recipe: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in ok:
        if r["tier"] == "long":
            by_recipe[r["recipe"]].append(r)
            continue
        by_recipe[r["recipe"].split(":")[0] + ":" + r["recipe"].split(":")[-1][:8]
                  + ("" if r["tier"] == "av2" else f" ({r['tier']})")
                  if r["tier"] in AV2_TIERS else r["recipe"]].append(r)
    lines += ["", "Per recipe (all tiers): right / wrong / undecided", ""]
    for k in sorted(by_recipe):
        right, wrong, und = _rate(by_recipe[k], lambda r: r["background"])
        lines.append(f"- {k}: {len(by_recipe[k])} scenes, {right:.2f} / {wrong:.2f} / {und:.2f}")
    longs = [r for r in ok if r["tier"] == "long"]
    if longs:
        lines += span_reliability(longs)
        lines += ["", "Long scenes (spans: segment / best guess / confidence):", ""]
        for r in sorted(longs, key=lambda r: r["seed"]):
            spans = "; ".join(f"{s or 'undecided'}" + (f" ({p})" if s is None else "")
                              + f" {c:.2f}" for s, p, c in r["spans"][:6])
            more = f" (+{len(r['spans']) - 6})" if len(r["spans"]) > 6 else ""
            lines.append(f"- {r['seed']} {r['description']}: {r['truth_spans']} true span(s), "
                         f"time right {r['time_right']:.2f}, {r['seconds']:.1f} s: {spans}{more}")
    if failed:
        lines += ["", f"{len(failed)} scenes failed:"]
        lines += [f"- {r['tier']} {r['seed']} {r['layout']}: {r.get('error', '')}" for r in failed]
    return lines


def main() -> int:
    """Run every scene, print the tables."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-tier", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--seed-base", type=int, default=200000)
    ap.add_argument("--no-av2", action="store_true")
    ap.add_argument("--av2-seeds", default="10,11,12", metavar="S,S,...",
                    help="seeds of the Argoverse 2 scenes (each gives up to 4 scenes per log: "
                    "other objects, scales and noise over the same real motion; default "
                    "10,11,12, seeds 0-2 were used while developing the scorer)")
    ap.add_argument("--av2-hard", action="store_true",
                    help="also run the Argoverse 2 scenes at the hard noise tier (av2-hard)")
    ap.add_argument("--long", type=int, default=0, metavar="N",
                    help="also run N long scenes (the long tier: 5-20 minutes, 20-200 "
                    "short-lived segments, map restarts)")
    ap.add_argument("--long-seed-base", type=int, default=900000)
    ap.add_argument("--out", help="also write results.json and results.md into this folder")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(t, args.seed_base + i, i, tmp) for t in TIERS for i in range(args.per_tier)]
        if not args.no_av2:
            from av2_scenes import all_av2_scenes, default_av2_root

            if default_av2_root() is None:
                print("Argoverse 2 logs not found: no real-motion scenes", file=sys.stderr)
            else:
                for av2_seed, tier in itertools.product(
                        (int(x) for x in args.av2_seeds.split(",") if x),
                        [t for t in AV2_TIERS if t == "av2" or args.av2_hard]):
                    n = len(all_av2_scenes(seed=av2_seed, noise=AV2_TIERS[tier]))
                    jobs += [(tier, av2_seed * AV2_STRIDE + i, len(jobs) + i, tmp)
                             for i in range(n)]
        jobs += [("long", args.long_seed_base + i, i, tmp) for i in range(args.long)]
        with Pool(args.jobs) as pool:
            rows = []
            for i, row in enumerate(pool.imap_unordered(_run, jobs), 1):
                rows.append(row)
                if sys.stderr.isatty():
                    print(f"\r{i}/{len(jobs)} scenes", end="", file=sys.stderr)
        if sys.stderr.isatty():
            print(file=sys.stderr)
    lines = report(rows)
    print(f"accuracy benchmark: {len(rows)} scenes through 'bgrerun analyze' in "
          f"{time.perf_counter() - t0:.0f} s ({args.jobs} jobs)")
    print("\n".join(lines))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(rows, indent=1))
        (out / "results.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
