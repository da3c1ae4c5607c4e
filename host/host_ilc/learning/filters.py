"""Zero-phase Q-filter for learning laws, with trial edges handled explicitly.

A Q-filter limits learning to the band where the model (and the
measurement) can be trusted: ``u_{k+1} = Q(u_k + L e_k)`` or
``u_{k+1} = u_k + Q(L e_k)``.  It must be zero-phase, or it shifts the
learned input in time; :func:`qfilter` runs a Butterworth low-pass forward
and backward (:func:`scipy.signal.filtfilt`), so the phase cancels and the
magnitude is ``|H(f)|²``.

**Trial edges.**  ``filtfilt`` needs samples beyond both ends.  Its default
(odd reflection about the end value) assumes the signal continues with the
same value and slope, which is wrong at the start of a trial: there the
error is 0 by construction (robot and reference at rest) and the input
cannot influence ``e[0]`` at all.  Reflecting about a noisy ``e[0]`` turns
that one sample's noise into a bias over the first filter time constant, and
a law that accumulates the filtered signal trial after trial lets that bias
grow, so the start of the trial drifts.  :func:`qfilter` therefore extends
the signal **odd about zero** before the start (the rest state, ``x(−t) =
−x(t)``, continuous in value and slope at t = 0 and anchored at 0), and
**odd about a robust end value** after the end: value and slope continue,
and the end value is that of a straight line fitted to the last ``1/f_c``
seconds, not the last (noisy) sample, which would otherwise pass through
unfiltered and be learned trial after trial.  The pads are ten time constants long (the
start-up transient of the padded filter decays below 1e-4 before the trial).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal

from host_ilc.errors import LawError


def check_cutoff(cutoff_hz: float, dt: float, order: int = 2) -> None:
    """Raise :class:`LawError` for a cutoff or order the trial grid cannot realise."""
    nyquist = 0.5 / dt
    if isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, (int, float)) or not math.isfinite(cutoff_hz):
        raise LawError(f"Q-filter cutoff {cutoff_hz!r} must be a number in Hz, e.g. --q-cutoff 1.0")
    if not 0 < cutoff_hz < nyquist:
        raise LawError(
            f"Q-filter cutoff {cutoff_hz} Hz must lie between 0 and the Nyquist frequency {nyquist:g} Hz of dt = {dt} s"
        )
    if order not in (1, 2, 3, 4):
        raise LawError(f"Q-filter order {order!r} must be 1, 2, 3 or 4 (applied twice: zero phase)")


def qfilter(x: np.ndarray, cutoff_hz: float, dt: float, order: int = 2) -> np.ndarray:
    """Zero-phase low-pass of a trial signal (see the module docstring for the edges).

    Parameters
    ----------
    x : ndarray, shape (N+1,)
        Signal on the trial grid; ``x[0]`` belongs to the rest state at t = 0.
    cutoff_hz : float
        −3 dB frequency of the one-way Butterworth filter, Hz (the two-way
        filter is −6 dB there).
    dt : float
        Sample time, s.
    order : int
        Butterworth order of the one-way filter.

    Returns
    -------
    ndarray
        Same shape as ``x``.
    """
    check_cutoff(cutoff_hz, dt, order)
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 3:
        return x.copy()
    b, a = scipy.signal.butter(order, cutoff_hz * 2 * dt)
    pad = min(n - 1, max(3 * order, int(math.ceil(10.0 / (2 * math.pi * cutoff_hz * dt)))))
    head = -x[1 : pad + 1][::-1]  # odd about zero: the rest state before t = 0
    fit = min(n - 1, max(2, int(math.ceil(1.0 / (cutoff_hz * dt)))))
    slope, intercept = np.polyfit(np.arange(fit), x[-fit:], 1)
    anchor = intercept + slope * (fit - 1)  # end value of a line fitted over the last 1/f_c seconds
    tail = 2 * anchor - x[-pad - 1 : -1][::-1]  # odd about that end value
    ext = np.concatenate((head, x[:-1], [anchor], tail))
    return scipy.signal.filtfilt(b, a, ext, padlen=0)[pad : pad + n]


def qfilter_rows(x: np.ndarray, cutoff_hz: float, dt: float, order: int = 2) -> np.ndarray:
    """:func:`qfilter` of every row of ``x`` (shape (m, N+1)), in one pass: the same filter, edges and all (to
    rounding: a linear map's matrix, ``qfilter_rows(np.eye(n))``, is what it is for)."""
    check_cutoff(cutoff_hz, dt, order)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = x.shape[1]
    if n < 3:
        return x.copy()
    b, a = scipy.signal.butter(order, cutoff_hz * 2 * dt)
    pad = min(n - 1, max(3 * order, int(math.ceil(10.0 / (2 * math.pi * cutoff_hz * dt)))))
    head = -x[:, 1 : pad + 1][:, ::-1]
    fit = min(n - 1, max(2, int(math.ceil(1.0 / (cutoff_hz * dt)))))
    slope, intercept = np.polyfit(np.arange(fit), x[:, -fit:].T, 1)
    anchor = (intercept + slope * (fit - 1))[:, None]
    tail = 2 * anchor - x[:, -pad - 1 : -1][:, ::-1]
    ext = np.concatenate((head, x[:, :-1], anchor, tail), axis=1)
    return scipy.signal.filtfilt(b, a, ext, axis=1, padlen=0)[:, pad : pad + n]


def qfilter_gain(cutoff_hz: float, dt: float, freqs_hz: np.ndarray, order: int = 2) -> np.ndarray:
    """Magnitude ``|H(f)|²`` of :func:`qfilter` away from the edges."""
    check_cutoff(cutoff_hz, dt, order)
    b, a = scipy.signal.butter(order, cutoff_hz * 2 * dt)
    _, h = scipy.signal.freqz(b, a, worN=2 * np.pi * np.asarray(freqs_hz) * dt)
    return np.abs(h) ** 2
