"""The result of an analysis, and its JSON (schema ``bgrerun.analysis/1``).

The JSON contract, relied on by other tools::

    {"schema": "bgrerun.analysis/1", "input", "segments": [...], "background": name|null,
     "decided": bool, "confidence": float, "co_moving": [[names]],
     "criteria": {"independence"|"heading"|"planarity"|"rotation_independence"|"rank":
                  {"background": name|null, "informative": bool, "margin": float,
                   "scores": {h: float}}},
     "hypotheses": {h: {"objects": {k: {"relative_scale": float, ...per-criterion detail}}}}}

Keys beyond these are additions (``pick``, ``probabilities``, ``reasons``, ``combiner``,
``warnings``, per-criterion ``reasons``; per object ``relative_scale_interval`` ``[lo, hi]``
(90 %), ``scale_observable`` and ``scale_unobservable_reason``: ``relative_scale`` is
``null`` when the data cannot fix it) and may grow; the ones above do not change within
``/1``. Non-finite numbers are written as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from bgrerun.core.criteria.base import F64, CriterionResult, PairScore

if TYPE_CHECKING:
    from bgrerun.core.bodies import Bodies
    from bgrerun.core.family import PairFamily, Track
    from bgrerun.core.timeline import Span, Timeline
    from bgrerun.core.verdict import CombinerModel, Verdict
    from readers.pairing import PairedFrames
    from readers.records import Recording

SCHEMA = "bgrerun.analysis/1"

#: The CLI summary lists at most this many relative scales (the JSON has them all).
SUMMARY_SCALES = 30


@runtime_checkable
class PairingSource(Protocol):
    """Families that can hand out a pair's common frames without being rebuilt (the
    scorer's :class:`~bgrerun.core.scorer.Families`)."""

    def pairing(self, key: tuple[str, str], *,
                select: Callable[[np.ndarray], np.ndarray] | None = None) -> PairedFrames:
        """The common frames of ``key = (h, k)``, paired as the scorer paired them (only
        the rows ``select`` picks from the common stamps, when given)."""
        ...


@dataclass(frozen=True, slots=True)
class ScaleChoice:
    """An object's relative scale under one hypothesis: the factor that brings its
    reconstruction (in the recording's units) into the background's units; ``None`` when
    unobservable. ``source`` names the criteria (or co-moving fit) it comes from.

    ``interval`` is the 90 % interval ``(lo, hi)`` of ``m`` (recording units); every
    observable scale has one (for an unobservable one it may bound what the criteria
    say). ``reason`` says why the scale is unobservable (``no turn``, ``straight
    co-driving``, ``too few frames``, ``criteria disagree``, ``flat minimum``,
    ``as fast as the camera``, ``static camera``, ``co-moving along a straight path``, ...).
    """

    m: float | None
    source: str
    interval: tuple[float, float] | None = None
    reason: str | None = None

    @property
    def observable(self) -> bool:
        """Whether the data fix the scale (``m`` is then set, with its interval)."""
        return self.m is not None


@dataclass(frozen=True, slots=True)
class SegmentSummary:
    """A segment as the analysis saw it."""

    name: str
    pose_topic: str
    points_topic: str | None
    frames: int
    points: int
    outliers: int
    static: bool
    scored: bool


@dataclass(frozen=True, eq=False)
class Evidence:
    """The criteria on the frames seen so far.

    Attributes
    ----------
    stamps_ns:
        ``(T,)`` the end stamp of each prefix.
    frames:
        ``(T,)`` how many distinct stamps each prefix holds.
    scores:
        ``scores[criterion][hypothesis]`` ``(T,)``, NaN where not computable yet.
    probabilities:
        ``probabilities[hypothesis]`` ``(T,)`` of the combiner.
    """

    stamps_ns: np.ndarray
    frames: np.ndarray
    scores: dict[str, dict[str, F64]]
    probabilities: dict[str, F64]


@dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the scorer found, for the JSON, the report and the annotation."""

    input: str
    recording: Recording
    segments: tuple[SegmentSummary, ...]
    tracks: dict[str, Track]
    bodies: Bodies
    hypotheses: tuple[str, ...]
    families: Mapping[tuple[str, str], PairFamily]
    pair_frames: Mapping[tuple[str, str], int]
    criteria: dict[str, CriterionResult]
    verdict: Verdict
    scales: dict[str, dict[str, ScaleChoice]]
    evidence: Evidence | None
    model: CombinerModel
    warnings: tuple[str, ...]
    seconds: float
    spans: tuple[Span, ...] = ()
    timeline: Timeline | None = None

    # ------------------------------------------------------------------ geometry

    def object_path(self, h: str, k: str, m: float | None = None, *,
                    select: Callable[[np.ndarray], np.ndarray] | None = None,
                    ) -> tuple[np.ndarray, F64]:
        """Centroid path of segment ``k`` in ``h``'s frame, in ``h``'s recording units.

        Returns ``(stamps_ns (M,), path (M, 3))``; ``m`` (recording units) defaults to the
        chosen relative scale (the ratio of viewing depths when unobservable, as
        :meth:`object_poses`); ``select`` as there. Raises ``KeyError`` if the pair was not
        scored.
        """
        if (h, k) not in self.families:
            raise KeyError((h, k))
        stamps, rot, trans, m_used = self.object_poses(h, k, m, select=select)
        path = trans + m_used * (rot @ self.tracks[k].centroid)
        return stamps, np.asarray(path, dtype=np.float64)

    def object_poses(
        self, h: str, k: str, m: float | None = None, *,
        select: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> tuple[np.ndarray, F64, F64, float]:
        """Per-frame pose of segment ``k``'s reconstruction in ``h``'s frame, at scale ``m``.

        A point ``P`` of ``k``'s reconstruction (recording units) sits at frame ``i`` at
        ``translation[i] + m * rotation[i] @ P`` in ``h``'s frame (``h``'s recording units):
        the camera sees ``P`` at ``R_k(i)^T (P - t_k(i))`` in ``k``'s units, ``m`` times that in
        ``h``'s, placed by ``h``'s camera pose, so ``rotation = R_h R_k^T = R_o`` and
        ``translation = t_h - m R_o t_k``. ``k``'s centroid follows :meth:`object_path`.

        Works for every pair of scored segments, also co-moving members that have no family
        (paired on common stamps with the default tolerance). ``m`` (recording units)
        defaults to the chosen relative scale, or, when that is unobservable, to the ratio of
        the two reconstructions' viewing depths.

        ``select`` receives the pair's common stamps and returns the rows wanted (indices,
        ascending): only those are computed (the report draws a decimated replay). The
        pair is taken from the families' own pairing when they offer one
        (:class:`PairingSource`), so no family is rebuilt for it.

        Returns ``(stamps_ns (M,), rotation (M, 3, 3), translation (M, 3), m)``.
        Raises ``KeyError`` if ``h`` or ``k`` was not scored.
        """
        th, tk = self.tracks[h], self.tracks[k]
        if m is None:
            choice = self.scales.get(h, {}).get(k)
            m = choice.m if choice is not None and choice.m is not None else th.scale / tk.scale
        fams = self.families
        if isinstance(fams, PairingSource) and (h, k) in fams:
            # only the rows wanted are paired and gathered
            paired = fams.pairing((h, k), select=select)
            select = None
        elif (h, k) in fams:
            fam = fams[(h, k)]
            rows = (np.arange(fam.frames) if select is None
                    else np.asarray(select(fam.stamps_ns), dtype=np.int64))
            r_o = fam.rot_o(rows)
            t_h = fam.t[rows] * th.scale + th.centroid
            # fam.u = R_o (t_k - c_k) / s_k, so R_o t_k = s_k u + R_o c_k
            ro_tk = fam.u[rows] * tk.scale + r_o @ tk.centroid
            translation = np.asarray(t_h - m * ro_tk, dtype=np.float64)
            return (fam.stamps_ns[rows], np.asarray(r_o, dtype=np.float64), translation,
                    float(m))
        else:
            from readers.pairing import pair_tracks

            paired = pair_tracks(th.as_segment(), tk.as_segment())
        rows = (np.arange(paired.frames) if select is None
                else np.asarray(select(paired.stamps_ns), dtype=np.int64))
        r_h = th.rot_at(paired.index_a[rows])
        if paired.interpolated:
            from bgrerun.core.family import quat_to_matrix

            r_k = quat_to_matrix(paired.quat_b[rows])
            pos_k = paired.pos_b[rows]
        else:
            r_k = tk.rot_at(paired.index_b[rows])
            pos_k = tk.pos[paired.index_b[rows]]
        r_o = r_h @ r_k.transpose(0, 2, 1)
        t_h = th.pos[paired.index_a[rows]] * th.scale + th.centroid
        t_k = pos_k * tk.scale + tk.centroid
        ro_tk = (r_o @ t_k[:, :, None])[:, :, 0]
        translation = np.asarray(t_h - m * ro_tk, dtype=np.float64)
        return (paired.stamps_ns[rows], np.asarray(r_o, dtype=np.float64), translation,
                float(m))

    def camera_poses(self, h: str) -> tuple[np.ndarray, F64, F64]:
        """The camera in ``h``'s frame over ``h``'s kept samples (gross outliers dropped).

        Returns ``(stamps_ns (N,), rotation (N, 3, 3) camera -> h, centre (N, 3))`` in
        ``h``'s recording units.
        """
        th = self.tracks[h]
        return th.stamps_ns, th.rot, np.asarray(th.pos * th.scale + th.centroid,
                                                dtype=np.float64)

    @property
    def background(self) -> str | None:
        """The background's representative segment, or ``None`` when undecided."""
        return self.verdict.background

    # ------------------------------------------------------------------ JSON

    def to_json(self) -> dict[str, Any]:
        """The analysis as a JSON-ready dict (schema ``bgrerun.analysis/1``)."""
        crit: dict[str, Any] = {}
        for name, res in self.criteria.items():
            crit[name] = {
                "background": res.background,
                "informative": bool(res.informative),
                "margin": _num(res.margin),
                "scores": {h: _num(v) for h, v in res.scores.items()},
                "reasons": list(res.reasons),
                **({"extra": {k: {h: _num(v) for h, v in d.items()}
                              for k, d in res.extra.to_json().items()}}
                   if res.extra is not None else {}),
            }
        hyps: dict[str, Any] = {}
        for h in self.hypotheses:
            objects: dict[str, Any] = {}
            for k, choice in self.scales.get(h, {}).items():
                entry: dict[str, Any] = {
                    "relative_scale": _num(choice.m),
                    "scale_from": choice.source,
                    **scale_json(choice),
                }
                frames = self.pair_frames.get((h, k))
                if frames is not None:
                    entry["frames"] = frames
                for name, res in self.criteria.items():
                    p = res.pairs.get((h, k))
                    if p is not None:
                        entry[name] = _pair_json(p)
                objects[k] = entry
            hyps[h] = {
                "probability": _num(self.verdict.probabilities.get(h)),
                "objects": objects,
            }
        return {
            "schema": SCHEMA,
            "input": self.input,
            "segments": [
                {"name": s.name, "pose_topic": s.pose_topic, "points_topic": s.points_topic,
                 "frames": s.frames, "points": s.points, "outliers_dropped": s.outliers,
                 "static_camera": s.static, "scored": s.scored}
                for s in self.segments
            ],
            "background": self.verdict.background,
            "decided": bool(self.verdict.decided),
            "confidence": _num(self.verdict.confidence),
            "pick": self.verdict.pick,
            "method": self.verdict.method,
            "reasons": list(self.verdict.reasons),
            "co_moving": [list(g) for g in self.bodies.co_moving],
            "probabilities": {h: _num(v) for h, v in self.verdict.probabilities.items()},
            "criteria": crit,
            "hypotheses": hyps,
            "combiner": {
                "weights": {k: _num(v) for k, v in self.model.named_weights().items()},
                "threshold": self.model.threshold,
                "fitted_on": self.model.fitted_on,
            },
            "background_spans": [
                {"segment": sp.segment, "start_ns": int(sp.start_ns), "end_ns": int(sp.end_ns),
                 "confidence": _num(sp.confidence), "pick": sp.pick, "windows": sp.windows,
                 "objects": self._span_objects(sp)}
                for sp in self.spans
            ],
            **({"timeline": self._timeline_json()} if self.timeline is not None else {}),
            "warnings": list(self.warnings),
            "seconds": round(self.seconds, 4),
        }

    def _span_objects(self, sp: Span) -> dict[str, float | None]:
        """The relative scale (under the span's segment, or its best guess) of every object
        tracked during the span."""
        out: dict[str, float | None] = {}
        for k, choice in self.scales.get(sp.pick, {}).items():
            tr = self.tracks.get(k)
            if tr is None or tr.frames == 0:
                continue
            if tr.stamps_ns[0] <= sp.end_ns and tr.stamps_ns[-1] >= sp.start_ns:
                out[k] = _num(choice.m)
        return out

    def _timeline_json(self) -> dict[str, Any]:
        tl = self.timeline
        assert tl is not None
        return {
            "windows": int(tl.starts_ns.shape[0]),
            "window_s": (round(float(np.median(tl.ends_ns - tl.starts_ns)) / 1e9, 3)
                         if tl.starts_ns.size else None),
            "switch_penalty": tl.switch_penalty,
            "path": list(tl.path),
        }

    # ------------------------------------------------------------------ text

    def summary_lines(self) -> list[str]:
        """A short human-readable summary (what the CLI prints)."""
        v = self.verdict
        lines: list[str] = []
        if v.decided:
            lines.append(f"background: {v.background}  (confidence {v.confidence:.2f}, "
                         f"{v.method})")
        else:
            lines.append(f"background: undecided  (best guess {v.pick}, confidence "
                         f"{v.confidence:.2f})")
        lines.extend(f"  {r}" for r in v.reasons)
        if self.timeline is not None:
            origin = int(self.timeline.starts_ns[0]) if self.timeline.starts_ns.size else 0
            lines.append("background over time:")
            for sp in self.spans[:20]:
                who = sp.segment or f"undecided (best guess {sp.pick})"
                lines.append(f"  {(sp.start_ns - origin) / 1e9:8.1f} s - "
                             f"{(sp.end_ns - origin) / 1e9:8.1f} s  {who}  "
                             f"(confidence {sp.confidence:.2f})")
            if len(self.spans) > 20:
                lines.append(f"  ... and {len(self.spans) - 20} more spans (see the JSON)")
        for g in self.bodies.co_moving:
            lines.append(f"one body: {', '.join(g)}")
        if self.criteria:
            lines.append("criteria:" if self.timeline is None else
                         "criteria over the whole recording at once (the timeline judges each "
                         "window on its own):")
            width = max(len(n) for n in self.criteria)
            for name, res in self.criteria.items():
                pick = res.background or "-"
                state = "informative" if res.informative else "not informative"
                extra = f"  ({'; '.join(res.reasons)})" if res.reasons else ""
                lines.append(f"  {name:<{width}}  {pick:<14} margin {res.margin:6.3f}  "
                             f"{state}{extra}")
        target = v.background or v.pick
        if target and target in self.scales and self.scales[target]:
            lines.append(f"relative scales under {target}:")
            items = list(self.scales[target].items())
            shown = items if len(items) <= SUMMARY_SCALES else items[:SUMMARY_SCALES]
            for k, choice in shown:
                if choice.m is None:
                    lines.append(f"  {k}: {format_scale(choice)}")
                else:
                    lines.append(f"  {k}: {format_scale(choice)}  ({choice.source})")
            if len(items) > len(shown):
                lines.append(f"  ... and {len(items) - len(shown)} more objects (see the JSON)")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return lines


