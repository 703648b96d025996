"""Criterion 5: rank (the paper's future work).

Under a wrong background, linear paths look planar and planar ones 3-D, and rotations
about one axis gain the other two: the background gives the lowest overall rank of the
other motions. The rank of a motion is measured as the effective rank
``exp(entropy(lambda / sum lambda))`` (between 1 and 3) of

- the path's scatter matrix, minimised over ``m`` (the same quadratic ``S(m)`` as planarity);
- the second moment of the segment's angular velocities (no scale needed).

The pair's score is the sum of the two (a rotation slower than 2 deg/s has rank 0); per
hypothesis the mean over segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bgrerun.core.criteria.base import (
    F64,
    CriterionResult,
    Feature,
    JsonValue,
    PairContext,
    PairScore,
    bounded_refine,
    margin_of,
    own_scores,
)
from bgrerun.core.criteria.planarity import scatter, split_cov
from bgrerun.core.family import Moments, PairFamily

NAME = "rank"
FLOOR = 0.05
#: Rotations slower than this (RMS, degrees per second) have rank 0.
MIN_RATE_DEG_S = 2.0


@dataclass(frozen=True, slots=True)
class RankDetail:
    """One pair's two ranks (their sum is the score): the path's effective rank at its best
    ``m`` and the rotation's (0 for a segment that does not rotate)."""

    path_rank: float
    rotation_rank: float

    def to_json(self) -> dict[str, JsonValue]:
        """The pair's JSON keys."""
        return {"path_rank": self.path_rank, "rotation_rank": self.rotation_rank}


def effective_rank(s: F64) -> F64:
    """Effective rank of (a stack of) symmetric PSD 3x3 matrices, in ``[1, 3]``."""
    ev = np.maximum(np.linalg.eigvalsh(s), 0.0)
    p = ev / np.maximum(ev.sum(axis=-1, keepdims=True), 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        ent = -np.where(p > 0, p * np.log(p), 0.0).sum(axis=-1)
    return np.asarray(np.exp(ent), dtype=np.float64)


def score_moments(pos: Moments, rot: Moments, frames: int, grid: F64, to_raw: float, *,
                  refine: bool = True) -> PairScore:
    """Rank from the moments of the positions ``[t, u]`` (over ``frames`` frames) and of the
    angular velocities ``[omega_h, omega_o]``."""
    if frames < 8:
        return PairScore(value=float("nan"), informative=False, reasons=("too few frames",))
    s_oo = rot.second()[3:, 3:]
    rate = float(np.rad2deg(np.sqrt(np.trace(s_oo)))) if rot.count else 0.0
    return score_cov(*split_cov(pos), count=rot.count, s_oo=s_oo, rate=rate, grid=grid,
                     to_raw=to_raw, refine=refine)


def score_cov(ctt: F64, ctu: F64, cuu: F64, *, count: int, s_oo: F64, rate: float, grid: F64,
              to_raw: float, refine: bool = True) -> PairScore:
    """Rank from the centred position covariances and the object's angular velocities'
    count, second moment ``(3, 3)`` (about 0) and RMS rate (degrees per second)."""
    er = effective_rank(scatter(ctt, ctu, cuu, grid))

    def f(lm: float) -> float:
        return float(effective_rank(scatter(ctt, ctu, cuu, np.array([lm])))[0])

    lm, pos_rank, on_bound, _ = bounded_refine(f, grid, er, floor=0.0, min_ratio=1.05,
                                               refine=refine)
    if count < 5:
        rot_rank = 2.0
    elif rate < MIN_RATE_DEG_S:
        # no rotation at all: rank 0 (the effective rank of pure noise would be 3)
        rot_rank = 0.0
    else:
        rot_rank = float(effective_rank(s_oo[None])[0])
    reasons: tuple[str, ...] = ()
    if on_bound:
        reasons = ("the path's rank is lowest on the edge of the scale range",)
    return PairScore(value=pos_rank + rot_rank, m=float(np.exp(lm) * to_raw),
                     informative=not on_bound, reasons=reasons,
                     detail=RankDetail(path_rank=pos_rank, rotation_rank=rot_rank))


def score_pair(fam: PairFamily, grid: F64, *, refine: bool = True) -> PairScore:
    """Effective rank of ``fam.k``'s path and rotation under hypothesis ``fam.h`` (from the
    family's moments over all its frames, :meth:`PairFamily.moments`)."""
    mo = fam.moments()
    return score_moments(mo.pos[0], mo.rot[0], fam.frames, grid, fam.to_raw, refine=refine)


def score_prefixes(fam: PairFamily, ns: tuple[int, ...], grid: F64) -> list[PairScore]:
    """:func:`score_pair` (quick) on the first ``n`` frames for every ``n`` of ``ns``, from
    running sums."""
    mo = fam.moments(ns)
    return [score_moments(p, r, n, grid, fam.to_raw, refine=False)
            for n, p, r in zip(mo.frames, mo.pos, mo.rot, strict=True)]


def aggregate(pairs: dict[tuple[str, str], PairScore], hypotheses: list[str]) -> CriterionResult:
    """Per hypothesis: the mean (path rank + rotation rank) over its segments, minus 1 (so
    0 is a segment that moves along a line without rotating)."""
    scores: dict[str, float] = {}
    for h in hypotheses:
        own = [p.value for (hh, _), p in pairs.items() if hh == h and np.isfinite(p.value)]
        scores[h] = float(np.mean(own)) - 1.0 if own else float("nan")
    best, margin = margin_of(scores, floor=FLOOR)
    return CriterionResult(
        name=NAME, scores=scores, background=best, informative=best is not None,
        margin=margin, reasons=(), pairs=pairs,
    )


class Rank:
    """The rank criterion (:class:`bgrerun.core.criteria.base.Criterion`)."""

    name = NAME
    section = "the paper's future work"
    description = "effective rank of paths and rotations"
    needs_scale = True
    scale = False
    features = (Feature("scores", FLOOR, own_scores),)

    def score(self, fam: PairFamily, ctx: PairContext) -> PairScore:
        """:func:`score_pair` on the scorer's grid."""
        return score_pair(fam, ctx.grid, refine=not ctx.quick)

    def score_prefixes(self, fam: PairFamily, ns: tuple[int, ...],
                       ctx: PairContext) -> list[PairScore]:
        """:func:`score_prefixes` on the scorer's grid."""
        return score_prefixes(fam, ns, ctx.grid)

    def aggregate(self, pairs: dict[tuple[str, str], PairScore],
                  hypotheses: list[str]) -> CriterionResult:
        """:func:`aggregate`."""
        return aggregate(pairs, hypotheses)


CRITERION = Rank()
