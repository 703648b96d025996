"""Criterion 3: planarity of the object paths (paper 3.3), symmetric.

Ground-bound motion is planar. Non-planarity of a path is ``lambda3 / lambda2`` of its
scatter matrix (eigenvalues descending). The scatter of ``x(m) = t - m u`` is quadratic in
``m``: ``S(m) = S_tt - m (S_tu + S_ut) + m^2 S_uu``, so the whole grid is one batched
3x3 eigenvalue call. Initialisation: the plane fit linear in ``(n, m n)``, the smallest
right singular vector of the centred ``[t, -u]``; then bounded refinement.

Per hypothesis the paper takes the MAX over segments; the smallest max wins (Table 2).
Symmetric: with one moving object it cannot decide, and objects on parallel planes see
each other as planar too. Both cases are detected and reported.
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
)
from bgrerun.core.family import LOG_M_RANGE, Moments, PairFamily
from bgrerun.core.numerics import minimize_bounded

NAME = "planarity"
FLOOR = 1e-3
#: Noise floor of a dip in the non-planarity curve.
DIP_FLOOR = 1e-4
#: A path whose non-planarity stays below this is called planar.
PLANAR = 0.02
#: Plane normals closer than this (degrees) count as parallel.
PARALLEL_DEG = 12.0


@dataclass(frozen=True, slots=True)
class PlanarityDetail:
    """One pair's numbers beside its score.

    Attributes
    ----------
    nonplanarity:
        ``lambda3 / lambda2`` at the best ``m`` (the score).
    normal:
        The path's plane normal there (the hypothesis' frame).
    linearity:
        ``lambda2 / lambda1`` there (near 0: a line, every plane through it fits).
    dip_ratio:
        How clearly the curve dips (:func:`bgrerun.core.criteria.base.dips`).
    svd_init_m:
        The linear plane fit's ``m`` (recording units), ``None`` when not usable.
    linearity_curve:
        ``lambda2 / lambda1`` over ``m`` (for the report; not in the JSON).
    """

    nonplanarity: float
    normal: tuple[float, float, float]
    linearity: float
    dip_ratio: float
    svd_init_m: float | None
    linearity_curve: Curve

    def to_json(self) -> dict[str, JsonValue]:
        """The pair's JSON keys."""
        return {"nonplanarity": self.nonplanarity, "normal": list(self.normal),
                "linearity": self.linearity, "dip_ratio": self.dip_ratio,
                "svd_init_m": self.svd_init_m}


@dataclass(frozen=True, slots=True)
class PlanarityExtra:
    """Per hypothesis, the mean over segments of ``log(nonplanarity + FLOOR)``."""

    mean_log: dict[str, float]

    def to_json(self) -> dict[str, dict[str, float]]:
        """The criterion's JSON ``extra``."""
        return {"mean_log": self.mean_log}


def detail_of(p: PairScore) -> PlanarityDetail | None:
    """``p``'s detail, when ``p`` is a planarity pair that was scored."""
    return p.detail if isinstance(p.detail, PlanarityDetail) else None


def scatter(ctt: F64, ctu: F64, cuu: F64, log_m: F64) -> F64:
    """``S(m)`` ``(G, 3, 3)`` for a grid of ``log m``."""
    m = np.exp(log_m)[:, None, None]
    return np.asarray(ctt[None] - m * (ctu + ctu.T)[None] + m * m * cuu[None], dtype=np.float64)


def _nonplanarity(s: F64) -> tuple[F64, F64]:
    ev = np.linalg.eigvalsh(s)  # ascending
    ev = np.maximum(ev, 0.0)
    ratio = ev[:, 0] / np.maximum(ev[:, 1], 1e-300)
    linearity = ev[:, 1] / np.maximum(ev[:, 2], 1e-300)
    return ratio, linearity


def covariances(fam: PairFamily) -> tuple[F64, F64, F64]:
    """Centred ``S_tt``, ``S_tu``, ``S_uu`` of the pair (``3x3`` each), from the family's
    moments over all its frames (computed once per family, shared with rank and the
    velocity criteria)."""
    return split_cov(fam.moments().pos[0])


def split_cov(pos: Moments) -> tuple[F64, F64, F64]:
    """``S_tt``, ``S_tu``, ``S_uu`` from the moments of ``[t, u]``."""
    c = pos.cov()
    return c[:3, :3], c[:3, 3:], c[3:, 3:]


def svd_init(ctt: F64, ctu: F64, cuu: F64) -> float | None:
    """``log m0`` from the plane fit linear in ``(n, m n)``: the smallest right singular
    vector of the centred ``[t, -u]`` (here from its 6x6 scatter), or ``None`` if not usable."""
    big = np.block([[ctt, -ctu], [-ctu.T, cuu]])
    try:
        _, vecs = np.linalg.eigh(big)
    except np.linalg.LinAlgError:
        return None
    v = vecs[:, 0]
    n1, n2 = v[:3], v[3:]
    den = float(n1 @ n1)
    if den < 1e-12:
        return None
    m0 = float(n2 @ n1) / den
    if m0 <= 0 or not np.isfinite(m0):
        return None
    lm = float(np.log(m0))
    if not LOG_M_RANGE[0] < lm < LOG_M_RANGE[1]:
        return None
    return lm


def score_pair(fam: PairFamily, grid: F64, *, refine: bool = True) -> PairScore:
    """Non-planarity of ``fam.k``'s path under hypothesis ``fam.h``, minimised over ``m``."""
    if fam.frames < 8:
        return PairScore(value=float("nan"), informative=False, reasons=("too few frames",))
    return score_cov(*covariances(fam), grid, fam.to_raw, refine=refine)


