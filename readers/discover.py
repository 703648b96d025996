"""Topics to segments (``docs/input-layout.md``), with a reason for every candidate.

Auto-detection:

- every pose-like topic (PoseStamped, PoseWithCovarianceStamped, Odometry, TransformStamped,
  Path, foxglove PoseInFrame / PosesInFrame / FrameTransform) is a candidate camera track;
  its segment name is the topic's parent path (``/sfm/<seg>/camera_pose`` -> ``<seg>``), or,
  for a top-level topic, its frame id (``/odom`` with frame ``odom`` -> ``odom``);
- TF (TFMessage, FrameTransforms, and transforms on a topic named ``tf``/``tf_static``): each
  root frame (nobody's child) with a chain of transforms down to the camera frame is a
  segment, the chain composed at the camera's stamps (:mod:`readers.tf`); with the default
  layout that chain is one ``<seg> -> camera`` edge;
- when several candidates give one segment name, the preferred one is taken (a
  ``camera_pose`` topic first, then by type: PoseStamped/PoseInFrame, covariance pose,
  transform, path, odometry, TF) and the others say why they were not;
- points topics are matched to segments by parent path, then by frame id.

An explicit mapping (``--segment``) takes exactly the mapped topics and fails loudly when a
topic is missing or of the wrong type.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from readers import msgtypes as mt
from readers.collect import PointsTopic, PoseTopic
from readers.errors import ReaderError
from readers.records import ReadOptions, SegmentDetection, TopicInfo
from readers.tf import (
    Chain,
    Composed,
    Edge,
    chain_from,
    compose,
    find_chains,
    make_edge,
    qmul,
    rotate,
)

_NAME_OK = re.compile(r"^[A-Za-z0-9_-]+$")
_NAME_BAD = re.compile(r"[^A-Za-z0-9_-]+")
TF_TOPIC_NAMES = ("tf", "tf_static")


@dataclass
class Part:
    """Rows of one decoded topic that belong to a segment."""

    topic: PoseTopic
    rows: NDArray[np.int64]


@dataclass
class Take:
    """A segment to build."""

    name: str
    pose_topic: str
    frame_id: str
    parts: list[Part]
    reason: str
    points: PointsTopic | None = None
    points_reason: str = ""
    composed: Composed | None = None
    static_frames: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = field(
        default_factory=dict)
    """Frames of a TF chain fixed to the segment's frame (static edges from the root): their
    pose in it, for points given in one of them."""


@dataclass
class _Cand:
    name: str
    topic: str
    type: str
    frame_id: str
    parts: list[Part]
    rank: tuple[int, int, str]
    reason: str
    samples: int
    problem: str | None = None
    composed: Composed | None = None
    static_frames: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = field(
        default_factory=dict)


@dataclass
class Discovery:
    """What discovery decided."""

    takes: list[Take]
    detections: list[SegmentDetection]
    warnings: list[str] = field(default_factory=list)


def strip_frame(frame: str) -> str:
    """Frame ids compare without leading / trailing slashes."""
    return frame.strip("/")


def sanitise(name: str) -> str:
    """A segment name from free text: characters outside ``[A-Za-z0-9_-]`` become ``_``."""
    return _NAME_BAD.sub("_", strip_frame(name)).strip("_")


def valid_name(name: str) -> bool:
    """Letters, digits, ``_`` and ``-`` only."""
    return bool(_NAME_OK.match(name))


def _parts(topic: str) -> list[str]:
    return [p for p in topic.split("/") if p]


def parent_name(topic: str) -> str | None:
    """``<seg>`` of ``/sfm/<seg>/camera_pose``; ``None`` for a top-level topic."""
    parts = _parts(topic)
    return parts[-2] if len(parts) >= 2 else None


def basename(topic: str) -> str:
    """Last component of a topic."""
    parts = _parts(topic)
    return parts[-1] if parts else topic


def _main_frame(t: PoseTopic) -> tuple[str, int]:
    """The most common frame id of a topic's samples, and how many distinct ones it has."""
    if t.size == 0 or not t.frame_names:
        return "", 0
    counts = np.bincount(t.frame, minlength=len(t.frame_names))
    return t.frame_names[int(np.argmax(counts))], int((counts > 0).sum())


def _is_tf(t: PoseTopic) -> bool:
    return t.kind == "tf" or (t.kind == "transform" and basename(t.topic) in TF_TOPIC_NAMES)


def _rank(topic: str, type_name: str) -> tuple[int, int, str]:
    return (0 if basename(topic) == "camera_pose" else 1, mt.PREFERENCE.get(type_name, 9), topic)


