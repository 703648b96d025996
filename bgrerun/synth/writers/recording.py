"""The one public function, :func:`write_recording`: segments -> streams of neutral
messages -> an encoder -> a container, staged beside the target and renamed when complete."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bgrerun.synth.writers.foxglove import JsonEncoder, ProtobufEncoder
from bgrerun.synth.writers.images import Video
from bgrerun.synth.writers.layouts import (
    FOXGLOVE_LAYOUTS,
    TF_TYPES,
    TOPIC_SUFFIX,
    check_options,
)
from bgrerun.synth.writers.messages import (
    Encoder,
    Payload,
    Pose,
    Poses,
    Stream,
    Text,
    invert_poses,
    pack_cloud,
)
from bgrerun.synth.writers.ros import RosEncoder
from bgrerun.synth.writers.sinks import McapSink, Ros1BagSink, Ros2BagSink, Sink
from readers.records import F64, I64, SegmentTrack

# --------------------------------------------------------------------------------------
# Staging: write beside the target, rename on success.


@contextmanager
def _staging(target: Path, *, overwrite: bool) -> Iterator[Path]:
    if (target.exists() or target.is_symlink()) and not overwrite:
        msg = f"{target} exists already (pass overwrite=True to replace it)"
        raise FileExistsError(msg)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        staged = tmpdir / target.name
        yield staged
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif staged.is_dir() and (target.exists() or target.is_symlink()):
            target.unlink()
        os.replace(staged, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


# --------------------------------------------------------------------------------------
# Streams.


@dataclass(frozen=True, slots=True)
class _Track:
    """A segment as it is written: its frame and its (possibly inverted) poses."""

    seg: SegmentTrack
    frame: str
    stamps: I64
    quat: F64
    pos: F64

    def pose(self, i: int, child: str) -> Pose:
        x, y, z = (float(v) for v in self.pos[i])
        qx, qy, qz, qw = (float(v) for v in self.quat[i])
        return Pose(int(self.stamps[i]), self.frame, child, (x, y, z), (qx, qy, qz, qw))

    def poses(self, child: str) -> tuple[Pose, ...]:
        return tuple(self.pose(i, child) for i in range(self.stamps.shape[0]))


def _single_stream(topic: str, type_key: str, track: _Track, child: str) -> Stream:
    return Stream(topic, type_key, track.stamps, lambda i: track.pose(i, child))


def _batch_stream(topic: str, type_key: str, track: _Track, child: str, stamp: int) -> Stream:
    return Stream(
        topic,
        type_key,
        np.array([stamp], dtype=np.int64),
        lambda _i: Poses(stamp, track.frame, track.poses(child)),
    )


def _tf_stream(
    topic: str, type_key: str, tracks: Sequence[tuple[_Track, str]], *, group: bool, latching: bool
) -> Stream:
    """Transforms of several tracks on one TF topic, one message per stamp or per transform."""
    stamps = np.concatenate([t.stamps for t, _ in tracks]).astype(np.int64)
    which = np.concatenate([np.full(t.stamps.shape[0], k) for k, (t, _) in enumerate(tracks)])
    row = np.concatenate([np.arange(t.stamps.shape[0]) for t, _ in tracks])
    order = np.lexsort((row, which, stamps))
    stamps, which, row = stamps[order], which[order], row[order]
    if group and type_key != "FrameTransform":
        times, starts = np.unique(stamps, return_index=True)
        ends = np.append(starts[1:], stamps.shape[0])
    else:
        times = stamps
        starts = np.arange(stamps.shape[0])
        ends = starts + 1

    def make(i: int) -> Payload:
        items = tuple(
            tracks[int(which[j])][0].pose(int(row[j]), tracks[int(which[j])][1])
            for j in range(int(starts[i]), int(ends[i]))
        )
        if type_key == "FrameTransform":
            return items[0]
        return Poses(int(times[i]), "", items)

    return Stream(topic, type_key, times.astype(np.int64), make, latching=latching)


def _points_stream(
    topic: str,
    type_key: str,
    track: _Track,
    *,
    fallback: int,
    repeat: int,
    split: bool,
    cloud_layout: str,
    big_endian: bool,
    organised: bool,
) -> Stream:
    n = track.stamps.shape[0]
    if n:
        idx = [round((j + 1) * (n - 1) / repeat) for j in range(repeat)]
        times = track.stamps[idx].astype(np.int64)
    else:
        times = np.full(repeat, fallback, dtype=np.int64)
    pts = np.asarray(track.seg.points, dtype=np.float64)
    parts = np.array_split(pts, repeat) if split else [pts] * repeat

    def make(i: int) -> Payload:
        return pack_cloud(
            parts[i],
            stamp=int(times[i]),
            frame_id=track.frame,
            cloud_layout=cloud_layout,
            big_endian=big_endian,
            organised=organised,
        )

    return Stream(topic, type_key, times, make)


def _topic(prefix: str, name: str, suffix: str) -> str:
    base = prefix.rstrip("/")
    return f"{base}/{name}/{suffix}"


# --------------------------------------------------------------------------------------
# The public function.


def write_recording(
    path: str | Path,
    segments: Sequence[SegmentTrack],
    *,
    layout: str = "mcap-ros2",
    pose_type: str = "PoseStamped",
    points_type: str = "PointCloud2",
    camera_frame: str = "camera",
    points_repeat: int = 1,
    points_split: bool = False,
    cloud_layout: str = "xyz32",
    big_endian: bool = False,
    organised: bool = False,
    compression: str | None = None,
    pose_direction: str = "camera-in-segment",
    topic_prefix: str = "/sfm",
    pose_topics: Mapping[str, str] | None = None,
    points_topics: Mapping[str, str] | None = None,
    tf_topic: str = "/tf",
    tf_static_topic: str = "/tf_static",
    tf_static_segments: Collection[str] = (),
    tf_group_by_stamp: bool = True,
    distractors: bool = False,
    chunk_size: int | None = None,
    mcap_summary: bool = True,
    ros2bag_version: int = 9,
    overwrite: bool = False,
    video: Video | None = None,
) -> Path:
    """Write ``segments`` as a multi-body SfM recording in one of :data:`LAYOUTS`.

    The output is staged in a hidden temporary directory beside ``path`` and renamed onto
    ``path`` only once complete: a failure never leaves a partial recording behind.

    Parameters
    ----------
    path:
        Target file (MCAP, ROS 1 bag) or directory (ROS 2 bag, holding ``metadata.yaml``
        and ``<name>.db3`` or ``<name>.mcap``). Its parent must exist.
    segments:
        The segments to write, in this order. ``name`` is used in topic names,
        ``frame_id`` (or ``name`` if empty) as ``header.frame_id`` / foxglove ``frame_id``
        and as the TF parent frame. ``pose_topic`` / ``points_topic`` are ignored (see
        ``pose_topics``, ``points_topics``). Empty ``points`` mean no points topic for the
        segment. Values are written as given (non-finite values and non-unit
        quaternions included, for bad-input tests); stamps must be non-negative integers.
    layout:
        ``mcap-ros2`` (ROS 2 Humble definitions, ``ros2msg`` schemas, CDR little-endian),
        ``mcap-ros1`` (ROS 1 Noetic definitions, ``ros1msg``, channel metadata ``md5sum``),
        ``mcap-json`` / ``mcap-protobuf`` (foxglove schemas), ``ros1bag``,
        ``ros2bag-sqlite3``, ``ros2bag-mcap``.
    pose_type:
        ROS layouts: ``PoseStamped`` (``<prefix>/<seg>/camera_pose``), ``Odometry``
        (``.../odom``, ``pose.pose``, ``child_frame_id`` = camera frame),
        ``PoseWithCovarianceStamped`` (``.../pose_cov``), ``TransformStamped``
        (``.../transform``, ``child_frame_id`` = camera frame), ``TFMessage`` (on
        ``tf_topic``: parent = segment frame, child = camera frame), ``Path``
        (``.../path``: one message holding all poses, each a PoseStamped with its own
        stamp; the Path's stamp is the segment's last stamp). Foxglove layouts:
        ``PoseInFrame`` (``.../camera_pose``), ``PosesInFrame`` (``.../path``, one message,
        stamped with the last stamp; the schema has no per-pose stamps),
        ``FrameTransform`` (on ``tf_topic``, one transform per message) and
        ``FrameTransforms`` (on ``tf_topic``). Covariances are ``1e-4`` on the diagonal,
        twists zero.
    points_type:
        ``PointCloud2`` (ROS layouts), ``PointCloud`` (foxglove layouts: identity ``pose``)
        or ``none``; topic ``<prefix>/<seg>/points``.
    camera_frame:
        Child frame id of the camera (TF, TransformStamped, Odometry).
    points_repeat:
        Number of clouds per segment, stamped at the segment stamps with indices
        ``round((j + 1) (N - 1) / points_repeat)``, ``j = 0..points_repeat-1`` (one cloud:
        at the last stamp).
    points_split:
        With ``points_repeat > 1``: ``False`` repeats the whole cloud in every message
        (latest = union = all points); ``True`` splits the points, in order, into
        ``points_repeat`` consecutive parts (``numpy.array_split``), so that their union is
        all points and the latest is the last part.
    cloud_layout:
        ``xyz32`` (float32 ``x, y, z``, point step 12), ``xyzi-padded`` (float32 ``x, y, z``
        at 0, 4, 8, padding, float32 ``intensity`` at 16, uint16 ``ring`` at 20, float64
        ``time`` at 24, point step 32) or ``xyz64`` (float64, point step 24).
    big_endian:
        PointCloud2 only: ``is_bigendian`` true, field data byte-swapped.
    organised:
        PointCloud2 only: a 4-row cloud (``height`` 4, ``is_dense`` false) where every 5th
        cell, and the padding cells at the end, are NaN points; the valid cells hold the
        points in order, so dropping NaN points gives the input points back.
    compression:
        MCAP layouts: ``zstd`` (default), ``lz4``, ``none`` (chunk compression).
        ``ros1bag``: ``none`` (default), ``bz2``, ``lz4``. ``ros2bag-sqlite3``: ``none``
        (default) or ``zstd`` (per-message); ``ros2bag-mcap``: ``none`` (default) or
        ``zstd`` (MCAP chunks).
    pose_direction:
        ``camera-in-segment`` writes the poses as given; ``segment-in-camera`` writes their
        inverses (world-to-camera, COLMAP-style), with frame ids and parent/child
        unchanged, to test readers' ``--pose-direction``.
    topic_prefix:
        Prefix of the per-segment topics (``/sfm``).
    pose_topics, points_topics:
        Per segment name, a topic replacing the default pose / points topic (explicit
        mapping tests). Pose topics do not apply to TF pose types.
    tf_topic, tf_static_topic:
        TF topics for ``TFMessage``, ``FrameTransform`` and ``FrameTransforms``.
    tf_static_segments:
        Names of segments whose transforms go to ``tf_static_topic`` (latched / transient
        local) instead of ``tf_topic``.
    tf_group_by_stamp:
        ``TFMessage`` / ``FrameTransforms``: one message per distinct stamp holding every
        segment's transform at that stamp (as a TF broadcaster does); ``False``: one
        transform per message.
    distractors:
        Add what real recordings carry besides the segments: a ``world -> base_link``
        transform on ``tf_topic`` at the first segment's stamps (``TFMessage`` for ROS
        layouts, ``FrameTransforms`` if that is the pose type, else ``FrameTransform``)
        and, in ROS layouts, ``/sfm/status`` (``std_msgs/String``) at each segment's first
        stamp.
    chunk_size:
        MCAP chunk size, ROS 1 bag chunk threshold, in bytes (default 1 MiB); not
        settable for ROS 2 bags.
    mcap_summary:
        ``False`` writes an MCAP without summary section (no index, no statistics).
    ros2bag_version:
        ``metadata.yaml`` version, 8 or 9.
    overwrite:
        Replace an existing ``path``; otherwise :class:`FileExistsError`.
    video:
        A camera's images, intrinsics and segment masks to write too (:class:`Video`).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        Unknown option values or impossible combinations (foxglove types in a ROS layout,
        ``big_endian`` with foxglove ``PointCloud``, bad segment names, ...).
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

    Notes
    -----
    Every message is stamped with its segment's stamps (integer nanoseconds; MCAP log and
    publish time, ROS bag time = the message stamp), and messages of all topics are
    written merged in stamp order (ties: pose topics, TF, points, others; each in segment
    order), as a recorder would. Segments keep their own stamps; nothing is resampled.
    Non-finite values in ``mcap-json`` come out as the ``NaN`` / ``Infinity`` tokens of
    Python's ``json``.
    """
    target = Path(path)
    segs = list(segments)
    pose_map = dict(pose_topics or {})
    points_map = dict(points_topics or {})
    static = set(tf_static_segments)
    chosen = check_options(
        segs,
        layout=layout,
        pose_type=pose_type,
        points_type=points_type,
        camera_frame=camera_frame,
        points_repeat=points_repeat,
        points_split=points_split,
        cloud_layout=cloud_layout,
        big_endian=big_endian,
        organised=organised,
        compression=compression,
        pose_direction=pose_direction,
        chunk_size=chunk_size,
        mcap_summary=mcap_summary,
        tf_static_segments=static,
        ros2bag_version=ros2bag_version,
        pose_topics=pose_map,
        points_topics=points_map,
    )
    foxglove = layout in FOXGLOVE_LAYOUTS

    tracks: list[_Track] = []
    for seg in segs:
        quat = np.asarray(seg.quat_xyzw, dtype=np.float64)
        pos = np.asarray(seg.position, dtype=np.float64)
        if pose_direction == "segment-in-camera":
            quat, pos = invert_poses(quat, pos)
        stamps = np.asarray(seg.stamps_ns).astype(np.int64)
        tracks.append(_Track(seg, seg.frame_id or seg.name, stamps, quat, pos))
    nonempty = [t for t in tracks if t.stamps.shape[0]]
    fallback = min((int(t.stamps.min()) for t in nonempty), default=0)

    streams: list[Stream] = []
    tf_entries: dict[bool, list[tuple[_Track, str]]] = {False: [], True: []}
    for track in tracks:
        name = track.seg.name
        if pose_type in TF_TYPES:
            tf_entries[name in static].append((track, camera_frame))
            continue
        topic = pose_map.get(name) or _topic(topic_prefix, name, TOPIC_SUFFIX[pose_type])
        if pose_type in ("Path", "PosesInFrame"):
            last = int(track.stamps.max()) if track.stamps.shape[0] else fallback
            streams.append(_batch_stream(topic, pose_type, track, camera_frame, last))
        else:
            streams.append(_single_stream(topic, pose_type, track, camera_frame))

    tf_type = (
        pose_type if pose_type in TF_TYPES else ("FrameTransform" if foxglove else "TFMessage")
    )
    if distractors and nonempty:
        first = nonempty[0]
        n = first.stamps.shape[0]
        world = _Track(
            first.seg,
            "world",
            first.stamps,
            np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
            np.tile([1.0, 0.0, 0.5], (n, 1)),
        )
        tf_entries[False].insert(0, (world, "base_link"))
    for is_static, entries in tf_entries.items():
        if entries:
            streams.append(
                _tf_stream(
                    tf_static_topic if is_static else tf_topic,
                    tf_type,
                    entries,
                    group=tf_group_by_stamp,
                    latching=is_static,
                )
            )

    if points_type != "none":
        for track in tracks:
            if track.seg.points.shape[0] == 0:
                continue
            name = track.seg.name
            streams.append(
                _points_stream(
                    points_map.get(name) or _topic(topic_prefix, name, "points"),
                    points_type,
                    track,
                    fallback=fallback,
                    repeat=points_repeat,
                    split=points_split,
                    cloud_layout=cloud_layout,
                    big_endian=big_endian,
                    organised=organised,
                )
            )

    if distractors and not foxglove and nonempty:
        firsts = sorted((int(t.stamps.min()), k) for k, t in enumerate(tracks) if t.stamps.shape[0])
        texts = [f"tracking {tracks[k].seg.name}" for _, k in firsts]
        streams.append(
            Stream(
                "/sfm/status",
                "String",
                np.array([s for s, _ in firsts], dtype=np.int64),
                lambda i: Text(firsts[i][0], texts[i]),
            )
        )

    if video is not None:
        streams.extend(video.streams(foxglove=foxglove))

    topics = [s.topic for s in streams]
    duplicated = sorted({t for t in topics if topics.count(t) > 1})
    if duplicated:
        msg = f"several streams would share topic(s) {', '.join(duplicated)}"
        raise ValueError(msg)

    with _staging(target, overwrite=overwrite) as staged:
        _write_streams(
            staged,
            streams,
            layout=layout,
            compression=chosen,
            chunk_size=chunk_size,
            mcap_summary=mcap_summary,
            ros2bag_version=ros2bag_version,
        )
    return target


def _open_sink(
    path: Path,
    *,
    layout: str,
    compression: str,
    chunk_size: int | None,
    mcap_summary: bool,
    ros2bag_version: int,
) -> tuple[Sink, Encoder]:
    if layout in ("mcap-ros2", "mcap-ros1"):
        ros1 = layout == "mcap-ros1"
        ros = RosEncoder(ros1=ros1)
        sink: Sink = McapSink(
            path,
            ros,
            profile="ros1" if ros1 else "ros2",
            compression=compression,
            chunk_size=chunk_size,
            summary=mcap_summary,
        )
        return sink, ros
    if layout in FOXGLOVE_LAYOUTS:
        enc: Encoder = JsonEncoder() if layout == "mcap-json" else ProtobufEncoder()
        sink = McapSink(
            path,
            enc,
            profile="",
            compression=compression,
            chunk_size=chunk_size,
            summary=mcap_summary,
        )
        return sink, enc
    if layout == "ros1bag":
        ros = RosEncoder(ros1=True)
        return Ros1BagSink(path, ros, compression=compression, chunk_size=chunk_size), ros
    ros = RosEncoder(ros1=False)
    storage = "mcap" if layout == "ros2bag-mcap" else "sqlite3"
    sink = Ros2BagSink(
        path, ros, storage=storage, compression=compression, version=ros2bag_version
    )
    return sink, ros


def _write_streams(
    path: Path,
    streams: Sequence[Stream],
    *,
    layout: str,
    compression: str,
    chunk_size: int | None,
    mcap_summary: bool,
    ros2bag_version: int,
) -> None:
    sink, encoder = _open_sink(
        path,
        layout=layout,
        compression=compression,
        chunk_size=chunk_size,
        mcap_summary=mcap_summary,
        ros2bag_version=ros2bag_version,
    )
    try:
        channels = [sink.channel(s) for s in streams]
        if streams:
            times = np.concatenate([s.times for s in streams])
            which = np.concatenate([np.full(s.times.shape[0], k) for k, s in enumerate(streams)])
            local = np.concatenate([np.arange(s.times.shape[0]) for s in streams])
            for j in np.lexsort((local, which, times)):
                k, i = int(which[j]), int(local[j])
                stream = streams[k]
                data = encoder.encode(stream.type_key, stream.make(i), i)
                sink.write(channels[k], int(times[j]), data)
    except BaseException:
        sink.abort()
        raise
    sink.close()