def score_prefixes(fam: PairFamily, ns: tuple[int, ...], grid: F64) -> list[PairScore]:
    """:func:`score_pair` (quick) on the first ``n`` frames for every ``n`` of ``ns``, from
    running sums."""
    mo = fam.moments(ns)
    return [score_moments(p, n, grid, fam.to_raw, refine=False)
            for n, p in zip(mo.frames, mo.pos, strict=True)]


def score_moments(pos: Moments, frames: int, grid: F64, to_raw: float, *,
                  refine: bool = True) -> PairScore:
    """Planarity from the moments of the positions ``[t, u]`` over ``frames`` frames."""
    if frames < 8:
        return PairScore(value=float("nan"), informative=False, reasons=("too few frames",))
    return score_cov(*split_cov(pos), grid, to_raw, refine=refine)


def score_cov(ctt: F64, ctu: F64, cuu: F64, grid: F64, to_raw: float, *,
              refine: bool = True) -> PairScore:
    """Planarity from the centred position covariances ``S_tt``, ``S_tu``, ``S_uu``."""
    s = scatter(ctt, ctu, cuu, grid)
    ratio, linearity = _nonplanarity(s)

    def f(lm: float) -> float:
        return float(_nonplanarity(scatter(ctt, ctu, cuu, np.array([lm])))[0][0])

    lm, val, on_bound, dip = bounded_refine(f, grid, ratio, floor=DIP_FLOOR, refine=refine)
    lm0 = svd_init(ctt, ctu, cuu)
    step = float(grid[1] - grid[0])
    if refine and lm0 is not None and not on_bound and abs(lm0 - lm) <= 3 * step:
        rx, rf = minimize_bounded(f, lm0 - 2 * step, lm0 + 2 * step, xatol=1e-5)
        if np.isfinite(rf) and rf < val:
            lm, val = rx, rf
    s_best = scatter(ctt, ctu, cuu, np.array([lm]))[0]
    w, vecs = np.linalg.eigh(s_best)
    normal = vecs[:, 0]
    lin = float(max(w[1], 0.0) / max(w[2], 1e-300))
    reasons: list[str] = []
    if on_bound:
        reasons.append("non-planarity is lowest on the edge of the scale range")
    if lin < 1e-3:
        reasons.append("the path is a line: every plane through it fits")
    return PairScore(
        value=val,
        m=float(np.exp(lm) * to_raw),
        informative=not on_bound and lin >= 1e-3,
        reasons=tuple(reasons),
        curve=Curve(log_m=grid, value=ratio, to_raw=to_raw),
        detail=PlanarityDetail(
            nonplanarity=val, normal=(float(normal[0]), float(normal[1]), float(normal[2])),
            linearity=lin, dip_ratio=dip,
            svd_init_m=None if lm0 is None else float(np.exp(lm0) * to_raw),
            linearity_curve=Curve(log_m=grid, value=linearity, to_raw=to_raw)),
    )


def aggregate(pairs: dict[tuple[str, str], PairScore], hypotheses: list[str]) -> CriterionResult:
    """Per hypothesis: the MAX non-planarity over its segments (paper Table 2)."""
    scores: dict[str, float] = {}
    mean_log: dict[str, float] = {}
    for h in hypotheses:
        own = [p.value for (hh, _), p in pairs.items() if hh == h and np.isfinite(p.value)]
        scores[h] = float(np.max(own)) if own else float("nan")
        mean_log[h] = float(np.mean(np.log(np.asarray(own) + FLOOR))) if own else float("nan")
    best, margin = margin_of(scores, floor=FLOOR)
    reasons: list[str] = []
    informative = best is not None
    if len(hypotheses) == 2:
        reasons.append("one moving object: planarity is symmetric and cannot decide")
        informative = False
    if best is not None and informative:
        normals = [np.asarray(d.normal) for (hh, _), p in pairs.items()
                   if hh == best and np.isfinite(p.value) and p.value < PLANAR
                   and (d := detail_of(p)) is not None]
        if len(normals) >= len(hypotheses) - 1 and len(normals) >= 2:
            cosines = [abs(float(normals[0] @ n)) for n in normals[1:]]
            if min(cosines) > np.cos(np.deg2rad(PARALLEL_DEG)):
                reasons.append("all motion on parallel planes: the objects see each other "
                               "as planar too")
                informative = False
        if all(np.isfinite(v) and v > 10 * PLANAR for v in scores.values()):
            reasons.append("no hypothesis makes the motion planar")
            informative = False
    return CriterionResult(
        name=NAME, scores=scores, background=best if informative else None,
        informative=informative, margin=margin, reasons=tuple(reasons), pairs=pairs,
        extra=PlanarityExtra(mean_log=mean_log),
    )


def _mean_log(res: CriterionResult, hypotheses: Sequence[str]) -> Mapping[str, float]:
    return res.extra.mean_log if isinstance(res.extra, PlanarityExtra) else {}


class Planarity:
    """The planarity criterion (:class:`bgrerun.core.criteria.base.Criterion`)."""

    name = NAME
    section = "paper 3.3"
    description = "lambda3 / lambda2 of the path"
    needs_scale = True
    scale = True
    features = (Feature("scores", FLOOR, own_scores),
                Feature("mean_log", 0.0, _mean_log, log=False))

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


CRITERION = Planarity()


def table(result: CriterionResult, names: list[str]) -> list[list[float | None]]:
    """The paper's Table 2: row = hypothesis, column = segment, ``None`` on the diagonal."""
    out: list[list[float | None]] = []
    for h in names:
        row: list[float | None] = []
        for k in names:
            p = result.pairs.get((h, k))
            row.append(None if p is None or not np.isfinite(p.value) else float(p.value))
        out.append(row)
    return out
