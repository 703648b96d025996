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

from bgrerun.core.criteria import heading, registry
from bgrerun.core.criteria.base import F64, CriterionResult, Feature
from bgrerun.core.criteria.heading import (
    CAMERA_DECISIVE,
    HEADING_CAMERA,
    camera_decisive,
    camera_residuals,
    supported_turn,
)

__all__ = [
    "APART_RATIO",
    "CAMERA_DECISIVE",
    "CONTEXTS",
    "FORWARD",
    "HEADING_CAMERA",
    "TURN_SUPPORT_DEG",
    "CombinerModel",
    "Verdict",
    "camera_decisive",
    "camera_tells_apart",
    "combine",
    "default_model",
    "feature_matrix",
    "feature_names",
    "features",
    "probabilities",
    "scene_context",
]


def features() -> tuple[tuple[str, Feature], ...]:
    """Each input of the combiner: ``(criterion, feature)``, in the order of the weights
    (every registered criterion's :attr:`~bgrerun.core.criteria.base.Criterion.features`).
    Lower is better, except for support features (:attr:`Feature.support`: the degrees the
    camera turns in a hypothesis' frame while it obeys heading clearly there)."""
    return tuple((c.name, f) for c in registry() for f in c.features)


#: The scene context the weights depend on, from the camera's own motion: a *free* camera
#: (hand-held, following), a camera that obeys heading in some hypothesis' frame while
#: moving sideways (an orbit, a dolly), and one that obeys heading while looking where it
#: goes (a vehicle's camera). On vehicles the other road users drive along the same roads
#: and turn together with the camera, so independence, rotation and rank mislead there: each
#: context has weights of its own.
CONTEXTS: tuple[str, ...] = ("free camera", "sideways heading camera", "vehicle camera")
#: A camera obeys heading when its residual in the best hypothesis' frame is below
#: :data:`HEADING_CAMERA`, and decides between hypotheses when it obeys heading more
#: clearly than :data:`CAMERA_DECISIVE` in one frame and not in another (both defined with
#: the heading criterion, :mod:`bgrerun.core.criteria.heading`). It looks where it goes
#: when its travel is within about 45 degrees of its axis (``|cos|`` above this).
FORWARD = 0.7


def scene_context(criteria: dict[str, CriterionResult]) -> int:
    """Index into :data:`CONTEXTS` for a scene."""
    res = criteria.get(heading.NAME)
    cams = camera_residuals(res)
    ex = heading.extra_of(res)
    if ex is None or not cams:
        return 0
    best = min(cams, key=cams.__getitem__)
    if cams[best] >= HEADING_CAMERA:
        return 0
    forward = ex.camera_forward.get(best, 0.0)
    return 2 if np.isfinite(forward) and forward > FORWARD else 1


#: The camera's turn backs a pick (in the verdict's reasons) when it turns this many
#: degrees more in the pick's frame, obeying heading clearly, than in any other.
TURN_SUPPORT_DEG = 10.0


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
    cams = camera_residuals(res)
    if a not in cams or b not in cams:
        return False
    lo, hi = sorted((cams[a], cams[b]))
    return lo < CAMERA_DECISIVE and hi >= max(HEADING_CAMERA, APART_RATIO * lo)


def feature_names() -> list[str]:
    """Names of the model's inputs, ``<criterion>.<source>.<informative|degenerate>`` per
    scene context."""
    out: list[str] = []
    for ctx in CONTEXTS:
        for crit, feat in features():
            out.append(f"{crit}.{feat.source}.informative [{ctx}]")
            out.append(f"{crit}.{feat.source}.degenerate [{ctx}]")
    return out


def feature_matrix(criteria: dict[str, CriterionResult], hypotheses: list[str]) -> F64:
    """``(H, F)`` features: per hypothesis, how much worse than the best on each feature,
    in the columns of the scene's context (the other context's columns are 0)."""
    cols: list[F64] = []
    for crit, feat in features():
        res = criteria.get(crit)
        floor = feat.floor
        z = np.zeros(len(hypotheses))
        if res is not None and feat.support:
            vals = feat.values(res, hypotheses)
            raw = np.array([vals.get(h, 0.0) for h in hypotheses], dtype=float)
            logv = np.log(raw + floor)
            z = logv.max() - logv
        elif res is not None:
            vals = feat.values(res, hypotheses)
            raw = np.array([vals.get(h, np.nan) for h in hypotheses], dtype=float)
            if not feat.log:
                logv = raw
            else:
                logv = np.log(np.maximum(raw, 0.0) + floor) if floor > 0 else np.log(raw)
            if np.any(np.isfinite(logv)):
                worst = np.nanmax(np.where(np.isfinite(logv), logv, np.nan))
                logv = np.where(np.isfinite(logv), logv, worst)
                z = logv - logv.min()
        if res is None:
            informative = 0.0
        elif feat.informative is not None:
            informative = 1.0 if feat.informative(res) else 0.0
        elif feat.support:
            informative = 1.0 if z.any() else 0.0
        else:
            informative = 1.0 if res.informative else 0.0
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
    features:
        The :func:`feature_names` the weights are for (default: those of the criteria
        registered when the model is made).
    """

    weights: tuple[float, ...]
    threshold: float
    fitted_on: str = ""
    calibration: tuple[tuple[float, float, int, float], ...] = ()
    features: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.features:
            object.__setattr__(self, "features", tuple(feature_names()))
        if len(self.features) != len(self.weights):
            msg = f"{len(self.weights)} combiner weights for {len(self.features)} features"
            raise ValueError(msg)

    def named_weights(self) -> dict[str, float]:
        """Weights by feature name."""
        return dict(zip(self.features, self.weights, strict=True))

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "features": list(self.features),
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
            features=tuple(str(f) for f in data["features"]),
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
    """Combine the criteria into a verdict with the model's weights.

    Raises ``ValueError`` when the model's weights are for other features than the
    registered criteria's (a criterion added without refitting the combiner)."""
    if model.features != tuple(feature_names()):
        msg = "the combiner's weights are for other features than the registered criteria's"
        raise ValueError(msg)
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
        cams = camera_residuals(criteria[heading.NAME])
        if cams and min(cams, key=cams.__getitem__) == pick:
            agree.append("the camera's own heading")
            informative.append("camera heading")
        # ... and where it turns while obeying it, no other frame explains it as well
        turns = supported_turn(criteria[heading.NAME], hypotheses)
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
