"""The reader and scorer options of one analysis, as ``analyze``, ``annotate`` and
``batch`` take them (from the command line or from Python).

Kept apart from the scorer so that the batch process and the workers' job descriptions can
carry them without importing numpy.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from bgrerun.core.defaults import COMMON_FRAMES, SWITCH_PENALTY, WINDOW_S  # numpy-free

if TYPE_CHECKING:
    from bgrerun.core.scorer import ScoreOptions
    from readers.records import ReadOptions


@dataclass(frozen=True, slots=True)
class AnalysisOptions:
    """How to read a recording and score it.

    Attributes
    ----------
    segments:
        Explicit ``NAME=POSE_TOPIC[,POINTS_TOPIC]`` mappings (empty: auto-detection).
    mapping:
        A TOML mapping file (see :func:`readers.load_mapping`); flags win over it.
    camera_frame, pose_direction, points_mode:
        As ``--camera-frame``, ``--pose-direction``, ``--points-mode`` (``None``: default).
    tolerance_ms:
        Stamp matching tolerance between segments (``None``: a quarter period).
    interpolate:
        Resample segments (linear + SLERP) instead of matching stamps.
    min_frames:
        Fewest common frames for two segments to be compared.
    seed:
        Seed of the heading criterion's sampling.
    fps:
        As ``--fps``: frame rate of inputs without stamps (COLMAP models, KITTI files).
    max_inflate_ratio, max_inflate_bytes:
        As ``--max-inflate-ratio``, ``--max-inflate-size`` (``None``: the readers' defaults,
        :class:`readers.ReadOptions`).
    window_s, switch_penalty:
        As ``--window-s``, ``--switch-penalty``: the background timeline's window and cost
        of a change of background (``None``: the scorer's defaults,
        :class:`bgrerun.core.scorer.ScoreOptions`).
    """

    segments: tuple[str, ...] = ()
    mapping: str | None = None
    camera_frame: str | None = None
    pose_direction: str | None = None
    points_mode: str | None = None
    tolerance_ms: float | None = None
    interpolate: bool = False
    min_frames: int = COMMON_FRAMES
    seed: int = 0
    fps: float | None = None
    max_inflate_ratio: float | None = None
    max_inflate_bytes: int | None = None
    window_s: float | None = None
    switch_penalty: float | None = None

    def read_options(self) -> ReadOptions:
        """The readers' options: the mapping file first, the explicit values on top.

        Raises :class:`readers.ReaderError` for a bad mapping file or value.
        """
        from readers.options import build_options

        return build_options(segments=self.segments, mapping=self.mapping,
                             camera_frame=self.camera_frame,
                             pose_direction=self.pose_direction, points_mode=self.points_mode,
                             fps=self.fps, max_inflate_ratio=self.max_inflate_ratio,
                             max_inflate_bytes=self.max_inflate_bytes)

    def score_options(self, *, evidence: bool = False, jobs: int = 0) -> ScoreOptions:
        """The scorer's options (``evidence``, ``jobs``: as
        :class:`bgrerun.core.scorer.ScoreOptions`; a batch worker passes ``jobs=1``)."""
        from bgrerun.core.scorer import ScoreOptions

        return ScoreOptions(
            tolerance_ns=None if self.tolerance_ms is None else round(self.tolerance_ms * 1e6),
            interpolate=self.interpolate, min_common_frames=self.min_frames, seed=self.seed,
            evidence=evidence, jobs=jobs,
            window_s=WINDOW_S if self.window_s is None else self.window_s,
            switch_penalty=SWITCH_PENALTY if self.switch_penalty is None else self.switch_penalty,
        )

    def as_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict (every field, so that the digest covers any
        option added later)."""
        doc = {**asdict(self), "segments": list(self.segments)}
        for key in ("max_inflate_ratio", "max_inflate_bytes", "window_s", "switch_penalty"):
            if doc[key] is None:  # unset: digests of earlier batch indexes stay valid
                del doc[key]
        return doc

    def digest(self) -> str:
        """SHA-256 of the options as canonical JSON; a mapping file counts by its content.

        Raises ``OSError`` when the mapping file cannot be read.
        """
        doc = self.as_dict()
        if doc.get("fps") is None:
            del doc["fps"]  # added later: digests of runs without it stay as they were
        if self.mapping is not None:
            with open(self.mapping, "rb") as fh:
                doc["mapping"] = {"sha256": hashlib.file_digest(fh, "sha256").hexdigest()}
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()
