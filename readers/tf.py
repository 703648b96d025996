"""TF trees: a segment's camera pose composed along a chain of transforms.

A robot publishes ``map -> odom -> base_link -> camera_link -> camera_optical`` rather than
one ``<segment> -> camera`` edge. Every ``parent -> child`` pair seen on the TF topics
(``/tf``, ``/tf_static``, foxglove FrameTransform(s)) is an :class:`Edge`; edges that only
come from a ``tf_static`` topic are static (their latest value holds at all times).

- **Segments**: every *root* frame (one that is nobody's child) from which the camera frame
  can be reached is a segment; its pose is the composition of the chain from the root down
  to the camera (``X_root = T_1 T_2 ... T_k X_cam``). A direct ``<seg> -> camera`` edge is
  the chain of length one (the default layout, where the camera frame has one parent per
  segment); a root with a direct edge uses it, whatever longer paths there are. A frame
  that has a parent is a link of its root's chain, not a segment of its own (a robot's
  ``base_link``, a pan-tilt's ``camera_link``); an explicit mapping may name any ancestor
  of the camera (``--segment odom=/tf``).
- **Stamps**: the chain is evaluated at the camera's stamps, those of the dynamic edge
  nearest the camera; every other dynamic edge is interpolated there (linear positions,
  SLERP rotations, as :func:`readers.pairing.pair_tracks` interpolates).
- **No extrapolation**: camera stamps outside an edge's data (by more than half that
  edge's median period) are dropped, with one warning naming the edge and the span.
- **Problems**, one line each: a cycle (``a -> b -> a``), two paths from one root to the
  camera, a frame not connected to the camera frame, a chain with no stamp left.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from readers.errors import ReaderError
from readers.pairing import median_period_ns, slerp
from readers.records import F64, I64

__all__ = ["Chain", "Composed", "Edge", "TfProblem", "compose", "find_chains", "qmul", "rotate"]


@dataclass
class Edge:
    """One ``parent -> child`` transform over time (child pose in the parent frame)."""

    parent: str
    child: str
    static: bool
    stamps: I64
    quat: F64
    pos: F64
    topics: tuple[str, ...]

    @property
    def label(self) -> str:
        """``'odom' -> 'base_link'``."""
        return f"{self.parent!r} -> {self.child!r}"


@dataclass
class Chain:
    """A path of edges from ``root`` down to the camera frame."""

    root: str
    edges: list[Edge]

    def describe(self) -> str:
        """``map -> odom (dynamic) -> base_link (static) -> camera (dynamic)``."""
        parts = [self.root] + [f"{e.child} ({'static' if e.static else 'dynamic'})"
                               for e in self.edges]
        return " -> ".join(parts)


@dataclass
class TfProblem:
    """A root (or a frame) whose chain to the camera cannot be used, and why."""

    frame: str
    reason: str


@dataclass
class Composed:
    """A chain evaluated at the camera's stamps."""

    stamps: I64
    quat: F64
    pos: F64
    warnings: list[str] = field(default_factory=list)


def make_edge(
    parent: str, child: str, stamps: I64, quat: F64, pos: F64, *, topics: Sequence[str],
    static: bool,
) -> Edge:
    """An edge with its samples sorted by stamp (duplicates: the last one kept), quaternions
    normalised."""
    order = np.argsort(stamps, kind="stable")
    s, q, p = stamps[order], quat[order], pos[order]
    if s.shape[0] > 1:
        keep = np.ones(s.shape[0], dtype=bool)
        keep[:-1] = s[1:] != s[:-1]
        s, q, p = s[keep], q[keep], p[keep]
    with np.errstate(invalid="ignore", over="ignore"):
        # non-finite samples stay non-finite: the track's checks name them
        norms = np.linalg.norm(q, axis=1)
        q = q / np.where(norms > 0, norms, 1.0)[:, None]
    if static:
        s, q, p = s[-1:], q[-1:], p[-1:]
    return Edge(parent, child, static, s.astype(np.int64), q, p, tuple(topics))


def find_chains(
    edges: Mapping[tuple[str, str], Edge], camera: str
) -> tuple[dict[str, Chain], list[TfProblem]]:
    """Chains from every root frame to ``camera``, and the problems met on the way."""
    parents: dict[str, list[Edge]] = {}
    for (_p, c), e in edges.items():
        parents.setdefault(c, []).append(e)
    for lst in parents.values():
        lst.sort(key=lambda e: e.parent)
    found: dict[str, list[list[Edge]]] = {}
    problems: list[TfProblem] = []
    cycles: set[tuple[str, ...]] = set()

    def walk(frame: str, below: list[Edge], on_path: list[str]) -> None:
        ups = parents.get(frame, [])
        if not ups:
            if below:
                found.setdefault(frame, []).append(list(reversed(below)))
            return
        for e in ups:
            if e.parent in on_path:
                loop = [*on_path[on_path.index(e.parent):], e.parent]
                key = tuple(sorted(set(loop)))
                if key not in cycles:
                    cycles.add(key)
                    text = " -> ".join(reversed(loop))
                    problems.append(TfProblem(e.parent, f"TF cycle {text}: a frame cannot be "
                                              "its own ancestor; these transforms are not used"))
                continue
            walk(e.parent, [*below, e], [*on_path, e.parent])

    if camera in parents:
        walk(camera, [], [camera])
    chains: dict[str, Chain] = {}
    for root, paths in found.items():
        direct = [p for p in paths if len(p) == 1]
        if len(paths) > 1 and direct:
            chains[root] = Chain(root, direct[0])  # a direct edge is the segment's own pose
            continue
        if len(paths) > 1:
            texts = "; ".join(Chain(root, p).describe() for p in paths[:3])
            problems.append(TfProblem(root, f"{len(paths)} TF paths lead from {root!r} to the "
                                      f"camera frame {camera!r} ({texts}); which one holds is "
                                      "ambiguous, so none is used"))
            continue
        chains[root] = Chain(root, paths[0])
    return chains, problems


