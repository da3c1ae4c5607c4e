"""The speed and clock options of the simulated and the emulated UNO, checked in one place.

``sim://?speed=..&clock_ppm=..``, ``emu://?speed=..&clock_ppm=..``, ``host-ilc emulate --speed/--clock-ppm``,
``host-ilc sim-device`` and :class:`host_ilc.device.emulator.Emulator` all refuse the same values with the
same one-line reason (a NaN, an infinity, a speed so small the device would never reach its first knot, a
clock error no crystal or resonator has).
"""

from __future__ import annotations

import math

#: speed: device time per wall time (1: real time), both bounds included.
SPEED = (1e-3, 1000.0)
#: clock_ppm: the device clock's error in parts per million (an UNO's resonator is within about ±5000).
CLOCK_PPM = (-100_000.0, 100_000.0)


def _number(value) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def speed_problem(value, unthrottled: bool = False) -> str | None:
    """Why ``value`` is not a valid speed (None: it is). ``unthrottled``: 0 (as fast as the host can) is valid."""
    number = _number(value)
    if unthrottled and number == 0:
        return None
    lo, hi = SPEED
    if number is None or not lo <= number <= hi:
        zero = " (or 0: as fast as this machine can)" if unthrottled else ""
        return f"speed={value!r} must be a number from {lo:g} to {hi:g}{zero}; 1 is real time"
    return None


def clock_ppm_problem(value) -> str | None:
    """Why ``value`` is not a valid clock error in ppm (None: it is)."""
    number = _number(value)
    lo, hi = CLOCK_PPM
    if number is None or not lo <= number <= hi:
        return f"clock_ppm={value!r} must be a number from {lo:g} to {hi:g} (an UNO's resonator: within ±5000)"
    return None
