"""Criterion 4: rotation independence (the paper's future work), needs no scale.

Under the true background, the camera's and an object's angular velocities are
independent. Under a wrong hypothesis ``h`` (an object ``o`` taken as the world) every
rotation is seen relative to ``o``: the camera's angular velocity becomes about
``omega_c - omega_o`` and every other segment's carries ``-omega_o`` too, so they are
coupled. The measure is the RV coefficient between the camera's and the segment's
angular velocities (over a lag of a few frames, in ``h``'s frame), pooled over segments
by how much each rotates.
Beside it, ``energy``: the mean angular speed of the camera and the segments seen from ``h``
(the background is the frame in which everything turns least: under a wrong ``h`` every
other motion gains ``-omega_o``).

It fails when objects barely rotate (nothing to couple) and is weak when the camera and
the objects turn together (driving).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bgrerun.core.criteria.base import (
    F64,
    CriterionResult,
    Feature,
    JsonValue,
    PairContext,
    PairScore,
    margin_of,
    own_scores,
    rv_coefficient,
)
from bgrerun.core.family import Moments, PairFamily

NAME = "rotation_independence"
FLOOR = 0.02
#: Objects rotating slower than this (RMS, degrees per second) tell nothing.
MIN_RATE_DEG_S = 2.0
#: Floor of the rotation energy feature (degrees per second).
ENERGY_FLOOR = 0.5


@dataclass(frozen=True, slots=True)
class RotationDetail:
    """One pair's numbers beside its score: the RV (the score), the segment's and the
    camera's RMS rotation rates (degrees per second) and the two pieces of the RV
    (``||S_co||^2`` and ``||S_cc|| ||S_oo||``) that the aggregate pools."""

    rv: float
    rate_deg_s: float
    camera_rate_deg_s: float
    rv_num: float
    rv_den: float

    def to_json(self) -> dict[str, JsonValue]:
        """The pair's JSON keys."""
        return {"rv": self.rv, "rate_deg_s": self.rate_deg_s,
                "camera_rate_deg_s": self.camera_rate_deg_s, "rv_num": self.rv_num,
                "rv_den": self.rv_den}


@dataclass(frozen=True, slots=True)
class RotationExtra:
    """Per hypothesis, ``energy``: the mean angular speed of the segments plus the camera's
    (degrees per second) seen from it."""

    energy: dict[str, float]

    def to_json(self) -> dict[str, dict[str, float]]:
        """The criterion's JSON ``extra``."""
        return {"energy": self.energy}


def score_moments(rot: Moments) -> PairScore:
    """Rotation independence from the moments of ``[omega_h, omega_o]`` over the valid
    angular velocities."""
    if rot.count < 10:
        return _too_few()
    c = rot.cov()
    second = rot.second()
    return score_cov(c[:3, 3:], c[:3, :3], c[3:, 3:],
                     float(np.rad2deg(np.sqrt(np.trace(second[3:, 3:])))),
                     float(np.rad2deg(np.sqrt(np.trace(second[:3, :3])))))


def _too_few() -> PairScore:
    return PairScore(value=float("nan"), informative=False, reasons=("too few frames",))


def score_cov(s_co: F64, s_cc: F64, s_oo: F64, rate_o: float, rate_c: float) -> PairScore:
    """Rotation independence from the angular velocities' centred covariances (``3x3``)
    and the RMS rates (degrees per second) of the object and the camera."""
    rv = float(rv_coefficient(s_co, s_cc, s_oo))
    # the pieces of the RV, so that segments can be pooled by how much they rotate
    num = float(np.sum(s_co * s_co))
    den = float(np.sqrt(np.sum(s_cc * s_cc) * np.sum(s_oo * s_oo)))
    reasons: list[str] = []
    informative = True
    if rate_o < MIN_RATE_DEG_S:
        reasons.append(f"the segment rotates at only {rate_o:.1f} deg/s")
        informative = False
    if rate_c < MIN_RATE_DEG_S:
        reasons.append(f"the camera rotates at only {rate_c:.1f} deg/s")
        informative = False
    return PairScore(value=rv, informative=informative, reasons=tuple(reasons),
                     detail=RotationDetail(rv=rv, rate_deg_s=rate_o, camera_rate_deg_s=rate_c,
                                           rv_num=num, rv_den=den))


def score_pair(fam: PairFamily) -> PairScore:
    """Coupling of the camera's and ``fam.k``'s rotations under hypothesis ``fam.h``: from
    the moments of ``[omega_h, omega_o]`` over the valid angular velocities
    (:meth:`PairFamily.moments`, shared with the other criteria)."""
    return score_moments(fam.moments().rot[0])


def score_prefixes(fam: PairFamily, ns: tuple[int, ...]) -> list[PairScore]:
    """:func:`score_pair` on the first ``n`` frames for every ``n`` of ``ns``, from running
    sums."""
    return [score_moments(r) for r in fam.moments(ns).rot]


def aggregate(pairs: dict[tuple[str, str], PairScore], hypotheses: list[str]) -> CriterionResult:
    """Per hypothesis: the angular-velocity RV pooled over its segments.

    ``sum_k ||S_ck||^2 / sum_k ||S_cc|| ||S_kk||``: each segment counts by how much it
    rotates, so a segment that does not rotate (whose RV alone would be the correlation of
    noise) adds nothing. The per-pair RVs are in the pairs' details.
    """
    scores: dict[str, float] = {}
    energy: dict[str, float] = {}
    for h in hypotheses:
        mine = [p.detail for (hh, _), p in pairs.items()
                if hh == h and np.isfinite(p.value) and isinstance(p.detail, RotationDetail)]
        den = sum(d.rv_den for d in mine)
        scores[h] = (float(sum(d.rv_num for d in mine) / den)
                     if mine and den > 0 else float("nan"))
        energy[h] = (float(np.mean([d.rate_deg_s for d in mine])
                           + np.mean([d.camera_rate_deg_s for d in mine]))
                     if mine else float("nan"))
    best, margin = margin_of(scores, floor=FLOOR)
    reasons: list[str] = []
    moving = [p for p in pairs.values() if p.informative]
    if not moving:
        reasons.append("nothing rotates enough for rotation independence to tell")
    informative = best is not None and bool(moving)
    return CriterionResult(
        name=NAME, scores=scores, background=best if informative else None,
        informative=informative, margin=margin, reasons=tuple(reasons), pairs=pairs,
        extra=RotationExtra(energy=energy),
    )


def _energy(res: CriterionResult, hypotheses: Sequence[str]) -> Mapping[str, float]:
    return res.extra.energy if isinstance(res.extra, RotationExtra) else {}


class RotationIndependence:
    """The rotation independence criterion (:class:`bgrerun.core.criteria.base.Criterion`)."""

    name = NAME
    section = "the paper's future work"
    description = "camera vs object angular velocities"
    needs_scale = False
    scale = False
    features = (Feature("scores", FLOOR, own_scores),
                Feature("energy", ENERGY_FLOOR, _energy))

    def score(self, fam: PairFamily, ctx: PairContext) -> PairScore:
        """:func:`score_pair` (no scale, no grid)."""
        return score_pair(fam)

    def score_prefixes(self, fam: PairFamily, ns: tuple[int, ...],
                       ctx: PairContext) -> list[PairScore]:
        """:func:`score_prefixes`."""
        return score_prefixes(fam, ns)

    def aggregate(self, pairs: dict[tuple[str, str], PairScore],
                  hypotheses: list[str]) -> CriterionResult:
        """:func:`aggregate`."""
        return aggregate(pairs, hypotheses)


CRITERION = RotationIndependence()
