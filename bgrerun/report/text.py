"""The report's markdown documents: summary, the paper's tables, one note per hypothesis and
per (hypothesis, object) pair. Plain strings, no Rerun."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import PurePath
from typing import TYPE_CHECKING

import numpy as np

from bgrerun.core.analysis import Analysis, format_scale
from bgrerun.core.criteria import heading, independence, planarity
from bgrerun.core.criteria.heading import CAMERA_DECISIVE
from bgrerun.report.geometry import (
    BACKGROUND_GREYS,
    PALETTE,
    RGB,
    Frames,
    display_target,
    settle_index,
)

if TYPE_CHECKING:
    from bgrerun.report.camera import CameraStats

COLOUR_NAMES: dict[RGB, str] = dict(zip(
    (*PALETTE, *BACKGROUND_GREYS),
    ("orange", "sky blue", "green", "yellow", "purple", "vermillion", "blue", "light green",
     "light grey", "grey", "dark grey"),
    strict=True,
))


@dataclass(frozen=True, slots=True)
class Drawing:
    """What the report decimated, for the summary."""

    frames: int
    stride: int
    drawn_frames: int
    points_total: int
    points_drawn: int
    max_points: int
    scale_fallbacks: tuple[str, ...] = ()
    video: tuple[str, ...] = ()
    report_warnings: tuple[str, ...] = ()
    handovers: tuple[str, ...] = ()


def video_lines(cam: CameraStats, frames: Frames) -> tuple[str, ...]:
    """What the camera view shows, for the summary's drawing section."""
    shown = f"{cam.frames_shown} of {cam.frames_total} frames of `{cam.video_topic}` shown"
    how = (f"{cam.encoding.upper()}, passed on as recorded" if cam.passed_encoded
           else f"raw {cam.encoding}" + (f", one frame in {frames.stride}"
                                         if frames.stride > 1 else ""))
    out = [f"camera view: {shown} ({how})"]
    if cam.frames_bad:
        out[0] += f"; {cam.frames_bad} could not be shown (see the warnings)"
    if cam.mask_topic:
        out.append(f"segment masks: {cam.masks_shown} of {cam.masks_total} frames of "
                   f"`{cam.mask_topic}`" + (f" (one frame in {frames.stride})"
                                            if frames.stride > 1 else ""))
    out.append(f"camera view points: at most {cam.points_per_frame} per frame, each segment's "
               "through its own camera pose")
    if cam.distortion_ignored:
        out.append(f"camera view: the {cam.distortion_ignored} distortion of the intrinsics is "
                   "not applied (radial-tangential only): points off the image centre may sit "
                   "off their pixels")
    return tuple(out)


