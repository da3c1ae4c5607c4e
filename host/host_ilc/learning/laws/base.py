"""The interface every learning law implements."""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.linalg

from host_ilc.errors import LawError
from host_ilc.learning.filters import check_cutoff, qfilter


@runtime_checkable
class LearningLaw(Protocol):
    """A first-order ILC law ``u_{k+1} = u_k + L e_k``.

    Arrays cover the whole trial grid ``t_j = j·dt``, ``j = 0..N`` (length
    ``N + 1``).  The input ``u[j]`` is held on ``[t_j, t_{j+1})`` and first
    affects ``y[j+1]``.
    """

    name: str
    gain: float
    dt: float

    def update(self, u: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Input of the next trial from this trial's input ``u`` and error ``e = y_d − y``."""
        ...

    def learning_column(self, n: int) -> np.ndarray:
        """First column of the lifted learning operator.

        The operator is lower-triangular Toeplitz of size ``n`` and maps the
        errors the inputs can influence, ``e[1..n]``, to the input change
        ``Δu[0..n−1]``.
        """
        ...


def learning_matrix(law: LearningLaw, n: int) -> np.ndarray:
    """Dense ``n × n`` lifted learning operator of ``law``."""
    col = law.learning_column(n)
    return scipy.linalg.toeplitz(col, np.zeros(n))


def check_gain(gain: float) -> float:
    """A learning gain as float, or :class:`LawError` saying why not."""
    if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not math.isfinite(gain):
        raise LawError(f"learning gain {gain!r} must be a finite number, e.g. --gain 0.05")
    if gain <= 0:
        raise LawError(
            f"learning gain {gain!r} must be positive (the paper uses 0.05 in simulation and 1 in the "
            "experiment); a zero gain never learns and a negative one unlearns."
        )
    return float(gain)


class FilteredLaw:
    """Base of the first-order laws: ``u_{k+1} = u_k + Q(Δu(u_k, e_k))``.

    Subclasses define ``delta(u, e)``; ``Q`` is the optional zero-phase
    Q-filter (:func:`host_ilc.learning.filters.qfilter`) on the input change.
    """

    name = "base"

    def __init__(self, gain: float, dt: float, q_cutoff_hz: float | None = None, q_order: int = 2):
        self.gain = check_gain(gain)
        if not (dt > 0 and math.isfinite(dt)):
            raise LawError(f"sample time dt = {dt!r} s must be positive")
        self.dt = float(dt)
        if q_cutoff_hz is not None:
            check_cutoff(q_cutoff_hz, dt, q_order)
        self.q_cutoff_hz = q_cutoff_hz
        self.q_order = q_order

    def delta(self, u: np.ndarray, e: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def update(self, u, e) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        e = np.asarray(e, dtype=float)
        if u.shape != e.shape or u.ndim != 1 or u.size < 2:
            raise LawError(
                f"input and error lengths differ or are too short ({u.shape} vs {e.shape}): they must be "
                "equal-length trial signals of at least two samples"
            )
        du = self.delta(u, e)
        if self.q_cutoff_hz is not None:
            du = qfilter(du, self.q_cutoff_hz, self.dt, self.q_order)
        return u + du

    def _no_column_if_filtered(self) -> None:
        if self.q_cutoff_hz is not None:
            raise LawError("a Q-filtered law has no Toeplitz learning column; analyse it with its dense operator")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(gain={self.gain!r}, dt={self.dt!r}, q_cutoff_hz={self.q_cutoff_hz!r})"
