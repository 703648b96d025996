"""Criterion 1: independence of the object's motion from the camera's (paper 3.1).

Under the true background and the true relative scale, the object's path and the camera's
path are statistically independent; a wrong ``m`` or a wrong ``h`` couples them through the
shared term ``-R_o^T t_o`` (paper Eqs. 5-6).

Two measures, both minimised over ``m`` on the log grid and refined with bounded Brent:

- ``paper``: the paper's "classical correlation between the translation components",
  ``sum_a |pearson(x_a(m), t_a)|`` on positions, in ``[0, 3]`` (comparable with its
  Table 1);
- ``rv`` (the score): the rotation-invariant RV coefficient between the object's and the
  camera's *velocities*, in ``[0, 1]``. Smooth paths have few effective degrees of freedom,
  so position correlations are large by chance; velocities separate far better.

Both are quadratic forms in ``m`` of 3x3 covariances, so the whole grid costs nothing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bgrerun.core.criteria.base import (
    F64,
    CriterionResult,
    Curve,
    Feature,
    JsonValue,
    PairContext,
    PairScore,
    bounded_refine,
    margin_of,
    own_scores,
    rv_coefficient,
)
from bgrerun.core.family import Moments, PairFamily

NAME = "independence"
#: Added to the scores before taking log ratios in the margin.
FLOOR = 0.02
CENTRED = True
PAPER_FLOOR = 0.05


@dataclass(frozen=True, slots=True)
class IndependenceDetail:
    """One pair's numbers beside its score.

    Attributes
    ----------
    rv:
        The minimum velocity RV (the score).
    dip_ratio:
        How clearly the curve dips there (:func:`bgrerun.core.criteria.base.dips`).
    paper:
        The paper's measure ``sum_a |pearson|`` on positions at its own minimum.
    m_paper:
        Where that minimum lies (recording units).
    paper_on_bound:
        Whether it lies on the edge of the scale range.
    paper_curve:
        The paper's measure over ``m`` (for the report; not in the JSON).
    frames:
        Frames with velocities.
    """

    rv: float
    dip_ratio: float
    paper: float
    m_paper: float
    paper_on_bound: bool
    paper_curve: Curve
    frames: int

    def to_json(self) -> dict[str, JsonValue]:
        """The pair's JSON keys."""
        return {"rv": self.rv, "dip_ratio": self.dip_ratio, "paper": self.paper,
                "m_paper": self.m_paper, "paper_on_bound": self.paper_on_bound,
                "frames": self.frames}


@dataclass(frozen=True, slots=True)
class IndependenceExtra:
    """Per hypothesis, the paper's measure (mean over segments) next to the score."""

    paper: dict[str, float]

    def to_json(self) -> dict[str, dict[str, float]]:
        """The criterion's JSON ``extra``."""
        return {"paper": self.paper}


def detail_of(p: PairScore) -> IndependenceDetail | None:
    """``p``'s detail, when ``p`` is an independence pair that was scored."""
    return p.detail if isinstance(p.detail, IndependenceDetail) else None


def _rv_curve(saa: F64, sab: F64, sbb: F64, log_m: F64) -> F64:
    m = np.exp(log_m)[:, None, None]
    sxy = saa[None] - m * sab.T[None]
    sxx = saa[None] - m * (sab + sab.T)[None] + m * m * sbb[None]
    return rv_coefficient(sxy, sxx, saa[None])


def _paper_curve(ctt: F64, ctu: F64, cuu: F64, log_m: F64) -> F64:
    m = np.exp(log_m)[:, None]
    cov = ctt[None] - m * ctu[None]
    var = ctt[None] - 2.0 * m * ctu[None] + m * m * cuu[None]
    r = np.abs(cov) / np.sqrt(np.maximum(var * ctt[None], 1e-300))
    return np.asarray(r.sum(axis=1), dtype=np.float64)


def score_moments(vel: Moments, pos: Moments, grid: F64, to_raw: float, *,
                  refine: bool = True) -> PairScore:
    """Independence from a pair's sufficient statistics: the moments of the velocities
    ``[a, b]`` (over the frames with velocities) and of the positions ``[t, u]``."""
    if vel.count < 10:
        return _too_few()
    sv = vel.cov() if CENTRED else vel.second()
    sp = np.diagonal(pos.cov().reshape(2, 3, 2, 3), axis1=1, axis2=3)  # (2, 2, 3)
    return score_cov(sv[:3, :3], sv[:3, 3:], sv[3:, 3:], sp[0, 0], sp[0, 1], cuu=sp[1, 1],
                     count=vel.count, grid=grid, to_raw=to_raw, refine=refine)


