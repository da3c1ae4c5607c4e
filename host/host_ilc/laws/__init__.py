"""Learning laws: pure functions of arrays (no I/O).

Every law implements :class:`~host_ilc.laws.base.LearningLaw`: given the
input played in trial k and the error measured in it, return the input of
trial k+1.  Laws with a Toeplitz lifted form also expose it, so that
:mod:`host_ilc.analysis` can predict convergence before a single trial runs.

=================  =======================================================
``d2``             the paper's D² law (eq. 17), u₀ = 0
``p``, ``pd``      proportional / proportional-derivative, optional Q-filter
``inverse``        nominal-model inverse with a gain
``gradient``       steepest descent on the nominal model
``norm-optimal``   norm-optimal ILC (O(n) Riccati form)
``adaptive``       norm-optimal with the nominal gain corrected every trial
=================  =======================================================
"""

from __future__ import annotations

from ..errors import LawError
from ..model import StateSpace
from ..params import DEAParams
from .adaptive import AdaptiveNormOptimalLaw
from .base import LearningLaw
from .d2 import D2Law, second_difference
from .model_based import GradientLaw, InverseLaw, NormOptimalLaw, PDLaw, PLaw

LAW_NAMES = ("d2", "p", "pd", "inverse", "gradient", "norm-optimal", "adaptive")
DEFAULT_GAINS = {
    "d2": 0.05,
    "p": 1000.0,
    "pd": 1000.0,
    "inverse": 1.0,
    "gradient": 1.0,
    "norm-optimal": 1.0,
    "adaptive": 0.5,
}
LAWS = dict.fromkeys(LAW_NAMES)  # kept for the CLI's choices

__all__ = [
    "LAWS",
    "LAW_NAMES",
    "AdaptiveNormOptimalLaw",
    "D2Law",
    "GradientLaw",
    "InverseLaw",
    "LearningLaw",
    "NormOptimalLaw",
    "PDLaw",
    "PLaw",
    "make_law",
    "second_difference",
]


def make_law(
    name: str,
    gain: float | None,
    dt: float,
    params: DEAParams | None = None,
    q_cutoff_hz: float | None = None,
    s_rel: float = 1e-3,
    r_rel: float = 0.0,
    derivative_time: float = 0.1,
) -> LearningLaw:
    """Build a law by its CLI name; model-based laws use ``params`` as the nominal model.

    ``gain=None`` takes the law's default (:data:`DEFAULT_GAINS`).
    """
    if name not in LAW_NAMES:
        raise LawError(f"unknown law {name!r}; choose one of: {', '.join(LAW_NAMES)}.")
    gain = DEFAULT_GAINS[name] if gain is None else gain
    if name == "d2":
        if q_cutoff_hz is not None:
            raise LawError("the paper's d2 law has no Q-filter here; use p, pd or a model-based law with --q-cutoff")
        return D2Law(gain=gain, dt=dt)
    if name == "p":
        return PLaw(gain, dt, q_cutoff_hz)
    if name == "pd":
        return PDLaw(gain, dt, derivative_time, q_cutoff_hz)
    if params is None:
        raise LawError(f"law {name!r} is model-based and needs the nominal plant")
    model = StateSpace.from_params(params).discretize(dt)
    static_gain = params.mass_model / params.k
    if name == "inverse":
        return InverseLaw(model, gain, q_cutoff_hz)
    if name == "gradient":
        return GradientLaw(model, gain, q_cutoff_hz)
    if name == "norm-optimal":
        return NormOptimalLaw(model, static_gain, s_rel, r_rel, gain, q_cutoff_hz)
    return AdaptiveNormOptimalLaw(model, static_gain, gain=gain, s_rel=s_rel, q_cutoff_hz=q_cutoff_hz or 1.0)
