"""Host–device clock synchronisation from ping round trips.

The host sends a ping at host time ``t_send`` (s, :func:`time.monotonic`);
the device answers with its own clock ``T`` (µs, ``micros()``: a uint32 that
wraps every 2³² µs ≈ 71.6 min, in steps of 4 µs on a 16 MHz UNO); the host
reads the answer at ``t_recv``.  The device stamped ``T`` at some host time
``τ`` inside ``[t_send, t_recv]``; with the same base latency in both
directions the best single guess is the **midpoint** ``(t_send + t_recv)/2``,
wrong by at most ``RTT/2``.

The UNO's ceramic resonator is off by up to ±0.5 %, so the device clock runs
at a rate ``1 + drift`` relative to host time.  :class:`ClockSync` collects
pings and fits the model (see :class:`ClockFit`)::

    device_s = (host_s − host_epoch_s)·(1 + drift) + offset_s

Method
------
1. **Unwrap** the device stamps (:func:`unwrap_us`, :func:`unwrap_one`),
   using the host time elapsed between pings, so wraps and long gaps are
   harmless.
2. **Minimum round-trip filter.**  USB-serial latency is a floor plus
   positive, skewed jitter (USB frames, scheduling, occasional 10–20 ms
   stalls).  A ping's midpoint error is at most ``(RTT − RTT_min)/2``, so the
   fastest pings carry the most information.  The window is cut into bins of
   ``bin_s`` host seconds and in each bin the fastest ``quantile`` of the
   pings is kept (at least 3, or all of a sparser bin).  Binning keeps the
   selection spread over the whole window and lets it follow a floor that
   changes during a long session.
3. **Fit.**  Because the device stamp is the precise variable (4 µs) and the
   midpoint carries the latency error, host midpoint is regressed on device
   time, then inverted to the form above (at 10 s windows and ms jitter the
   regression direction changes nothing measurable; this one is the
   textbook-correct one).  Three choices of estimator:

   ``"huber"``
       Weighted least squares with Huber weights, iterated (IRLS).  A ping's
       weight is ``1/σ²`` with ``σ = (RTT − RTT_min)/2 + sigma_floor_s``, the
       half-width of its uncertainty interval; Huber down-weights what still
       disagrees (a glitched stamp, a slow ping that passed the filter).  Its
       cost is linear in the number of pings, so it fits hour-long windows,
       where Theil–Sen and Siegel (quadratic in pings, all pair slopes in
       memory) do not.  Weighting by RTT roughly halves the drift error of
       an unweighted robust fit, but a least-squares fit cannot exploit that
       the errors are *bounded*: on 10 s at 50 Hz with 4 ms + exponential
       (mean 1 ms) latency per direction its drift error has a 99th
       percentile near 9 ppm.
   ``"bounds"``
       Interval (linear-programming) fit: the line through every ping's
       interval ``[t_send + L, t_recv − L]`` that maximises the common
       one-way base latency ``L``, as in TICSync (Harrison & Newman, 2011)
       and the convex-hull skew estimators of network timing.  It uses the
       fact that delays only ever add, which makes it immune to slow pings of
       any size and 3–5× more precise than ``"huber"`` (99th percentile near
       5 ppm and 30 µs on the link above); but one ping that is *faster* than
       physically possible (``t_send`` read after the write returned, a
       coarse host clock, a corrupted stamp) pulls it by up to that error.
       It raises :class:`ClockSyncError` when the intervals admit no line.
   ``"auto"`` (default)
       Both: the interval fit is kept while, at both ends of the window, it
       lies within :data:`AUTO_SIGMAS` standard errors of the Huber fit (on
       clean data it almost always does); otherwise the Huber fit is
       returned.  :attr:`ClockFit.method` says which.

All assume the base latency is the same in each direction; a constant
asymmetry ``a`` shifts ``offset_s`` by ``a/2`` and is unobservable from
round trips.  Take ``t_send`` immediately before writing the ping and
``t_recv`` as soon as its reply arrives.

Everything here is pure computation: no I/O, no clock reads.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from host_ilc.errors import HostILCError

#: Period of the device's uint32 microsecond counter, µs.
WRAP_US = 1 << 32

#: Resolution of ``micros()`` on a 16 MHz AVR, µs.
TICK_US = 4

#: Fewest pings a fit accepts.
MIN_SAMPLES = 3

METHODS = ("auto", "huber", "bounds")

#: ``method="auto"`` keeps the interval fit while it lies within this many
#: standard errors of the Huber fit at both ends of the window.
AUTO_SIGMAS = 5.0

_HALF_WRAP = 1 << 31


class ClockSyncError(HostILCError, ValueError):
    """Ping data cannot be used, or cannot be fitted, as given."""


# ----------------------------------------------------------------- unwrapping
def _as_counter(samples, what: str) -> np.ndarray:
    """``samples`` as an int64 array of uint32 counter values (0 ≤ v < 2³²)."""
    arr = np.asarray(samples)
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ClockSyncError(f"{what} must be integers (the device's µs counter), got dtype {arr.dtype}")
    flat = arr.ravel()

    def name(i: int) -> str:
        return what if flat.size == 1 else f"{what}[{i}]"

    if np.issubdtype(arr.dtype, np.floating):
        bad = np.flatnonzero(~np.isfinite(flat) | (flat != np.round(flat)))
        if bad.size:
            i = int(bad[0])
            raise ClockSyncError(
                f"{name(i)} = {flat[i].item()!r} is not a whole number: pass the raw uint32 µs counter"
            )
    bad = np.flatnonzero((flat < 0) | (flat >= WRAP_US))
    if bad.size:
        i = int(bad[0])
        raise ClockSyncError(
            f"{name(i)} = {flat[i].item()!r} is outside the uint32 range [0, 2**32) µs: pass the raw, wrapped counter"
        )
    return arr.astype(np.int64)


def _nearest(raw: np.ndarray, near) -> np.ndarray:
    """The value ≡ ``raw`` (mod 2³²) in ``[⌊near⌋ − 2³¹, ⌊near⌋ + 2³¹)``, elementwise, exact in int64."""
    base = np.floor(near).astype(np.int64)
    delta = np.mod(raw - base, WRAP_US)
    delta = np.where(delta >= _HALF_WRAP, delta - WRAP_US, delta)
    return base + delta


def unwrap_one(sample_us: int, near_us: float) -> float:
    """Unwrap one uint32 device timestamp.

    Parameters
    ----------
    sample_us : int
        Raw device counter, µs, ``0 ≤ sample_us < 2**32``.
    near_us : float
        Where the unwrapped value is expected, µs: the previous unwrapped
        stamp, or better, that stamp plus the time elapsed since (the clock
        rates differ by under 1 %).

    Returns
    -------
    float
        The value congruent to ``sample_us`` modulo 2³² that lies in
        ``[⌊near_us⌋ − 2³¹, ⌊near_us⌋ + 2³¹)`` µs, i.e. within ±35.8 min of
        ``near_us``.
    """
    if not math.isfinite(near_us):
        raise ClockSyncError(f"near_us = {near_us!r} must be finite (µs)")
    raw = _as_counter(np.asarray([sample_us]), "sample_us")
    return float(_nearest(raw, near_us)[0])


def unwrap_us(samples, reference: float | None = None) -> np.ndarray:
    """Undo the uint32 wraparound of a sequence of device timestamps.

    Parameters
    ----------
    samples : array_like of int
        Raw device counter values, µs, each ``0 ≤ v < 2**32``, in the order
        taken.  The sequence may step backwards a little (out-of-order
        replies) but consecutive samples must be less than 2³¹ µs
        (35.8 min) apart.  For longer gaps use :class:`ClockSync`, which
        unwraps with the host time elapsed.
    reference : float, optional
        Unwrapped value (µs) the first sample should lie nearest to, e.g.
        the last unwrapped stamp of the previous batch.  By default the
        first sample is kept as it is.

    Returns
    -------
    numpy.ndarray of float64
        Unwrapped timestamps, µs: the first as described, each next one the
        previous plus its step taken modulo 2³² into ``[−2³¹, 2³¹)``.  Exact
        (float64 holds integers to 2⁵³ µs ≈ 285 years).
    """
    raw = _as_counter(samples, "samples")
    if raw.ndim != 1:
        raise ClockSyncError(f"samples must be one-dimensional, got shape {raw.shape}")
    if raw.size == 0:
        return np.zeros(0)
    if reference is None:
        first = raw[0]
    else:
        if not math.isfinite(reference):
            raise ClockSyncError(f"reference = {reference!r} must be finite (µs)")
        first = _nearest(raw[:1], reference)[0]
    steps = _nearest(np.diff(raw), 0.0)
    return (first + np.concatenate(([0], np.cumsum(steps)))).astype(np.float64)


# ---------------------------------------------------------------------- fit
@dataclass(frozen=True)
class ClockFit:
    """A fitted device clock: ``device_s = (host_s − host_epoch_s)·(1 + drift) + offset_s``.

    ``host_s`` is host time (s, :func:`time.monotonic`) and ``device_s`` the
    *unwrapped* device clock in seconds (the µs counter / 10⁶, on the
    :class:`ClockSync`'s unwrapping branch).  The epoch is subtracted so the
    fit stays well conditioned whatever the host clock reads.

    Attributes
    ----------
    host_epoch_s : float
        Reference host time, s: the midpoint ``(t_send + t_recv)/2`` of the
        earliest ping in the fitted window.
    offset_s : float
        Device clock (unwrapped, s) at the host epoch: device time minus
        host time when host time is counted from ``host_epoch_s``.
    drift_ppm : float
        Device rate error, ppm: positive when the device clock runs fast.
    residual_rms_s : float
        RMS of the used pings' midpoint residuals from the fitted line, host
        s (the latency jitter that survived the filter).
    samples_used : int
        Pings kept by the minimum-RTT filter and fitted.
    samples_in_window : int
        Pings in the fitted window before filtering.
    rtt_min_s : float
        Shortest round trip in the window, s.
    span_s : float
        Host time from the first to the last ping midpoint in the window, s.
        Conversions far outside it extrapolate the drift.
    method : str
        The estimator that produced the fit, ``"huber"`` or ``"bounds"``
        (see :mod:`host_ilc.device.clocksync`); with ``method="auto"``, ``"huber"``
        means the interval fit disagreed and was set aside.
    """

    host_epoch_s: float
    offset_s: float
    drift_ppm: float
    residual_rms_s: float
    samples_used: int
    samples_in_window: int
    rtt_min_s: float
    span_s: float
    method: str

    @property
    def rate(self) -> float:
        """Device seconds per host second, ``1 + drift``."""
        return 1.0 + self.drift_ppm * 1e-6

    def host_to_device(self, host_s):
        """Device clock (unwrapped s) at host time ``host_s`` (s); scalar or array."""
        return (np.asarray(host_s, dtype=float) - self.host_epoch_s) * self.rate + self.offset_s

    def device_to_host(self, device_s):
        """Host time (s) at unwrapped device time ``device_s`` (s); scalar or array."""
        return (np.asarray(device_s, dtype=float) - self.offset_s) / self.rate + self.host_epoch_s

    def host_to_device_us(self, host_s):
        """Raw uint32 device counter (µs, rounded, wrapped) at host time ``host_s`` (s).

        For scheduling: the value to send the device for "at host time
        ``host_s``".  Returns ``numpy.int64`` values in ``[0, 2**32)``.
        """
        us = np.round(self.host_to_device(host_s) * 1e6).astype(np.int64)
        return np.mod(us, WRAP_US)

    def device_us_to_host(self, device_us, near_host_s: float | None = None):
        """Host time (s) of raw uint32 device stamps ``device_us`` (µs).

        Parameters
        ----------
        device_us : int or array_like of int
            Raw device counter values, µs.
        near_host_s : float, optional
            Host time (s) near which the stamps were taken, within ±35 min;
            by default the last ping of the fit.  Each stamp is unwrapped
            independently to the branch nearest the device time there.
        """
        near = self.host_epoch_s + self.span_s if near_host_s is None else near_host_s
        if not math.isfinite(near):
            raise ClockSyncError(f"near_host_s = {near!r} must be finite (host s)")
        raw = _as_counter(device_us, "device_us")
        unwrapped = _nearest(raw, float(self.host_to_device(near)) * 1e6)
        return self.device_to_host(unwrapped.astype(np.float64) * 1e-6)


def _select(mid_rel: np.ndarray, rtt: np.ndarray, bin_s: float, quantile: float) -> np.ndarray:
    """Indices of the fastest ``quantile`` of pings in each ``bin_s`` bin (at least 3, or the whole bin)."""
    bins = np.floor(mid_rel / bin_s).astype(np.int64)
    order = np.lexsort((rtt, bins))  # by bin, then by RTT
    bins_sorted = bins[order]
    starts = np.flatnonzero(np.r_[True, bins_sorted[1:] != bins_sorted[:-1]])
    counts = np.diff(np.r_[starts, bins.size])
    keep = np.maximum(np.ceil(quantile * counts).astype(np.int64), np.minimum(counts, MIN_SAMPLES))
    rank = np.arange(bins.size) - np.repeat(starts, counts)
    return np.sort(order[rank < np.repeat(keep, counts)])


def _fit_huber(u, w, sigma, c=1.345, max_iter=50):
    """IRLS Huber fit of ``w ≈ α + γ·u`` with prior scales ``sigma``.

    Returns ``(params, cov)``: ``[α, γ]`` and their covariance, the weighted
    least-squares one at the final weights scaled by the residual variance.
    """
    base = 1.0 / sigma**2
    weights = base
    design = np.column_stack((np.ones_like(u), u))
    params = np.zeros(2)
    for _ in range(max_iter):
        root = np.sqrt(weights)
        new, *_ = np.linalg.lstsq(design * root[:, None], w * root, rcond=None)
        standardised = (w - design @ new) / sigma
        # robust scale (MAD), floored so that near-perfect data cannot divide by zero
        scale = max(1.4826 * float(np.median(np.abs(standardised - np.median(standardised)))), 1e-3)
        ratio = np.abs(standardised) / (c * scale)
        weights = base * np.where(ratio <= 1.0, 1.0, 1.0 / np.maximum(ratio, 1.0))
        done = np.all(np.abs(new - params) <= 1e-9 * (1.0 + np.abs(new)))
        params = new
        if done:
            break
    residual = w - design @ params
    dof = max(u.size - 2, 1)
    weighted = design * np.sqrt(weights)[:, None]
    cov = np.linalg.pinv(weighted.T @ weighted) * float(np.sum(weights * residual**2)) / dof
    return params, cov


def _fit_bounds(u, w, half):
    """Line ``w ≈ α + γ·u`` through every ``[w − half + L, w + half − L]``, maximising L; returns (α, γ, L)."""
    from scipy.optimize import linprog

    ones = np.ones_like(u)
    a_ub = np.vstack((np.column_stack((ones, u, ones)), np.column_stack((-ones, -u, ones))))
    b_ub = np.concatenate((w + half, half - w))
    res = linprog([0.0, 0.0, -1.0], A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * 3, method="highs")
    if res.status != 0:  # feasible and bounded for half ≥ 0, but HiGHS can still give up on it numerically
        raise ClockSyncError(f"the interval fit failed ({res.message}); use method='huber'")
    return tuple(res.x)


class ClockSync:
    """Accumulate pings over a session and fit the device clock.

    Parameters
    ----------
    window_s : float, optional
        Fit only pings whose midpoint lies within ``window_s`` host seconds
        of the latest one (refresh the sync each trial with a short window);
        by default all pings since construction or :meth:`reset`.
    method : {"auto", "huber", "bounds"}
        Estimator, see :mod:`host_ilc.device.clocksync`.
    quantile : float
        Fraction ``(0, 1]`` of the fastest pings kept in each bin.
    bin_s : float
        Width of the filter's bins, host s.  Choose it to hold tens of
        pings (1 s at 50 Hz).
    sigma_floor_s : float
        Smallest uncertainty (s) given to a ping in the ``"huber"`` weights,
        so the fastest ping does not dominate (counter ticks, host timer
        resolution, the RTT floor's own error).
    max_drift_ppm : float
        A fit whose drift exceeds this magnitude (ppm) raises
        :class:`ClockSyncError`: it means wrong units or far too short a
        window.  The UNO's resonator is within ±5000 ppm.
    """

    def __init__(
        self,
        *,
        window_s: float | None = None,
        method: str = "auto",
        quantile: float = 0.25,
        bin_s: float = 1.0,
        sigma_floor_s: float = 30e-6,
        max_drift_ppm: float = 1e4,
    ):
        _check_window(window_s)
        if method not in METHODS:
            raise ClockSyncError(f"method = {method!r} is unknown; use one of {', '.join(METHODS)}")
        if not (_is_number(quantile) and 0 < quantile <= 1):
            raise ClockSyncError(f"quantile = {quantile!r} must be in (0, 1], e.g. 0.25")
        for name, value in (("bin_s", bin_s), ("sigma_floor_s", sigma_floor_s), ("max_drift_ppm", max_drift_ppm)):
            if not (_is_number(value) and value > 0):
                raise ClockSyncError(f"{name} = {value!r} must be a positive number")
        self.window_s = window_s
        self.method = method
        self.quantile = float(quantile)
        self.bin_s = float(bin_s)
        self.sigma_floor_s = float(sigma_floor_s)
        self.max_drift_ppm = float(max_drift_ppm)
        self.reset()

    def reset(self) -> None:
        """Forget every ping (after a device reset, or to start a new session)."""
        self._t_send: list[float] = []
        self._t_recv: list[float] = []
        self._device_us: list[float] = []  # unwrapped µs

    @property
    def n_samples(self) -> int:
        """Pings held."""
        return len(self._t_send)

    def add(self, t_send: float, device_us: int, t_recv: float) -> float:
        """Record one ping and return its unwrapped device stamp (µs).

        Parameters
        ----------
        t_send, t_recv : float
            Host times (s) just before sending the ping and on receiving its
            reply; ``t_recv > t_send``.
        device_us : int
            The device's raw uint32 µs counter in the reply.
        """
        return float(self._add([t_send], [device_us], [t_recv], single=True)[0])

    def add_many(self, t_send, device_us, t_recv) -> np.ndarray:
        """Record pings given as equal-length arrays (see :meth:`add`); returns their unwrapped stamps (µs).

        Stamps are unwrapped in the order given, each near the previous one
        plus the host time elapsed, so gaps of any length up to ~100 h are
        unwrapped correctly.  Nothing is recorded if any ping is invalid.
        """
        return self._add(t_send, device_us, t_recv, single=False)

    def _add(self, t_send, device_us, t_recv, single: bool) -> np.ndarray:
        ts = np.asarray(t_send, dtype=float).ravel()
        tr = np.asarray(t_recv, dtype=float).ravel()
        raw = _as_counter(np.asarray(device_us).ravel(), "device_us")

        def where(i: int) -> str:
            return "" if single else f"ping {i}: "

        if not (ts.size == tr.size == raw.size):
            raise ClockSyncError(
                f"t_send, device_us and t_recv must have the same length, got {ts.size}, {raw.size}, {tr.size}"
            )
        for name, arr in (("t_send", ts), ("t_recv", tr)):
            bad = ~np.isfinite(arr)
            if np.any(bad):
                i = int(np.flatnonzero(bad)[0])
                raise ClockSyncError(f"{where(i)}{name} = {float(arr[i])!r} is not finite; pass host times in s")
        rtt = tr - ts
        bad = rtt <= 0
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            if rtt[i] < 0:
                raise ClockSyncError(
                    f"{where(i)}t_recv = {float(tr[i])!r} is before t_send = {float(ts[i])!r}; are the two swapped?"
                )
            raise ClockSyncError(
                f"{where(i)}round trip t_recv − t_send = 0 s is not positive; read the host clock before sending "
                "and after the reply, with a fine clock (time.monotonic ticks every 15.6 ms on Windows before "
                "Python 3.13; time.perf_counter does not)"
            )
        if ts.size == 0:
            return np.zeros(0)
        mid = 0.5 * (ts + tr)
        if self._t_send:
            prev_mid = 0.5 * (self._t_send[-1] + self._t_recv[-1])
            first = _nearest(raw[:1], self._device_us[-1] + (mid[0] - prev_mid) * 1e6)
        else:
            first = raw[:1]
        steps = _nearest(np.diff(raw), np.diff(mid) * 1e6)
        unwrapped = (first[0] + np.concatenate(([0], np.cumsum(steps)))).astype(np.float64)
        self._t_send.extend(ts.tolist())
        self._t_recv.extend(tr.tolist())
        self._device_us.extend(unwrapped.tolist())
        return unwrapped

    def fit(self, window_s: float | None = None, method: str | None = None) -> ClockFit:
        """Fit the pings of the latest window.

        Parameters
        ----------
        window_s : float, optional
            Overrides the instance's ``window_s`` for this fit (``math.inf``:
            every ping).
        method : {"auto", "huber", "bounds"}, optional
            Overrides the instance's method for this fit.

        Raises
        ------
        ClockSyncError
            Fewer than 3 pings in the window, all at one host time, the
            fitted drift above ``max_drift_ppm``, or (``"bounds"``) pings
            that no line with one-sided delays can explain.
        """
        window_s = self.window_s if window_s is None else window_s
        _check_window(window_s)
        method = self.method if method is None else method
        if method not in METHODS:
            raise ClockSyncError(f"method = {method!r} is unknown; use one of {', '.join(METHODS)}")
        ts, tr = np.asarray(self._t_send), np.asarray(self._t_recv)
        dev = np.asarray(self._device_us)
        mid, rtt = 0.5 * (ts + tr), tr - ts
        if window_s is not None and mid.size:
            inside = mid >= mid.max() - window_s
            mid, rtt, dev = mid[inside], rtt[inside], dev[inside]
        n_window = mid.size
        where = "" if window_s is None else f" of the last {window_s:g} s"
        if n_window < MIN_SAMPLES:
            raise ClockSyncError(
                f"only {n_window} ping(s) in the window{where}; a clock fit needs at least {MIN_SAMPLES}: "
                "ping more (tens per second for a few seconds) or widen window_s"
            )
        epoch = float(mid.min())
        span = float(mid.max()) - epoch
        if span <= 0:
            raise ClockSyncError(
                f"all {n_window} pings in the window{where} share one host time; drift needs pings spread in time"
            )
        if dev.max() == dev.min():
            raise ClockSyncError(
                f"the device clock did not advance over the {n_window} pings in the window{where}: check that "
                "device_us is the device's running µs counter"
            )
        rtt_min = float(rtt.min())
        used = _select(mid - epoch, rtt, self.bin_s, self.quantile)
        mid, rtt, dev = mid[used], rtt[used], dev[used]

        # Well-conditioned variables, in µs: u = device time since the first
        # used ping, scaled to [0, 1] over the used span; w = host midpoint
        # minus device time, both since that ping.  Model w ≈ α + γ·u.
        dev0, mid0 = dev[0], mid[0]
        d_us = dev - dev0
        scale = float(np.max(np.abs(d_us))) or 1.0
        u = d_us / scale
        w = (mid - mid0) * 1e6 - d_us
        alpha, gamma, method = self._estimate(u, w, rtt * 1e6, rtt_min * 1e6, method)
        slope = 1.0 + gamma / scale  # host µs per device µs
        residual = w - alpha - gamma * u
        # host − mid0 = α + slope·(device − dev0)  ⇒  device at the epoch:
        offset_us = dev0 + ((epoch - mid0) * 1e6 - alpha) / slope
        drift_ppm = (1.0 / slope - 1.0) * 1e6
        if not abs(drift_ppm) <= self.max_drift_ppm:
            raise ClockSyncError(
                f"fitted device clock drift {drift_ppm:.0f} ppm exceeds {self.max_drift_ppm:.0f} ppm: pass the "
                "device counter in µs and host times in s, or fit a longer window"
            )
        return ClockFit(
            host_epoch_s=epoch,
            offset_s=float(offset_us) * 1e-6,
            drift_ppm=float(drift_ppm),
            residual_rms_s=float(np.sqrt(np.mean(residual**2))) * 1e-6,
            samples_used=int(used.size),
            samples_in_window=int(n_window),
            rtt_min_s=rtt_min,
            span_s=span,
            method=method,
        )

    def _estimate(self, u, w, rtt_us, rtt_min_us, method):
        """(α, γ, method used) for ``w ≈ α + γ·u``, all in µs."""
        if method != "bounds":
            sigma = (rtt_us - rtt_min_us) * 0.5 + self.sigma_floor_s * 1e6
            (alpha, gamma), cov = _fit_huber(u, w, sigma)
            if method == "huber":
                return alpha, gamma, "huber"
        try:
            b_alpha, b_gamma, latency = _fit_bounds(u, w, rtt_us * 0.5)
        except ClockSyncError:
            if method == "bounds":
                raise
            # the interval programme failed numerically (HiGHS once reported an unknown status for it, in a
            # crawl on a loaded host): the Huber fit stands, as it does where the two disagree
            return alpha, gamma, "huber"
        if method == "bounds":
            if latency < -TICK_US:
                raise ClockSyncError(
                    f"no straight line passes through every ping's interval [t_send, t_recv] (they miss by "
                    f"{-latency:.0f} µs): a glitched stamp, or t_send read after writing the ping? "
                    "Fix the timestamps or use method='huber'"
                )
            return b_alpha, b_gamma, "bounds"
        # auto: keep the interval fit where it lies inside the Huber fit's confidence band at both ends
        ends = np.array([[1.0, u.min()], [1.0, u.max()]])
        gap = np.abs(ends @ np.array([b_alpha - alpha, b_gamma - gamma]))
        band = AUTO_SIGMAS * np.sqrt(np.einsum("ij,jk,ik->i", ends, cov, ends)) + TICK_US
        if latency >= -TICK_US and np.all(gap <= band):
            return b_alpha, b_gamma, "bounds"
        return alpha, gamma, "huber"


def _is_number(value) -> bool:
    """A real number that is not NaN (bool excluded)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and not math.isnan(value)


def _check_window(window_s) -> None:
    if window_s is None:
        return
    if not (_is_number(window_s) and window_s > 0):
        raise ClockSyncError(f"window_s = {window_s!r} must be a positive number of host seconds (or None: all pings)")
