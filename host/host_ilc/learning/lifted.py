"""The lifted trial model: a whole trial as one matrix–vector product.

For the ZOH-sampled plant, the input ``u[j]`` first affects ``y[j+1]``
(``h[1] = C·Bd ≠ 0`` although ``CB = 0``).  Over a trial of ``n`` input
samples the map from ``u[0..n−1]`` to ``y[1..n]`` is the lower-triangular
Toeplitz matrix of the shifted Markov parameters::

    G = [[h1,   0,    …, 0 ],
         [h2,   h1,   …, 0 ],
         [ ⋮               ],
         [hn,   hn−1, …, h1]]

with ``h_i = C Ad^(i−1) Bd``.  :func:`lifted_matrix` builds it densely for
small ``n``; :class:`ToeplitzOperator` applies any lower-triangular
Toeplitz matrix in O(n log n) for long trials.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal
from scipy.sparse.linalg import LinearOperator

from host_ilc.robot.model import DiscreteModel


def lifted_column(model: DiscreteModel, n: int) -> np.ndarray:
    """First column ``[h1, …, hn]`` of the lifted plant (cm per cm/s²)."""
    return model.markov(n + 1)[1:]


def lifted_matrix(model: DiscreteModel, n: int) -> np.ndarray:
    """Dense ``n × n`` lifted plant ``G`` (see the module docstring)."""
    col = lifted_column(model, n)
    return scipy.linalg.toeplitz(col, np.zeros(n))


def ltt_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """First column of the product of two lower-triangular Toeplitz matrices."""
    n = a.shape[0]
    return scipy.signal.fftconvolve(a, b)[:n] if n > 64 else np.convolve(a, b)[:n]


class ToeplitzOperator(LinearOperator):
    """A lower-triangular Toeplitz matrix given by its first column, applied by FFT."""

    def __init__(self, column: np.ndarray):
        self.column = np.asarray(column, dtype=float)
        n = self.column.shape[0]
        super().__init__(dtype=np.float64, shape=(n, n))

    def _matvec(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x).ravel()
        return scipy.signal.fftconvolve(self.column, x)[: self.shape[0]]

    def _rmatvec(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x).ravel()
        n = self.shape[0]
        return scipy.signal.fftconvolve(self.column[::-1], x)[n - 1 : 2 * n - 1]

    def dense(self) -> np.ndarray:
        n = self.shape[0]
        return scipy.linalg.toeplitz(self.column, np.zeros(n))
