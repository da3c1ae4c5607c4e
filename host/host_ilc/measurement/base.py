"""What every measurement source gives: a trial's frames in the source's clock (:class:`Measurement`), when
the trial's knots were played (:class:`TrialTiming`), the sources' errors, and :func:`align`, which puts the
frames on the knot grid.

``sync``
    The sync pulse marks knot 0; knot ``j`` lies ``j / knot_rate`` device
    seconds later, converted to the source's time scale through the clock
    sync (sources whose clock ticks like the host's, ``timebase="host"``)
    or directly (``timebase="device"``).
``timestamps``
    No sync pulse: the source's clock is related to the host's by a known
    offset (:attr:`Measurement.host_offset_s`), e.g. Unix timestamps; knot
    ``j`` is placed at its host time from the clock sync.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from host_ilc.errors import HostILCError

#: Largest gap between usable frames (s of source time) accepted inside a trial (marker dropouts).
MAX_GAP_S = 0.25


#: ``zero=1`` subtracts the robot's rest just before knot 0: the mean of the usable frames over this window, s of
#: source time, which ends :data:`ZERO_GUARD_S` before knot 0.  A mean, so that the camera's noise in one frame
#: does not shift the whole trial (12 frames at 120 Hz: the noise / 3.5).
ZERO_WINDOW_S = 0.1
#: How long before knot 0 the zero's window ends, s: longer than the error of knot 0's time in the source's clock
#: (a frame with a sync input; a clock sync and a stream's latency, a few ms, without), so that a table whose knot 0
#: is a step never puts its first motion into the zero.
ZERO_GUARD_S = 0.01


def rest_zero(t: np.ndarray, x: np.ndarray, t0: float) -> float | None:
    """The displacement (cm) the robot rested at just before knot 0 (source time ``t0``, s): the mean of the usable
    frames in ``[t0 - ZERO_GUARD_S - ZERO_WINDOW_S, t0 - ZERO_GUARD_S]``; where no frame falls there (a recording
    that starts at the sync), the value interpolated at ``t0``; None when the usable frames do not reach ``t0``."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if not t.size or not (t[0] <= t0 <= t[-1]):
        return None
    end = t0 - ZERO_GUARD_S
    window = (t <= end) & (t >= end - ZERO_WINDOW_S)
    if window.any():
        return float(np.mean(x[window]))
    return float(np.interp(t0, t, x))


class MeasurementError(HostILCError, ValueError):
    """A trial's measurement is missing, malformed, or does not cover the trial."""


class MeasurementSettingError(MeasurementError):
    """The measurement source's options do not fit the export (a column that is not there or is ambiguous, a
    scale that contradicts the file): no trial can succeed until they are fixed, so ``learn`` stops at once."""


@dataclass
class Measurement:
    """Displacement frames of one trial, in the source's clock.

    Attributes
    ----------
    t : ndarray
        Frame times, s (source clock), increasing.
    x : ndarray
        Displacement, cm.
    sync_t : float or None
        Source time of the device's sync pulse (knot 0), s, if the source recorded it.
    timebase : {"host", "device"}
        Whether source seconds tick like the host's (a real motion-capture
        system, the simulated device's stream) or like the device's own clock
        (the robot simulated on the emulated firmware's output).
    host_offset_s : float or None
        Source time minus host ``time.monotonic()`` time, s, when known
        (sources without a sync pulse).
    origin : str
        Where the frames came from (a file name, "sim", "emu").
    truth_at_knots : ndarray or None
        The true displacement at every knot, cm, where the source knows it (the simulated robot without the
        camera's noise); None for a real robot.
    """

    t: np.ndarray
    x: np.ndarray
    sync_t: float | None
    timebase: str = "host"
    host_offset_s: float | None = None
    origin: str = ""
    truth_at_knots: np.ndarray | None = None


@dataclass(frozen=True)
class TrialTiming:
    """When a trial's knots were played.

    ``start_us`` is the device clock (µs, uint32) of knot 0 and ``knot_host``
    the host ``time.monotonic()`` time (s) of every knot, from the clock sync.
    """

    trial: int
    start_us: int
    knot_rate_hz: int
    knot_host: np.ndarray
    unix_minus_monotonic_s: float

    @property
    def n_knots(self) -> int:
        return int(self.knot_host.size)