def _all(t: PoseTopic) -> NDArray[np.int64]:
    return np.arange(t.size, dtype=np.int64)


def _pose_candidate(t: PoseTopic) -> _Cand:
    frame, nframes = _main_frame(t)
    parent = parent_name(t.topic)
    if parent is not None and sanitise(parent):
        name = sanitise(parent)
        how = f"segment name from the topic path ({t.topic})"
        if basename(t.topic) == "camera_pose" and len(_parts(t.topic)) == 3 and \
                _parts(t.topic)[0] == "sfm":
            how = "default layout /sfm/<seg>/camera_pose"
    elif sanitise(frame):
        name = sanitise(frame)
        how = f"segment name from frame id {frame!r}"
    else:
        name = sanitise(basename(t.topic)) or "segment"
        how = "segment name from the topic name"
    reason = f"{mt.short_name(t.type)} topic; {how}"
    if nframes > 1:
        reason += f"; {nframes} distinct frame ids, mostly {frame!r}"
    if t.child is not None and t.child_names and t.type == mt.ODOMETRY:
        child = t.child_names[int(np.argmax(np.bincount(t.child)))]
        if child:
            reason += f"; child frame {child!r}"
    for note in t.notes:
        reason += f"; {note}"
    cand = _Cand(
        name=name,
        topic=t.topic,
        type=t.type,
        frame_id=frame,
        parts=[Part(t, _all(t))],
        rank=_rank(t.topic, t.type),
        reason=reason,
        samples=t.size,
    )
    if t.size == 0:
        cand.problem = "no messages" if t.messages == 0 else "no pose samples"
    return cand


def _tf_pairs(
    topics: list[PoseTopic],
) -> dict[tuple[str, str], list[Part]]:
    pairs: dict[tuple[str, str], list[Part]] = {}
    for t in topics:
        if t.child is None or t.size == 0:
            continue
        parents = [strip_frame(n) for n in t.frame_names]
        children = [strip_frame(n) for n in (t.child_names or [])]
        key = t.frame.astype(np.int64) * max(len(children), 1) + t.child
        for k in np.unique(key).tolist():
            rows = np.flatnonzero(key == k).astype(np.int64)
            pair = (parents[int(t.frame[rows[0]])], children[int(t.child[rows[0]])])
            pairs.setdefault(pair, []).append(Part(t, rows))
    return pairs


def _is_static_topic(topic: str) -> bool:
    return basename(topic) == "tf_static"


def _tf_edges(pairs: dict[tuple[str, str], list[Part]]) -> dict[tuple[str, str], Edge]:
    """Every parent -> child pair as a :class:`readers.tf.Edge` (static when it only comes
    from ``tf_static`` topics)."""
    edges: dict[tuple[str, str], Edge] = {}
    for (parent, child), parts in pairs.items():
        stamps, quats, poss = [], [], []
        for part in parts:
            t, rows = part.topic, part.rows
            stamps.append(np.where(t.stamped[rows], t.stamp[rows], t.log_time[rows]))
            quats.append(t.quat[rows])
            poss.append(t.pos[rows])
        static = all(_is_static_topic(p.topic.topic) for p in parts)
        edges[(parent, child)] = make_edge(
            parent, child, np.concatenate(stamps).astype(np.int64), np.concatenate(quats),
            np.concatenate(poss), topics=sorted({p.topic.topic for p in parts}), static=static)
    return edges


def _chain_cand(
    path: Path | None, name: str, chain: Chain, pairs: dict[tuple[str, str], list[Part]],
    how: str,
) -> _Cand:
    """A candidate whose poses are a composed TF chain."""
    from readers.tf import camera_edge

    lead = camera_edge(chain)
    parts = pairs[(lead.parent, lead.child)]
    label = _tf_topic_label([p for e in chain.edges for p in pairs[(e.parent, e.child)]])
    reason = f"{how}: TF chain {chain.describe()}, composed at the stamps of {lead.label}"
    cand = _Cand(name=name, topic=label, type=parts[0].topic.type, frame_id=chain.root,
                 parts=parts, rank=(1, mt.PREFERENCE.get(mt.TF_MESSAGE, 9), label),
                 reason=reason, samples=0, static_frames=static_prefix(chain))
    try:
        composed = compose(chain, str(path) if path is not None else "-")
    except ReaderError as err:
        cand.problem = err.what
        return cand
    cand.composed = composed
    cand.samples = int(composed.stamps.shape[0])
    if composed.warnings:
        cand.reason += "; " + "; ".join(composed.warnings)
    return cand


