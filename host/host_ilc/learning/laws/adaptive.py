"""Adaptive norm-optimal ILC: the nominal model's gain is corrected from every trial.

Robot-to-robot spread (±30 % in every parameter is realistic for hand-made
DEAs) changes the plant's gain far more than its shape.  A model-based law
that trusts the nominal gain either overshoots (plant stronger) or learns
slowly (plant weaker).  This law therefore

1. plays the nominal model's **feedforward** first (the norm-optimal input
   for the reference from rest), not ``u = 0``;
2. after each trial estimates the **gain ratio** ``r`` between the measured
   and the model-predicted output by least squares over all trials so far,
   ``r = Σ⟨Q y_k, Ĝ u_k⟩ / Σ⟨Ĝ u_k, Ĝ u_k⟩`` (every trial starts at rest, so
   ``y_k ≈ r·Ĝ u_k``; the Q-filter keeps measurement noise out of it);
3. takes a norm-optimal step on the Q-filtered error with the corrected
   model ``r·Ĝ``: ``u_{k+1} = u_k + γ_k · N(Q e_k)/r``, with ``γ_k = 1`` for
   the first steps and a smaller gain afterwards, which averages the noise
   that a full step would copy from one trial into the next.

Pure numpy; the only state is the running sums of step 2.
"""

from __future__ import annotations

import numpy as np

from host_ilc.errors import LawError
from host_ilc.learning.filters import check_cutoff, qfilter
from host_ilc.learning.laws.base import check_gain
from host_ilc.learning.laws.norm_optimal import RiccatiSolver
from host_ilc.robot.model import DiscreteModel


class AdaptiveNormOptimalLaw:
    """See the module docstring.

    Parameters
    ----------
    model : DiscreteModel
        Nominal sampled model (virtual input → displacement).
    static_gain : float
        Nominal static gain m/k (s²), the scale of the weights.
    gain : float
        Step gain γ after the first ``full_steps`` updates.
    full_steps : int
        Number of updates taken with γ = 1.
    s_rel : float
        Input-change weight relative to ``static_gain²``.
    q_cutoff_hz : float
        Zero-phase Q-filter on the measured output and error, Hz.
    """

    name = "adaptive"

    def __init__(
        self,
        model: DiscreteModel,
        static_gain: float,
        gain: float = 0.5,
        full_steps: int = 2,
        s_rel: float = 1e-3,
        q_cutoff_hz: float = 1.0,
    ):
        self.gain = check_gain(gain)
        if gain > 1:
            raise LawError(f"adaptive law gain {gain} must be at most 1 (1 = the full norm-optimal step)")
        if not isinstance(full_steps, int) or full_steps < 0:
            raise LawError(f"full_steps {full_steps!r} must be a whole number ≥ 0")
        check_cutoff(q_cutoff_hz, model.dt)
        self.model = model
        self.dt = model.dt
        self.full_steps = full_steps
        self.q_cutoff_hz = q_cutoff_hz
        self.solver = RiccatiSolver(model, 1.0, s_rel * static_gain**2)
        self.reset()

    def reset(self) -> None:
        self._num = 0.0
        self._den = 0.0
        self._steps = 0
        self._y_d: np.ndarray | None = None
        self.ratio = 1.0

    def initial_input(self, y_d: np.ndarray) -> np.ndarray:
        """The nominal model's norm-optimal input for ``y_d`` from rest (the first trial's input)."""
        self.reset()
        self._y_d = np.asarray(y_d, dtype=float)
        return self.solver(self._y_d, np.zeros_like(self._y_d))

    def update(self, u: np.ndarray, e: np.ndarray) -> np.ndarray:
        if self._y_d is None:
            raise LawError("call initial_input(y_d) before the first update: the adaptive law needs the reference")
        u = np.asarray(u, dtype=float)
        e = np.asarray(e, dtype=float)
        if u.shape != e.shape or e.shape != self._y_d.shape:
            raise LawError("input, error and reference must have the same length")
        y = self._y_d - e
        predicted = self.model.simulate(u)
        self._num += float(qfilter(y, self.q_cutoff_hz, self.dt) @ predicted)
        self._den += float(predicted @ predicted)
        if self._den > 0 and self._num > 0:
            self.ratio = self._num / self._den
        step = 1.0 if self._steps < self.full_steps else self.gain
        self._steps += 1
        return self.linear_step(u, e, self.ratio, step)

    def linear_step(self, u: np.ndarray, e: np.ndarray, ratio: float = 1.0, step: float | None = None) -> np.ndarray:
        """The update for a given gain ratio and step gain, without touching the law's state (for analysis)."""
        step = self.gain if step is None else step
        return u + step * self.solver(qfilter(e, self.q_cutoff_hz, self.dt), u) / ratio
