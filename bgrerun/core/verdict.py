"""One verdict from the criteria, with a calibrated confidence.

A conditional-logit combiner: for each hypothesis ``h`` and each feature ``j`` (a
criterion's score, or an extra such as the rotation energy), the feature value is how
much worse ``h`` is than the best hypothesis on it,
``z_j(h) = log(s_j(h) + floor_j) - min_h' log(s_j(h') + floor_j)`` (0 for that feature's
pick), split into an informative and an uninformative copy by the criterion's own
degeneracy flags (the camera's own heading by :func:`camera_decisive`), and into one copy
per scene context (:data:`CONTEXTS`: does the camera obey heading, as on a vehicle?). Then

    P(h) = softmax_h( - sum_j w_j z_j(h) )

The weights ``w`` are fitted by maximum likelihood on simulated scenes and on scenes built
from real Argoverse 2 motion (``benchmarks/fit_combiner.py``), checked on other simulated
seeds and, leaving one driving log out at a time, on the log left out; they ship in
``combiner.json`` and are printed in the report. The
confidence is ``P`` of the pick; below :attr:`CombinerModel.threshold` the verdict is
undecided (``background: null``), as it is when no criterion is informative.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np

from bgrerun.core.criteria.base import F64, CriterionResult

#: Each feature: (criterion, where the per-hypothesis values come from, floor).
#: ``scores`` is the criterion's own score; anything else names an entry of ``extra``.
#: Lower is better, except for :data:`SUPPORT` sources.
FEATURES: tuple[tuple[str, str, float], ...] = (
    ("independence", "scores", 0.02),
    ("independence", "paper", 0.05),
    ("heading", "scores", 0.005),
    ("heading", "min", 0.002),
    ("heading", "camera", 0.002),
    ("heading", "camera_turn", 10.0),
    ("planarity", "scores", 1e-3),
    ("planarity", "mean_log", 0.0),
    ("rotation_independence", "scores", 0.02),
    ("rotation_independence", "energy", 0.5),
    ("rank", "scores", 0.05),
)

#: Sources where more is better: the degrees the camera turns in a hypothesis' frame while
#: it obeys heading clearly there (below :data:`CAMERA_DECISIVE`; 0 where it does not).
#: Driving straight, a camera obeys heading in the frame of anything else that drives
#: straight (a car seen only before the turn); obeying it through a turn is what singles
#: out the background. ``z = log(best + floor) - log(v + floor)``.
SUPPORT: frozenset[str] = frozenset({"camera_turn"})

#: The scene context the weights depend on, from the camera's own motion: a *free* camera
#: (hand-held, following), a camera that obeys heading in some hypothesis' frame while
#: moving sideways (an orbit, a dolly), and one that obeys heading while looking where it
#: goes (a vehicle's camera). On vehicles the other road users drive along the same roads
#: and turn together with the camera, so independence, rotation and rank mislead there: each
#: context has weights of its own.
CONTEXTS: tuple[str, ...] = ("free camera", "sideways heading camera", "vehicle camera")
#: A camera obeys heading when its residual in the best hypothesis' frame is below this.
HEADING_CAMERA = 0.006
#: ... and looks where it goes when its travel is within about 45 degrees of its axis.
FORWARD = 0.7
#: The camera's own heading decides between hypotheses (its feature counts as informative)
#: when it obeys heading clearly (below this) in some hypothesis' frame and not in another's.
#: Below it lie the true background's residuals on Argoverse 2 (0.0003-0.0013, the straight
#: drives 0.004) and the frames of cars driving parallel with the camera; above it, the
#: frames of objects moving across or turning apart (0.004-0.03).
CAMERA_DECISIVE = 0.003


def _camera_residuals(res: CriterionResult | None) -> dict[str, float]:
    """The camera's own heading residual per hypothesis (finite ones) from the heading
    criterion's result."""
    if res is None:
        return {}
    return {h: float(v) for h, v in res.extra.get("camera", {}).items() if np.isfinite(v)}


def scene_context(criteria: dict[str, CriterionResult]) -> int:
    """Index into :data:`CONTEXTS` for a scene."""
    res = criteria.get("heading")
    cams = _camera_residuals(res)
    if res is None or not cams:
        return 0
    best = min(cams, key=cams.__getitem__)
    if cams[best] >= HEADING_CAMERA:
        return 0
    forward = res.extra.get("camera_forward", {}).get(best, 0.0)
    return 2 if np.isfinite(forward) and forward > FORWARD else 1