def static_prefix(chain: Chain) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Frames reached from the chain's root through static edges only, with their pose
    (quaternion ``x, y, z, w``, position) in the root frame."""
    q = np.array([[0.0, 0.0, 0.0, 1.0]])
    t = np.zeros((1, 3))
    out: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for e in chain.edges:
        if not e.static:
            break
        t = t + rotate(q, e.pos[-1:])
        q = qmul(q, e.quat[-1:])
        out[e.child] = (q[0].copy(), t[0].copy())
    return out


def _moved(points: NDArray[np.float64], q: NDArray[np.float64], t: NDArray[np.float64]
           ) -> NDArray[np.float64]:
    """Points from a frame into the root frame: ``R(q) p + t``."""
    if points.shape[0] == 0:
        return points
    qq = np.broadcast_to(q, (points.shape[0], 4))
    return np.ascontiguousarray(rotate(np.ascontiguousarray(qq), points) + t)


def _tf_topic_label(parts: list[Part]) -> str:
    names = sorted({p.topic.topic for p in parts}, key=lambda s: (basename(s) != "tf", s))
    return names[0]


def _prefer_why(win: _Cand, lose: _Cand) -> str:
    if win.rank[0] < lose.rank[0]:
        return "a camera_pose topic is preferred"
    if win.rank[1] < lose.rank[1]:
        return f"{mt.short_name(win.type)} is preferred over {mt.short_name(lose.type)}"
    return "the first in topic order is used"


def _detection(c: _Cand, *, taken: bool, reason: str) -> SegmentDetection:
    return SegmentDetection(
        name=c.name,
        pose_topic=c.topic,
        points_topic=None,
        taken=taken,
        reason=reason,
        frames=c.samples,
    )


def discover(
    path: Path,
    topics: list[TopicInfo],
    poses: dict[str, PoseTopic],
    points: dict[str, PointsTopic],
    options: ReadOptions,
    *,
    unsupported: dict[str, str],
) -> Discovery:
    """Decide the segments; see the module docstring."""
    if options.segments:
        return _explicit(path, topics, poses, points, options, unsupported=unsupported)
    return _auto(poses, points, options, unsupported)


def _auto(
    poses: dict[str, PoseTopic],
    points: dict[str, PointsTopic],
    options: ReadOptions,
    unsupported: dict[str, str],
) -> Discovery:
    camera = strip_frame(options.camera_frame)
    cands: list[_Cand] = []
    detections: list[SegmentDetection] = []
    tf_topics = [t for t in poses.values() if _is_tf(t)]
    for t in poses.values():
        if not _is_tf(t):
            cands.append(_pose_candidate(t))
    pairs = _tf_pairs(tf_topics)
    children = sorted({c for (_p, c) in pairs})
    edges = _tf_edges(pairs)
    chains, problems = find_chains(edges, camera)
    on_chain = {(e.parent, e.child) for ch in chains.values() for e in ch.edges}
    for prob in problems:
        detections.append(SegmentDetection(name=sanitise(prob.frame) or None,
                                           pose_topic=_tf_topic_label(
                                               [p for ps in pairs.values() for p in ps]),
                                           points_topic=None, taken=False, reason=prob.reason))
    for root, chain in chains.items():
        if len(chain.edges) > 1:
            cands.append(_chain_cand(None, sanitise(root) or "segment", chain, pairs,
                                     "TF tree"))
    for (parent, child), parts in pairs.items():
        label = _tf_topic_label(parts)
        n = sum(int(p.rows.shape[0]) for p in parts)
        name = sanitise(parent)
        direct_root = parent in chains and len(chains[parent].edges) == 1
        if not direct_root and (parent, child) in on_chain:
            continue  # a link of a chain (described there)
        if child == camera and not direct_root:
            above = sorted(p for (p, c) in pairs if c == parent)
            why = (f"{parent!r} has a parent ({', '.join(repr(a) for a in above)}), so it is "
                   "a link of a TF chain, not a segment" if above else
                   "not used (see the TF problems listed)")
            detections.append(SegmentDetection(
                name=name or None, pose_topic=label, points_topic=None, taken=False,
                reason=f"TF {parent!r} -> {child!r}: {why}; map it explicitly "
                f"(--segment {name or parent}={label}) to use it", frames=n))
            continue
        if child != camera:
            hint = ""
            if camera not in children:
                hint = f"; no transform in the recording has child {camera!r} (--camera-frame)"
            else:
                hint = f"; not on a TF chain down to {camera!r}"
            detections.append(
                SegmentDetection(
                    name=name or None,
                    pose_topic=label,
                    points_topic=None,
                    taken=False,
                    reason=f"TF {parent!r} -> {child!r}: child frame is not the camera "
                    f"frame {camera!r}{hint}",
                    frames=n,
                )
            )
            continue
        topics_used = ", ".join(sorted({p.topic.topic for p in parts}))
        type_name = parts[0].topic.type
        cands.append(
            _Cand(
                name=name or "segment",
                topic=label,
                type=type_name,
                frame_id=parent,
                parts=parts,
                rank=(1, mt.PREFERENCE.get(mt.TF_MESSAGE, 9), label),
                reason=f"TF {parent!r} -> camera frame {camera!r} on {topics_used}",
                samples=n,
            )
        )
    for topic, why in unsupported.items():
        detections.append(
            SegmentDetection(name=None, pose_topic=topic, points_topic=None, taken=False,
                             reason=why)
        )

    takes: list[Take] = []
    by_name: dict[str, list[_Cand]] = {}
    for c in cands:
        by_name.setdefault(c.name, []).append(c)
    order = sorted(by_name, key=lambda n: min(c.rank[2] for c in by_name[n]))
    for name in order:
        group = by_name[name]
        usable = sorted((c for c in group if c.problem is None), key=lambda c: c.rank)
        for c in group:
            if c.problem is not None:
                detections.append(_detection(c, taken=False, reason=f"{c.reason}; {c.problem}"))
        if not usable:
            continue
        win = usable[0]
        takes.append(Take(win.name, win.topic, win.frame_id, win.parts, win.reason,
                          composed=win.composed, static_frames=win.static_frames))
        for lose in usable[1:]:
            detections.append(
                _detection(
                    lose,
                    taken=False,
                    reason=f"segment {name!r} already taken from {win.topic} "
                    f"({_prefer_why(win, lose)})",
                )
            )

    takes.sort(key=_first_log_time)
    _match_points(takes, points, detections)
    return Discovery(takes=takes, detections=detections)


def _first_log_time(take: Take) -> int:
    """Recording order: the log time of a segment's first sample."""
    times = [int(p.topic.log_time[p.rows].min()) for p in take.parts if p.rows.shape[0]]
    return min(times) if times else 2**63 - 1


