"""What a NatNet source measures: the ``x=`` expression of ``--mocap natnet:...?x=...``, evaluated on a frame.

The grammar is the CSV source's (:class:`host_ilc.measurement.motive.XSpec`), with NatNet's points, which a frame
names by number rather than by name:

``marker:N``  labeled marker ``N`` of the model given by ``model=`` (default: the robot's rigid body's id)
``body:N``    the position of rigid body ``N`` (tracked frames only)

and the expressions ``distance(P,Q)`` (their Euclidean distance), ``diff(P,Q,AXIS)`` (Q minus P along Motive's
X, Y or Z) and ``P/AXIS`` (one coordinate).  Every value is in cm (NatNet streams metres).

The default, :data:`DEFAULT_X`, is the DEA's own displacement: the distance of the two markers on the DEA's
rim at the junctions of feet 1 and 3 (:data:`DEA_MARKERS`), which is ``2R + x`` however the feet hold.  The
feet themselves (markers 1-4) are where the robot grips the floor: while feet 1 and 3 hold, their distance
does not change as the DEA expands, so it is not the DEA's displacement during a gait.

This module reads frames by duck typing (``frame.rigid_body(id)``, ``frame.markers(id, model)``) and imports
nothing of the decoder's.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from host_ilc.robot.planar import DEA_RIM_MARKERS as DEA_MARKERS
from host_ilc.robot.units import CM_PER_M

#: The default expression: the DEA's displacement (plus its rest diameter, which ``zero=1`` takes away).
DEFAULT_X = f"distance(marker:{DEA_MARKERS[0]},marker:{DEA_MARKERS[1]})"

AXES = ("X", "Y", "Z")
_POINT = re.compile(r"\s*(marker|body)\s*:\s*(\d+)\s*")


class ExprError(ValueError):
    """An ``x=`` expression that does not parse (the message says why and what is accepted)."""


@dataclass(frozen=True)
class Point:
    """A point of a frame: a labeled marker or a rigid body, by id."""

    kind: str  # "marker" or "body"
    id: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.id}"


@dataclass(frozen=True)
class NatNetX:
    """A parsed ``x=``: ``op`` is ``distance``, ``diff`` or ``coord``; ``axis`` (X, Y, Z) for diff and coord."""

    text: str
    op: str
    points: tuple[Point, ...]
    axis: str | None = None

    @classmethod
    def parse(cls, text: str) -> NatNetX:
        """Raises :class:`ExprError` naming what is wrong."""
        from host_ilc.measurement.motive import XSpec

        try:
            spec = XSpec.parse(text)
        except ValueError as exc:
            raise ExprError(str(exc)) from None
        if spec.op == "column":
            ref, sep, axis = spec.args[0].rpartition("/")
            if not sep or axis.strip().upper() not in AXES:
                raise ExprError(
                    f"x={text}: a NatNet displacement is distance(P,Q), diff(P,Q,AXIS) or P/AXIS, P and Q being "
                    "marker:N (a labeled marker) or body:N (a rigid body), AXIS X, Y or Z"
                )
            return cls(text, "coord", (_point(ref, text),), axis.strip().upper())
        if spec.op == "diff" and spec.axis is None:
            raise ExprError(f"x={text}: NatNet has no columns to subtract: give diff(P,Q,AXIS) with AXIS X, Y or Z")
        return cls(text, spec.op, tuple(_point(a, text) for a in spec.args), spec.axis)

    @property
    def markers(self) -> list[int]:
        return [p.id for p in self.points if p.kind == "marker"]

    @property
    def bodies(self) -> list[int]:
        return [p.id for p in self.points if p.kind == "body"]

    def value(self, frame, locate) -> float:
        """The expression on one frame, cm; NaN where a point is not seen. ``locate(frame, point)`` gives a
        point's position (m, Motive's axes) or None."""
        xyz = [locate(frame, p) for p in self.points]
        if any(p is None for p in xyz):
            return math.nan
        if self.op == "distance":
            return math.dist(xyz[0], xyz[1]) * CM_PER_M
        k = AXES.index(self.axis)
        if self.op == "diff":
            return (xyz[1][k] - xyz[0][k]) * CM_PER_M
        return xyz[0][k] * CM_PER_M


def _point(ref: str, text: str) -> Point:
    m = _POINT.fullmatch(ref)
    if not m:
        raise ExprError(
            f"x={text}: {ref.strip()!r} is not a point: marker:N (labeled marker N of model=) or body:N (rigid body N)"
        )
    return Point(m.group(1), int(m.group(2)))


__all__ = ["DEA_MARKERS", "DEFAULT_X", "ExprError", "NatNetX", "Point"]
