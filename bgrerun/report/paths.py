"""Entity paths of the report, shared by the logging and the blueprint.

::

    {prefix}/summary                               TextDocument (markdown)
    {prefix}/tables/{planarity,independence,scales} TextDocument
    {prefix}/hypotheses/{h}                        ViewCoordinates (display: +z up)
    {prefix}/hypotheses/{h}/note                   TextDocument
    {prefix}/hypotheses/{h}/world                  Transform3D (static: h's frame levelled)
    {prefix}/hypotheses/{h}/world/camera           Transform3D per frame, Pinhole
    {prefix}/hypotheses/{h}/world/camera_path      LineStrips3D
    {prefix}/hypotheses/{h}/world/segments/{k}/body  Transform3D per frame, Points3D
    {prefix}/hypotheses/{h}/world/camera_trail     LineStrips3D per frame (recent trail)
    {prefix}/hypotheses/{h}/world/segments/{k}/path  LineStrips3D (centroid path)
    {prefix}/hypotheses/{h}/world/segments/{k}/trail LineStrips3D per frame (recent trail)
    {prefix}/evidence/{probability,<criterion>}/hypotheses
                                                   Scalars on frame/time, one series per
                                                   hypothesis (NaN: none), SeriesLines
    {prefix}/evidence/probability/{undecided_below,settles}
                                                   Scalars: the threshold, the settling
    {prefix}/curves/{h}/{k}/{group}/curve          BarChart over log10 m (static): the
                                                   curve and its own optimum (a thin bar
                                                   standing out of it)
    {prefix}/curves/{h}/{k}/{group}/{own,chosen}   BarChart (static): the criterion's own
                                                   90 % interval (white); the chosen
                                                   scale and its interval (red)
    {prefix}/curves/{h}/{k}/note                   TextDocument
    {prefix}/timeline/replay                       the followed replay of a timeline: as a
                                                   hypothesis' replay (world/camera,
                                                   world/segments/{k}/...), in the frame of
                                                   whichever background segment is current,
    {prefix}/timeline/replay/world/background/{g}  Points3D per span of g (display frame)
"""

from __future__ import annotations

from dataclasses import dataclass

import rerun as rr

#: The curve groups drawn per (hypothesis, object) pair, one view each; every group holds a
#: ``curve`` with the criterion's own optimum as one more bar (planarity also a faint
#: ``linearity``), and where there is one to draw, ``own`` (the criterion's 90 % interval of
#: ``m``, white) and ``chosen`` (the relative scale chosen for the replay and its interval,
#: red): one bar chart per colour.
CURVE_GROUPS = ("independence_rv", "independence_paper", "planarity", "heading",
                "heading_histogram")


def part(name: str) -> str:
    """One escaped entity path part."""
    return str(rr.escape_entity_path_part(name))


@dataclass(frozen=True, slots=True)
class Paths:
    """Every entity path of a report under ``prefix``."""

    prefix: str = ""

    @property
    def root(self) -> str:
        """``/prefix`` or ``""``."""
        p = self.prefix.strip("/")
        return f"/{p}" if p else ""

    @property
    def summary(self) -> str:
        return f"{self.root}/summary"

    def table(self, name: str) -> str:
        return f"{self.root}/tables/{name}"

    def hypothesis(self, h: str) -> str:
        return f"{self.root}/hypotheses/{part(h)}"

    def note(self, h: str) -> str:
        return f"{self.hypothesis(h)}/note"

    def world(self, h: str) -> str:
        return f"{self.hypothesis(h)}/world"

    def camera(self, h: str) -> str:
        return f"{self.world(h)}/camera"

    def camera_path(self, h: str) -> str:
        return f"{self.world(h)}/camera_path"

    def segment(self, h: str, k: str) -> str:
        return f"{self.world(h)}/segments/{part(k)}"

    def body(self, h: str, k: str) -> str:
        return f"{self.segment(h, k)}/body"

    def path(self, h: str, k: str) -> str:
        return f"{self.segment(h, k)}/path"

    def trail(self, h: str, k: str) -> str:
        """The recent path of segment ``k`` (``"camera"``: of the camera)."""
        if k == "camera":
            return f"{self.world(h)}/camera_trail"
        return f"{self.segment(h, k)}/trail"

    @property
    def followed(self) -> str:
        """The followed replay of a timeline (:func:`bgrerun.report.geometry.followed_spans`)."""
        return f"{self.root}/timeline/replay"

    @property
    def followed_world(self) -> str:
        return f"{self.followed}/world"

    def followed_background(self, g: str) -> str:
        return f"{self.followed_world}/background/{part(g)}"

    def followed_segment(self, k: str) -> str:
        return f"{self.followed_world}/segments/{part(k)}"

    def followed_trail(self, k: str) -> str:
        """As :meth:`trail`, in the followed replay."""
        if k == "camera":
            return f"{self.followed_world}/camera_trail"
        return f"{self.followed_segment(k)}/trail"

    @property
    def evidence(self) -> str:
        return f"{self.root}/evidence"

    def series(self, group: str, name: str) -> str:
        """One series of ``group`` (``probability``: ``undecided_below``, ``settles``)."""
        return f"{self.evidence}/{group}/{part(name)}"

    def hypotheses_series(self, group: str) -> str:
        """Every hypothesis' series of ``group`` (one entity, a series per hypothesis)."""
        return f"{self.evidence}/{group}/hypotheses"

    def curves(self, h: str, k: str) -> str:
        return f"{self.root}/curves/{part(h)}/{part(k)}"

    def curve_group(self, h: str, k: str, group: str) -> str:
        return f"{self.curves(h, k)}/{group}"

    def pair_note(self, h: str, k: str) -> str:
        return f"{self.curves(h, k)}/note"
