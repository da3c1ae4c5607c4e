"""The model-updating law: re-identify the plant after every trial and play the best input on it.

Certainty equivalence for a model whose structure is right and whose parameters are off, plus a learned
correction for what the structure misses.  It learns the squared voltage (``v2`` domain, kV² per knot), so
``learn`` and ``simulate`` play its input as they play any ``v2`` law's.

Trial 1 (``initial_input``)
    The best table on the nominal plant (:func:`~host_ilc.learning.best_input.best_input`), with its knots
    capped at :data:`PULL_IN_MARGIN` of the nominal plant's pull-in voltage where that is below Vmax (a
    stronger robot than the nominal one would otherwise be driven past its pull-in on the first trial).
After each trial (``update``)
    1. **Re-identify.**  The played table (the input quantised as the device plays it) and the measured
       displacement at the knots become a :class:`~host_ilc.learning.identify.Record`; the parameters of
       :data:`FREE` are fitted to the latest trials (up to :data:`FIT_SECONDS` of record), warm-started
       from the previous estimate, as a maximum a posteriori estimate with the nominal plant as prior
       (±:data:`PRIOR_REL`): a parameter the trials barely excite stays near its nominal value.  The model
       then moves to the fit by the weight ``1 − 1/E``, where ``E`` (:func:`evidence`) says how far the
       trials' residuals against the current model stand out of their noise (1: noise alone; then the
       model stays): a right model is not pulled around by noise, a wrong one moves at once.  A fit that
       fails keeps the previous estimate.
    2. **Residual.**  What the identified model does not explain, ``d = y − ŷ`` (the measured displacement
       minus the model's for the same table), zero-phase low-pass filtered (``q_cutoff_hz``) and averaged
       over trials with weight ``gain``: ``r̄ ← (1 − gain)·r̄ + gain·Q(d)``; then shrunk towards zero by
       :data:`RESIDUAL_SIGMAS` times the noise that average still carries (the trial's noise σ, estimated by
       :func:`~host_ilc.learning.metrics.noise_sigma`, times the filter's and the average's noise gains), so
       that noise alone leaves no correction.  The noise enters only through the fitted parameters
       (thousands of samples) and what of the residual stands out of it.
    3. **Solve.**  The best table on the identified plant for the target ``y_d − r``, warm-started from the
       previous solution.
    4. **Step back.**  A trial whose measured MAER is worse than the best so far by more than the noise
       (twice the noise's σ, estimated from the trial, relative to ``max |y_d|``) halves the step: the next
       input is ``u_best + s·(u_new − u_best)`` with ``s`` halved after each such trial and restored after a
       good one.  So the law does not run away when the model is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.learning.best_input import best_input
from host_ilc.learning.filters import qfilter
from host_ilc.learning.identify import Record, fit
from host_ilc.learning.metrics import maer, noise_sigma
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback

#: What the refit may move: every parameter but the mass and the stiffness k (with m, which a slow motion
#: hardly feels, k sets the force scale that displacement and voltage cannot tell) and the slow creep spring
#: k3 (a plain damper over a trial).
FREE = ("zeta", "alpha", "beta", "k1", "c1", "k2", "c2", "c3")
#: The nominal plant is taken as known to about this fraction (the refit's prior, identify's ``prior_rel``).
PRIOR_REL = 0.2
#: The refit uses the most recent trials up to this many seconds of record (at least one trial): every trial
#: of a short reference, the last three of a 40 s one, so that an update takes seconds.
FIT_SECONDS = 120.0
#: Trial 1's knots stay below this fraction of the nominal pull-in voltage.
PULL_IN_MARGIN = 0.9
#: A trial worse than the best by more than this many noise σ (relative to max |y_d|) halves the step.
STEP_BACK_SIGMAS = 2.0
#: The residual is shrunk by this many standard deviations of its noise (what noise alone would leave in it).
RESIDUAL_SIGMAS = 3.0
#: Integration step of the refit's simulations, s.
FIT_DT = 0.005


@dataclass
class ModelUpdateState:
    """What the law has learned so far (rebuilt by replaying its updates, as ``learn --resume`` does)."""

    params: DEAParams
    records: list[Record] = field(default_factory=list)
    residual: np.ndarray | None = None  # the correction applied to the target (shrunk by the noise)
    residual_raw: np.ndarray | None = None  # its running average before shrinking
    codes: np.ndarray | None = None  # the last solution, real-valued codes (warm start)
    best_maer: float = math.inf
    best_u: np.ndarray | None = None
    step: float = 1.0
    fit_error: str | None = None
    evidence: float = 0.0  # how far the trials' residuals stood out of their noise at the last update (1: noise)
    weight: float = 0.0  # how far the last refit moved the model (0: kept, 1: the refit's estimate)
    history: list[dict] = field(default_factory=list)


def evidence(residuals: list[np.ndarray], sigma: float, smooth, noise_gain: float) -> float:
    """How far the residuals of the trials against the model (cm at the knots, one array per trial) stand out
    of noise of deviation ``sigma``: 1 for noise alone, more for a model error.

    What repeats is what counts: the residuals' mean over the trials, low-pass filtered (``smooth``, whose
    white-noise gain is ``noise_gain``), has mean square ``σ_q² = (σ·gain)²/k`` from noise alone; the
    evidence is its mean square over ``σ_q²`` (a chi-square statistic per degree of freedom).  A model error
    the noise hides in one trial stands out after a few; noise does not.  Noise-free trials (σ = 0): 0 for
    a residual of exactly zero, else infinite.
    """
    mean = np.mean(np.asarray(residuals, dtype=float), axis=0)
    if sigma <= 0 or mean.size < 5:
        return math.inf if np.any(mean) else 0.0
    sigma_q2 = (sigma * noise_gain) ** 2 / len(residuals)
    return float(np.mean(smooth(mean) ** 2)) / sigma_q2


def shrink(old: DEAParams, new: DEAParams, names, weight: float) -> DEAParams:
    """``old`` moved towards ``new`` by ``weight`` (0: old, 1: new) in the logarithms of ``names``."""
    return old.replace(**{k: math.exp((1 - weight) * math.log(getattr(old, k)) + weight * math.log(getattr(new, k)))
                          for k in names})  # fmt: skip


class ModelUpdateLaw:
    """Re-identify after every trial, then solve for the next input (see the module docstring).

    Parameters
    ----------
    params : DEAParams
        The nominal plant: the first trial's model and the refit's start.
    dt : float
        Knot spacing, s.
    playback : Playback
        The device's pipeline the tables are played through.
    gain : float
        Weight of the newest residual in its running average, 0 < gain ≤ 1.
    q_cutoff_hz : float
        Cutoff of the residual's zero-phase low-pass, Hz.
    free : tuple of str
        Parameters the refit may move (identify's names).
    """

    name = "model-update"
    domain = "v2"

    def __init__(
        self,
        params: DEAParams,
        dt: float,
        playback: Playback,
        gain: float = 0.5,
        q_cutoff_hz: float = 1.0,
        free: tuple[str, ...] = FREE,
    ):
        if not (0 < gain <= 1):
            raise HostILCError(f"the model-update law's gain {gain!r} weighs the newest residual: give 0 < gain ≤ 1")
        self.nominal = params
        self.dt = float(dt)
        self.playback = playback
        self.gain = float(gain)
        self.q_cutoff_hz = float(q_cutoff_hz)
        self.free = tuple(free)
        self.y_d: np.ndarray | None = None
        self.state = ModelUpdateState(params)
        # how much of white noise's deviation the residual's zero-phase low-pass lets through
        white = np.random.default_rng(0).standard_normal(4096)
        self.noise_gain = float(np.std(qfilter(white, self.q_cutoff_hz, self.dt)[512:-512]))

    # ------------------------------------------------------------------ the LearningLaw interface
    def initial_input(self, y_d: np.ndarray) -> np.ndarray:
        """Trial 1's input: the nominal plant's best table (kV² per knot), capped below its pull-in."""
        self.y_d = np.asarray(y_d, dtype=float)
        self.state = ModelUpdateState(self.nominal)
        sol = best_input(self.nominal, self.y_d, self.playback)
        self.state.codes = sol.codes.astype(float)
        volts = sol.volts
        pull_in = self.nominal.pull_in_voltage()
        if math.isfinite(pull_in) and PULL_IN_MARGIN * pull_in < self.playback.v_top:
            volts = np.minimum(volts, PULL_IN_MARGIN * pull_in)
        return volts**2

    def update(self, u: np.ndarray, e: np.ndarray) -> np.ndarray:
        """The next input from this trial's input ``u`` (kV²) and measured error ``e = y_d − y`` (cm)."""
        if self.y_d is None:
            raise HostILCError("the model-update law needs initial_input(y_d) before its first update")
        st = self.state
        pb = self.playback
        y_d = self.y_d
        u = np.asarray(u, dtype=float)
        y = y_d - np.asarray(e, dtype=float)
        codes = pb.codes_of(np.sqrt(np.clip(u, 0.0, None)))
        t = np.arange(y_d.size) * self.dt
        st.records.append(Record(t, codes * pb.kv_per_code, y, name=f"trial {len(st.records) + 1}"))
        while len(st.records) > 1 and sum(r.t[-1] - r.t[0] for r in st.records) > FIT_SECONDS:
            st.records.pop(0)
        # 1. re-identify, unless the current model already explains this trial to within its noise
        st.evidence = self._evidence(st.params)
        try:
            res = fit(
                st.records,
                self.nominal,
                self.free,
                starts=1,
                sim_dt=FIT_DT,
                v_max=pb.v_top,
                allow_vmax=True,
                drop_weak=True,
                prior_rel=PRIOR_REL,
                warm=st.params,
            )
            # a model error that barely stands out of the noise moves the model only a little (noise alone: not at
            # all), so that the refit does not copy noise into a right model
            weight = 1.0 - 1.0 / st.evidence if st.evidence > 1.0 else 0.0
            st.params, st.fit_error = shrink(st.params, res.params, self.free, weight), None
            st.weight = weight
        except HostILCError as exc:  # the trials do not determine a parameter: keep the previous estimate
            st.fit_error, st.weight = str(exc), 0.0
        # 2. what the identified model does not explain
        plant = pb.plant(st.params)
        y_hat = pb.at_knots(pb.play(plant, codes).x)
        d = qfilter(y - y_hat, self.q_cutoff_hz, self.dt)
        d[0] = 0.0
        avg = d * self.gain if st.residual_raw is None else (1 - self.gain) * st.residual_raw + self.gain * d
        st.residual_raw = avg
        # keep only what stands out of the noise: the average's noise σ is the trial's, times the filter's noise
        # gain, times the running average's; the residual is shrunk by RESIDUAL_SIGMAS of it (soft threshold)
        sigma = noise_sigma(y) * self.noise_gain * math.sqrt(self.gain / (2.0 - self.gain))
        st.residual = np.sign(avg) * np.maximum(np.abs(avg) - RESIDUAL_SIGMAS * sigma, 0.0)
        # 3. solve on the identified plant
        sol = best_input(st.params, y_d - st.residual, pb, start=st.codes)
        st.codes = sol.codes.astype(float)
        u_new = sol.volts**2
        # 4. step back after a trial worse than the best by more than the noise
        score = maer(y_d, y)
        margin = 100.0 * STEP_BACK_SIGMAS * noise_sigma(y) / float(np.max(np.abs(y_d)))
        if st.best_u is None or score < st.best_maer:
            st.best_maer, st.best_u = score, u.copy()
            st.step = min(1.0, 2.0 * st.step)
        elif score > st.best_maer + margin:
            st.step *= 0.5
        nxt = st.best_u + st.step * (u_new - st.best_u)
        st.history.append(
            {
                "measured_maer": score,
                "model_maer": sol.maer,
                "step": st.step,
                "fit_error": st.fit_error,
                "evidence": st.evidence,
                "refit_weight": st.weight,
                "params": {k: getattr(st.params, k) for k in self.free},
            }
        )
        return np.clip(nxt, 0.0, pb.v_top**2)

    def _evidence(self, params: DEAParams) -> float:
        """How far the trials the refit uses stand out of their noise under ``params`` (see :func:`evidence`)."""
        pb = self.playback
        plant = pb.plant(params)
        res = [r.y - pb.at_knots(pb.play(plant, pb.codes_of(r.volts)).x) for r in self.state.records]
        sigma = float(np.median([noise_sigma(r.y) for r in self.state.records]))
        return evidence(res, sigma, lambda x: qfilter(x, self.q_cutoff_hz, self.dt), self.noise_gain)

    def learning_column(self, n: int) -> np.ndarray:
        raise HostILCError(
            "the model-update law is not a fixed linear operator: it has no lifted form for host-ilc analyze; "
            "compare it in simulate or bench/learn_model_update.py instead"
        )
