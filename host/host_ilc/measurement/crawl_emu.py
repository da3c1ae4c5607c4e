"""The planar robot on the emulated firmware's pins (``emu://`` ports): the pose source of ``crawl --mocap emu``.

The harness records every write of the amplifier output, the feet and the sync pin in AVR cycles.  After each
trial (a new sync pulse), the output code and the feet are sampled once per output slot from the pulse on, the
codes are played into the 1D plant and the stroke and feet into the planar model
(:func:`host_ilc.robot.planar.integrate`), from where the robot stood.  The pose is what the firmware's pins
made the robot do: no host-side knowledge of what was asked enters it.
"""

from __future__ import annotations

import time

import numpy as np

from host_ilc.measurement.emulated import emulator_record, played_slots
from host_ilc.measurement.pose import Pose
from host_ilc.robot.planar import PlanarParams, by_hand, integrate


class EmulatedPoseSource:
    """Pose of the simulated planar robot driven by the emulated firmware's output and feet pins."""

    name = "emu"

    def __init__(self, plant: str = "default", planar: PlanarParams | None = None, start=(0.0, 0.0, 0.0)):
        from host_ilc.robot.params import DEAParams

        self.params = DEAParams.load(plant)
        self.planar = planar or PlanarParams()
        self.state = tuple(float(v) for v in start)
        self._feet = None
        self._done_edges = 0
        self._hand_rng = np.random.default_rng(0x4A4D)

    def pose(self, link, after_host: float | None = None) -> Pose:
        from host_ilc.robot.plant import VoltagePlant

        emu, timeline, rising = emulator_record(link)
        config = emu.config
        if len(rising) > self._done_edges and link.table is not None:
            c0 = rising[-1]
            self._done_edges = len(rising)
            # one slot more than the trial: the feet are off after its end
            codes, feet = played_slots(config, timeline, c0, int(link.table[0]), extra=1)
            run = VoltagePlant(self.params, 1.0 / config.output_rate_hz, require_drivable=False).run(
                codes * config.kv_per_code
            )
            track = integrate(run.x, feet, self.planar, self.state)
            self.state = track.final
            self._feet = track.feet[-1]
        if self._feet is None:
            self._feet = integrate(np.zeros(2), np.zeros(2, dtype=int), self.planar, self.state).feet[-1]
        t = time.monotonic() if after_host is None else max(after_host, time.monotonic())
        truth = Pose(t, *self.state, self._feet.copy())
        return Pose(t, *self.state, self._feet.copy(), truth)

    def place(self, link, xy, heading: float) -> None:
        """A hand puts the robot down at ``xy`` (cm), ``heading`` (rad), with a hand's error
        (:func:`host_ilc.robot.planar.by_hand`): ``crawl --start hand`` between runs."""
        self.state = by_hand((xy[0], xy[1], heading), self._hand_rng)
        self._feet = None


__all__ = ["EmulatedPoseSource"]
