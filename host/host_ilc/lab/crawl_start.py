"""The start of each crawl run: the same pose every run, the heading included.

The robot cannot turn in place: a circular DEA with four feet on the floor has no gait that yaws the body, and
what yaw it has is a drift (the simulated robot's 1.5°/cm of travel, always counter-clockwise).  Walking back
to the start brings the centre back but not the heading, so run-to-run learning would compare runs begun at
ever other headings.  With ``--start hand`` (the default) a hand puts the robot back before every run after
the first, as the paper's iteration-domain learning assumes (the same initial condition every iteration):

1. the pose source measures the robot; if its centre is within :data:`HAND_XY_TOL_CM` of the start and its
   heading within :data:`HAND_HEADING_TOL_DEG` of the start's, nothing is asked;
2. otherwise the hand is asked (:class:`Placement` says where to and how far off the robot is), and the robot is
   measured again, up to :data:`HAND_TRIES` times;
3. what is left of the centre's offset is walked back (the crawl's return cycles); at the simulated robot's
   yaw that turns it by at most 1.5°/cm × 0.3 cm = 0.45°.

On ``sim://`` and ``emu://`` the hand is simulated (:func:`host_ilc.robot.planar.by_hand`: σ 0.5 mm and 0.7°);
on a real robot ``host-ilc crawl`` asks the person at the robot and waits for Enter (or Abort).  ``--start walk``
keeps the heading the last run left (unattended runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host_ilc.errors import HostILCError

#: A run starts once the robot's heading is within this of the start's, degrees.
HAND_HEADING_TOL_DEG = 2.0
#: ... and its centre within this of the start, cm (the rest is walked back).
HAND_XY_TOL_CM = 0.3
#: Placements asked for before a run gives up (a hand that keeps missing, or a pose source that is off).
HAND_TRIES = 5
#: How a run starts: ``hand`` (put back at the start pose by hand) or ``walk`` (walk back to the start
#: position, heading as the last run left it).
STARTS = ("hand", "walk")


class StartError(HostILCError, ValueError):
    """A run that cannot start from its start pose (nobody to put the robot back, or it keeps missing)."""


def heading_offset_deg(heading: float, start_heading: float) -> float:
    """``heading - start_heading`` wrapped to (-180, 180] degrees (positive: counter-clockwise of the start)."""
    d = math.degrees(heading - start_heading) % 360.0
    return d - 360.0 if d > 180.0 else d


@dataclass(frozen=True)
class Placement:
    """What the hand is asked to do before run ``run``: put the robot's centre at ``xy`` (cm) with heading
    ``heading`` (rad); ``pose`` is where the robot is now, ``attempt`` counts the placements asked (1, 2, ...)."""

    run: int
    xy: np.ndarray
    heading: float
    pose: object  # host_ilc.measurement.pose.Pose
    attempt: int

    @property
    def offset_cm(self) -> float:
        return float(np.hypot(*(np.asarray(self.pose.xy) - self.xy)))

    @property
    def offset_deg(self) -> float:
        return heading_offset_deg(self.pose.heading, self.heading)

    def describe(self) -> str:
        """Where to put it, and how far off it is (cm, degrees), for a person at the robot."""
        turn = "counter-clockwise" if self.offset_deg > 0 else "clockwise"
        return (
            f"centre at ({self.xy[0]:.2f}, {self.xy[1]:.2f}) cm, heading {math.degrees(self.heading):.1f}° "
            f"(foot 1's direction, counter-clockwise from the floor's x); it is {self.offset_cm:.2f} cm from there "
            f"(within {HAND_XY_TOL_CM:g} cm will do) and turned {abs(self.offset_deg):.1f}° {turn} "
            f"(within {HAND_HEADING_TOL_DEG:g}° will do)"
        )


def at_start(pose, xy, heading: float) -> bool:
    """Whether ``pose`` is within the hand's tolerances of the start ``xy`` (cm), ``heading`` (rad)."""
    off = float(np.hypot(*(np.asarray(pose.xy) - np.asarray(xy))))
    return off <= HAND_XY_TOL_CM and abs(heading_offset_deg(pose.heading, heading)) <= HAND_HEADING_TOL_DEG


def put_back(measure, place, run: int, xy, heading: float, pose) -> tuple[object, int]:
    """Have the robot put back at its start before run ``run``; returns ``(pose measured, placements asked)``.

    ``measure()`` returns the robot's pose now; ``place(placement)`` puts it back (a simulated hand, or a
    person asked on the console: it returns once they say it is there) and may raise KeyboardInterrupt.
    Raises :class:`StartError` if ``place`` is None and the robot is not at its start, or after
    :data:`HAND_TRIES` placements that missed.
    """
    xy = np.asarray(xy, dtype=float)
    for attempt in range(1, HAND_TRIES + 1):
        if at_start(pose, xy, heading):
            return pose, attempt - 1
        asked = Placement(run, xy, heading, pose, attempt)
        if place is None:
            raise StartError(
                f"run {run} starts from the start pose, put back by hand (--start hand), and this crawl has no one "
                f"to do it: {asked.describe()}. Run crawl in a terminal (it asks and waits for Enter), or continue "
                "with --start walk (the heading stays as the last run left it)"
            )
        place(asked)
        pose = measure()
    if at_start(pose, xy, heading):
        return pose, HAND_TRIES
    missed = Placement(run, xy, heading, pose, HAND_TRIES + 1)
    raise StartError(
        f"run {run}: the robot is not at its start after {HAND_TRIES} placements: {missed.describe()}. Check the "
        "pose source (its heading offset: docs/natnet.md heading_offset=) and put it back; the crawl resumes with "
        "--resume"
    )


__all__ = [
    "HAND_HEADING_TOL_DEG",
    "HAND_TRIES",
    "HAND_XY_TOL_CM",
    "STARTS",
    "Placement",
    "StartError",
    "at_start",
    "heading_offset_deg",
    "put_back",
]
