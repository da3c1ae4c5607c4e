"""Norm-optimal ILC (Amann, Owens & Rogers): the update that minimises a quadratic cost.

For a sampled linear plant with lifted matrix ``G`` (:mod:`host_ilc.learning.lifted`),
the next trial's input change ``Δu`` minimises::

    J(Δu) = q‖e_k − G Δu‖² + s‖Δu‖² + r‖u_k + Δu‖²

(error weight ``q``, input-change weight ``s``, input weight ``r``), whose
solution is ``Δu = (q GᵀG + (s + r) I)⁻¹ (q Gᵀ e_k − r u_k)``.

Two solvers give the same answer (tested to 1e-9):

:func:`solve_lifted`
    The normal equations, dense: O(n²) memory and O(n³) time.  For analysis
    and as the reference.
:func:`solve_riccati`
    The two-point boundary-value form in O(n) time and memory.  The
    stationary Riccati solution ``P`` (discrete algebraic Riccati equation)
    splits the optimality conditions into a stable backward filter for the
    costate and a stable forward filter for the state, both applied with
    :func:`scipy.signal.lfilter` in the modal coordinates of the closed
    loop.  The finite horizon enters only through the terminal condition
    ``λ_{N+1} = 0``; it is met exactly by adding the homogeneous solution
    ``ξ_j = (A_clᵀ)^{N+1−j} w`` with the 5-vector ``w`` from a 5 × 5 system
    that uses the closed loop's finite-horizon controllability Gramian.  No
    time-varying Riccati recursion is needed, and no Python loop runs over
    the samples.

Units: ``e`` in cm, ``u`` in the law's domain; the weights make ``J``
dimensionless, so ``s`` and ``r`` carry (cm per input unit)².
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal

from host_ilc.errors import LawError
from host_ilc.learning.lifted import lifted_matrix
from host_ilc.robot.model import DiscreteModel


def _check(q: float, s: float, r: float) -> None:
    for name, value in (("q", q), ("s", s), ("r", r)):
        if not np.isfinite(value) or value < 0:
            raise LawError(f"norm-optimal weight {name} = {value!r} must be a finite number ≥ 0")
    if q <= 0:
        raise LawError("norm-optimal error weight q must be positive (it is what the law minimises)")
    if s + r <= 0:
        raise LawError(
            "norm-optimal weights s (input change) and r (input) cannot both be 0: the update would invert the "
            "plant exactly and amplify noise without bound; give s > 0"
        )


def solve_lifted(model: DiscreteModel, e: np.ndarray, u: np.ndarray, q: float, s: float, r: float = 0.0) -> np.ndarray:
    """Reference solver: dense normal equations.

    Parameters
    ----------
    model : DiscreteModel
        Sampled plant (input → displacement).
    e : ndarray, shape (N+1,)
        Error of the last trial on the grid ``0..N`` (cm); ``e[0]`` cannot be influenced.
    u : ndarray, shape (N+1,)
        Input of the last trial.
    q, s, r : float
        Weights on error, input change and input.

    Returns
    -------
    ndarray, shape (N+1,)
        ``Δu``; its last sample (which affects no output) repeats the one before.
    """
    _check(q, s, r)
    e = np.asarray(e, dtype=float)
    u = np.asarray(u, dtype=float)
    n = e.size - 1
    G = lifted_matrix(model, n)
    lhs = q * G.T @ G + (s + r) * np.eye(n)
    rhs = q * G.T @ e[1:] - r * u[:n]
    du = scipy.linalg.solve(lhs, rhs, assume_a="pos")
    return np.concatenate((du, du[-1:]))


class RiccatiSolver:
    """O(n) norm-optimal update for one model and set of weights (precomputes P, K, modes).

    Call it as ``solver(e, u)``; see :func:`solve_riccati`.
    """

    def __init__(self, model: DiscreteModel, q: float, s: float, r: float = 0.0):
        _check(q, s, r)
        A, B, C = model.Ad, model.Bd[:, None], model.C[None, :]
        rho = s + r
        self.q, self.rho, self.r = q, rho, r
        P = scipy.linalg.solve_discrete_are(A, B, q * C.T @ C, np.array([[rho]]))
        P = 0.5 * (P + P.T)
        rbar = float(rho + (B.T @ P @ B).item())
        K = (B.T @ P @ A) / rbar
        Acl = A - B @ K
        self.P, self.K, self.rbar, self.Acl = P, K.ravel(), rbar, Acl
        self.B = B.ravel()
        lam, V = np.linalg.eig(Acl)
        Vinv = np.linalg.inv(V)
        self.lam = lam
        self.V = V
        self.vb = Vinv @ self.B  # modal input direction
        # scalar kernels: (Acl^m B)ᵀ c = Σ_i vb_i λ_i^m (Vᵀ c)_i
        self.c_e = V.T @ (-q * C.ravel())  # f_j = c_e·ε_j + c_g·g_j
        self.c_g = V.T @ (-(A.T @ P @ B).ravel() / rbar)
        self.kv = self.K @ V  # K x = Σ_i kv_i x̃_i
        W_inf = scipy.linalg.solve_discrete_lyapunov(Acl, B @ B.T)
        self.W_inf = 0.5 * (W_inf + W_inf.T)
        self._gramians: dict[int, np.ndarray] = {}

    def _gramian(self, n: int) -> np.ndarray:
        if n not in self._gramians:
            Ap = np.linalg.matrix_power(self.Acl, n + 1)
            self._gramians[n] = self.W_inf - Ap @ self.W_inf @ Ap.T
        return self._gramians[n]

    def _modes(self):
        """Modes to filter: each real eigenvalue once, each complex pair once with weight 2 (signals are real)."""
        if not hasattr(self, "_mode_list"):
            keep = []
            for i, lam in enumerate(self.lam):
                if abs(lam.imag) < 1e-14 * max(1.0, abs(lam)):
                    keep.append((i, 1.0))
                elif lam.imag > 0:
                    keep.append((i, 2.0))
            self._mode_list = keep
        return self._mode_list

    def __call__(self, e: np.ndarray, u: np.ndarray) -> np.ndarray:
        e = np.asarray(e, dtype=float)
        u = np.asarray(u, dtype=float)
        if e.shape != u.shape or e.ndim != 1 or e.size < 2:
            raise LawError("norm-optimal update needs error and input of the same length ≥ 2")
        n = e.size - 1
        eps = e[1:]  # ε_j for j = 1..N
        g = self.r * u[:n]  # g_j for j = 0..N-1
        g_next = np.concatenate((g[1:], [0.0]))  # g_j for j = 1..N (g_N := 0)
        modes = self._modes()
        lfilter = scipy.signal.lfilter
        # 1. particular costate, backward: Bᵀξ^p_j = Σ_i vb_i Σ_{l≥j} λ_i^{l-j} (Vᵀf_l)_i, j = 1..N
        bp = np.zeros(n)
        for i, mult in modes:
            drive = (self.c_e[i] * eps + self.c_g[i] * g_next)[::-1].astype(complex)
            bp += mult * (self.vb[i] * lfilter([1.0], [1.0, -self.lam[i]], drive)[::-1]).real
        # 2. particular state at N+1, forward, with z^p_j = -(Bᵀξ^p_{j+1} + g_j)/R̄ and z^p_N = 0
        z_p = np.concatenate((-(bp + g) / self.rbar, [0.0]))
        xt_end = np.zeros(self.lam.size, dtype=complex)
        for i, _mult in modes:
            last = lfilter([1.0], [1.0, -self.lam[i]], (self.vb[i] * z_p).astype(complex))[-1]
            xt_end[i] = last
            j = np.flatnonzero(np.isclose(self.lam, np.conj(self.lam[i])) & (np.arange(self.lam.size) != i))
            if j.size:
                xt_end[j[0]] = np.conj(last)
        x_end = (self.V @ xt_end).real
        # 3. terminal condition λ_{N+1} = P x_{N+1} + ξ_{N+1} = 0 fixes ξ_{N+1} = w
        W = self._gramian(n)
        w = np.linalg.solve(np.eye(W.shape[0]) - self.P @ W / self.rbar, -self.P @ x_end)
        # 4. full Bᵀξ_j = Bᵀξ^p_j + (Acl^{N+1-j} B)ᵀ w for j = 1..N
        vw = self.V.T @ w
        impulse = np.zeros(n + 1, dtype=complex)
        impulse[0] = 1.0
        corr = np.zeros(n)
        for i, mult in modes:
            powers = lfilter([1.0], [1.0, -self.lam[i]], impulse)  # λ^k, k = 0..N
            corr += mult * (self.vb[i] * vw[i] * powers[n:0:-1]).real  # k = N+1-j for j = 1..N
        z = -(bp + corr + g) / self.rbar  # j = 0..N-1
        # 5. Δu_j = -K x_j + z_j with x_{j+1} = Acl x_j + B z_j, x_0 = 0
        kx = np.zeros(n)
        zc = z.astype(complex)
        for i, mult in modes:
            state = lfilter([0.0, 1.0], [1.0, -self.lam[i]], self.vb[i] * zc)  # x̃_i[j]
            kx += mult * (self.kv[i] * state).real
        du = z - kx
        return np.concatenate((du, du[-1:]))


def solve_riccati(model: DiscreteModel, e: np.ndarray, u: np.ndarray, q: float, s: float, r: float = 0.0) -> np.ndarray:
    """O(n) norm-optimal update; same arguments and result as :func:`solve_lifted`."""
    return RiccatiSolver(model, q, s, r)(e, u)