def _supported(res: CriterionResult, src: str, hypotheses: list[str]) -> dict[str, float]:
    """A :data:`SUPPORT` source per hypothesis where the camera obeys heading clearly there
    (0 elsewhere, and where missing or not finite)."""
    cams = _camera_residuals(res)
    vals = _values(res, src)
    out = {}
    for h in hypotheses:
        v = float(vals.get(h, 0.0))
        out[h] = max(v, 0.0) if np.isfinite(v) and cams.get(h, np.inf) < CAMERA_DECISIVE else 0.0
    return out


#: The camera's turn backs a pick (in the verdict's reasons) when it turns this many
#: degrees more in the pick's frame, obeying heading clearly, than in any other.
TURN_SUPPORT_DEG = 10.0


def camera_decisive(res: CriterionResult) -> bool:
    """Whether the camera obeys heading in some hypothesis' frame and breaks it in another's
    (see :data:`CAMERA_DECISIVE`)."""
    cams = _camera_residuals(res).values()
    return bool(cams) and min(cams) < CAMERA_DECISIVE <= max(cams)


#: Two hypotheses' frames are told apart by the camera's heading when it obeys heading
#: clearly in one (below :data:`CAMERA_DECISIVE`) and not at all in the other (above
#: :data:`HEADING_CAMERA` and this many times the first).
APART_RATIO = 10.0


def camera_tells_apart(res: CriterionResult | None, a: str, b: str) -> bool:
    """Whether the camera obeys heading clearly in one of two hypotheses' frames and not at
    all in the other's (:data:`APART_RATIO`): then they are not two estimates of one body,
    however close their paths. (Drifting estimates of one vehicle's path differ a little:
    ``evo/ROS_example.bag`` gives 0.0018 against 0.0054; an Argoverse 2 background against
    slow cars, 0.0001 against 0.011.)"""
    cams = _camera_residuals(res)
    if a not in cams or b not in cams:
        return False
    lo, hi = sorted((cams[a], cams[b]))
    return lo < CAMERA_DECISIVE and hi >= max(HEADING_CAMERA, APART_RATIO * lo)


def feature_names() -> list[str]:
    """Names of the model's inputs, ``<criterion>.<source>.<informative|degenerate>`` per
    scene context."""
    out: list[str] = []
    for ctx in CONTEXTS:
        for crit, src, _ in FEATURES:
            out.append(f"{crit}.{src}.informative [{ctx}]")
            out.append(f"{crit}.{src}.degenerate [{ctx}]")
    return out


def _values(res: CriterionResult, src: str) -> dict[str, float]:
    return res.scores if src == "scores" else res.extra.get(src, {})


def feature_matrix(criteria: dict[str, CriterionResult], hypotheses: list[str]) -> F64:
    """``(H, F)`` features: per hypothesis, how much worse than the best on each feature,
    in the columns of the scene's context (the other context's columns are 0)."""
    cols: list[F64] = []
    for crit, src, floor in FEATURES:
        res = criteria.get(crit)
        z = np.zeros(len(hypotheses))
        if res is not None and src in SUPPORT:
            raw = np.array(list(_supported(res, src, hypotheses).values()))
            logv = np.log(raw + floor)
            z = logv.max() - logv
        elif res is not None:
            vals = _values(res, src)
            raw = np.array([vals.get(h, np.nan) for h in hypotheses], dtype=float)
            if src == "mean_log":
                logv = raw
            else:
                logv = np.log(np.maximum(raw, 0.0) + floor) if floor > 0 else np.log(raw)
            if np.any(np.isfinite(logv)):
                worst = np.nanmax(np.where(np.isfinite(logv), logv, np.nan))
                logv = np.where(np.isfinite(logv), logv, worst)
                z = logv - logv.min()
        if crit == "heading" and src == "camera":
            informative = 1.0 if (res is not None and camera_decisive(res)) else 0.0
        elif src in SUPPORT:
            informative = 1.0 if res is not None and z.any() else 0.0
        else:
            informative = 1.0 if (res is not None and res.informative) else 0.0
        cols.append(z * informative)
        cols.append(z * (1.0 - informative))
    base = np.stack(cols, axis=1)
    ctx = scene_context(criteria)
    blocks = [base if i == ctx else np.zeros_like(base) for i in range(len(CONTEXTS))]
    return np.concatenate(blocks, axis=1)


