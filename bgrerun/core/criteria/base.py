"""Result types shared by the criteria, and small numeric helpers.

Every criterion scores each (hypothesis ``h``, segment ``k``) pair into a
:class:`PairScore`, then aggregates the pairs of each hypothesis into one score
(lower is better for every criterion) in a :class:`CriterionResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bgrerun.core.numerics import minimize_bounded

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Curve:
    """A criterion's value over the relative scale.

    Attributes
    ----------
    log_m:
        ``(G,)`` natural log of the normalised relative scale (the search grid).
    value:
        ``(G,)`` criterion value at each grid point.
    to_raw:
        Multiply ``exp(log_m)`` by this to get the relative scale in recording units.
    """

    log_m: F64
    value: F64
    to_raw: float

    @property
    def m_raw(self) -> F64:
        """``(G,)`` the grid as relative scales in the recording's units."""
        return np.asarray(np.exp(self.log_m) * self.to_raw, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Histogram:
    """Heading candidates of relative scale, binned in ``log m`` (recording units)."""

    edges_log_m: F64
    counts: F64
    samples: int
    attempts: int


@dataclass(frozen=True, eq=False)
class PairScore:
    """One criterion's verdict on one (hypothesis, segment) pair.

    Attributes
    ----------
    value:
        The pair's score (lower: ``k`` moves more simply seen from ``h``).
    m:
        The relative scale chosen by this criterion, in the recording's units, or ``None``
        (criteria that need no scale).
    informative:
        Whether this pair can tell anything (optimum inside the search range, enough motion).
    reasons:
        Why not informative, in words.
    curve:
        The value over ``m``, when the criterion has one.
    histogram:
        Heading candidates, for the heading criterion.
    detail:
        Extra numbers for the JSON (per criterion).
    """

    value: float
    m: float | None = None
    informative: bool = True
    reasons: tuple[str, ...] = ()
    curve: Curve | None = None
    histogram: Histogram | None = None
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class CriterionResult:
    """One criterion over every hypothesis.

    Attributes
    ----------
    name:
        ``independence``, ``heading``, ``planarity``, ``rotation_independence`` or ``rank``.
    scores:
        Per hypothesis, the aggregated score (lower is better).
    background:
        The hypothesis this criterion picks, or ``None`` when it is not informative.
    informative:
        Whether this criterion can tell anything in this scene.
    margin:
        How clearly the pick beats the runner-up: ``log(score_2 / score_1)`` (>= 0).
    reasons:
        What made it degenerate, in words.
    pairs:
        Every (hypothesis, segment) pair's score.
    extra:
        Additional per-hypothesis numbers (e.g. the paper's measure next to ours).
    """

    name: str
    scores: dict[str, float]
    background: str | None
    informative: bool
    margin: float
    reasons: tuple[str, ...]
    pairs: dict[tuple[str, str], PairScore]
    extra: dict[str, dict[str, float]] = field(default_factory=dict)


def dips(values: F64, *, floor: float, min_ratio: float = 1.5) -> list[tuple[int, float]]:
    """Local minima of a curve that are real dips, with their prominence ratio.

    A local minimum ``i`` is a dip when the curve rises on both sides of it, somewhere
    before the ends, to at least ``min_ratio`` times its value (``floor`` added to both, so
    that noise on a flat curve near zero is not a dip). The ends of the ``log m`` range are
    asymptotes (``m -> 0`` gives the camera path itself, ``m -> inf`` the camera seen from
    the object) and never count.

    Returns ``[(index, ratio), ...]``.
    """
    v = np.where(np.isfinite(values), values, np.inf)
    n = v.shape[0]
    if n < 3:
        return []
    inner = np.arange(1, n - 1)
    is_min = (v[inner] <= v[inner - 1]) & (v[inner] < v[inner + 1]) & np.isfinite(v[inner])
    fin = np.where(np.isfinite(v), v, -np.inf)
    left_max = np.maximum.accumulate(fin)
    right_max = np.maximum.accumulate(fin[::-1])[::-1]
    out: list[tuple[int, float]] = []
    for i in inner[is_min]:
        lo = min(left_max[i - 1], right_max[i + 1])
        ratio = float((lo + floor) / (v[i] + floor))
        if ratio >= min_ratio:
            out.append((int(i), ratio))
    return out


def bounded_refine(
    func: Callable[[float], float],
    grid: F64,
    values: F64,
    *,
    floor: float,
    span: int = 1,
    min_ratio: float = 1.5,
    refine: bool = True,
) -> tuple[float, float, bool, float]:
    """Refine the deepest dip of a curve over ``log m`` with bounded Brent.

    Parameters
    ----------
    func:
        Objective of ``log m``.
    grid, values:
        The grid and the objective on it.
    floor:
        The criterion's noise floor (see :func:`dips`).
    span:
        Grid steps on each side of the minimum that bound the refinement.
    min_ratio:
        How much the curve must rise on both sides of a dip.
    refine:
        Refine with Brent (else the grid point is returned).

    Returns
    -------
    (log_m, value, on_bound, ratio):
        The refined minimiser and its value; when the curve has no dip, its global minimum
        (often on an end of the range) with ``on_bound`` true: the criterion then says
        nothing about ``m``. ``ratio`` is the dip's prominence (see :func:`dips`; 1 when
        there is no dip).
    """
    finite = np.isfinite(values)
    if not np.any(finite):
        return float(grid[len(grid) // 2]), float("inf"), True, 1.0
    v = np.where(finite, values, np.inf)
    found = dips(v, floor=floor, min_ratio=min_ratio)
    if found:
        i, ratio = min(found, key=lambda jr: v[jr[0]])
        on_bound = False
    else:
        i = int(np.argmin(v))
        on_bound = True
        ratio = 1.0
    lo = grid[max(i - span, 0)]
    hi = grid[min(i + span, len(grid) - 1)]
    best_x, best_v = float(grid[i]), float(v[i])
    if refine and hi > lo:
        rx, rf = minimize_bounded(func, float(lo), float(hi), xatol=1e-4)
        if np.isfinite(rf) and rf < best_v:
            best_x, best_v = rx, rf
    return best_x, best_v, on_bound, ratio


def margin_of(scores: dict[str, float], *, floor: float) -> tuple[str | None, float]:
    """The best (lowest) hypothesis and ``log((s2 + floor) / (s1 + floor))``."""
    finite = {h: s for h, s in scores.items() if np.isfinite(s)}
    if not finite:
        return None, 0.0
    order = sorted(finite, key=lambda h: finite[h])
    best = order[0]
    if len(order) < 2:
        return best, 0.0
    s1, s2 = finite[order[0]], finite[order[1]]
    return best, float(np.log((s2 + floor) / (s1 + floor)))


def rv_coefficient(sxy: F64, sxx: F64, syy: F64) -> F64:
    """RV coefficient from (stacks of) 3x3 cross- and auto-covariances, in ``[0, 1]``.

    ``RV = tr(S_xy S_yx) / sqrt(tr(S_xx^2) tr(S_yy^2))``; works on ``(..., 3, 3)``.
    """
    num = np.einsum("...ij,...ij->...", sxy, sxy)
    den = np.sqrt(np.einsum("...ij,...ij->...", sxx, sxx) * np.einsum("...ij,...ij->...", syy, syy))
    return np.asarray(num / np.maximum(den, 1e-300), dtype=np.float64)


def centred_cov(x: F64, y: F64) -> F64:
    """Cross-covariance ``(3, 3)`` of centred ``x`` and ``y`` ``(M, 3)``."""
    n = max(x.shape[0], 1)
    return np.asarray((x.T @ y) / n - np.outer(x.sum(axis=0) / n, y.sum(axis=0) / n),
                      dtype=np.float64)
