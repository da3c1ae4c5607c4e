"""Tracking metrics."""

from __future__ import annotations

import numpy as np


def maer(y_d: np.ndarray, y: np.ndarray) -> float:
    """Maximum absolute error rate in percent (paper, Table 2 footnote).

    ``MAER = e_max / y_d,max`` with ``e_max = max_t |y_d(t) − y(t)|`` and
    ``y_d,max = max_t |y_d(t)|``, the largest desired displacement.
    Returned ×100 (percent), as Table 2 prints it.
    """
    y_d = np.asarray(y_d, dtype=float)
    peak = float(np.max(np.abs(y_d)))
    if peak == 0:
        raise ValueError("MAER is undefined for a trajectory that is zero everywhere")
    return 100.0 * float(np.max(np.abs(y_d - np.asarray(y, dtype=float)))) / peak


def noise_floor(noise_cm: float, y_d: np.ndarray) -> float:
    """The measurement noise relative to the reference, percent: ``σ / mean |y_d|``.

    ``noise_cm`` is the noise's standard deviation σ (cm). How large the noise is against the motion; the
    MAER it causes is :func:`noise_maer`.
    """
    mean = float(np.mean(np.abs(np.asarray(y_d, dtype=float))))
    if mean == 0:
        raise ValueError("the noise floor is undefined for a trajectory that is zero everywhere")
    return 100.0 * float(noise_cm) / mean


def noise_maer(noise_cm: float, y_d: np.ndarray) -> float:
    """The MAER (percent) that white Gaussian measurement noise alone gives a perfect input, expected value.

    ``E[max_k |n_k|] / y_d,max`` over the ``N = len(y_d)`` knots with ``n_k ~ N(0, σ²)`` independent, σ =
    ``noise_cm``: ``E[max |n|] = σ ∫₀^∞ 1 − (2Φ(x) − 1)^N dx``. A trial whose MAER is near it is as good as
    the measurement can tell; two such trials differ by noise. (Knots interpolated between frames carry a
    little less noise than a frame, so this is an upper estimate.)
    """
    from scipy.integrate import trapezoid  # numpy's own is numpy >= 2 only; pyproject allows numpy 1.24
    from scipy.special import ndtr

    y_d = np.asarray(y_d, dtype=float)
    peak = float(np.max(np.abs(y_d)))
    if peak == 0:
        raise ValueError("MAER is undefined for a trajectory that is zero everywhere")
    x = np.linspace(0.0, 12.0, 24_001)
    tail = 1.0 - (2.0 * ndtr(x) - 1.0) ** y_d.size
    return 100.0 * float(noise_cm) * float(trapezoid(tail, x)) / peak


def noise_figures(noise_cm: float | None, y_d: np.ndarray) -> dict:
    """``noise_cm`` with its :func:`noise_floor` (``noise_floor_maer``) and :func:`noise_maer`, percent; all None
    where the noise is unknown (``noise_cm`` None) or the reference is zero everywhere."""
    y_d = np.asarray(y_d, dtype=float)
    if noise_cm is None or not np.any(y_d):
        return {"noise_cm": None, "noise_floor_maer": None, "noise_maer": None}
    return {
        "noise_cm": noise_cm,
        "noise_floor_maer": noise_floor(noise_cm, y_d),
        "noise_maer": noise_maer(noise_cm, y_d),
    }


def noise_sigma(y: np.ndarray) -> float:
    """The measurement noise's standard deviation (cm) estimated from one trial's samples ``y`` (cm).

    Estimator: the second differences ``Δ²y_k = y_{k+1} − 2y_k + y_{k−1}`` of white noise of deviation σ have
    deviation ``√6·σ``, while those of a smooth motion sampled at 25 Hz or faster are far smaller.  Their root
    mean square about the median, over those within five robust deviations of it (1.4826 times the median
    absolute deviation), is ``√6·σ``: the few kinks of a stick–slip motion and lost-marker spikes fall outside
    and do not count, and noise whose variance varies from sample to sample (a camera faster than the knots,
    interpolated to them: each knot a mix of two frames) is measured by its mean variance, which the median
    absolute deviation alone underestimates by about 5 %.  Zero for fewer than five samples.
    """
    y = np.asarray(y, dtype=float)
    if y.size < 5:
        return 0.0
    d2 = np.diff(y, 2)
    dev = np.abs(d2 - np.median(d2))
    scale = 1.4826 * float(np.median(dev))
    kept = dev[dev <= 5.0 * scale] if scale > 0 else dev[dev <= 0.0]
    return float(np.sqrt(np.mean(kept**2) / 6.0)) if kept.size else 0.0


#: The error's band kept by :func:`denoised_maer`, Hz.
DENOISE_CUTOFF_HZ = 1.0


def denoised_maer(y_d: np.ndarray, y: np.ndarray, dt: float, cutoff_hz: float = DENOISE_CUTOFF_HZ) -> float:
    """The MAER (percent) of the tracking error with the measurement's noise filtered out.

    Estimator: the error ``e = y_d − y`` on the knot grid (spacing ``dt`` s) through the zero-phase low-pass
    of the learning laws (:func:`~host_ilc.learning.filters.qfilter`, ``cutoff_hz``), then the MAER of
    what is left.  A robot's tracking error moves at the reference's pace (the paper's references change
    over seconds), white noise spreads over every frequency up to the knot rate: the filter keeps the first
    and about a quarter of the second's deviation at 25 Hz knots and 1 Hz (its noise gain, printed beside).
    Errors faster than the cutoff (a sharp corner of the reference) are underestimated.
    """
    from host_ilc.learning.filters import qfilter

    e = np.asarray(y_d, dtype=float) - np.asarray(y, dtype=float)
    smooth = qfilter(e, cutoff_hz, dt)
    smooth[0] = e[0]
    return maer(y_d, np.asarray(y_d, dtype=float) - smooth)
