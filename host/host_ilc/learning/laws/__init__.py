"""Learning laws: pure functions of arrays (no I/O).

Every law implements :class:`~host_ilc.learning.laws.base.LearningLaw`: given the
input played in trial k and the error measured in it, return the input of
trial k+1.  Laws with a Toeplitz lifted form also expose it, so that
:mod:`host_ilc.learning.analysis` can predict convergence before a single trial runs.

=================  =======================================================
``d2``             the paper's D² law (eq. 17), u₀ = 0
``p``, ``pd``      proportional / proportional-derivative, optional Q-filter
``inverse``        nominal-model inverse with a gain
``gradient``       steepest descent on the nominal model
``norm-optimal``   norm-optimal ILC (O(n) Riccati form)
``adaptive``       norm-optimal with the nominal gain corrected every trial
``model-update``   re-identify the plant after every trial, play the best
                   input on it, learn what the model misses (always ``v2``)
=================  =======================================================
"""

from __future__ import annotations

from host_ilc.errors import LawError
from host_ilc.learning.laws.adaptive import AdaptiveNormOptimalLaw
from host_ilc.learning.laws.base import LearningLaw
from host_ilc.learning.laws.d2 import D2Law, second_difference
from host_ilc.learning.laws.model_based import GradientLaw, InverseLaw, NormOptimalLaw, PDLaw, PLaw
from host_ilc.learning.laws.model_update import GAIN as MODEL_UPDATE_GAIN
from host_ilc.learning.laws.model_update import ModelUpdateLaw
from host_ilc.learning.names import DOMAINS, LAW_NAMES  # re-exported
from host_ilc.robot.model import DiscreteModel, StateSpace
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback

#: Operating point (cm) about which the V² and V domains are linearised.
DOMAIN_X_REF = 0.1
DEFAULT_GAINS = {
    "d2": 0.05,
    "p": 1000.0,
    "pd": 1000.0,
    "inverse": 1.0,
    "gradient": 1.0,
    "norm-optimal": 1.0,
    "adaptive": 0.5,
    "model-update": MODEL_UPDATE_GAIN,
}
LAWS = dict.fromkeys(LAW_NAMES)  # kept for the CLI's choices
#: The laws that choose ITN 0's input themselves (``initial_input``: the best table on their plant); the others
#: play what ``learn --first-trial`` names (optimum: the best table on --plant; zero: 0 V, the paper's start).
OWN_FIRST_INPUT = frozenset({"model-update", "adaptive"})

__all__ = [
    "LAWS",
    "LAW_NAMES",
    "OWN_FIRST_INPUT",
    "AdaptiveNormOptimalLaw",
    "D2Law",
    "GradientLaw",
    "InverseLaw",
    "LearningLaw",
    "ModelUpdateLaw",
    "NormOptimalLaw",
    "PDLaw",
    "PLaw",
    "domain_gain",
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
    domain: str = "u",
    playback: Playback | None = None,
) -> LearningLaw:
    """Build a law by its CLI name; model-based laws use ``params`` as the nominal model.

    ``gain=None`` takes the law's default (:data:`DEFAULT_GAINS`, stated for
    the u domain and rescaled for the others).  ``domain`` is what the law
    learns (see :func:`domain_gain`): ``u``, the paper's virtual acceleration
    (voltage from eq. 16); ``v2``, the squared voltage (kV², proportional to
    the Maxwell force); ``v``, the voltage itself (kV).  ``model-update`` always learns ``v2`` (whatever
    ``domain`` says) and plays its tables through ``playback``, the device's pipeline (default: 25 Hz knots,
    1 kHz output, 10 bits over 5 kV, the plant's Vmax).
    """
    if name not in LAW_NAMES:
        raise LawError(f"unknown law {name!r}; choose one of: {', '.join(LAW_NAMES)}.")
    if domain not in DOMAINS:
        raise LawError(f"unknown learning domain {domain!r}; choose u, v2 or v")
    if domain != "u" and params is None:
        raise LawError(f"the {domain} domain needs the nominal plant to linearise about")
    if name == "model-update":
        if params is None:
            raise LawError("the model-update law is model-based and needs the nominal plant")
        if playback is None:
            playback = Playback.default(params.v_max)
        if abs(1.0 / playback.knot_rate_hz - dt) > 1e-9 * dt:
            raise LawError(
                f"the model-update law's knots are {1 / playback.knot_rate_hz:g} s apart, the grid's {dt:g} s"
            )
        return ModelUpdateLaw(
            params, dt, playback, gain=DEFAULT_GAINS[name] if gain is None else gain, q_cutoff_hz=q_cutoff_hz or 1.0
        )
    scale = 1.0 if domain == "u" else domain_gain(params, domain)
    if gain is None:
        gain = DEFAULT_GAINS[name] / (scale if name in ("d2", "p", "pd") else 1.0)
    law = _make(name, gain, dt, params, q_cutoff_hz, s_rel, r_rel, derivative_time, scale)
    law.domain = domain
    return law


def domain_gain(params: DEAParams, domain: str, x_ref: float = DOMAIN_X_REF) -> float:
    """Virtual acceleration (cm/s²) per unit of the domain's input, linearised at ``x_ref`` cm.

    ``v2``: ``(α·x_ref + β)/m̃`` per kV²; ``v``: that times ``2·V_ref`` per kV,
    with ``V_ref`` the static voltage that holds ``x_ref`` against the spring and friction.
    """
    per_v2 = (params.alpha * x_ref + params.beta) / params.mass_model
    if per_v2 <= 0:
        raise LawError(
            f"{params.label}: the actuator cannot push at x = {x_ref} cm, so the {domain} domain has no linearisation"
        )
    if domain == "v2":
        return per_v2
    v_ref = ((params.k * x_ref + params.zeta) / (params.alpha * x_ref + params.beta)) ** 0.5
    return per_v2 * 2.0 * v_ref


def _make(name, gain, dt, params, q_cutoff_hz, s_rel, r_rel, derivative_time, scale):
    if name == "d2":
        return D2Law(gain=gain, dt=dt, q_cutoff_hz=q_cutoff_hz)
    if name == "p":
        return PLaw(gain, dt, q_cutoff_hz)
    if name == "pd":
        return PDLaw(gain, dt, derivative_time, q_cutoff_hz)
    if params is None:
        raise LawError(f"law {name!r} is model-based and needs the nominal plant")
    model = StateSpace.from_params(params).discretize(dt)
    if scale != 1.0:  # the linear model seen from the domain's input
        model = DiscreteModel(model.Ad, model.Bd * scale, model.C, model.dt)
    static_gain = params.mass_model / params.k * scale
    if name == "inverse":
        return InverseLaw(model, gain, q_cutoff_hz)
    if name == "gradient":
        return GradientLaw(model, gain, q_cutoff_hz)
    if name == "norm-optimal":
        return NormOptimalLaw(model, static_gain, s_rel, r_rel, gain, q_cutoff_hz)
    return AdaptiveNormOptimalLaw(model, static_gain, gain=gain, s_rel=s_rel, q_cutoff_hz=q_cutoff_hz or 1.0)