def fmt(x: float | None, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant digits, ``–`` when missing."""
    if x is None:
        return "–"
    f = float(x)
    if not math.isfinite(f):
        return "–"
    if f == 0:
        return "0"
    if 1e-3 <= abs(f) < 1e5:
        return f"{f:.{digits}g}"
    return f"{f:.{max(digits - 1, 1)}e}"


def _verdict_line(a: Analysis) -> str:
    v = a.verdict
    if v.decided:
        return f"# Background: **{v.background}**  (confidence {v.confidence:.2f})"
    return (f"# Background: undecided  (best guess **{v.pick}**, confidence "
            f"{v.confidence:.3f} below the threshold {a.model.threshold:.3g})")


def _seconds(frames: Frames, i: int) -> float:
    return float(frames.stamps_ns[i] - frames.stamps_ns[0]) * 1e-9


def settle_sentence(a: Analysis, frames: Frames) -> str:
    """When the verdict settles, in words."""
    ev = a.evidence
    if ev is None or ev.stamps_ns.size == 0:
        return "No evidence over time was computed (run the scorer with `evidence=True`)."
    j = settle_index(a)
    who = a.verdict.background or a.verdict.pick
    if j is None:
        return ("The combiner's favourite is not yet settled at the last evidence step: "
                "the verdict could still change with more frames.")
    f = int(frames.index(ev.stamps_ns[j : j + 1])[0])
    return (f"**{who}** leads from frame {f} on ({_seconds(frames, f):.1f} s into the "
            f"recording, after {int(ev.frames[j])} frames) and stays ahead to the end"
            + (" above the threshold." if a.verdict.decided else "."))


def summary(a: Analysis, frames: Frames, colors: dict[str, RGB], drawing: Drawing) -> str:
    """The summary document: verdict, criteria, scales, combiner, warnings, decimation."""
    v = a.verdict
    target = display_target(a)
    lines = [_verdict_line(a), ""]
    name = PurePath(a.input).name or a.input
    lines.append(f"`{name}` · {len(a.recording.segments)} segments · {frames.count} frames · "
                 f"decided by: {v.method}")
    lines.append("")
    lines.extend(f"- {r}" for r in v.reasons)
    if not v.decided:
        lines.append(f"- the replay shows the best guess **{v.pick}**; it is **not** a verdict")
    lines.append(f"- {settle_sentence(a, frames)}")
    lines.append("")
    lines.append("## Colours")
    for s in a.recording.names:
        c = colors.get(s)
        role = ""
        if s == target:
            role = " (the background)" if v.decided else " (best guess for the background)"
        elif target is not None and s in _body(a, target):
            role = f" (moves with {target}: same body)"
        lines.append(f"- {COLOUR_NAMES.get(c, str(c)) if c else '?'}: **{s}**{role}")
    lines.append("- white: the camera (frustum) and its path")
    lines.append("")
    if a.criteria:
        lines.append("## Criteria (lower score is better)")
        lines.append("| criterion | picks | margin | informative | why not |")
        lines.append("| --- | --- | --- | --- | --- |")
        for cname, res in a.criteria.items():
            why = "; ".join(res.reasons) if res.reasons else ""
            lines.append(f"| {cname} | {res.background or '–'} | {res.margin:.3f} | "
                         f"{'yes' if res.informative else 'no'} | {why} |")
        lines.append("")
    if v.probabilities:
        lines.append("## Probability of each hypothesis")
        lines.append("| background hypothesis | probability |")
        lines.append("| --- | --- |")
        for h, p in sorted(v.probabilities.items(), key=lambda kv: -kv[1]):
            lines.append(f"| {h} | {p:.3f} |")
        lines.append("")
    if target and a.scales.get(target):
        lines.append(f"## Relative scales under {target}")
        lines.append("| segment | m (recording units) [90 % interval] | from |")
        lines.append("| --- | --- | --- |")
        for k, ch in a.scales[target].items():
            lines.append(f"| {k} | {format_scale(ch)} | {ch.source} |")
        lines.append("")
    if a.bodies.co_moving or a.bodies.static:
        lines.append("## Bodies")
        lines.extend(f"- one rigid body: {', '.join(g)}" for g in a.bodies.co_moving)
        lines.extend(f"- static camera in {s}" for s in a.bodies.static)
        lines.append("")
    lines.append("## Combiner")
    lines.append(f"Conditional logit over hypotheses; undecided below confidence "
                 f"{a.model.threshold:.2f}. Fitted on: {a.model.fitted_on or 'unknown'}.")
    lines.append("")
    lines.append("| feature | weight if informative | weight if degenerate |")
    lines.append("| --- | --- | --- |")
    weights = a.model.named_weights()
    feats = list(dict.fromkeys(n.rsplit(".", 1)[0] for n in weights))
    for f in feats:
        lines.append(f"| {f} | {fmt(weights.get(f + '.informative'))} | "
                     f"{fmt(weights.get(f + '.degenerate'))} |")
    lines.append("")
    warnings = list(a.warnings) + list(drawing.report_warnings)
    if warnings:
        lines.append("## Warnings")
        lines.extend(f"- {w}" for w in warnings)
        lines.append("")
    lines.append("## Drawing")
    if drawing.stride > 1:
        lines.append(f"- decimated for display: one frame in {drawing.stride} drawn "
                     f"(about {drawing.drawn_frames} of {drawing.frames}); every frame was "
                     "scored")
    else:
        lines.append(f"- every one of the {drawing.frames} frames is drawn")
    if drawing.points_drawn < drawing.points_total:
        lines.append(f"- points: {drawing.points_drawn} of {drawing.points_total} drawn per "
                     f"replay (at most {drawing.max_points})")
    lines.extend(f"- {s}" for s in drawing.scale_fallbacks)
    lines.extend(f"- {s}" for s in drawing.video)
    lines.append("")
    if drawing.handovers:
        lines.append("## Replay over time")
        lines.append("The Verdict tab's replay follows whichever background segment is current: "
                     "within each span everything is drawn in that segment's frame.")
        lines.extend(f"- {s}" for s in drawing.handovers)
        lines.append("")
    lines.append("## How to read this report")
    if drawing.video:
        lines.append(
            "- **Camera view** (top left): the recording's video with every segment's points "
            "projected through that segment's own camera pose: if the verdict is right, the "
            "grey points sit on the static scene and each object's points on that object; "
            "the segment masks, when the recording has them, tint each segment's pixels.")
    lines.append(
        "- **Verdict** tab: the scene replayed in the background's frame, every object at its "
        "recovered relative scale. If the verdict is right, objects move like real objects "
        "(on the ground, along their heading) and the background stands still.")
    lines.append(
        "- **Under ...** tabs: the same replay if that segment were the background, with each "
        "criterion's curve over the relative scale `m` for every object (x axis: log10 m). "
        "Under a wrong hypothesis the true background swings with the camera.")
    lines.append("- **Evidence** tab: each criterion's score on the frames seen so far, and the "
                 "combiner's probability of each hypothesis over time.")
    lines.append("- **Tables**: the paper's Table 2 (planarity) and its Table 1 analogue.")
    return "\n".join(lines) + "\n"


def _body(a: Analysis, name: str) -> tuple[str, ...]:
    try:
        return a.bodies.group_of(name)
    except KeyError:
        return (name,)


def planarity_table(a: Analysis) -> str:
    """The paper's Table 2: non-planarity of each segment (column) seen from each background
    hypothesis (row) at its best scale; the hypothesis with the smallest row maximum wins."""
    res = a.criteria.get(planarity.NAME)
    lines = ["# Planarity (paper Table 2)", ""]
    if res is None:
        return "\n".join([*lines, "Not computed (fewer than two scored hypotheses)."]) + "\n"
    hyps = list(a.hypotheses)
    lines.append("Non-planarity `λ3/λ2` of each segment's path (column) if the row's segment "
                 "were the background, at the scale that makes it most planar. The paper "
                 "picks the row with the smallest maximum.")
    lines.append("")
    lines.append("| background ↓ / segment → | " + " | ".join(hyps) + " | max |")
    lines.append("| --- |" + " --- |" * (len(hyps) + 1))
    finite = {h: s for h, s in res.scores.items() if np.isfinite(s)}
    best = min(finite, key=lambda h: finite[h]) if finite else None
    for h in hyps:
        cells = []
        for k in hyps:
            p = res.pairs.get((h, k))
            cells.append("–" if h == k or p is None else fmt(p.value))
        mx = fmt(res.scores.get(h))
        row = f"| {h} | " + " | ".join(cells) + f" | {mx} |"
        if h == best:
            row = f"| **{h}** | " + " | ".join(cells) + f" | **{mx}** |"
        lines.append(row)
    lines.append("")
    state = "informative" if res.informative else "NOT informative"
    lines.append(f"Planarity is {state} here" + (f": {'; '.join(res.reasons)}." if res.reasons
                                                 else "."))
    return "\n".join(lines) + "\n"


def independence_table(a: Analysis) -> str:
    """Table 1 analogue: the minimum correlation of each pair, ours (velocity RV) and the
    paper's (sum of |Pearson| of positions, in [0, 3])."""
    res = a.criteria.get(independence.NAME)
    lines = ["# Independence (paper Table 1 analogue)", ""]
    if res is None:
        return "\n".join([*lines, "Not computed."]) + "\n"
    hyps = list(a.hypotheses)
    lines.append("Minimum over `m` of the correlation between the segment's path and the "
                 "camera's, if the row's segment were the background: velocity RV "
                 "(the score) / the paper's measure. The lowest mean wins.")
    lines.append("")
    lines.append("| background ↓ / segment → | " + " | ".join(hyps) + " | mean RV | mean paper |")
    lines.append("| --- |" + " --- |" * (len(hyps) + 2))
    paper = res.extra.paper if isinstance(res.extra, independence.IndependenceExtra) else {}
    for h in hyps:
        cells = []
        for k in hyps:
            p = res.pairs.get((h, k))
            if h == k or p is None:
                cells.append("–")
            else:
                d = independence.detail_of(p)
                cells.append(f"{fmt(p.value)} / {fmt(d.paper if d is not None else None)}")
        name = f"**{h}**" if h == res.background else h
        lines.append(f"| {name} | " + " | ".join(cells)
                     + f" | {fmt(res.scores.get(h))} | {fmt(paper.get(h))} |")
    return "\n".join(lines) + "\n"


def scales_table(a: Analysis) -> str:
    """Every object's relative scale under every hypothesis, and where it comes from."""
    hyps = list(a.hypotheses)
    names = list(a.recording.names)
    lines = ["# Relative scales", "",
             "`m` (recording units) of each segment (column) if the row's segment were the "
             "background, its 90 % interval in brackets, and the criteria it comes from; "
             "*unobservable* when the data cannot fix it, and why.", "",
             "| background ↓ / segment → | " + " | ".join(names) + " |",
             "| --- |" + " --- |" * len(names)]
    for h in hyps:
        cells = []
        for k in names:
            ch = a.scales.get(h, {}).get(k)
            if k == h:
                cells.append("1")
            elif ch is None:
                cells.append("–")
            else:
                cells.append(format_scale(ch) if ch.m is None
                             else f"{format_scale(ch)} ({ch.source})")
        lines.append(f"| {h} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _rank(scores: dict[str, float], h: str) -> tuple[int, int]:
    finite = sorted((s, x) for x, s in scores.items() if np.isfinite(s))
    order = [x for _, x in finite]
    return (order.index(h) + 1 if h in order else 0), len(order)


def hypothesis_note(a: Analysis, h: str) -> str:
    """Why hypothesis ``h`` explains the scene as well or as badly as it does."""
    v = a.verdict
    p = v.probabilities.get(h)
    target = display_target(a)
    if h == v.background:
        head = f"## {h} is the background (the verdict)"
    elif h == target:
        head = f"## {h}: best guess, undecided"
    else:
        head = f"## If {h} were the background"
    lines = [head, ""]
    if p is not None:
        lines.append(f"Combiner probability **{p:.3f}**.")
        lines.append("")
    if a.criteria:
        lines.append("| criterion | score | rank | best hypothesis |")
        lines.append("| --- | --- | --- | --- |")
        for cname, res in a.criteria.items():
            r, n = _rank(res.scores, h)
            lines.append(f"| {cname} | {fmt(res.scores.get(h))} | "
                         f"{f'{r} of {n}' if r else '–'} | {res.background or '–'}"
                         f"{'' if res.informative else ' (not informative)'} |")
        lines.append("")
    hd = heading.extra_of(a.criteria.get(heading.NAME))
    cam = hd.camera_in(h) if hd is not None else None
    if cam is not None:
        obeys = {"clearly": "obeys heading clearly", "obeys": "obeys heading",
                 "no": "does not obey heading"}[cam.obeys]
        degrees = f"{cam.turn_deg:.0f}" if np.isfinite(cam.turn_deg) else "–"
        lines.append(f"The camera itself, in this frame: heading residual "
                     f"{fmt(cam.residual, 4)} beyond "
                     f"pose noise ({obeys}; clearly below {CAMERA_DECISIVE}), turning "
                     f"{degrees} degrees. A vehicle's camera obeys heading in the true "
                     "background's frame, and only there while it turns.")
        lines.append("")
    own = a.scales.get(h, {})
    if own:
        lines.append("Objects at their best scale under this hypothesis:")
        for k, ch in own.items():
            lines.append(f"- **{k}**: m = {format_scale(ch)}"
                         + ("" if ch.m is None else f" ({ch.source})"))
    if h != target and target is not None:
        lines.append("")
        lines.append(f"In the replay, watch **{target}** (grey): here it is treated as a moving "
                     "object, so its points swing with the camera instead of standing still.")
    return "\n".join(lines) + "\n"


def pair_note(a: Analysis, h: str, k: str) -> str:
    """The numbers behind one (hypothesis, object) pair's curves."""
    ch = a.scales.get(h, {}).get(k)
    lines = [f"## {k} seen from {h}", ""]
    if ch is not None:
        own = ("the thin bar standing out of each curve is the criterion's own optimum, "
               "its 90 % interval (the curve's flat region at this pair's noise) shaded "
               "white.")
        if ch.m is None:
            lines.append(f"The relative scale is **{format_scale(ch)}**: no red bar; {own}")
        else:
            lines.append(f"Chosen relative scale m = **{format_scale(ch)}** ({ch.source}): "
                         f"the red bar in the plots, its 90 % interval shaded red; {own}")
        lines.append("")
    lines.append("| criterion | value | its m | informative | why not |")
    lines.append("| --- | --- | --- | --- | --- |")
    for cname, res in a.criteria.items():
        p = res.pairs.get((h, k))
        if p is None:
            continue
        lines.append(f"| {cname} | {fmt(p.value)} | {fmt(p.m)} | "
                     f"{'yes' if p.informative else 'no'} | {'; '.join(p.reasons)} |")
    ind = a.criteria.get(independence.NAME)
    pi = ind.pairs.get((h, k)) if ind else None
    di = independence.detail_of(pi) if pi is not None else None
    if di is not None:
        lines.append("")
        lines.append(f"The paper's measure: {fmt(di.paper)} at m = {fmt(di.m_paper)}.")
    hd = a.criteria.get(heading.NAME)
    ph = hd.pairs.get((h, k)) if hd else None
    d = ph.detail if ph is not None else None
    if isinstance(d, heading.HeadingDetail):
        lines.append(f"Heading: {d.samples} two-frame candidates, peak mass "
                     f"{fmt(d.peak_mass)} at m = {fmt(d.peak_m)}; the object "
                     f"turns by {fmt(d.turn_deg)} degrees.")
    return "\n".join(lines) + "\n"
