"""The DEA knowledge-based model as a linear state-space system (paper eq. 6–12).

State ``X = [x1, x2, x3, x, ẋ]`` (cm, cm, cm, cm, cm/s): the deformations of the
three Maxwell (creep) springs, the displacement and the velocity.  The input
is the paper's *virtual input* ``u = (F_active + f̃)/m̃`` (eq. 7), an
acceleration in cm/s²; the output is the displacement ``y = x`` in cm::

    A = [[-k1/c1, 0,      0,      0,     1],
         [0,      -k2/c2, 0,      0,     1],
         [0,      0,      -k3/c3, 0,     1],
         [0,      0,      0,      0,     1],
         [-k1/m,  -k2/m,  -k3/m,  -k/m,  0]]
    B = [0, 0, 0, 0, 1]ᵀ
    C = [0, 0, 0, 1, 0]

with ``m`` in N·s²/cm (:mod:`host_ilc.robot.units`).  All functions here are pure:
arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.signal

from host_ilc.robot.params import DEAParams


@dataclass(frozen=True)
class StateSpace:
    """Continuous-time state-space model ``Ẋ = A X + B u``, ``y = C X``.

    Units: X in (cm, cm, cm, cm, cm/s), u in cm/s², y in cm, time in s.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    @classmethod
    def from_params(cls, p: DEAParams) -> StateSpace:
        """Eq. 10–12 built from validated parameters."""
        m = p.mass_model
        A = np.array(
            [
                [-p.k1 / p.c1, 0.0, 0.0, 0.0, 1.0],
                [0.0, -p.k2 / p.c2, 0.0, 0.0, 1.0],
                [0.0, 0.0, -p.k3 / p.c3, 0.0, 1.0],
                [0.0, 0.0, 0.0, 0.0, 1.0],
                [-p.k1 / m, -p.k2 / m, -p.k3 / m, -p.k / m, 0.0],
            ]
        )
        B = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
        C = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
        return cls(A, B, C)

    def static_gain(self) -> float:
        """DC gain ``-C A⁻¹ B`` from u (cm/s²) to y (cm), in s² (equals m/k)."""
        return float(-self.C @ np.linalg.solve(self.A, self.B))

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """``C (jωI − A)⁻¹ B`` at angular frequencies ``omega`` (rad/s)."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        eye = np.eye(self.A.shape[0])
        return np.array([self.C @ np.linalg.solve(1j * w * eye - self.A, self.B) for w in omega])

    def discretize(self, dt: float) -> DiscreteModel:
        """Exact zero-order-hold discretisation with sample time ``dt`` (s)."""
        return DiscreteModel.zoh(self, dt)


@dataclass(frozen=True)
class DiscreteModel:
    """ZOH-sampled model ``X[j+1] = Ad X[j] + Bd u[j]``, ``y[j] = C X[j]``.

    ``u[j]`` is held constant on ``[j·dt, (j+1)·dt)``; the first sample it
    affects is ``y[j+1]`` (relative degree one in samples, although ``CB = 0``
    in continuous time).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    dt: float

    @classmethod
    def zoh(cls, ss: StateSpace, dt: float) -> DiscreteModel:
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"sample time dt = {dt!r} s must be a positive number")
        n = ss.A.shape[0]
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = ss.A
        aug[:n, n] = ss.B
        phi = scipy.linalg.expm(aug * dt)
        return cls(phi[:n, :n], phi[:n, n].copy(), ss.C.copy(), float(dt))

    @cached_property
    def _modal(self) -> tuple[np.ndarray, np.ndarray]:
        lam, vec = np.linalg.eig(self.Ad)
        b = np.linalg.solve(vec, self.Bd.astype(complex))
        c = self.C @ vec
        return lam, c * b

    def markov(self, n: int) -> np.ndarray:
        """Markov parameters ``h[0..n-1]``: ``h[0] = 0``, ``h[i] = C Ad^(i-1) Bd`` (cm per cm/s²).

        Computed by the exact recurrence (n matrix–vector products), so the
        result has no eigen-decomposition error.
        """
        h = np.zeros(n)
        x = self.Bd.copy()
        for i in range(1, n):
            h[i] = self.C @ x
            x = self.Ad @ x
        return h

    def simulate(self, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Output ``y[0..n-1]`` for input ``u[0..n-1]`` from state ``x0`` (rest by default).

        O(n): the model is split into its (complex) modes and each is run with
        :func:`scipy.signal.lfilter`.  Agrees with the plain recursion to
        rounding (tested).
        """
        u = np.asarray(u, dtype=float)
        lam, gain = self._modal
        y = np.zeros(u.shape[0], dtype=complex)
        if x0 is not None:
            lam_full, vec = np.linalg.eig(self.Ad)
            z0 = np.linalg.solve(vec, np.asarray(x0, dtype=complex))
            cvec = self.C @ vec
            steps = np.arange(u.shape[0])
            y += (cvec * z0 * lam_full[None, :] ** steps[:, None]).sum(axis=1)
        for lam_i, g_i in zip(lam, gain, strict=True):
            # z[j+1] = lam z[j] + u[j]; y += g z  ->  transfer g z^-1 / (1 - lam z^-1)
            y += scipy.signal.lfilter([0.0, g_i], [1.0, -lam_i], u.astype(complex))
        return y.real

    def simulate_loop(self, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Reference implementation of :meth:`simulate` by plain recursion (slow)."""
        x = np.zeros(self.Ad.shape[0]) if x0 is None else np.asarray(x0, dtype=float).copy()
        y = np.empty(len(u))
        for j, uj in enumerate(u):
            y[j] = self.C @ x
            x = self.Ad @ x + self.Bd * uj
        return y


def linear_model(params: DEAParams) -> StateSpace:
    """Shorthand for :meth:`StateSpace.from_params`."""
    return StateSpace.from_params(params)