class MeasurementSource(Protocol):
    """What ``learn`` needs from a measurement source."""

    name: str

    def before_trial(self, trial: int) -> None:
        """Called just before trial ``trial`` is armed (remember what exists, start recording)."""
        ...

    def collect(self, timing: TrialTiming, link) -> Measurement:
        """The trial's frames, once the device has reported TRIAL_DONE."""
        ...


def align(meas: Measurement, timing: TrialTiming) -> tuple[np.ndarray, str]:
    """The displacement (cm) at every knot of the trial, and the method used (``sync`` or ``timestamps``).

    Raises
    ------
    MeasurementError
        Too few frames, no way to place knot 0, a measurement that does not
        cover the trial, or a gap longer than :data:`MAX_GAP_S`.
    """
    t = np.asarray(meas.t, dtype=float)
    x = np.asarray(meas.x, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    where = meas.origin or "the measurement"
    if t.size < 2:
        raise MeasurementError(f"{where}: fewer than two usable frames in trial {timing.trial}")
    if np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise MeasurementError(f"{where}: frame times do not increase at t = {t[i + 1]:.6f} s (frame {i + 1})")
    if meas.timebase == "device":
        rel = np.arange(timing.n_knots) / timing.knot_rate_hz
    elif meas.timebase == "host":
        rel = timing.knot_host - timing.knot_host[0]
    else:
        raise MeasurementError(f"{where}: unknown timebase {meas.timebase!r}")
    if meas.sync_t is not None:
        query, method = meas.sync_t + rel, "sync"
    elif meas.host_offset_s is not None and meas.timebase == "host":
        query, method = timing.knot_host + meas.host_offset_s, "timestamps"
    else:
        raise MeasurementError(
            f"{where}: no sync pulse and no clock relation to the host, so knot 0 cannot be placed. Record the "
            "device's sync output in the export (sync=COLUMN), or give timestamps the host can relate (clock=unix)."
        )
    frame = float(np.median(np.diff(t)))
    # 1.5 frames, plus 0.1 % of the trial for the clock sync's rate error at the far end
    tol = 1.5 * frame + 1e-9
    tol_end = tol + 1e-3 * float(query[-1] - query[0])
    if query[0] < t[0] - tol or query[-1] > t[-1] + tol_end:
        raise MeasurementError(
            f"{where}: the frames cover {t[0]:.3f}..{t[-1]:.3f} s but trial {timing.trial} needs "
            f"{query[0]:.3f}..{query[-1]:.3f} s ({method} alignment): the recording started late or stopped early"
        )
    inside = (t >= query[0] - tol) & (t <= query[-1] + tol)
    gaps = np.diff(t[inside])
    if gaps.size and gaps.max() > max(MAX_GAP_S, tol):
        i = int(np.argmax(gaps))
        raise MeasurementError(
            f"{where}: no frames for {gaps[i]:.3f} s after t = {t[inside][i]:.3f} s in trial {timing.trial} "
            f"(limit {MAX_GAP_S} s): the markers were lost; repeat the trial"
        )
    return np.interp(query, t, x), method


def frames_on_trial_time(meas: Measurement, timing: TrialTiming, method: str) -> tuple[np.ndarray, np.ndarray]:
    """The frames inside the trial, their times converted to trial time (device s after knot 0).

    The inverse of :func:`align`'s mapping, for users of every frame (system
    identification) rather than the knot grid's resampling.
    """
    t = np.asarray(meas.t, dtype=float)
    x = np.asarray(meas.x, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    duration = (timing.n_knots - 1) / timing.knot_rate_hz
    if meas.timebase == "device":
        rate = 1.0
    else:
        span = float(timing.knot_host[-1] - timing.knot_host[0])
        rate = duration / span if span > 0 else 1.0  # device s per source s
    origin = meas.sync_t if method == "sync" else timing.knot_host[0] + (meas.host_offset_s or 0.0)
    tau = (t - origin) * rate
    inside = (tau >= 0) & (tau <= duration + 1e-9)
    return tau[inside], x[inside]


def unix_minus_monotonic() -> float:
    """Unix time minus ``time.monotonic()``, s (for sources stamped with wall-clock time)."""
    return time.time() - time.monotonic()


__all__ = [
    "MAX_GAP_S",
    "Measurement",
    "MeasurementError",
    "MeasurementSettingError",
    "MeasurementSource",
    "TrialTiming",
    "align",
    "frames_on_trial_time",
    "unix_minus_monotonic",
]