def chain_from(
    edges: Mapping[tuple[str, str], Edge], start: str, camera: str
) -> Chain | str:
    """The chain from any frame ``start`` down to ``camera`` (explicit mappings), or why
    there is none."""
    children: dict[str, list[Edge]] = {}
    for (p, _c), e in edges.items():
        children.setdefault(p, []).append(e)
    paths: list[list[Edge]] = []
    cycle: list[str] = []

    def walk(frame: str, above: list[Edge], on_path: list[str]) -> None:
        if frame == camera:
            paths.append(list(above))
            return
        for e in children.get(frame, []):
            if e.child in on_path:
                if not cycle:
                    cycle.extend([*on_path[on_path.index(e.child):], e.child])
                continue
            walk(e.child, [*above, e], [*on_path, e.child])

    walk(start, [], [start])
    if cycle:
        return f"TF cycle {' -> '.join(cycle)}"
    if not paths:
        frames = sorted({f for pc in edges for f in pc})
        if start not in frames:
            return f"frame {start!r} is in no transform (frames: {', '.join(frames) or 'none'})"
        return (f"frame {start!r} is not connected to the camera frame {camera!r} by "
                "parent -> child transforms")
    if len(paths) > 1:
        texts = "; ".join(Chain(start, p).describe() for p in paths[:3])
        return f"{len(paths)} TF paths lead from {start!r} to {camera!r} ({texts})"
    return Chain(start, paths[0])


def rotate(q: F64, v: F64) -> F64:
    u, w = q[:, :3], q[:, 3:4]
    uv = np.cross(u, v)
    return np.asarray(v + 2.0 * w * uv + 2.0 * np.cross(u, uv), dtype=np.float64)


def qmul(a: F64, b: F64) -> F64:
    ax, ay, az, aw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=1)


def _sample(edge: Edge, at: I64) -> tuple[F64, F64, np.ndarray]:
    """The edge at stamps ``at``: poses, and which stamps it covers."""
    n = at.shape[0]
    if edge.static:
        return (np.repeat(edge.quat[-1:], n, axis=0), np.repeat(edge.pos[-1:], n, axis=0),
                np.ones(n, dtype=bool))
    s = edge.stamps
    slack = median_period_ns(s) // 2
    covered = (at >= s[0] - slack) & (at <= s[-1] + slack)
    clamped = np.clip(at, s[0], s[-1])
    hi = np.clip(np.searchsorted(s, clamped, side="left"), 1, max(1, s.shape[0] - 1))
    if s.shape[0] == 1:
        return (np.repeat(edge.quat, n, axis=0), np.repeat(edge.pos, n, axis=0),
                at == s[0])
    lo = hi - 1
    span = (s[hi] - s[lo]).astype(np.float64)
    t = np.where(span > 0, (clamped - s[lo]) / np.where(span > 0, span, 1.0), 0.0)
    pos = edge.pos[lo] + (edge.pos[hi] - edge.pos[lo]) * t[:, None]
    quat = slerp(edge.quat[lo], edge.quat[hi], t)
    exact = s[hi] == clamped
    quat = np.where(exact[:, None], edge.quat[hi], quat)
    pos = np.where(exact[:, None], edge.pos[hi], pos)
    return quat, pos, covered


def camera_edge(chain: Chain) -> Edge:
    """The edge whose stamps are the camera's: the dynamic edge nearest the camera (the
    last edge when all are static)."""
    for e in reversed(chain.edges):
        if not e.static:
            return e
    return chain.edges[-1]


def compose(chain: Chain, path: str) -> Composed:
    """The camera's pose in the chain's root frame at the camera's stamps.

    Raises
    ------
    ReaderError
        When no camera stamp is covered by every edge.
    """
    lead = camera_edge(chain)
    at = lead.stamps
    quat = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (at.shape[0], 1))
    pos = np.zeros((at.shape[0], 3))
    keep = np.ones(at.shape[0], dtype=bool)
    warnings: list[str] = []
    for e in chain.edges:
        if e is lead:
            q, p, cov = e.quat, e.pos, np.ones(at.shape[0], dtype=bool)
        else:
            q, p, cov = _sample(e, at)
        lost = int((~cov & keep).sum())
        if lost:
            warnings.append(
                f"TF {e.label}: {lost} of {at.shape[0]} camera stamps lie beyond its data "
                f"({e.stamps[0] / 1e9:.3f} .. {e.stamps[-1] / 1e9:.3f} s); those frames are "
                "dropped (no extrapolation)"
            )
        keep &= cov
        # X_root = R_acc (R_e X + p_e) + p_acc
        pos = pos + rotate(quat, p)
        quat = qmul(quat, q)
    if not bool(keep.any()):
        raise ReaderError(path, f"TF chain {chain.describe()}: no camera stamp lies within "
                          "the data of every transform (no extrapolation)")
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return Composed(at[keep], quat[keep], pos[keep], warnings)