def format_scale(choice: ScaleChoice) -> str:
    """``2.35 [2.1, 2.6]`` (the scale and its 90 % interval, three significant digits), or
    ``unobservable (no turn)``."""
    if choice.m is None:
        return f"unobservable ({choice.reason or 'no criterion fixes it'})"
    if choice.interval is None:
        return f"{choice.m:.3g}"
    lo, hi = choice.interval
    return f"{choice.m:.3g} [{lo:.3g}, {hi:.3g}]"


def scale_json(choice: ScaleChoice) -> dict[str, Any]:
    """The JSON additions of an object's scale: ``relative_scale_interval`` (``[lo, hi]``,
    90 %, or ``null``), ``scale_observable`` and ``scale_unobservable_reason`` (``null``
    when observable)."""
    iv = choice.interval
    return {
        "relative_scale_interval": None if iv is None else [_num(iv[0]), _num(iv[1])],
        "scale_observable": choice.observable,
        "scale_unobservable_reason": None if choice.observable else (
            choice.reason or "no criterion fixes it"),
    }


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _pair_json(p: PairScore) -> dict[str, Any]:
    out: dict[str, Any] = {
        "value": _num(p.value),
        "m": _num(p.m),
        "informative": bool(p.informative),
    }
    if p.reasons:
        out["reasons"] = list(p.reasons)
    details = {**(p.detail.to_json() if p.detail is not None else {}),
               **(p.scale.to_json() if p.scale is not None else {})}
    for key, val in details.items():
        if isinstance(val, bool | int | str) or val is None:
            out[key] = val
        elif isinstance(val, float):
            out[key] = _num(val)
        else:
            out[key] = [_num(x) for x in val]
    if p.histogram is not None:
        out["histogram_samples"] = p.histogram.samples
    return out
