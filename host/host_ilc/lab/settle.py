"""Is the robot at rest near its zero before a trial?  (The creep a DEA carries from one trial to the next.)

A DEA relaxes for tens of seconds after a trial, and friction can hold it short of its zero.  A trial that
starts elsewhere is not the trial the law planned: the law would learn the offset as tracking error.  Two
checks, both against a tolerance on the displacement (cm, :data:`DEFAULT_TOL_CM`):

* **before ARM, with a live source** (one that can give its latest frame, such as the simulated device's
  camera): :func:`wait_for_rest` waits, up to a timeout (:data:`DEFAULT_TIMEOUT_S`), until the displacement,
  averaged over :data:`WINDOW_S`, is within the tolerance of zero and no longer moving (the two halves of the
  window agree within half the tolerance), and says how long it waited or that it did not settle;
* **after the trial, from its own frames** (every source: recorded takes too): :func:`preroll_offset` is the
  displacement filmed in the :data:`WINDOW_S` before knot 0; :func:`not_at_rest` turns an offset beyond the
  tolerance into a reason, and ``learn`` refuses that trial (nothing is learned from it; the same input
  plays again, and ``--resume`` continues).

Pure functions but :func:`wait_for_rest`, whose clock, sleep and reading are given to it, and :func:`rest`
(``--rest``), which sleeps on a link's :meth:`~host_ilc.device.link.Link.lab_clock`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from host_ilc.measurement.base import Measurement, TrialTiming

#: Default tolerance on the displacement at rest, cm (30 µm: a few times a good camera's noise averaged over
#: the window, and a few % of the paper's 0.12–0.25 cm references).
DEFAULT_TOL_CM = 0.003
#: Default longest wait for the robot to settle before a trial, s (a slow creep element relaxes over ~60 s).
DEFAULT_TIMEOUT_S = 60.0
#: The window the displacement is averaged over, s.
WINDOW_S = 0.5


def preroll_offset(meas: Measurement, timing: TrialTiming, method: str, window_s: float = WINDOW_S) -> float | None:
    """The mean displacement (cm) filmed in the ``window_s`` before the trial's knot 0, or None when the
    measurement has no frame there (a recording started at the sync)."""
    t = np.asarray(meas.t, dtype=float)
    x = np.asarray(meas.x, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if method == "sync" and meas.sync_t is not None:
        knot0 = float(meas.sync_t)
    elif meas.host_offset_s is not None:
        knot0 = float(timing.knot_host[0]) + float(meas.host_offset_s)
    else:
        return None
    # source seconds before knot 0 (a device-timebase source ticks like the trial; the difference is ppm)
    before = (t < knot0) & (t >= knot0 - window_s)
    return float(np.mean(x[before])) if np.any(before) else None


def not_at_rest(offset_cm: float | None, tol_cm: float, rested_s: float | None = None) -> str | None:
    """Why a trial whose pre-roll sat at ``offset_cm`` did not start at rest, or None when it did (or the
    check is off: ``tol_cm`` 0, or no pre-roll); ``rested_s``, the rest it had since the trial before (s, host;
    None: unknown), is said with it."""
    if offset_cm is None or not tol_cm > 0 or abs(offset_cm) <= tol_cm:
        return None
    rest = "" if rested_s is None or not math.isfinite(rested_s) else f" after a rest of {rested_s:.1f} s"
    return (
        f"the robot did not start at rest{rest}: in the {WINDOW_S:g} s before knot 0 it was at {offset_cm:+.4f} cm "
        f"from its zero (with zero=1 its rest just before knot 0: it was still moving), beyond the tolerance "
        f"{tol_cm:g} cm (creep carried from the last trial, or the zero moved). Nothing is learned from this "
        "trial: rest longer (--rest S), re-zero the measurement, or widen --settle-tol"
    )


def wait_for_rest(
    latest: Callable[[], tuple[float, float] | None],
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    tol_cm: float,
    timeout_s: float,
    window_s: float = WINDOW_S,
    poll_s: float = 0.02,
    show: Callable[[float, float | None], None] | None = None,
) -> dict:
    """Wait until the robot is at rest near zero, as :func:`latest` (``() -> (time s, x cm)`` of the newest
    frame, or None; the time on the source's own clock, which need not be ``clock``'s) films it: the mean
    over ``window_s`` within ``tol_cm`` of zero and its two halves within ``tol_cm / 2`` of each other; at most ``timeout_s`` (of ``clock``).  ``show(waited_s, x)`` is called
    while it waits.  Returns ``{"settled": bool, "waited_s", "x_cm"}`` (``x_cm`` the last window's mean, None
    without frames)."""
    start = clock()
    frames: list[tuple[float, float]] = []
    mean = None
    while True:
        now = clock()
        got = latest()
        fresh = got is not None and math.isfinite(got[1]) and (not frames or got[0] > frames[-1][0])
        if fresh:  # the window on the source's own clock (its frames'), judged only on a new frame: a stream that
            # stops never settles on what it last showed
            frames.append((float(got[0]), float(got[1])))
            frames = [f for f in frames if f[0] >= frames[-1][0] - window_s]
        if fresh and len(frames) >= 4 and frames[-1][0] - frames[0][0] >= 0.5 * window_s:
            t = np.array([f[0] for f in frames])
            x = np.array([f[1] for f in frames])
            mid = 0.5 * (t[0] + t[-1])
            mean = float(np.mean(x))
            drift = abs(float(np.mean(x[t >= mid])) - float(np.mean(x[t < mid])))
            if abs(mean) <= tol_cm and drift <= 0.5 * tol_cm:
                return {"settled": True, "waited_s": now - start, "x_cm": mean}
        if now - start >= timeout_s:
            return {"settled": False, "waited_s": now - start, "x_cm": mean}
        if show is not None:
            show(now - start, mean)
        sleep(poll_s)


def rest(link, seconds: float, tick: float, show) -> None:
    """Rest ``seconds`` before a trial (``--rest``), calling ``show(seconds done)`` at least every ``tick`` s: on
    the link's :meth:`~host_ilc.device.link.Link.lab_clock`, so that a simulated robot rests exactly that long."""
    _clock, sleep = link.lab_clock()
    done = 0.0
    while (left := seconds - done) > 0:
        show(done)
        sleep(min(tick, left))
        done += min(tick, left)
