"""The interface every learning law implements."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import scipy.linalg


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