@dataclass(frozen=True, slots=True)
class CombinerModel:
    """Weights of the combiner and the undecided threshold.

    Attributes
    ----------
    weights:
        One per :func:`feature_names` entry.
    threshold:
        The smallest confidence that is reported as decided.
    fitted_on:
        Free text: which scenes the weights were fitted on.
    calibration:
        Reliability table measured on held-out scenes: rows ``[low, high, count, accuracy]``.
    """

    weights: tuple[float, ...]
    threshold: float
    fitted_on: str = ""
    calibration: tuple[tuple[float, float, int, float], ...] = ()

    def named_weights(self) -> dict[str, float]:
        """Weights by feature name."""
        return dict(zip(feature_names(), self.weights, strict=True))

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "features": feature_names(),
            "weights": list(self.weights),
            "threshold": self.threshold,
            "fitted_on": self.fitted_on,
            "calibration": [list(r) for r in self.calibration],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CombinerModel:
        """Inverse of :meth:`to_json`; the feature list must match this version's."""
        if list(data.get("features", [])) != feature_names():
            msg = "combiner weights were fitted for other features"
            raise ValueError(msg)
        return cls(
            weights=tuple(float(w) for w in data["weights"]),
            threshold=float(data["threshold"]),
            fitted_on=str(data.get("fitted_on", "")),
            calibration=tuple(
                (float(r[0]), float(r[1]), int(r[2]), float(r[3]))
                for r in data.get("calibration", [])
            ),
        )


def default_model() -> CombinerModel:
    """The shipped model (``bgrerun/core/combiner.json``)."""
    text = resources.files("bgrerun.core").joinpath("combiner.json").read_text(encoding="utf-8")
    return CombinerModel.from_json(json.loads(text))


def probabilities(features: F64, weights: F64) -> F64:
    """Softmax over hypotheses of ``-features @ weights``."""
    logit = -(features @ weights)
    logit -= logit.max()
    p = np.exp(logit)
    return np.asarray(p / p.sum(), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Verdict:
    """The combined decision.

    Attributes
    ----------
    background:
        The background's representative segment, or ``None`` when undecided.
    decided:
        Whether a background is named.
    confidence:
        Probability that the pick is right (calibrated on simulation).
    pick:
        The most probable hypothesis, also when undecided.
    probabilities:
        Per hypothesis.
    method:
        ``combiner``, ``static-camera`` or ``single-body``.
    reasons:
        What the decision rests on, or why it is undecided.
    """

    background: str | None
    decided: bool
    confidence: float
    pick: str | None
    probabilities: dict[str, float]
    method: str
    reasons: tuple[str, ...] = field(default=())


def combine(
    criteria: dict[str, CriterionResult], hypotheses: list[str], model: CombinerModel
) -> Verdict:
    """Combine the criteria into a verdict with the model's weights."""
    feats = feature_matrix(criteria, hypotheses)
    p = probabilities(feats, np.asarray(model.weights, dtype=float))
    i = int(np.argmax(p))
    pick = hypotheses[i]
    conf = float(p[i])
    probs = {h: float(v) for h, v in zip(hypotheses, p, strict=True)}
    informative = [c for c, r in criteria.items() if r.informative]
    reasons: list[str] = []
    agree = [c for c in informative if criteria[c].background == pick]
    ctx = scene_context(criteria)
    if ctx > 0:
        # a camera that obeys heading does so in the true background's frame only
        cams = _camera_residuals(criteria["heading"])
        if cams and min(cams, key=cams.__getitem__) == pick:
            agree.append("the camera's own heading")
            informative.append("camera heading")
        # ... and where it turns while obeying it, no other frame explains it as well
        turns = _supported(criteria["heading"], "camera_turn", hypotheses)
        others = max((t for h, t in turns.items() if h != pick), default=0.0)
        if turns.get(pick, 0.0) >= others + TURN_SUPPORT_DEG:
            agree.append(f"the camera turning {turns[pick]:.0f} degrees while it obeys "
                         "heading")
            informative.append("camera turn")
    disagree = [c for c in informative
                if c in criteria and criteria[c].background not in (None, pick)]
    if agree:
        reasons.append("supported by " + ", ".join(agree))
    if disagree:
        reasons.append("contradicted by " + ", ".join(
            f"{c} ({criteria[c].background})" for c in disagree))
    decided = True
    if not informative:
        reasons.append("no criterion is informative in this scene")
        decided = False
    elif not agree:
        reasons.append(f"no informative criterion picks {pick}: the criteria disagree")
        decided = False
    elif conf < model.threshold:
        reasons.append(f"confidence {conf:.2f} is below the decision threshold "
                       f"{model.threshold:.2f}")
        decided = False
    return Verdict(
        background=pick if decided else None, decided=decided, confidence=conf, pick=pick,
        probabilities=probs, method="combiner", reasons=tuple(reasons),
    )
