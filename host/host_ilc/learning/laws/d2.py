"""The paper's D²-type law (Chi et al. eq. 17): ``u_{k+1} = u_k + γ ë_k``."""

from __future__ import annotations

import numpy as np

from host_ilc.errors import LawError
from host_ilc.learning.laws.base import FilteredLaw


def second_difference(e: np.ndarray, dt: float) -> np.ndarray:
    """Second time derivative of a trial signal, as the D² law uses it.

    Central three-point difference ``(e[j+1] − 2 e[j] + e[j−1]) / dt²`` at
    every sample ``j = 0..N−1``, with ``e[−1] = 0``: before the trial the
    robot and the reference are both at rest at zero.  ``ë[N]`` repeats
    ``ë[N−1]``; the input at the last sample affects no measured output.

    The stencil reaches one sample ahead, which is exactly the sampled
    plant's relative degree: ``u[j]`` first moves ``y[j+1]``.  The lifted
    operator from ``e[1..N]`` to ``ë[0..N−1]`` is therefore lower-triangular
    Toeplitz with first column ``[1, −2, 1, 0, …] / dt²``.

    Parameters
    ----------
    e : ndarray, shape (N+1,)
        Error samples in cm.
    dt : float
        Sample time in s.

    Returns
    -------
    ndarray, shape (N+1,)
        ë in cm/s².
    """
    e = np.asarray(e, dtype=float)
    out = np.empty_like(e)
    if e.size < 2:
        raise LawError("the D² law needs at least two samples per trial")
    prev = np.concatenate(([0.0], e[:-2]))
    out[:-1] = (e[1:] - 2.0 * e[:-1] + prev) / dt**2
    out[-1] = out[-2]
    return out


class D2Law(FilteredLaw):
    """D²-type ILC in the virtual input (paper eq. 17).

    ``u_{k+1}(t) = u_k(t) + γ ë_k(t)``, with ë from :func:`second_difference`.
    Theorem 1 of the paper claims convergence for γ ∈ (0, 2) in continuous
    time; :func:`host_ilc.learning.analysis.analyze` tells what happens for the
    sampled plant.

    Parameters
    ----------
    gain : float
        Learning gain γ (dimensionless: ë is in cm/s² like u).
    dt : float
        Sample time of the trial grid in s.
    q_cutoff_hz : float, optional
        Zero-phase Q-filter on the input change (not in the paper), Hz.
    """

    name = "d2"

    def delta(self, u: np.ndarray, e: np.ndarray) -> np.ndarray:
        return self.gain * second_difference(e, self.dt)

    def learning_column(self, n: int) -> np.ndarray:
        self._no_column_if_filtered()
        col = np.zeros(n)
        stencil = np.array([1.0, -2.0, 1.0])[:n]
        col[: stencil.size] = self.gain * stencil / self.dt**2
        return col
