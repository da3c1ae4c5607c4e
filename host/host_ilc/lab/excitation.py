"""Excitation signals for system identification: voltage (kV) on the knot grid.

``sweep``     the paper's (§5.1): a sinusoid whose frequency rises linearly from 0.2 to 1 Hz,
              amplitude 0.36 kV on a 3 kV offset
``sine``      a sinusoid (default 0.5 Hz, same amplitude and offset): Figure 9's validation signals
``triangle``  a triangle wave (default 0.5 Hz)
``PATH.csv``  a user signal with header ``t,v`` (s, kV), linearly interpolated onto the grid

Every signal starts at its offset (the first knot steps from rest to it) and
must stay within [0, Vmax]: a signal above Vmax is refused, not clipped.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.errors import HostILCError

SIGNALS = ("sweep", "sine", "triangle")
SWEEP_F0_HZ, SWEEP_F1_HZ = 0.2, 1.0
AMPLITUDE_KV, OFFSET_KV = 0.36, 3.0
#: Shortest excitation, s (as :data:`host_ilc.learning.identify.MIN_DURATION_S`).
MIN_DURATION_S = 2.0


class ExcitationError(HostILCError, ValueError):
    """An excitation signal that cannot be played."""


@dataclass(frozen=True)
class Excitation:
    name: str
    t: np.ndarray
    volts: np.ndarray


def make(spec: str, dt: float, duration: float | None = None, v_max: float = 3.4, frequency_hz: float = 0.5,
         amplitude_kv: float = AMPLITUDE_KV, offset_kv: float = OFFSET_KV) -> Excitation:  # fmt: skip
    """The signal ``spec`` (see the module docstring) sampled every ``dt`` s."""
    if spec in SIGNALS:
        T = float(duration if duration is not None else (30.0 if spec == "sweep" else 20.0))
        if not (T > 0 and math.isfinite(T)):
            raise ExcitationError(f"--duration {duration!r}: give a positive number of seconds")
        t = np.arange(int(round(T / dt)) + 1) * dt
        if spec == "sweep":
            phase = 2 * np.pi * (SWEEP_F0_HZ * t + (SWEEP_F1_HZ - SWEEP_F0_HZ) * t**2 / (2 * T))
            wave = np.sin(phase)
        elif spec == "sine":
            wave = np.sin(2 * np.pi * frequency_hz * t)
        else:
            wave = 2 / np.pi * np.arcsin(np.sin(2 * np.pi * frequency_hz * t))
        volts = offset_kv + amplitude_kv * wave
        name = spec if spec == "sweep" else f"{spec} {frequency_hz:g} Hz"
    else:
        t_file, v_file = _read_csv(Path(spec))
        T = float(duration if duration is not None else t_file[-1])
        t = np.arange(int(round(T / dt)) + 1) * dt
        volts = np.interp(t, t_file, v_file)
        name = spec
    if t.size < 2 or t[-1] < MIN_DURATION_S:
        raise ExcitationError(
            f"excitation {name}: {t[-1]:.3g} s is too short to identify anything; give at least {MIN_DURATION_S:g} s"
        )
    over = np.flatnonzero(volts > v_max + 1e-12)
    if over.size:
        i = int(over[0])
        raise ExcitationError(
            f"excitation {name}: {volts[i]:.3f} kV at t = {t[i]:.2f} s is above Vmax = {v_max:g} kV; lower the "
            "amplitude or the offset (a clipped signal would identify the clamp, not the robot)"
        )
    if np.any(volts < 0):
        i = int(np.flatnonzero(volts < 0)[0])
        raise ExcitationError(f"excitation {name}: {volts[i]:.3f} kV at t = {t[i]:.2f} s is negative")
    return Excitation(name, t, volts)


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8-sig").splitlines()))
    except UnicodeDecodeError:
        raise ExcitationError(f"excitation file {str(path)!r} is not UTF-8 text; save it as UTF-8 CSV") from None
    except OSError as exc:
        raise ExcitationError(
            f"excitation {str(path)!r} is not one of {', '.join(SIGNALS)} and cannot be read as a CSV file "
            f"({exc.strerror})"
        ) from None
    if not rows or [c.strip() for c in rows[0]][:2] != ["t", "v"]:
        got = ",".join(rows[0]) if rows else "(empty)"
        raise ExcitationError(f"{path}: the header must be 't,v' (s, kV), got {got!r}")
    t, v = [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            a, b = float(row[0]), float(row[1])
        except (ValueError, IndexError):
            raise ExcitationError(f"{path}, line {lineno}: {','.join(row)!r} is not two numbers t,v") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ExcitationError(f"{path}, line {lineno}: values must be finite")
        if t and a <= t[-1]:
            raise ExcitationError(f"{path}, line {lineno}: time {a:g} s does not increase")
        t.append(a)
        v.append(b)
    if len(t) < 2 or t[0] != 0:
        raise ExcitationError(f"{path}: needs at least two lines, the first at t = 0")
    return np.array(t), np.array(v)
