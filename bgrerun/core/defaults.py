"""The background timeline's defaults (:mod:`bgrerun.core.timeline` says what they mean and
how they were set), in a module of their own that imports nothing: the command line's
``--help`` (:mod:`bgrerun.options`) shows them without loading numpy."""

from __future__ import annotations

#: Window length of the timeline, seconds, and the shortest one accepted.
WINDOW_S = 10.0
MIN_WINDOW_S = 1.0
#: A recording shorter than this many windows is judged as a whole (one window).
MIN_WINDOWS = 4
#: Log-odds cost of a change of background between two windows.
SWITCH_PENALTY = 8.0