def _match_points(
    takes: list[Take], points: dict[str, PointsTopic], detections: list[SegmentDetection]
) -> None:
    by_name = {t.name: t for t in takes}
    by_frame: dict[str, Take] = {}
    for t in takes:
        by_frame.setdefault(strip_frame(t.frame_id), t)
    fixed: dict[str, tuple[Take, tuple[NDArray[np.float64], NDArray[np.float64]]]] = {}
    for t in takes:
        for f, pose in t.static_frames.items():
            fixed.setdefault(f, (t, pose))
    claims: dict[str, list[tuple[tuple[int, int, str], PointsTopic, str]]] = {}
    for given in points.values():
        pt = given
        parent = parent_name(pt.topic)
        frame = strip_frame(pt.frame_id)
        target: Take | None = None
        how = ""
        prio = 9
        if parent is not None and sanitise(parent) in by_name:
            target, how, prio = by_name[sanitise(parent)], "topic path", 0
        elif frame and frame in by_frame:
            target, how, prio = by_frame[frame], f"frame id {frame!r}", 1
        elif frame and sanitise(frame) in by_name:
            target, how, prio = by_name[sanitise(frame)], f"frame id {frame!r}", 1
        elif frame and frame in fixed:
            target, (fq, ft) = fixed[frame]
            how = (f"frame id {frame!r}, fixed to {target.frame_id!r} by static transforms, "
                   f"moved into it")
            prio = 2
            pt = replace(pt, points=_moved(pt.points, fq, ft))
        if target is None:
            want = []
            if parent is not None:
                want.append(f"named {sanitise(parent)!r}")
            if frame:
                want.append(f"with frame id {frame!r}")
            detections.append(
                SegmentDetection(
                    name=None,
                    pose_topic=None,
                    points_topic=pt.topic,
                    taken=False,
                    reason=f"{mt.short_name(pt.type)} topic: no segment "
                    f"{' or '.join(want) or 'to match'}",
                    points=int(pt.points.shape[0]),
                )
            )
            continue
        rank = (0 if basename(pt.topic) == "points" else 1, prio, pt.topic)
        claims.setdefault(target.name, []).append((rank, pt, how))
    for name, group in claims.items():
        group.sort(key=lambda g: g[0])
        _rank_w, win, how = group[0]
        take = by_name[name]
        take.points = win
        take.points_reason = f"points from {win.topic} (matched by {how})"
        for _r, lose, _how in group[1:]:
            detections.append(
                SegmentDetection(
                    name=name,
                    pose_topic=None,
                    points_topic=lose.topic,
                    taken=False,
                    reason=f"segment {name!r} already has points from {win.topic}",
                    points=int(lose.points.shape[0]),
                )
            )


