"""Convergence analysis of a learning law on a sampled plant.

For a first-order law ``u_{k+1} = u_k + L e_k`` and the lifted plant ``G``
(:mod:`host_ilc.learning.lifted`), the error the inputs can influence evolves as
``e_{k+1} = T e_k`` with the iteration matrix ``T = I − G L`` (and the input
error as ``I − L G``, which has the same eigenvalues).  Three numbers tell a
practitioner what to expect:

* the **spectral radius** ρ(T): the error converges eventually iff ρ < 1.
  For lower-triangular Toeplitz ``T`` it is ``|1 − l0·h1|``, read off the
  diagonal.
* the **induced 2-norm** ‖T‖₂: if it is below 1 the error's 2-norm shrinks
  every trial (monotonic convergence); if not, it may grow, possibly by many
  orders of magnitude, before it decays.
* the **frequency-domain test**: ``max_ω |1 − G(e^{jω}) L(e^{jω})| < 1``
  is sufficient for monotonic convergence on every trial length; the value
  at a trajectory's frequencies tells how fast those are learned.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from host_ilc.errors import AnalysisError
from host_ilc.learning.laws.base import LearningLaw
from host_ilc.learning.lifted import ToeplitzOperator, lifted_column, ltt_product
from host_ilc.robot.model import DiscreteModel

#: Largest trial (samples) whose 2-norm is computed by a dense SVD.
DENSE_LIMIT = 1500


@dataclass(frozen=True)
class ConvergenceReport:
    """Result of :func:`analyze`; every figure is computed, none assumed.

    Attributes
    ----------
    samples : int
        Input samples per trial, n.
    spectral_radius : float
        ρ(T).
    norm_2 : float
        ‖T‖₂ for this trial length.
    freq_max : float
        max over ω of |T(e^{jω})|.
    freq_max_hz : float
        Frequency (Hz) where that maximum occurs.
    fundamental_hz : float
        1 / trial duration.
    factor_at_fundamental : float
        |T(e^{jω})| at the fundamental: how much the slowest part of the
        error changes per trial.
    verdict : str
        ``"monotonic"``, ``"eventual"`` or ``"diverges"``.
    explanation : str
        The verdict in plain words.
    """

    law: str
    gain: float
    dt: float
    samples: int
    diagonal: float
    spectral_radius: float
    norm_2: float
    freq_max: float
    freq_max_hz: float
    fundamental_hz: float
    factor_at_fundamental: float
    trials_to_halve_fundamental: float
    verdict: str
    explanation: str

    def to_dict(self) -> dict:
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return out


def iteration_column(law: LearningLaw, model: DiscreteModel, n: int) -> np.ndarray:
    """First column of ``T = I − G L`` (lower-triangular Toeplitz, n × n)."""
    g = lifted_column(model, n)
    col = -ltt_product(g, law.learning_column(n))
    col[0] += 1.0
    return col


def iteration_matrix(law: LearningLaw, model: DiscreteModel, n: int) -> np.ndarray:
    """Dense iteration matrix ``T`` for small ``n``."""
    return ToeplitzOperator(iteration_column(law, model, n)).dense()


def induced_norm(column: np.ndarray, start_omega_dt: float | None = None, max_iter: int = 400) -> float:
    """‖T‖₂ of the lower-triangular Toeplitz matrix with first column ``column``.

    Up to :data:`DENSE_LIMIT` samples: a dense SVD (exact to rounding).
    Beyond it: power iteration on ``TᵀT`` with FFT products, started from a
    sinusoid at ``start_omega_dt`` (rad/sample; the frequency where the
    symbol peaks) plus a little noise.  The Rayleigh quotient never exceeds
    the true norm and converges quadratically in the vector's error; the
    iteration stops when it changes by less than 1e-12 relative.
    """
    n = column.shape[0]
    op = ToeplitzOperator(column)
    if n <= DENSE_LIMIT:
        return float(np.linalg.norm(op.dense(), 2))
    rng = np.random.default_rng(0)
    v = rng.standard_normal(n) * 1e-3
    if start_omega_dt is not None:
        v += np.cos(start_omega_dt * np.arange(n))
    v /= np.linalg.norm(v)
    estimate = 0.0
    for _ in range(max_iter):
        w = op.rmatvec(op.matvec(v))
        new = math.sqrt(float(v @ w))
        norm_w = float(np.linalg.norm(w))
        if norm_w == 0:
            return 0.0
        v = w / norm_w
        if abs(new - estimate) <= 1e-12 * max(new, 1e-300):
            return new
        estimate = new
    return estimate


def law_symbol(law: LearningLaw, omega_dt: np.ndarray, taps: int = 64) -> np.ndarray:
    """Frequency response of the learning operator, from its (finite) column."""
    col = law.learning_column(taps)
    if np.any(col[taps // 2 :] != 0):
        raise AnalysisError(f"law {law.name!r} has a long learning filter; its symbol needs more taps")
    m = np.arange(taps)
    return np.exp(-1j * np.outer(omega_dt, m)) @ col


def iteration_symbol(law: LearningLaw, model: DiscreteModel, omega_dt: np.ndarray) -> np.ndarray:
    """``T(e^{jω}) = 1 − z·G(z)·L(z)`` at ``z = e^{jω·dt}`` (``omega_dt`` = ω·dt in rad)."""
    eye = np.eye(model.Ad.shape[0])
    z = np.exp(1j * omega_dt)
    g = np.array([model.C @ np.linalg.solve(zi * eye - model.Ad, model.Bd) for zi in z])
    return 1.0 - z * g * law_symbol(law, omega_dt)


def analyze(law: LearningLaw, model: DiscreteModel, samples: int) -> ConvergenceReport:
    """Spectral radius, 2-norm and frequency test of ``law`` on ``model`` for an n-sample trial.

    Parameters
    ----------
    law : LearningLaw
        The law; its ``dt`` must equal the model's.
    model : DiscreteModel
        The sampled linear plant (virtual input → displacement).
    samples : int
        Input samples per trial, n (``duration / dt``).
    """
    if abs(law.dt - model.dt) > 1e-12 * model.dt:
        raise AnalysisError(f"law dt = {law.dt} s differs from model dt = {model.dt} s")
    if samples < 2:
        raise AnalysisError("a trial needs at least two samples")
    dt = model.dt
    col = iteration_column(law, model, samples)
    diagonal = float(col[0])
    rho = abs(diagonal)
    duration = samples * dt
    f0 = 1.0 / duration
    nyquist = 0.5 / dt
    freqs = np.unique(np.concatenate((np.geomspace(f0 / 10, nyquist, 2000), np.linspace(0, nyquist, 2001)[1:])))
    mags = np.abs(iteration_symbol(law, model, 2 * np.pi * freqs * dt))
    i_max = int(np.argmax(mags))
    norm = induced_norm(col, start_omega_dt=2 * np.pi * freqs[i_max] * dt)
    at_f0 = float(np.abs(iteration_symbol(law, model, np.array([2 * np.pi * f0 * dt]))[0]))
    halve = math.log(0.5) / math.log(at_f0) if 0 < at_f0 < 1 else math.inf
    verdict, text = _verdict(rho, norm, float(mags[i_max]), float(freqs[i_max]), f0, at_f0, halve)
    return ConvergenceReport(
        law=law.name,
        gain=law.gain,
        dt=dt,
        samples=samples,
        diagonal=diagonal,
        spectral_radius=rho,
        norm_2=norm,
        freq_max=float(mags[i_max]),
        freq_max_hz=float(freqs[i_max]),
        fundamental_hz=f0,
        factor_at_fundamental=at_f0,
        trials_to_halve_fundamental=halve,
        verdict=verdict,
        explanation=text,
    )


def _verdict(rho: float, norm: float, fmax: float, fmax_hz: float, f0: float, at_f0: float, halve: float):
    slow = f"At the trajectory's fundamental ({f0:.4g} Hz) the error is multiplied by {at_f0:.9g} per trial" + (
        f", so halving it takes about {halve:.3g} trials."
        if math.isfinite(halve)
        else ", so it is never reduced there."
    )
    if rho >= 1:
        return "diverges", (
            f"The error will grow: the spectral radius is {rho:.4g} ≥ 1, so some error component is amplified "
            f"every trial. Lower the gain. {slow}"
        )
    if norm < 1:
        return "monotonic", (
            f"The error will decrease monotonically: ‖T‖₂ = {norm:.6g} < 1, so its 2-norm shrinks by at least "
            f"that factor every trial. {slow}"
        )
    return "eventual", (
        f"The error will decrease only eventually: all eigenvalues have modulus {rho:.4g} < 1, but ‖T‖₂ = "
        f"{norm:.6g} ≥ 1, so the error can grow, possibly by orders of magnitude, before it decays; the "
        f"frequency test fails with |T| = {fmax:.6g} at {fmax_hz:.4g} Hz. {slow}"
    )


# ---------------------------------------------------------------------------- robustness
#: Parameter groups whose joint scaling the robustness analysis varies.
MISMATCH_GROUPS = {
    "stiffness": ("k",),
    "creep springs": ("k1", "k2", "k3"),
    "damping": ("c1", "c2", "c3"),
    "mass": ("m",),
}
#: Largest trial (samples) of the dense robustness analysis; longer trials are analysed on a coarser grid.
ROBUST_SAMPLES = 500


def lifted_learning_operator(law, n: int) -> np.ndarray:
    """The n × n matrix ``L`` with ``Δu[0..n−1] = L e[1..n]`` of a law that is linear in the error.

    Built by probing: column i is the update for a unit error at sample i+1
    from ``u = 0``.  Q-filters are linear, so they are included exactly.
    """
    cols = np.empty((n, n))
    zero = np.zeros(n + 1)
    update = getattr(law, "linear_step", law.update)  # stateful laws expose their stateless step
    for i in range(n):
        e = np.zeros(n + 1)
        e[i + 1] = 1.0
        cols[:, i] = (update(zero, e) - zero)[:n]
    return cols


def robustness(make_law, params, duration: float, dt: float, max_mismatch: float = 0.9) -> dict:
    """Monotonic convergence margin and tolerated mismatch of a law, computed on the lifted model.

    A law with a Q-filter leaves the error above its cutoff unlearned on
    purpose, so ``‖I − G L‖₂ ≥ 1`` for it by construction.  For such a law
    the criterion is taken in the filter's pass band: ``‖Bᵀ (I − G L) B‖₂``
    with ``B`` the orthonormal sine basis (zero at the trial start, like the
    error) of frequencies below the cutoff; ``band_hz`` says which was used.

    Parameters
    ----------
    make_law : callable
        ``make_law(dt) -> law`` for the nominal plant (called with the analysis grid's dt).
    params : DEAParams
        Nominal plant.
    duration, dt : float
        Trial length and the requested sample time, s; the analysis uses
        ``dt`` or a coarser grid of at most :data:`ROBUST_SAMPLES` samples.
    max_mismatch : float
        Largest relative change searched.

    Returns
    -------
    dict
        ``dt`` used, ``samples``, ``norm_2`` (‖I − G L‖₂ on the nominal model),
        ``monotonic_margin`` (1 − norm_2; positive means monotonic), and
        ``tolerated_mismatch``: for each group of :data:`MISMATCH_GROUPS`, the
        largest decrease and increase (fractions) of all its parameters
        together for which the error still decreases monotonically
        (‖I − G_true L‖₂ < 1), found by bisection to 1 %.
    """
    n = int(round(duration / dt))
    if n > ROBUST_SAMPLES:
        n = ROBUST_SAMPLES
        dt = duration / n
    law = make_law(dt)
    L = lifted_learning_operator(law, n)
    adaptive = getattr(law, "name", "") == "adaptive"
    band_hz = getattr(law, "q_cutoff_hz", None)
    basis = None
    if band_hz is not None:
        k = np.arange(1, n + 1)
        keep = k / (2 * (n + 1) * dt) < band_hz
        j = np.arange(1, n + 1)[:, None]
        basis = np.sqrt(2.0 / (n + 1)) * np.sin(np.pi * j * k[keep][None, :] / (n + 1))

    def norm_for(p) -> float:
        G = _dense_lifted(p, dt, n)
        if adaptive:  # the law divides its step by the measured gain ratio of its feedforward trial
            G_nom = _dense_lifted(params, dt, n)
            u_ff = law.initial_input(np.concatenate(([0.0], np.ones(n))))[:n]
            r = float((G @ u_ff) @ (G_nom @ u_ff) / ((G_nom @ u_ff) @ (G_nom @ u_ff)))
            G = G / r
        T = np.eye(n) - G @ L
        if basis is not None:
            T = basis.T @ T @ basis
        return float(np.linalg.norm(T, 2))

    nominal = norm_for(params)
    tolerated = {}
    for group, keys in MISMATCH_GROUPS.items():
        limits = []
        for sign in (-1.0, 1.0):
            if nominal >= 1:
                limits.append(0.0)
                continue
            lo, hi = 0.0, max_mismatch
            scaled = _scaled(params, keys, 1 + sign * hi)
            if scaled is not None and norm_for(scaled) < 1:
                limits.append(hi)
                continue
            while hi - lo > 0.01:
                mid = 0.5 * (lo + hi)
                scaled = _scaled(params, keys, 1 + sign * mid)
                if scaled is not None and norm_for(scaled) < 1:
                    lo = mid
                else:
                    hi = mid
            limits.append(lo)
        tolerated[group] = {"decrease": limits[0], "increase": limits[1]}
    return {
        "dt": dt,
        "samples": n,
        "band_hz": band_hz,
        "norm_2": nominal,
        "monotonic_margin": 1 - nominal,
        "tolerated_mismatch": tolerated,
    }


def _dense_lifted(params, dt: float, n: int) -> np.ndarray:
    from host_ilc.learning.lifted import lifted_matrix
    from host_ilc.robot.model import StateSpace

    return lifted_matrix(StateSpace.from_params(params).discretize(dt), n)


def _scaled(params, keys, factor: float):
    from host_ilc.errors import ParameterError

    try:
        return params.replace(**{k: getattr(params, k) * factor for k in keys})
    except ParameterError:
        return None  # e.g. the creep ordering breaks: not a valid robot
