"""Pose sources: where ``crawl`` reads the robot's planar pose (body position, heading, the four feet).

A pose source answers one question between cycles: where is the robot now?  It returns a :class:`Pose`
(cm, rad, host ``time.monotonic()`` seconds).  The world frame is the floor's: x and y in cm, heading
counter-clockwise from the world x axis, the body's x axis pointing at foot 1 (``docs/crawling.md``).

Sources (:func:`host_ilc.measurement.sources.open_pose_source` builds one from a ``--mocap`` spec):

``sim``         the in-process simulated device's motion capture (``sim://`` ports)
``emu``         the planar robot driven by the emulated firmware's output and feet (``emu://`` ports)
``natnet:...``  an OptiTrack NatNet stream (Motive, or ``host-ilc sim-device --natnet``): see
                :mod:`host_ilc.measurement.natnet`
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from host_ilc.measurement.base import MeasurementError

#: How long a source waits for a frame taken at or after the time asked for, host s.
POSE_WAIT_S = 1.0


@dataclass(frozen=True)
class Pose:
    """The robot's planar pose at one motion-capture frame.

    Attributes
    ----------
    t_host : float
        Host ``time.monotonic()`` time of the frame, s.
    x, y : float
        Body centre in the floor's frame, cm.
    heading : float
        Body x axis (towards foot 1) counter-clockwise from the floor's x axis, rad.
    feet : ndarray or None
        Shape (4, 2): feet 1-4 positions in the floor's frame, cm, where the source sees them.
    truth : Pose or None
        The simulated robot's true pose at that frame (no camera noise), where the source knows it.
    """

    t_host: float
    x: float
    y: float
    heading: float
    feet: np.ndarray | None = None
    truth: Pose | None = None

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def finite(self, where: str) -> Pose:
        """This pose, if its time, centre and heading are finite numbers; else a :class:`MeasurementError`
        naming ``where`` it came from (a source that let a NaN through must not steer the robot)."""
        values = {"t_host": self.t_host, "x": self.x, "y": self.y, "heading": self.heading}
        bad = [k for k, v in values.items() if not np.isfinite(v)]
        if bad:
            raise MeasurementError(
                f"{where}: the robot's pose has {', '.join(f'{k}={values[k]}' for k in bad)}: not a number, so no "
                "step can be planned from it. Check the motion capture tracks the body (its markers in view)"
            )
        return self

    def to_dict(self) -> dict:
        out = {"t_host_s": self.t_host, "x_cm": self.x, "y_cm": self.y, "heading_rad": self.heading}
        if self.feet is not None:
            out["feet_cm"] = np.asarray(self.feet).tolist()
        if self.truth is not None:
            out["truth"] = self.truth.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Pose:
        feet = np.asarray(d["feet_cm"], dtype=float) if d.get("feet_cm") is not None else None
        truth = cls.from_dict(d["truth"]) if d.get("truth") else None
        return cls(float(d["t_host_s"]), float(d["x_cm"]), float(d["y_cm"]), float(d["heading_rad"]), feet, truth)


class PoseSource(Protocol):
    """What ``crawl`` needs from a pose source."""

    name: str

    def pose(self, link, after_host: float | None = None) -> Pose:
        """The latest pose, from a frame taken at or after host time ``after_host`` (waiting up to
        :data:`POSE_WAIT_S` for it); raises :class:`MeasurementError` when none comes."""
        ...


class SimPoseSource:
    """The planar motion capture of the in-process simulated device behind a ``sim://`` port."""

    name = "sim"

    def pose(self, link, after_host: float | None = None) -> Pose:
        sim = getattr(link.port, "sim", None)
        if sim is None:
            raise MeasurementError(
                "--mocap sim reads the simulated device's stream, which only a sim:// port has; give the "
                "pose source of this port (e.g. --mocap natnet:127.0.0.1)"
            )
        mocap = sim.device.mocap
        deadline = time.monotonic() + POSE_WAIT_S
        while True:
            now = link.clock()
            # after a trial, the first frame at or after its last knot (the robot, its feet off, stays put there
            # through the post-roll): the same frame however late the host asks, so that its noise is too; else the
            # last frame, once the camera has stopped filming the trial
            if after_host is not None:
                latest = mocap.latest_pose(now, at_or_after=mocap.last_knot_host)
            else:
                latest = mocap.latest_pose(now) if now >= mocap.end_host else None
            if latest is not None:
                break
            if time.monotonic() > deadline:
                raise MeasurementError(
                    "the simulated motion capture sent no pose frame within "
                    f"{POSE_WAIT_S:g} s (is the device running a planar robot?)"
                )
            time.sleep(0.001)
        t, x, y, th, feet, truth = latest
        true_pose = Pose(t, *truth[:3], truth[3]) if truth is not None else None
        return Pose(t, x, y, th, feet, true_pose)

    def place(self, link, xy, heading: float) -> None:
        """The simulated lab's hand puts the robot down at ``xy`` (cm), ``heading`` (rad), with a hand's error
        (``sim://``'s ``hand_cm``, ``hand_deg``): ``crawl --start hand`` between runs."""
        link.port.sim.place(float(xy[0]), float(xy[1]), float(heading))


__all__ = ["POSE_WAIT_S", "Pose", "PoseSource", "SimPoseSource"]
