"""Topics to segments (``docs/input-layout.md``), with a reason for every candidate.

Auto-detection:

- every pose-like topic (PoseStamped, PoseWithCovarianceStamped, Odometry, TransformStamped,
  Path, foxglove PoseInFrame / PosesInFrame / FrameTransform) is a candidate camera track;
  its segment name is the topic's parent path (``/sfm/<seg>/camera_pose`` -> ``<seg>``), or,
  for a top-level topic, its frame id (``/odom`` with frame ``odom`` -> ``odom``);
- TF (TFMessage, FrameTransforms, and transforms on a topic named ``tf``/``tf_static``): each
  distinct parent frame with a transform to the camera frame is a segment;
- when several candidates give one segment name, the preferred one is taken (a
  ``camera_pose`` topic first, then by type: PoseStamped/PoseInFrame, covariance pose,
  transform, path, odometry, TF) and the others say why they were not;
- points topics are matched to segments by parent path, then by frame id.

An explicit mapping (``--segment``) takes exactly the mapped topics and fails loudly when a
topic is missing or of the wrong type.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from readers import msgtypes as mt
from readers.collect import PointsTopic, PoseTopic
from readers.errors import ReaderError
from readers.records import ReadOptions, SegmentDetection, TopicInfo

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
    unsupported: dict[str, str],
) -> Discovery:
    """Decide the segments; see the module docstring."""
    if options.segments:
        return _explicit(path, topics, poses, points, options)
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
    for (parent, child), parts in pairs.items():
        label = _tf_topic_label(parts)
        n = sum(int(p.rows.shape[0]) for p in parts)
        name = sanitise(parent)
        if child != camera:
            hint = ""
            if camera not in children:
                hint = f"; no transform in the recording has child {camera!r} (--camera-frame)"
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
        takes.append(Take(win.name, win.topic, win.frame_id, win.parts, win.reason))
        for lose in usable[1:]:
            detections.append(
                _detection(
                    lose,
                    taken=False,
                    reason=f"segment {name!r} already taken from {win.topic} "
                    f"({_prefer_why(win, lose)})",
                )
            )

    _match_points(takes, points, detections)
    return Discovery(takes=takes, detections=detections)


def _match_points(
    takes: list[Take], points: dict[str, PointsTopic], detections: list[SegmentDetection]
) -> None:
    by_name = {t.name: t for t in takes}
    by_frame: dict[str, Take] = {}
    for t in takes:
        by_frame.setdefault(strip_frame(t.frame_id), t)
    claims: dict[str, list[tuple[tuple[int, int, str], PointsTopic, str]]] = {}
    for pt in points.values():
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
            raise ReaderError(path, f"segment {spec.name!r}: {topic} cannot be decoded",
                              topic=topic)
        if _is_tf(t):
            pairs = _tf_pairs([t])
            parts = pairs.get((strip_frame(spec.name), camera))
            if not parts:
                have = ", ".join(f"{p}->{c}" for p, c in sorted(pairs)) or "none"
                raise ReaderError(
                    path,
                    f"segment {spec.name!r}: no transform {spec.name!r} -> camera frame "
                    f"{camera!r} (transforms: {have})",
                    topic=topic,
                )
            frame = strip_frame(spec.name)
            reason = f"explicit mapping: TF {frame!r} -> {camera!r}"
        else:
            parts = [Part(t, _all(t))]
            frame = _main_frame(t)[0]
            reason = f"explicit mapping: {mt.short_name(t.type)} topic"
            for note in t.notes:
                reason += f"; {note}"
        take = Take(spec.name, topic, frame, parts, reason)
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
                raise ReaderError(path, f"segment {spec.name!r}: {ptopic} cannot be decoded",
                                  topic=ptopic)
            take.points = pt
            take.points_reason = "explicit mapping"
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


def frame_summary(counter: Counter[str]) -> str:
    """``'a' (3), 'b' (1)`` for messages."""
    return ", ".join(f"{k!r} ({v})" for k, v in counter.most_common())
