"""Result types shared by the criteria, and small numeric helpers.

Every criterion scores each (hypothesis ``h``, segment ``k``) pair into a
:class:`PairScore`, then aggregates the pairs of each hypothesis into one score
(lower is better for every criterion) in a :class:`CriterionResult`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bgrerun.core.numerics import minimize_bounded

if TYPE_CHECKING:
    from bgrerun.core.family import PairFamily

F64 = NDArray[np.float64]

#: What a detail's :meth:`PairDetail.to_json` gives: plain numbers (non-finite floats are
#: written as ``null`` by the analysis JSON), strings, flags and lists of numbers.
JsonValue = float | int | bool | str | None | list[float | None]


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


class PairDetail(Protocol):
    """A criterion's extra numbers about one pair (one dataclass per criterion)."""

    def to_json(self) -> dict[str, JsonValue]:
        """The detail's keys in the pair's analysis JSON entry (``bgrerun.analysis/1``)."""
        ...


class Extras(Protocol):
    """A criterion's additional per-hypothesis numbers (one dataclass per criterion)."""

    def to_json(self) -> dict[str, dict[str, float]]:
        """``{name: {hypothesis: value}}``, the criterion's ``extra`` in the analysis JSON."""
        ...


@dataclass(frozen=True, slots=True)
class ScaleEvidence:
    """A scale criterion's estimate of one pair's relative scale with its 90 % interval,
    from :func:`bgrerun.core.scale.scale_evidence` (recording units).

    Attributes
    ----------
    scale_m:
        The estimate.
    m_interval:
        ``(lo, hi)``, the 90 % interval (``0`` or ``inf`` on an unbounded side).
    flat:
        Share of the bootstrap replicates that found the curve flat.
    blocks:
        Blocks of frames the bootstrap drew.
    spread:
        What the interval is made of (``log m``): the bootstrap's distances down and up
        from the estimate (``inf`` when unbounded) and the width of the curve's minimum at
        its own level (:class:`bgrerun.core.scale.Interval`), or ``None``.
    speed_ratio:
        Independence's premise check: the object's mean speed in the hypothesis' frame at
        the estimate over the camera's (:func:`bgrerun.core.scale.speed_ratio`); ``None``
        for the other criteria.
    """

    scale_m: float
    m_interval: tuple[float, float]
    flat: float
    blocks: int
    spread: tuple[float, float, float] | None = None
    speed_ratio: float | None = None

    def to_json(self) -> dict[str, JsonValue]:
        """The keys the pair's JSON entry carries after the criterion's detail."""
        out: dict[str, JsonValue] = {"scale_m": self.scale_m,
                                     "m_interval": list(self.m_interval),
                                     "scale_flat": self.flat, "scale_blocks": self.blocks}
        if self.spread is not None:
            out["scale_spread"] = list(self.spread)
        if self.speed_ratio is not None:
            out["scale_speed_ratio"] = self.speed_ratio
        return out


