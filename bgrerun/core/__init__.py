"""The numpy core: segment tracks and pair families (:mod:`~bgrerun.core.family`), the five
criteria (:mod:`~bgrerun.core.criteria`), bodies, relative scales, the timeline of long
recordings, the verdict and the scorer that runs them, and the :class:`Analysis` they make.

Imports numpy and scipy and :mod:`readers.records` only: no container library, no Rerun,
no CLI. The layers above (``bgrerun.api``, ``report``, ``annotate``, ``batch``, ``cli``)
import it, never the other way round.
"""