def _too_few() -> PairScore:
    return PairScore(value=float("nan"), informative=False,
                     reasons=("too few frames with velocities",))


def score_cov(saa: F64, sab: F64, sbb: F64, ctt: F64, ctu: F64, *, cuu: F64, count: int,
              grid: F64, to_raw: float, refine: bool = True) -> PairScore:
    """Independence from the velocity covariances (``3x3``) and the per-axis position
    covariances (``3``) of ``t`` and ``u``."""
    reasons: list[str] = []
    rv = _rv_curve(saa, sab, sbb, grid)

    def f_rv(lm: float) -> float:
        return float(_rv_curve(saa, sab, sbb, np.array([lm]))[0])

    lm, val, on_bound, ratio = bounded_refine(f_rv, grid, rv, floor=FLOOR, refine=refine)
    # the paper's measure on positions
    paper = _paper_curve(ctt, ctu, cuu, grid)

    def f_paper(lmp: float) -> float:
        return float(_paper_curve(ctt, ctu, cuu, np.array([lmp]))[0])

    lmp, valp, bound_p, _ = bounded_refine(f_paper, grid, paper, floor=PAPER_FLOOR, refine=refine)
    if on_bound:
        reasons.append("velocity correlation is lowest on the edge of the scale range")
    return PairScore(
        value=val,
        m=float(np.exp(lm) * to_raw),
        informative=not on_bound,
        reasons=tuple(reasons),
        curve=Curve(log_m=grid, value=rv, to_raw=to_raw),
        detail=IndependenceDetail(
            rv=val,
            dip_ratio=ratio,
            paper=valp,
            m_paper=float(np.exp(lmp) * to_raw),
            paper_on_bound=bound_p,
            paper_curve=Curve(log_m=grid, value=paper, to_raw=to_raw),
            frames=count,
        ),
    )


def score_pair(fam: PairFamily, grid: F64, *, refine: bool = True) -> PairScore:
    """Independence of ``fam.k`` from the camera under hypothesis ``fam.h``: from the
    family's sufficient statistics over all its frames (:meth:`PairFamily.moments`, shared
    with planarity, rank and rotation)."""
    mo = fam.moments()
    return score_moments(mo.vel[0], mo.pos[0], grid, fam.to_raw, refine=refine)


def score_prefixes(fam: PairFamily, ns: tuple[int, ...], grid: F64) -> list[PairScore]:
    """:func:`score_pair` (quick) on the first ``n`` frames for every ``n`` of ``ns``, from
    running sums."""
    mo = fam.moments(ns)
    return [score_moments(v, p, grid, fam.to_raw, refine=False)
            for v, p in zip(mo.vel, mo.pos, strict=True)]


def aggregate(pairs: dict[tuple[str, str], PairScore], hypotheses: list[str]) -> CriterionResult:
    """Per hypothesis: the mean over its segments of the minimum velocity RV."""
    scores: dict[str, float] = {}
    paper: dict[str, float] = {}
    for h in hypotheses:
        own = [p for (hh, _), p in pairs.items() if hh == h and np.isfinite(p.value)]
        scores[h] = float(np.mean([p.value for p in own])) if own else float("nan")
        details = [d for d in map(detail_of, own) if d is not None]
        paper[h] = float(np.mean([d.paper for d in details])) if details else float("nan")
    best, margin = margin_of(scores, floor=FLOOR)
    reasons: list[str] = []
    interior = [p for p in pairs.values() if p.informative]
    if not interior:
        reasons.append("every minimum lies on the edge of the scale range")
    informative = best is not None and bool(interior)
    return CriterionResult(
        name=NAME, scores=scores, background=best if informative else None,
        informative=informative, margin=margin, reasons=tuple(reasons), pairs=pairs,
        extra=IndependenceExtra(paper=paper),
    )


def _paper(res: CriterionResult, hypotheses: Sequence[str]) -> Mapping[str, float]:
    return res.extra.paper if isinstance(res.extra, IndependenceExtra) else {}


class Independence:
    """The independence criterion (:class:`bgrerun.core.criteria.base.Criterion`)."""

    name = NAME
    section = "paper 3.1"
    description = "object vs camera velocities"
    needs_scale = True
    scale = True
    features = (Feature("scores", FLOOR, own_scores), Feature("paper", PAPER_FLOOR, _paper))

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


CRITERION = Independence()