@dataclass(eq=False)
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
        The criterion's own numbers about the pair (its typed dataclass, e.g.
        :class:`bgrerun.core.criteria.heading.HeadingDetail`), or ``None`` when the pair could
        not be scored.
    scale:
        The relative scale's interval, set by :func:`bgrerun.core.scale.scale_evidence` for
        the criteria :func:`bgrerun.core.scale.choose_scale` may use (the only field set
        after construction).
    """

    value: float
    m: float | None = None
    informative: bool = True
    reasons: tuple[str, ...] = ()
    curve: Curve | None = None
    histogram: Histogram | None = None
    detail: PairDetail | None = None
    scale: ScaleEvidence | None = None


@dataclass(frozen=True, eq=False)
class CriterionResult:
    """One criterion over every hypothesis.

    Attributes
    ----------
    name:
        The criterion's name (:attr:`Criterion.name`).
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
        Additional per-hypothesis numbers (e.g. the paper's measure next to ours), the
        criterion's typed dataclass, or ``None``.
    """

    name: str
    scores: dict[str, float]
    background: str | None
    informative: bool
    margin: float
    reasons: tuple[str, ...]
    pairs: dict[tuple[str, str], PairScore]
    extra: Extras | None = None


@dataclass(frozen=True, slots=True)
class PairContext:
    """What the scorer hands every criterion with a pair's family.

    Attributes
    ----------
    grid:
        The ``log m`` search grid (normalised units).
    heading_grid:
        The coarser grid of the heading residual curve.
    rng:
        The pair's own generator (its samples do not depend on the other pairs).
    heading_samples:
        Two-frame heading candidates to draw.
    quick:
        For the evidence over time: no refinement, no sampling.
    """

    grid: F64
    heading_grid: F64
    rng: np.random.Generator
    heading_samples: int = 400
    quick: bool = False


@dataclass(frozen=True, slots=True)
class Feature:
    """One input of the combiner (:mod:`bgrerun.core.verdict`) a criterion offers.

    Attributes
    ----------
    source:
        ``scores`` (the criterion's own score) or the name of one of its extras: the
        feature is named ``<criterion>.<source>`` in the combiner's weights.
    floor:
        Added before taking logs (``log(v + floor)``).
    values:
        The per-hypothesis values from the criterion's result (and the hypotheses).
    log:
        Take ``log(v + floor)``; ``False`` when the values are logs already.
    support:
        More is better (else lower is better).
    informative:
        Whether the feature counts as informative in a scene (default: the criterion's
        :attr:`CriterionResult.informative`; a support feature: whenever it tells the
        hypotheses apart).
    """

    source: str
    floor: float
    values: Callable[[CriterionResult, Sequence[str]], Mapping[str, float]]
    log: bool = True
    support: bool = False
    informative: Callable[[CriterionResult], bool] | None = None


def own_scores(res: CriterionResult, hypotheses: Sequence[str]) -> Mapping[str, float]:
    """The criterion's own per-hypothesis scores (the ``scores`` feature's values)."""
    return res.scores


class Criterion(Protocol):
    """What every criterion declares; :data:`bgrerun.core.criteria.REGISTRY` holds them.

    The scorer scores every pair with :meth:`score` and aggregates with :meth:`aggregate`,
    the combiner takes :attr:`features`, the scale chooser the criteria with
    :attr:`scale`; the batch index, the annotation schema and the report list the
    registry's names.
    """

    @property
    def name(self) -> str:
        """Key of the criterion in every output (JSON, index column ``criterion_<name>``)."""
        ...

    @property
    def section(self) -> str:
        """Where the criterion comes from (``paper 3.1``, ``paper's future work``, ...)."""
        ...

    @property
    def description(self) -> str:
        """What it measures, in a few words."""
        ...

    @property
    def needs_scale(self) -> bool:
        """Whether its score is minimised over the relative scale ``m``."""
        ...

    @property
    def scale(self) -> bool:
        """Whether :func:`bgrerun.core.scale.choose_scale` reads its pairs (with the interval
        :func:`bgrerun.core.scale.scale_evidence` attaches)."""
        ...

    @property
    def features(self) -> tuple[Feature, ...]:
        """Its inputs to the combiner, in the order of the combiner's weights."""
        ...

    def score(self, fam: PairFamily, ctx: PairContext) -> PairScore:
        """Score one (hypothesis, segment) pair (lower: ``fam.k`` moves more simply seen
        from ``fam.h``)."""
        ...

    def aggregate(self, pairs: dict[tuple[str, str], PairScore],
                  hypotheses: list[str]) -> CriterionResult:
        """Every hypothesis' score from its pairs, the pick, whether it is informative and
        its margin."""
        ...


@runtime_checkable
class PrefixScoring(Protocol):
    """A criterion that also scores a pair's prefixes from running sums (the evidence over
    time): :meth:`score_prefixes` gives, for every ``n`` of ``ns`` (non-decreasing), what
    :meth:`Criterion.score` with ``ctx.quick`` gives on the pair's first ``n`` frames.
    The scorer re-scores the prefixes of the criteria without it."""

    def score_prefixes(self, fam: PairFamily, ns: tuple[int, ...],
                       ctx: PairContext) -> list[PairScore]:
        """The quick score of every prefix ``fam`` restricted to its first ``n`` frames."""
        ...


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
