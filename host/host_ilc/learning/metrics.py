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
    from scipy.special import ndtr

    y_d = np.asarray(y_d, dtype=float)
    peak = float(np.max(np.abs(y_d)))
    if peak == 0:
        raise ValueError("MAER is undefined for a trajectory that is zero everywhere")
    x = np.linspace(0.0, 12.0, 24_001)
    tail = 1.0 - (2.0 * ndtr(x) - 1.0) ** y_d.size
    return 100.0 * float(noise_cm) * float(np.trapezoid(tail, x)) / peak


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
