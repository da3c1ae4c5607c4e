"""The simulated robot driven by the emulated firmware's output (``emu://`` ports): the displacement source
``--mocap emu``, and the harness's record of the output slots that the pose source reads too."""

from __future__ import annotations

import time

import numpy as np

from host_ilc.measurement.base import Measurement, MeasurementError, TrialTiming


class EmulatedRobotSource:
    """The simulated robot driven by the emulated firmware's amplifier output (``emu://`` ports).

    The harness records every output write in AVR cycles; the amplifier
    output (code × kV per code) is sampled once per output slot from the
    sync pulse on and played into :class:`~host_ilc.robot.plant.VoltagePlant`; the
    displacement is "filmed" at ``rate_hz`` in AVR seconds, with the sync
    pulse's rising edge as knot 0 (as a motion-capture system with a sync
    input would see it).
    """

    name = "emu"

    def __init__(self, plant: str = "default", rate_hz: float = 120.0, noise_cm: float = 0.0, seed: int = 0):
        from host_ilc.robot.params import DEAParams

        self.params = DEAParams.load(plant)
        self.rate_hz = rate_hz
        self.noise_cm = noise_cm
        self.seed = int(seed)
        self.trials = 0  # trials filmed: trial n's noise is drawn from (seed, n), not from a generator's running state

    def before_trial(self, trial: int) -> None:
        pass

    def while_playing(self, link) -> None:
        """Digest the harness's record as it grows, so that little is left to read after the trial."""
        emu = getattr(link.port, "emulator", None)
        if emu is not None:
            emu.timeline()

    def collect(self, timing: TrialTiming, link) -> Measurement:
        from host_ilc.robot.plant import VoltagePlant

        emu, timeline, rising = emulator_record(link)
        config = emu.config
        if not rising:
            raise MeasurementError("the emulated firmware raised no sync pulse in this trial")
        c0 = rising[-1]
        codes, _feet = played_slots(config, timeline, c0, timing.n_knots)
        n_out = codes.size
        run = VoltagePlant(self.params, 1.0 / config.output_rate_hz, require_drivable=False).run(
            codes * config.kv_per_code
        )
        t_out = np.arange(n_out) / config.output_rate_hz
        t_frames = np.arange(0.0, t_out[-1] + 1e-12, 1.0 / self.rate_hz)
        x = np.interp(t_frames, t_out, run.x)
        if self.noise_cm > 0:
            rng = np.random.default_rng([self.seed & 0xFFFFFFFF, self.trials, 0xE3])
            x = x + self.noise_cm * rng.standard_normal(x.size)
        self.trials += 1
        # frame times from the sync edge (knot 0 at 0 s): the same samples and alignment wherever in the emulator's
        # run the host armed the trial (AVR seconds since boot would round differently)
        return Measurement(t_frames, x, 0.0, "device", origin="emulated robot")


def played_slots(config, timeline, c0: int, n_knots: int, extra: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The output codes and the feet the emulated firmware held in each output slot of a trial of ``n_knots``
    knots whose sync edge is at AVR cycle ``c0``, sampled mid-slot, and in ``extra`` slots after its end.

    ``timeline`` is the harness's ``(cycle, output code, feet, sync)`` at every change (see
    :func:`emulator_record`).
    """
    from host_ilc.device.emulator import F_CPU

    slot = F_CPU // config.output_rate_hz
    n_out = (n_knots - 1) * config.output_rate_hz // config.knot_rate_hz + 1
    cycles = np.array([c for c, *_ in timeline])
    at = c0 + slot // 2 + slot * np.arange(n_out + extra)  # mid-slot: what the amplifier and feet hold in slot i
    idx = np.searchsorted(cycles, at, side="right") - 1
    codes = np.array([timeline[i][1] for i in idx])
    feet = np.array([timeline[i][2] for i in idx], dtype=int)
    return codes, feet


def emulator_record(link):
    """``(emulator, timeline, sync rising edges in AVR cycles)`` of an ``emu://`` port's harness, read after its
    log is flushed; :class:`MeasurementError` for another port."""
    emu = getattr(link.port, "emulator", None)
    if emu is None:
        raise MeasurementError("--mocap emu needs an emu:// port (the emulated firmware run in-process)")
    time.sleep(0.005)  # the harness flushes its log every 250 µs of AVR time
    timeline = emu.timeline()
    rising = [c for (c, _o, _f, s), prev in zip(timeline[1:], timeline[:-1], strict=True) if s and not prev[3]]
    return emu, timeline, rising


__all__ = ["EmulatedRobotSource", "emulator_record", "played_slots"]
