"""The criteria: one module each, every one scoring (hypothesis, segment) pairs and
aggregating them per hypothesis (lower is better).

=========================  ===========================================  =============
name                       what                                         needs ``m``
=========================  ===========================================  =============
``independence``           object vs camera velocities (paper 3.1)      yes
``heading``                body-frame velocity direction (paper 3.2)    yes
``planarity``              ``lambda3 / lambda2`` of the path (3.3)      yes
``rotation_independence``  camera vs object angular velocities          no
``rank``                   effective rank of paths and rotations        yes (path)
=========================  ===========================================  =============
"""

from __future__ import annotations

from bgrerun.core.criteria.base import CriterionResult, Curve, Histogram, PairScore

CRITERIA: tuple[str, ...] = (
    "independence",
    "heading",
    "planarity",
    "rotation_independence",
    "rank",
)

__all__ = ["CRITERIA", "CriterionResult", "Curve", "Histogram", "PairScore"]