def _resolve(topic: str, known: dict[str, str]) -> str | None:
    if topic in known:
        return topic
    stripped = topic.strip("/")
    for t in known:
        if t.strip("/") == stripped:
            return t
    return None


def _explicit(
    path: Path,
    topics: list[TopicInfo],
    poses: dict[str, PoseTopic],
    points: dict[str, PointsTopic],
    options: ReadOptions,
    *,
    unsupported: dict[str, str],
) -> Discovery:
    camera = strip_frame(options.camera_frame)
    types = {t.topic: t.type for t in topics}
    seen: set[str] = set()
    takes: list[Take] = []
    detections: list[SegmentDetection] = []
    for spec in options.segments:
        if spec.name in seen:
            raise ReaderError(path, f"segment {spec.name!r} is mapped twice")
        seen.add(spec.name)
        topic = _resolve(spec.pose_topic, types)
        if topic is None:
            raise ReaderError(
                path, f"segment {spec.name!r}: pose topic {spec.pose_topic} is not in the "
                f"recording (topics: {', '.join(sorted(types)) or 'none'})"
            )
        kind = mt.kind_of(types[topic])
        if kind is None or kind == "points":
            raise ReaderError(
                path, f"segment {spec.name!r}: {topic} has type {types[topic]}, not a pose type"
            )
        t = poses.get(topic)
        if t is None:
            why = unsupported.get(topic, "no decoder")
            raise ReaderError(path, f"segment {spec.name!r}: {topic} cannot be decoded ({why})",
                              topic=topic)
        composed: Composed | None = None
        static_frames: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        if _is_tf(t):
            pairs = _tf_pairs([t])
            parts = pairs.get((strip_frame(spec.name), camera))
            frame = strip_frame(spec.name)
            reason = f"explicit mapping: TF {frame!r} -> {camera!r}"
            if not parts:
                tf_all = [x for x in poses.values() if _is_tf(x)]
                all_pairs = _tf_pairs(tf_all)
                found = chain_from(_tf_edges(all_pairs), frame, camera)
                if isinstance(found, str):
                    have = ", ".join(f"{p}->{c}" for p, c in sorted(all_pairs)) or "none"
                    raise ReaderError(
                        path,
                        f"segment {spec.name!r}: no transform chain {frame!r} -> camera frame "
                        f"{camera!r}: {found} (transforms: {have})",
                        topic=topic,
                    )
                cand = _chain_cand(path, spec.name, found, all_pairs, "explicit mapping")
                if cand.problem is not None:
                    raise ReaderError(path, f"segment {spec.name!r}: {cand.problem}",
                                      topic=topic)
                parts, reason, composed = cand.parts, cand.reason, cand.composed
                static_frames = cand.static_frames
        else:
            parts = [Part(t, _all(t))]
            frame = _main_frame(t)[0]
            reason = f"explicit mapping: {mt.short_name(t.type)} topic"
            for note in t.notes:
                reason += f"; {note}"
        take = Take(spec.name, topic, frame, parts, reason, composed=composed,
                    static_frames=static_frames)
        if spec.points_topic:
            ptopic = _resolve(spec.points_topic, types)
            if ptopic is None:
                raise ReaderError(
                    path, f"segment {spec.name!r}: points topic {spec.points_topic} is not in "
                    "the recording"
                )
            if mt.kind_of(types[ptopic]) != "points":
                raise ReaderError(
                    path,
                    f"segment {spec.name!r}: {ptopic} has type {types[ptopic]}, not a points "
                    "type",
                )
            pt = points.get(ptopic)
            if pt is None:
                why = unsupported.get(ptopic, "no decoder")
                raise ReaderError(
                    path, f"segment {spec.name!r}: {ptopic} cannot be decoded ({why})",
                    topic=ptopic,
                )
            take.points = pt
            take.points_reason = f"points from {ptopic}"
        takes.append(take)
    mapped = {t.pose_topic for t in takes}
    for info in topics:
        kind = mt.kind_of(info.type)
        if kind is not None and kind != "points" and info.topic not in mapped:
            detections.append(
                SegmentDetection(
                    name=None,
                    pose_topic=info.topic,
                    points_topic=None,
                    taken=False,
                    reason="not in the explicit mapping (auto-detection is off)",
                )
            )
    return Discovery(takes=takes, detections=detections)
