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
