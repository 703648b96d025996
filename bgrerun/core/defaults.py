"""Scorer defaults the layers above show or check before they load the scorer: the common
frames a pair needs and the background timeline's constants (:mod:`bgrerun.core.timeline`
says what they mean and how they were set). A module of its own that imports nothing, so
that the command line's ``--help`` (:mod:`bgrerun.options`) and the Rerun importer's check
before its first bytes need no numpy."""

from __future__ import annotations

#: Window length of the timeline, seconds, and the shortest one accepted.
WINDOW_S = 10.0
MIN_WINDOW_S = 1.0
#: A recording shorter than this many windows is judged as a whole (one window).
MIN_WINDOWS = 4
#: Log-odds cost of a change of background between two windows.
SWITCH_PENALTY = 8.0
#: Fewest common frames for a pair to be compared (``ScoreOptions.min_common_frames``), and
#: the smallest value of that option accepted (the velocities need three).
COMMON_FRAMES = 20
MIN_COMMON_FRAMES = 3
