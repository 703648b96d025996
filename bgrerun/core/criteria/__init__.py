"""The criteria: one module each, every one scoring (hypothesis, segment) pairs and
aggregating them per hypothesis (lower is better), and the registry of them.

=========================  ===========================================  =============
name                       what                                         needs ``m``
=========================  ===========================================  =============
``independence``           object vs camera velocities (paper 3.1)      yes
``heading``                body-frame velocity direction (paper 3.2)    yes
``planarity``              ``lambda3 / lambda2`` of the path (3.3)      yes
``rotation_independence``  camera vs object angular velocities          no
``rank``                   effective rank of paths and rotations        yes (path)
=========================  ===========================================  =============

Each module declares one :class:`~bgrerun.core.criteria.base.Criterion` (``CRITERION``):
its name, section, description, whether it needs a scale and feeds the scale chooser, how
it scores a pair (a :class:`~bgrerun.core.criteria.base.PairScore` with the criterion's own
typed detail) and aggregates the pairs (informative, margin), and its inputs to the
combiner. :data:`REGISTRY` is the tuple of them that the scorer, the combiner, the batch
index, the annotation schema and the report iterate (through :func:`registry`). A sixth
criterion is a module of its own and one entry here; the combiner's weights
(``bgrerun/core/combiner.json``) are then refitted for its features
(``benchmarks/fit_combiner.py``). :func:`extended` adds criteria for a while (tests,
experiments).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from bgrerun.core.criteria import heading, independence, planarity, rank, rotation
from bgrerun.core.criteria.base import (
    Criterion,
    CriterionResult,
    Curve,
    Feature,
    Histogram,
    PairContext,
    PairScore,
    ScaleEvidence,
)

REGISTRY: tuple[Criterion, ...] = (
    independence.CRITERION,
    heading.CRITERION,
    planarity.CRITERION,
    rotation.CRITERION,
    rank.CRITERION,
)
"""The shipped criteria, in the order of every output."""

CRITERIA: tuple[str, ...] = tuple(c.name for c in REGISTRY)
"""The shipped criteria's names."""

_ACTIVE: list[tuple[Criterion, ...]] = [REGISTRY]


def registry() -> tuple[Criterion, ...]:
    """The criteria in use: :data:`REGISTRY`, and any :func:`extended` adds."""
    return _ACTIVE[-1]


def names() -> tuple[str, ...]:
    """The names of :func:`registry`'s criteria, in order."""
    return tuple(c.name for c in _ACTIVE[-1])


@contextmanager
def extended(*extra: Criterion) -> Iterator[tuple[Criterion, ...]]:
    """Use :data:`REGISTRY` and ``extra`` (after it) within the ``with`` block.

    Raises ``ValueError`` when a name is taken. The combiner's weights are per feature:
    score with a :class:`~bgrerun.core.verdict.CombinerModel` that has weights for the new
    criteria's features (the shipped one has none).
    """
    current = registry()
    taken = {c.name for c in current}
    for c in extra:
        if c.name in taken:
            msg = f"a criterion named {c.name!r} is already registered"
            raise ValueError(msg)
        taken.add(c.name)
    _ACTIVE.append((*current, *extra))
    try:
        yield _ACTIVE[-1]
    finally:
        _ACTIVE.pop()


__all__ = [
    "CRITERIA",
    "REGISTRY",
    "Criterion",
    "CriterionResult",
    "Curve",
    "Feature",
    "Histogram",
    "PairContext",
    "PairScore",
    "ScaleEvidence",
    "extended",
    "names",
    "registry",
]
