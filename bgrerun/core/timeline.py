"""The background as a timeline: which segment is the static scene at each time.

A long recording shows dozens of segments that live a few seconds to a few minutes, and a
long SfM / SLAM run may restart its map, so the static scene itself can arrive as several
segments one after the other. A segment can only be the background while it is tracked;
the static scene, though, exists during the whole recording. So:

1. **Pairs that can be scored** (:func:`overlapping_pairs`): a pair of segments is scored
   only when their stamp intervals overlap, and not at all when the overlap holds fewer
   than ``min_frames`` stamps of either (an interval test on the stamps, before any family
   is built: the cost grows with the pairs that overlap in time, not with all pairs).
2. **Windows** (:func:`windows`): the recording is cut into windows of ``window_s``
   seconds. A segment is *alive* in a window when it is tracked over at least half of it
   (or over half of its own lifetime, for a segment shorter than a window).
3. **Evidence per window**: the criteria and the combiner, exactly as for a whole
   recording, on the hypotheses alive in that window and the pairs among them (each pair
   scored over the frames both segments are tracked). Each window gives a probability
   over *its* candidates, so every window weighs the same: a segment alive for 30 s is
   judged by 3 windows where it competes with what lives beside it, one alive for 10
   minutes by 60, and neither is favoured for its length.
4. **Chaining** (:func:`chain`): a hidden Markov model over "which segment is the
   background now": the emission of a window is its combiner probability (0 for
   segments not alive there), and every change of state costs ``switch_penalty`` (log
   odds; the background changes only when the map restarts, and a segment that dies
   forces a change, so a car tracked for 6 s has to beat the static scene by that much
   twice). Windows share evidence (a pair is scored once, over all the frames both
   segments are tracked, and counts in every window they share), so a window's log
   probabilities weigh :data:`EVIDENCE_WEIGHT` in the chain. The Viterbi path gives the
   spans; the forward-backward posterior gives each
   span's confidence (its mean over the span's windows), and a span whose confidence is
   below the decision threshold is undecided (its ``segment`` is ``None``, its ``pick``
   the best guess). A map restart is a *handover*, not a switch: a segment that begins
   within :data:`HANDOVER_S` of the current one's end (overlapping it, or after it by less
   than a second) takes over for :data:`HANDOVER_PENALTY` only, when the two move rigidly
   together over their overlap, overlap too little to tell, or turn together while the
   camera's translation over the overlap is too small to fix a scale (the scorer's
   ``may_hand_over``: nothing over the overlap says they move differently). The path
   depends only on the ratios of the two costs to :data:`EVIDENCE_WEIGHT` (16 and 2): every
   development scene is right from 8 to 32 (``benchmarks/fit_timeline.py``). Without this
   a car tracked
   for two minutes would be cheaper than the two restarts of the map it spans.

A window where the camera does not translate in some alive segment's frame (a vehicle
stopped at a light, a person standing; or a car ahead keeping its distance, a person
walking beside a hand-held camera) says nothing about that segment: the relative scales,
and with them every criterion but rotation, are unobservable under it, and the combiner,
fitted on moving cameras, is confidently wrong about it. Such a segment
(:func:`still_windows`: over a quarter of the window or more, the camera's spread about
its mean is within :data:`STILL_NOISE` times its own frame-to-frame noise) neither gains
nor loses in that window (:func:`unjudged_neutral`: the window's probability is
renormalised over the segments it can judge and the others get their mean), so the chain
carries the background through a stop, and a segment that moves with the camera is never
favoured for it. The spread and the noise come from running sums of the positions and of
their second differences, so each window costs O(1).

numpy only, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bgrerun.core import defaults as _defaults

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]

# The defaults the command line shows live in bgrerun.core.defaults (its help needs no numpy).
#: Window length of the timeline, seconds (the default), and the shortest one accepted.
WINDOW_S = _defaults.WINDOW_S
MIN_WINDOW_S = _defaults.MIN_WINDOW_S
#: A recording shorter than this many windows is judged as a whole (one window).
MIN_WINDOWS = _defaults.MIN_WINDOWS
#: Log-odds cost of a change of background between two windows (the default).
SWITCH_PENALTY = _defaults.SWITCH_PENALTY
#: Weight of a window's log probabilities in the chain: windows share evidence (a pair is
#: scored once over its whole overlap, and that score counts in every window the two
#: share), so a window counts as half an independent observation. Fitted on development
#: seeds (``benchmarks/fit_timeline.py``): the windows' own temperature (1.40) over the
#: integrated autocorrelation time of consecutive windows' evidence (2.5) is 0.56; 0.5 is
#: the conservative end of that estimate.
EVIDENCE_WEIGHT = 0.5
#: Log-odds cost of a handover: a background segment ends and the next one begins within
#: :data:`HANDOVER_S` (a map restart, with or without an overlap).
HANDOVER_PENALTY = 1.0
HANDOVER_S = 5.0
#: The camera stands still in a window when its RMS spread there is within this many times
#: its frame-to-frame noise (estimated from second differences in the same window).
STILL_NOISE = 3.0
#: ... over one of this many parts of a window (a stop of a quarter window flattens it).
STILL_PARTS = 4


@dataclass(frozen=True, slots=True)
class Span:
    """One stretch of the timeline with one background segment.

    Attributes
    ----------
    segment:
        The background segment over the span, ``None`` when undecided.
    pick:
        The best guess (``segment`` when decided).
    start_ns, end_ns:
        The span, both ends included.
    confidence:
        Mean posterior probability of ``pick`` over the span's windows.
    windows:
        How many windows the span covers.
    """

    segment: str | None
    pick: str
    start_ns: int
    end_ns: int
    confidence: float
    windows: int = 1


@dataclass(frozen=True, eq=False)
class Timeline:
    """The background over time.

    Attributes
    ----------
    starts_ns, ends_ns:
        ``(W,)`` the windows.
    alive:
        Per hypothesis, ``(W,)`` whether it is a candidate in each window.
    probabilities:
        Per hypothesis, ``(W,)`` the window's combiner probability (NaN where not alive;
        where the camera stands still in its frame, :func:`unjudged_neutral`'s value).
    posterior:
        Per hypothesis, ``(W,)`` the chained (forward-backward) probability.
    path:
        The Viterbi background per window (``None`` where no segment is alive).
    spans:
        The background spans, in time order.
    scores:
        ``scores[criterion][hypothesis]`` ``(W,)``: each window's criterion scores.
    switch_penalty:
        The log-odds cost of a change of background.
    still:
        ``(W, H)`` where the camera stands still in a hypothesis' frame (in hypothesis
        order; such a hypothesis gets the mean of the others, :func:`unjudged_neutral`).
    """

    starts_ns: I64
    ends_ns: I64
    alive: dict[str, Bool]
    probabilities: dict[str, F64]
    posterior: dict[str, F64]
    path: tuple[str | None, ...]
    spans: tuple[Span, ...]
    scores: dict[str, dict[str, F64]]
    switch_penalty: float = SWITCH_PENALTY
    still: np.ndarray | None = None


def lifetimes(stamps: Mapping[str, np.ndarray]) -> dict[str, tuple[int, int]]:
    """First and last stamp of every segment."""
    return {n: (int(s[0]), int(s[-1])) for n, s in stamps.items() if s.shape[0]}


def common_frames_bound(a: np.ndarray, b: np.ndarray) -> int:
    """An upper bound of the common frames of two sorted stamp arrays: the fewer of
    either's stamps inside the other's interval (exact enough to skip pairs)."""
    if a.shape[0] == 0 or b.shape[0] == 0 or a[-1] < b[0] or b[-1] < a[0]:
        return 0
    lo, hi = max(a[0], b[0]), min(a[-1], b[-1])
    na = int(np.searchsorted(a, hi, side="right") - np.searchsorted(a, lo, side="left"))
    nb = int(np.searchsorted(b, hi, side="right") - np.searchsorted(b, lo, side="left"))
    return min(na, nb)


def overlapping_pairs(names: Sequence[str], stamps: Mapping[str, np.ndarray], *,
                      min_frames: int) -> tuple[list[tuple[str, str]], int]:
    """The ordered pairs whose stamps overlap by at least ``min_frames`` (interval sweep:
    only pairs whose intervals meet are looked at), and how many unordered pairs were
    skipped."""
    order = sorted(names, key=lambda n: int(stamps[n][0]))
    keys: set[tuple[str, str]] = set()
    for i, a in enumerate(order):
        end_a = int(stamps[a][-1])
        for b in order[i + 1:]:
            if int(stamps[b][0]) > end_a:
                break
            if common_frames_bound(stamps[a], stamps[b]) >= min_frames:
                keys.add((a, b))
                keys.add((b, a))
    total = len(names) * (len(names) - 1) // 2
    rank = {n: i for i, n in enumerate(names)}
    ordered = sorted(keys, key=lambda k: (rank[k[0]], rank[k[1]]))
    return ordered, total - len(keys) // 2


def windows(start_ns: int, end_ns: int, window_s: float = WINDOW_S) -> tuple[I64, I64]:
    """``(starts, ends)`` of equal windows covering ``[start_ns, end_ns]`` (about
    ``window_s`` each; the last one ends at ``end_ns``)."""
    span = max(end_ns - start_ns, 1)
    count = max(1, round(span / (window_s * 1e9)))
    edges = np.linspace(float(start_ns), float(end_ns), count + 1).round().astype(np.int64)
    edges[0], edges[-1] = start_ns, end_ns
    return edges[:-1].copy(), edges[1:].copy()


def alive_in(life: tuple[int, int], starts: I64, ends: I64) -> Bool:
    """Whether a segment living over ``life`` is a candidate in each window: tracked over
    at least half of the window, or over half of its own life."""
    lo, hi = life
    overlap = np.clip(np.minimum(ends, hi) - np.maximum(starts, lo), 0, None)
    need = np.minimum((ends - starts) / 2.0, (hi - lo) / 2.0)
    return np.asarray((overlap > 0) & (overlap >= need), dtype=bool)


def still_windows(stamps: np.ndarray, pos: F64, starts: I64, ends: I64) -> Bool:
    """``(W,)`` whether the camera stands still in each window (positions ``(N, 3)`` at
    ``stamps``, in any units): its RMS spread about its mean in the window is within
    :data:`STILL_NOISE` times its noise, ``sqrt(mean |second difference|^2 / 6)`` (white
    noise of std ``s`` per axis has spread ``s`` and second differences ``sqrt(6) s``)."""
    n = pos.shape[0]
    lo = np.searchsorted(stamps, starts, side="left")
    hi = np.searchsorted(stamps, ends, side="right")
    out = np.zeros(starts.shape[0], dtype=bool)
    if n < 3:
        return out
    c1 = np.vstack([np.zeros((1, 3)), np.cumsum(pos, axis=0)])
    c2 = np.concatenate([[0.0], np.cumsum(np.sum(pos * pos, axis=1))])
    dd = pos[2:] - 2.0 * pos[1:-1] + pos[:-2]
    c3 = np.concatenate([[0.0], np.cumsum(np.sum(dd * dd, axis=1))])
    cnt = hi - lo
    ok = cnt >= 5
    k = np.where(ok, cnt, 1).astype(np.float64)
    mean = (c1[hi] - c1[lo]) / k[:, None]
    spread2 = np.clip((c2[hi] - c2[lo]) / k - np.sum(mean * mean, axis=1), 0.0, None)
    # second differences centred on frames lo+1 .. hi-2
    a = np.clip(lo, 0, n - 2)
    b = np.clip(hi - 2, a, n - 2)
    m = np.maximum(b - a, 1).astype(np.float64)
    noise2 = (c3[b] - c3[a]) / m / 6.0
    scale2 = np.maximum(np.mean(np.sum((pos - pos.mean(axis=0)) ** 2, axis=1)), 1e-300)
    out = ok & (spread2 <= STILL_NOISE**2 * noise2 + 1e-12 * scale2)
    return np.asarray(out, dtype=bool)


def _logsumexp(x: F64, axis: int) -> F64:
    m = np.max(x, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - m), axis=axis, keepdims=True)) + m
    return np.asarray(np.squeeze(out, axis=axis), dtype=np.float64)


def chain(log_emission: F64, switch_penalty: float = SWITCH_PENALTY, *,
          handovers: Mapping[int, Sequence[tuple[int, int]]] | None = None,
          handover_penalty: float = HANDOVER_PENALTY) -> tuple[I64, F64]:
    """Viterbi path and forward-backward posterior of ``(W, S)`` log emissions (``-inf``
    where a state is impossible) with a switching cost.

    ``handovers[w]`` lists the changes ``(from, to)`` that cost only ``handover_penalty``
    on entering window ``w`` (a map restart: one background segment ends as the next one
    begins). Rows where every state is impossible are gaps: the path there is ``-1`` and
    the chain starts afresh after them (no cost). Returns ``(path (W,), posterior (W, S))``.
    """
    hand = handovers or {}
    w, s = log_emission.shape
    path = np.full(w, -1, dtype=np.int64)
    post = np.zeros((w, s))
    if w == 0 or s == 0:
        return path, post
    ok = np.isfinite(log_emission).any(axis=1)
    # stay: 0; switch to any other state: -penalty (normalised so rows sum to one)
    stay = -np.log1p((s - 1) * np.exp(-switch_penalty)) if s > 1 else 0.0
    move = stay - switch_penalty
    cheap = stay - handover_penalty
    w_idx = np.flatnonzero(ok)
    # split into runs of consecutive non-gap windows
    runs = np.split(w_idx, np.flatnonzero(np.diff(w_idx) > 1) + 1) if w_idx.size else []
    for run in runs:
        e = log_emission[run]
        n = e.shape[0]
        # Viterbi
        delta = e[0].copy()
        back = np.zeros((n, s), dtype=np.int64)
        for i in range(1, n):
            best = int(np.argmax(delta))
            cand_stay = delta + stay
            cand_move = delta[best] + move
            take = cand_move > cand_stay
            back[i] = np.where(take, best, np.arange(s))
            new = np.where(take, cand_move, cand_stay)
            for a, b in hand.get(int(run[i]), ()):
                if delta[a] + cheap > new[b]:
                    new[b] = delta[a] + cheap
                    back[i, b] = a
            delta = new + e[i]
        states = np.zeros(n, dtype=np.int64)
        states[-1] = int(np.argmax(delta))
        for i in range(n - 1, 0, -1):
            states[i - 1] = back[i, states[i]]
        path[run] = states
        # forward-backward (log space; the transition is "stay" or "move to any other")
        fwd = np.zeros((n, s))
        fwd[0] = e[0]
        for i in range(1, n):
            tot = _logsumexp(fwd[i - 1], 0)
            into = np.logaddexp(fwd[i - 1] + stay, _log_sub(tot, fwd[i - 1]) + move)
            for a, b in hand.get(int(run[i]), ()):
                into[b] = np.logaddexp(into[b], fwd[i - 1, a] + cheap)
            fwd[i] = into + e[i]
            fwd[i] -= _logsumexp(fwd[i], 0)  # rescaled: no underflow over long runs
        bwd = np.zeros((n, s))
        for i in range(n - 2, -1, -1):
            nxt = bwd[i + 1] + e[i + 1]
            tot = _logsumexp(nxt, 0)
            bwd[i] = np.logaddexp(nxt + stay, _log_sub(tot, nxt) + move)
            for a, b in hand.get(int(run[i + 1]), ()):
                bwd[i, a] = np.logaddexp(bwd[i, a], nxt[b] + cheap)
            bwd[i] -= _logsumexp(bwd[i], 0)
        lp = fwd + bwd
        lp -= _logsumexp(lp, 1)[:, None]
        post[run] = np.exp(lp)
    return path, post


def _log_sub(total: float | F64, parts: F64) -> F64:
    """``log(exp(total) - exp(parts))`` elementwise, ``-inf`` where that is not positive."""
    with np.errstate(divide="ignore", invalid="ignore"):
        diff = 1.0 - np.exp(parts - total)
        out = np.where(diff > 1e-12, total + np.log(np.clip(diff, 1e-300, None)), -np.inf)
    return np.asarray(out, dtype=np.float64)


WindowVerdict = Callable[[frozenset[str]], tuple[dict[str, float], dict[str, dict[str, float]]]]


def build_timeline(
    hypotheses: Sequence[str],
    life: Mapping[str, tuple[int, int]],
    judge: WindowVerdict,
    *,
    start_ns: int,
    end_ns: int,
    window_s: float = WINDOW_S,
    switch_penalty: float = SWITCH_PENALTY,
    threshold: float = 0.5,
    criteria: Sequence[str] = (),
    camera: Mapping[str, tuple[np.ndarray, F64]] | None = None,
    may_hand_over: Callable[[str, str], bool] | None = None,
) -> Timeline:
    """Chain per-window evidence into background spans.

    Parameters
    ----------
    hypotheses:
        The candidate segments (states).
    life:
        Each hypothesis' first and last stamp.
    judge:
        ``judge(alive)`` returns, for a set of alive hypotheses, the combiner's
        probability of each and the criteria's scores ``{criterion: {h: score}}`` (it is
        called once per distinct set).
    start_ns, end_ns:
        The recording's extent.
    window_s, switch_penalty, threshold:
        Window length, cost of a change of background, and the decision threshold of a
        span's confidence.
    criteria:
        The criteria names (for :attr:`Timeline.scores`).
    camera:
        Per hypothesis, the camera's ``(stamps, positions)`` in its frame: in windows where
        it stands still in an alive hypothesis' frame, that hypothesis neither gains nor
        loses (:func:`unjudged_neutral`).
    may_hand_over:
        ``may_hand_over(a, b)``: whether ``b`` beginning as ``a`` ends may be a map restart
        (the scorer says no for pairs whose overlap was compared and found not to move
        together); default: yes.
    """
    starts, ends = windows(start_ns, end_ns, window_s)
    hyps = list(hypotheses)
    nw, ns = starts.shape[0], len(hyps)
    alive = {h: alive_in(life[h], starts, ends) for h in hyps}
    mat = np.stack([alive[h] for h in hyps], axis=1) if ns else np.zeros((nw, 0), bool)
    # the camera stands still in h's frame over a quarter of a window (or more)
    still = np.zeros((nw, ns), dtype=bool)
    f_starts, f_ends = windows(start_ns, end_ns, window_s / STILL_PARTS)
    owner = np.clip(np.searchsorted(ends, (f_starts + f_ends) // 2, side="left"), 0, nw - 1)
    for j, h in enumerate(hyps if camera is not None else []):
        assert camera is not None
        if h in camera:
            fine = still_windows(*camera[h], f_starts, f_ends)
            np.logical_or.at(still[:, j], owner[fine], True)
    still &= mat
    probs = np.full((nw, ns), np.nan)
    scores = {c: {h: np.full(nw, np.nan) for h in hyps} for c in criteria}
    cache: dict[frozenset[str], tuple[dict[str, float], dict[str, dict[str, float]]]] = {}
    for w in range(nw):
        here = frozenset(h for h, j in zip(hyps, mat[w], strict=True) if j)
        if not here:
            continue
        if here not in cache:
            cache[here] = judge(here)
        p, sc = cache[here]
        for j, h in enumerate(hyps):
            if h in p:
                probs[w, j] = p[h]
        for c, d in sc.items():
            if c in scores:
                for h, v in d.items():
                    if h in scores[c]:
                        scores[c][h][w] = v
    probs = unjudged_neutral(probs, still)
    with np.errstate(divide="ignore"):
        loge = EVIDENCE_WEIGHT * np.where(
            np.isfinite(probs), np.log(np.clip(np.nan_to_num(probs), 1e-12, 1.0)), -np.inf)
    handovers = _handovers(hyps, life, mat, may_hand_over)
    path_idx, post = chain(loge, switch_penalty, handovers=handovers)
    path = tuple(hyps[i] if i >= 0 else None for i in path_idx)
    spans = _spans(path_idx, post, hyps, life, starts=starts, threshold=threshold)
    return Timeline(
        starts_ns=starts, ends_ns=ends, alive=alive,
        probabilities={h: probs[:, j] for j, h in enumerate(hyps)},
        posterior={h: post[:, j] for j, h in enumerate(hyps)},
        path=path, spans=spans, scores=scores, switch_penalty=switch_penalty, still=still,
    )


def unjudged_neutral(probs: F64, still: Bool) -> F64:
    """``(W, H)`` window probabilities (NaN where not alive) where every hypothesis whose
    frame the camera stands still in (``still``) neither gains nor loses: the window's
    probability is renormalised over the hypotheses it can judge, and each one it cannot
    gets the mean of those (a window that can judge none is flat).

    Giving such a hypothesis the window's *best* probability instead favours whatever
    moves with the camera: a person walking beside a hand-held camera has the camera still
    in its frame window after window, and would tie the static scene in every one of them
    (and win wherever the static scene is not the window's favourite).
    """
    out = probs.copy()
    alive = np.isfinite(probs)
    st = still & alive
    rows = np.flatnonzero(st.any(axis=1))
    if rows.size == 0:
        return out
    judged = alive[rows] & ~st[rows]
    vals = np.where(judged, np.nan_to_num(probs[rows]), 0.0)
    tot = vals.sum(axis=1)
    n = judged.sum(axis=1)
    ok = (n > 0) & (tot > 0)
    part = np.where(ok[:, None], vals / np.where(ok, tot, 1.0)[:, None], 0.0)
    mean = np.where(ok, 1.0 / np.maximum(n, 1), 1.0)
    sub = np.where(judged & ok[:, None], part, np.where(alive[rows], mean[:, None], np.nan))
    sub = sub / np.nansum(sub, axis=1, keepdims=True)
    out[rows] = sub
    return out


def _handovers(hyps: list[str], life: Mapping[str, tuple[int, int]], mat: Bool,
               may: Callable[[str, str], bool] | None) -> dict[int, list[tuple[int, int]]]:
    """The cheap changes ``a -> b`` where ``b`` begins within :data:`HANDOVER_S` of ``a``'s
    end (before it, or after it by less than a second), allowed on entering any window where
    ``b`` is alive up to the one after ``a``'s last."""
    out: dict[int, list[tuple[int, int]]] = {}
    births = np.array([life[h][0] for h in hyps], dtype=np.int64)
    order = np.argsort(births)
    sorted_births = births[order]
    for i, h in enumerate(hyps):
        lo_i, hi_i = life[h]
        a = np.searchsorted(sorted_births, hi_i - int(HANDOVER_S * 1e9), side="left")
        b = np.searchsorted(sorted_births, hi_i + int(1e9), side="right")
        alive_i = np.flatnonzero(mat[:, i])
        if alive_i.size == 0:
            continue
        last_i = int(alive_i[-1])
        for jj in order[a:b]:
            j = int(jj)
            if j == i or births[j] <= lo_i or (may is not None and not may(h, hyps[j])):
                continue
            alive_j = np.flatnonzero(mat[:, j])
            if alive_j.size == 0:
                continue
            for w in alive_j[(alive_j >= 1) & (alive_j <= max(last_i + 1, int(alive_j[0])))]:
                out.setdefault(int(w), []).append((i, j))
    return out


def _spans(path: I64, post: F64, hyps: list[str], life: Mapping[str, tuple[int, int]], *,
           starts: I64, threshold: float) -> tuple[Span, ...]:
    """Runs of the Viterbi path as time-disjoint spans: a span begins and ends with its
    segment's life, and where two segments are both alive at a change of background, the
    change is at the window edge where the path changes."""
    runs: list[tuple[int, int, int]] = []  # (state, first window, last window)
    for w, s in enumerate(path):
        if s < 0:
            continue
        if runs and runs[-1][0] == s and runs[-1][2] == w - 1:
            runs[-1] = (s, runs[-1][1], w)
        else:
            runs.append((int(s), w, w))
    bounds = [[life[hyps[s]][0], life[hyps[s]][1]] for s, _, _ in runs]
    for i in range(1, len(runs)):
        prev_hi = life[hyps[runs[i - 1][0]]][1]
        lo = life[hyps[runs[i][0]]][0]
        if lo > prev_hi:
            continue  # a gap: each keeps its own end
        edge = int(np.clip(starts[runs[i][1]], lo, prev_hi))
        bounds[i - 1][1] = min(bounds[i - 1][1], max(edge - 1, bounds[i - 1][0]))
        bounds[i][0] = max(bounds[i][0], edge)
    out: list[Span] = []
    for (s, a, b), (lo, hi) in zip(runs, bounds, strict=True):
        h = hyps[s]
        conf = float(np.mean(post[a:b + 1, s]))
        out.append(Span(segment=h if conf >= threshold else None, pick=h, start_ns=int(lo),
                        end_ns=int(hi), confidence=conf, windows=b - a + 1))
    return tuple(out)
