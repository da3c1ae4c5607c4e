"""Model-based and filtered learning laws (pure numpy; I/O-free).

All laws here learn in the virtual input ``u`` (cm/s²) of the linear model;
the voltage is derived from it by eq. 16 exactly as for the paper's law.
Each takes an optional zero-phase Q-filter (:func:`host_ilc.learning.filters.qfilter`)
applied to the input change: ``u_{k+1} = u_k + Q(Δu)``.

``PLaw``
    ``Δu[j] = γ·e[j+1]``: proportional, shifted by the sampled plant's
    relative degree (``u[j]`` first moves ``y[j+1]``).
``PDLaw``
    ``Δu[j] = γ·(e[j+1] + T_d·(e[j+1] − e[j])/dt)``.
``InverseLaw``
    ``Δu = γ·G⁻¹ e``: one model inversion per trial (lower-triangular
    solve on the dense lifted model: O(n²) memory, so at most
    :data:`MAX_DENSE_INVERSE` samples; the norm-optimal law with a small
    ``s`` is the O(n) alternative).
``GradientLaw``
    ``Δu = γ·Gᵀe / ‖G‖²``: steepest descent of ‖e‖², monotonic for
    0 < γ < 2 on the model; ``Gᵀ`` applied by FFT in O(n log n).
``NormOptimalLaw``
    See :mod:`.norm_optimal`; O(n).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from host_ilc.errors import LawError
from host_ilc.learning.laws.base import FilteredLaw
from host_ilc.learning.laws.norm_optimal import RiccatiSolver
from host_ilc.learning.lifted import ToeplitzOperator, lifted_column
from host_ilc.robot.model import DiscreteModel

MAX_DENSE_INVERSE = 6000


class PLaw(FilteredLaw):
    name = "p"

    def delta(self, u, e):
        du = np.empty_like(e)
        du[:-1] = self.gain * e[1:]
        du[-1] = du[-2]
        return du

    def learning_column(self, n: int) -> np.ndarray:
        self._no_column_if_filtered()
        col = np.zeros(n)
        col[0] = self.gain
        return col


class PDLaw(FilteredLaw):
    name = "pd"

    def __init__(
        self, gain: float, dt: float, derivative_time: float, q_cutoff_hz: float | None = None, q_order: int = 2
    ):
        super().__init__(gain, dt, q_cutoff_hz, q_order)
        if not (derivative_time >= 0 and math.isfinite(derivative_time)):
            raise LawError(f"derivative time {derivative_time!r} s must be ≥ 0")
        self.derivative_time = float(derivative_time)

    def delta(self, u, e):
        de = np.diff(e) / self.dt  # (e[j+1] - e[j]) / dt for j = 0..N-1
        du = np.empty_like(e)
        du[:-1] = self.gain * (e[1:] + self.derivative_time * de)
        du[-1] = du[-2]
        return du

    def learning_column(self, n: int) -> np.ndarray:
        self._no_column_if_filtered()
        col = np.zeros(n)
        k = self.derivative_time / self.dt
        col[0] = self.gain * (1 + k)
        if n > 1:
            col[1] = -self.gain * k
        return col


class InverseLaw(FilteredLaw):
    """``Δu = γ·G⁻¹ e`` on the nominal model (exact inverse of the lifted plant)."""

    name = "inverse"

    def __init__(self, model: DiscreteModel, gain: float = 1.0, q_cutoff_hz: float | None = None, q_order: int = 2):
        super().__init__(gain, model.dt, q_cutoff_hz, q_order)
        self.model = model
        self._cache: dict[int, np.ndarray] = {}

    def _matrix(self, n: int) -> np.ndarray:
        if n > MAX_DENSE_INVERSE:
            raise LawError(
                f"the inverse law solves a dense {n}-sample system; use at most {MAX_DENSE_INVERSE} samples (coarser dt) or the norm-optimal law"
            )
        if n not in self._cache:
            self._cache = {n: scipy.linalg.toeplitz(lifted_column(self.model, n), np.zeros(n))}
        return self._cache[n]

    def delta(self, u, e):
        n = e.size - 1
        du = np.empty_like(e)
        du[:-1] = self.gain * scipy.linalg.solve_triangular(self._matrix(n), e[1:], lower=True)
        du[-1] = du[-2]
        return du


class GradientLaw(FilteredLaw):
    """Steepest descent on the nominal model: ``Δu = γ Gᵀ e / ‖G‖₂²`` (monotonic on the model for 0 < γ < 2)."""

    name = "gradient"

    def __init__(self, model: DiscreteModel, gain: float = 1.0, q_cutoff_hz: float | None = None, q_order: int = 2):
        super().__init__(gain, model.dt, q_cutoff_hz, q_order)
        self.model = model
        self._ops: dict[int, tuple[ToeplitzOperator, float]] = {}

    def _op(self, n: int):
        if n not in self._ops:
            op = ToeplitzOperator(lifted_column(self.model, n))
            # ‖G‖₂ by power iteration on GᵀG (the largest singular value, a few dozen FFT products)
            v = np.ones(n) / math.sqrt(n)
            sigma2 = 0.0
            for _ in range(200):
                w = op.rmatvec(op.matvec(v))
                new = float(np.linalg.norm(w))
                v = w / new
                if abs(new - sigma2) <= 1e-10 * new:
                    break
                sigma2 = new
            self._ops = {n: (op, new)}
        return self._ops[n]

    def delta(self, u, e):
        n = e.size - 1
        op, sigma2 = self._op(n)
        du = np.empty_like(e)
        du[:-1] = self.gain * op.rmatvec(e[1:]) / sigma2
        du[-1] = du[-2]
        return du


class NormOptimalLaw(FilteredLaw):
    """Norm-optimal ILC with weights relative to the model's static gain g0 = m/k.

    ``s = s_rel·g0²`` and ``r = r_rel·g0²`` (so ``s_rel = 1e-3`` weighs an
    input change that would move the output by 1 cm like 0.03 cm of error).
    The gain scales the optimal step (1 = the optimum).
    """

    name = "norm-optimal"

    def __init__(
        self,
        model: DiscreteModel,
        static_gain: float,
        s_rel: float = 1e-3,
        r_rel: float = 0.0,
        gain: float = 1.0,
        q_cutoff_hz: float | None = None,
        q_order: int = 2,
    ):
        super().__init__(gain, model.dt, q_cutoff_hz, q_order)
        if not (static_gain > 0 and math.isfinite(static_gain)):
            raise LawError(f"static gain {static_gain!r} must be positive")
        self.model = model
        self.s_rel, self.r_rel = float(s_rel), float(r_rel)
        self.solver = RiccatiSolver(model, 1.0, s_rel * static_gain**2, r_rel * static_gain**2)

    def delta(self, u, e):
        return self.gain * self.solver(e, u)
