"""How the firmware turns a lookup table into the amplifier's output, and the robot's answer to it (pure).

The LUT holds one output code per knot (``knot_rate_hz``).  The firmware
interpolates linearly between knots in exact integer arithmetic and writes
one code per output slot (``output_rate_hz``, a whole multiple of the knot
rate), never above its Vmax code; the amplifier turns a code into
``code · kv_per_code`` kV.  :class:`Playback` is that pipeline, with the
plant (:class:`~host_ilc.robot.plant.VoltagePlant`) simulated at the output
rate, so that a table can be scored exactly as the robot plays it.

The same interpolation is used by the simulated device
(:mod:`host_ilc.device.simdevice`); the generated firmware's is
``templates/hilc_playback.c.j2`` (the emulator tests check they agree sample
for sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import PlantRun, VoltagePlant


def slot_codes(lut: np.ndarray, output_rate_hz: int, knot_rate_hz: int, t_out: np.ndarray, t_knot: np.ndarray):
    """The output code of every slot, as the firmware computes it (templates/hilc_playback.c.j2).

    With a whole number of output steps per knot, the code at step s of knot k is
    a + sign(d) * floor((|d| * s + STEPS // 2) / STEPS), d = b - a: exact integers, rounded half away from
    zero. Otherwise (a rate the firmware refuses, kept for the simulated device's own tests) the linear
    interpolation at the slot times, rounded half away from zero.
    """
    lut = np.asarray(lut, dtype=np.int64)
    if output_rate_hz % knot_rate_hz == 0:
        steps = output_rate_hz // knot_rate_hz
        a = np.repeat(lut[:-1], steps)
        d = np.repeat(np.diff(lut), steps)
        s = np.tile(np.arange(steps), lut.size - 1)
        codes = a + np.sign(d) * ((np.abs(d) * s + steps // 2) // steps)
        return np.append(codes, lut[-1])[: t_out.size]
    x = np.interp(t_out, t_knot, lut.astype(float))
    return np.floor(x + 0.5).astype(np.int64)


@dataclass(frozen=True)
class Amplifier:
    """The analogue chain between the output pin and the DEA, as README's wiring has it: the PWM's RC
    low-pass (corner ``rc_hz``, e.g. 10 kΩ / 1 µF: 16 Hz) and the HV amplifier's own first-order lag
    (``lag_s``).  Zero switches a stage off.  Outside host-ilc's model (the laws assume the voltage follows
    the code at once): a simulated robot with it tests what the model misses."""

    rc_hz: float = 0.0
    lag_s: float = 0.0

    def apply(self, volts: np.ndarray, dt: float) -> np.ndarray:
        """The DEA's voltage (kV) for the output's ``volts`` (kV per slot of ``dt`` s), from rest at 0 V: each
        stage's exact response to a held input, ``y[j+1] = a·y[j] + (1 − a)·u[j]`` with ``a = exp(−dt/τ)``."""
        out = np.asarray(volts, dtype=float)
        for tau in (1.0 / (2.0 * math.pi * self.rc_hz) if self.rc_hz > 0 else 0.0, self.lag_s):
            if tau > 0:
                a = math.exp(-dt / tau)
                out = scipy.signal.lfilter([0.0, 1.0 - a], [1.0, -a], out)
        return out


@dataclass(frozen=True)
class Playback:
    """The device's playback of a LUT (units in the names).

    Attributes
    ----------
    knot_rate_hz, output_rate_hz : int
        Knots per second in the table and output codes per second written to
        the amplifier (a whole multiple of the knot rate).
    kv_per_code : float
        Output voltage of one code step, kV.
    top_code : int
        Highest code the table may hold: the firmware's Vmax code, and never
        above the plant's (or the user's) Vmax.
    amplifier : Amplifier, optional
        The analogue chain after the output (none: the voltage is the code's).
    """

    knot_rate_hz: int = 25
    output_rate_hz: int = 1000
    kv_per_code: float = 5.0 / 1023
    top_code: int = 695
    amplifier: Amplifier | None = None

    def __post_init__(self) -> None:
        if self.knot_rate_hz < 1 or self.output_rate_hz % self.knot_rate_hz:
            raise ValueError(
                f"output_rate_hz = {self.output_rate_hz} must be a whole multiple of knot_rate_hz = {self.knot_rate_hz}"
            )
        if not (self.kv_per_code > 0 and self.top_code >= 1):
            raise ValueError(f"kv_per_code = {self.kv_per_code} kV and top_code = {self.top_code} must be positive")

    @classmethod
    def default(cls, v_max_kv: float) -> Playback:
        """The default device (25 Hz knots, 1 kHz output, 10 bits over 5 kV), capped at ``v_max_kv``."""
        kv = cls.kv_per_code
        return cls(top_code=math.floor(v_max_kv / kv + 1e-9))

    @classmethod
    def of(cls, config, v_max_kv: float | None = None) -> Playback:
        """The playback of a :class:`~host_ilc.firmware.robotconfig.RobotConfig` (or anything with its
        ``knot_rate_hz``, ``output_rate_hz``, ``kv_per_code`` and ``vmax_code``), capped at ``v_max_kv``."""
        top = int(config.vmax_code)
        if v_max_kv is not None:
            top = min(top, math.floor(v_max_kv / config.kv_per_code + 1e-9))
        return cls(int(config.knot_rate_hz), int(config.output_rate_hz), float(config.kv_per_code), top)

    @property
    def steps(self) -> int:
        """Output slots per knot interval."""
        return self.output_rate_hz // self.knot_rate_hz

    @property
    def dt_out(self) -> float:
        """Output slot length, s."""
        return 1.0 / self.output_rate_hz

    @property
    def v_top(self) -> float:
        """The voltage of :attr:`top_code`, kV."""
        return self.top_code * self.kv_per_code

    def codes_of(self, volts: np.ndarray) -> np.ndarray:
        """Nearest codes for knot voltages (kV), within ``[0, top_code]``."""
        v = np.nan_to_num(np.asarray(volts, dtype=float), nan=0.0)
        return np.clip(np.round(v / self.kv_per_code), 0, self.top_code).astype(np.int64)

    def slots(self, codes: np.ndarray) -> np.ndarray:
        """The integer code of every output slot, ``(n_knots − 1)·steps + 1`` of them (the firmware's)."""
        codes = np.minimum(np.asarray(codes, dtype=np.int64), self.top_code)
        n = (codes.size - 1) * self.steps + 1
        return slot_codes(codes, self.output_rate_hz, self.knot_rate_hz, np.empty(n), np.empty(0))

    def slot_volts(self, knot_codes: np.ndarray) -> np.ndarray:
        """Slot voltages (kV) for *real-valued* knot codes: the interpolation without the rounding (for a solver)."""
        c = np.clip(np.asarray(knot_codes, dtype=float), 0.0, self.top_code)
        frac = np.arange(self.steps) / self.steps
        a, b = c[:-1, None], c[1:, None]
        return self.analogue(np.append((a + (b - a) * frac).ravel(), c[-1]) * self.kv_per_code)

    def analogue(self, volts: np.ndarray) -> np.ndarray:
        """The output's slot voltages (kV) as they reach the DEA (through :attr:`amplifier`, if any)."""
        return volts if self.amplifier is None else self.amplifier.apply(volts, self.dt_out)

    def play(self, plant: VoltagePlant, codes: np.ndarray) -> PlantRun:
        """The robot's run for a table of integer codes, at the output rate."""
        return plant.run(self.analogue(self.slots(codes) * self.kv_per_code))

    def at_knots(self, run_x: np.ndarray) -> np.ndarray:
        """Displacement at the knot times from a run at the output rate."""
        return np.asarray(run_x)[:: self.steps]

    def plant(self, params: DEAParams, require_drivable: bool = False) -> VoltagePlant:
        """The plant simulated at the output rate."""
        return VoltagePlant(params, self.dt_out, require_drivable=require_drivable)
