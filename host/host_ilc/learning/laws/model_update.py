"""The model-updating law: re-identify the plant after every trial, check the model against the trial, and play
the best input on it.

Certainty equivalence for a model whose structure is right and whose parameters are off, plus a learned
correction for what the structure misses, and guards for a robot that is not the model at all (hysteresis,
drift, creep carried between trials: ``docs/robots.md``).  It learns the squared voltage (``v2`` domain, kV²
per knot), so ``learn`` and ``simulate`` play its input as they play any ``v2`` law's.

Before trial 1 (``probe``, optional)
    ``learn --first-trial probe`` plays a probe trial first (a sweep, then 0 V: :func:`host_ilc.lab.learn.probe_signal`)
    and gives it to :meth:`ModelUpdateLaw.probe`: the free parameters are fitted to it with the plant file as
    prior, and the fit becomes the law's nominal plant (trial 1's plant, and the centre of the refits' prior).
Trial 1 (``initial_input``)
    The best table on the nominal plant (:func:`~host_ilc.learning.best_input.best_input`), with its knots
    capped at :data:`PULL_IN_MARGIN` of the nominal plant's pull-in voltage where that is below Vmax (a
    stronger robot than the nominal one would otherwise be driven past its pull-in on the first trial).
The floor on the identified plant (``identified_floor``)
    The best table on the refitted parameters with the correction, solved in full, never above a table the
    law has played as its model predicts it; each update's own shorter solve is ``floor_maer`` in the history.
After each trial (``update``)
    0. **Check the prediction.**  Before it learns from the trial, the law compares it with what its model
       (and correction) predicted for the table it played: the *prediction ratio* is the RMS of the low-passed
       difference over the noise's (about 1: the model explains the trial to within its noise; infinite for
       any difference of noise-free trials), printed by ``learn`` and kept in the history with the MAER the
       model predicted.
    1. **Re-identify.**  The played table (the input quantised as the device plays it) and the measured
       displacement at the knots become a :class:`~host_ilc.learning.identify.Record`; the parameters of
       :data:`FREE` are fitted to the latest :data:`FIT_SECONDS` of record since the robot last changed (step 2),
       warm-started from the previous estimate, as a maximum a posteriori estimate with the nominal plant as
       prior (±:data:`PRIOR_REL`): a parameter the trials barely excite stays near its nominal value.  The
       model then moves to the fit by the weight ``1 − 1/E``, where ``E`` (:func:`evidence`) says how far
       the trials' residuals against the current model stand out of their noise (1: noise alone; then the
       model stays): a right model is not pulled around by noise, a wrong one moves at once.  A fit that fails keeps the previous estimate.  The window is
       bounded, so an update takes as long on trial 20 as on trial 2.
    2. **Residual, with forgetting.**  What the identified model does not explain, ``d = Q(y − ŷ)`` (the
       measured displacement minus the model's for the same table, zero-phase low-pass filtered at
       ``q_cutoff_hz``), for each of the trials since the robot last changed (at most
       :data:`RESIDUAL_WINDOW`); their mean is the correction.  When the newest trial's residual departs from
       the earlier ones' mean by more than their noise allows (:data:`CHANGE_LIMIT`, a chi-square per degree
       of freedom), the robot changed (or the mismatch at this input did): the window restarts from the
       newest trial, for the correction and the refit alike, so a drifting robot is learned from its latest
       trials, and a fixed one from the average of many.  The mean is then shrunk towards zero by the noise
       it still carries at each knot (the trials' noise σ, estimated by
       :func:`~host_ilc.learning.metrics.noise_sigma`, times the filter's noise gain at that knot, over
       √(trials averaged)) times the level noise alone rarely exceeds anywhere in the trial (``√(2·ln 2n)``
       deviations for its ``n`` independent filtered samples: about 3), so that noise alone leaves no
       correction.
    3. **Solve.**  The best table on the identified plant for the target ``y_d − r``, warm-started from the
       previous solution (at most :data:`WARM_ITERATIONS` linearised steps and :data:`WARM_POLISH_STEPS`
       polish: the next update goes on from there, so the solve is spread over the trials and an update stays
       within about 2 s on M).
    3b. **Model-free fallback.**  Where the model has not predicted :data:`FALLBACK_AFTER` trials in a row
       (prediction ratio above :data:`EXPLAINED_RATIO`) and its plan promises a MAER below what one trial's
       noise lets the correction resolve (the shrink level of step 2, relative to ``max |y_d|``), the plan
       is exact for a robot the trials do not show: the next table is instead a P-type step that uses no
       model, ``u + ρ·Q(e)/g`` (:func:`model_free_step`, ρ = :data:`FALLBACK_GAIN`), from the table just
       played, with the robot's static gain ``g`` measured from the last two trials (:func:`static_gain`).
       Steps 4 and 5 check it as they check a plan.  A drifting robot on a trajectory whose floor is a code
       step (S) is where this happens; where the floor is physical (Vmax on M), the plan goes on.
    4. **Step back.**  A trial whose measured MAER is worse than the best so far by more than the noise
       (twice the noise's σ, relative to ``max |y_d|``; with noise-free trials, any worse trial) halves the
       step: the next input is ``u_best + s·(u_new − u_best)``, ``s`` halved after each such trial and
       restored after a good one (from the table just played instead of ``u_best`` when the robot changed in
       that trial, step 2).  The best so far is judged on the robot as it is now: where the refitted
       model explains the trial just played (its residual within :data:`EXPLAINED_RATIO` of the noise) and
       predicts that the best table scores worse today than it measured, that prediction replaces its score
       (a drifting robot ages it, so the law does not step back towards a table that no longer fits the
       robot; a trial the model cannot explain, a bad measurement or a wrong model, ages nothing).  And after
       :data:`CHANGES_TO_RESTART` consecutive trials in which the robot changed (step 2), the best so far is
       given up: the law goes on from the latest trial with a full step.  A single changed trial (a bump, a
       bad measurement) only halves the step.
    5. **Never predicted worse.**  The law never plays a table that its own model (with the correction)
       predicts worse than the best table so far: the step is halved until the prediction is no worse (down
       to :data:`MIN_STEP`), else the best table plays again.  With noise-free trials (σ below
       :data:`SIGMA_FLOOR` of the peak) the law also remembers its *optimism*, how much worse than the model
       promised the last table scored, and plays a new table only where the promise beats the best measured
       score by that much, else the best table again (whose trial then calibrates the model at it): so a
       noise-free run does not get worse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.learning.best_input import BestInput, best_input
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
#: The refit uses the latest trials since the robot last changed, up to this many seconds of record (at least
#: one trial): a bounded window, so that an update takes as long on trial 20 as on trial 6.
FIT_SECONDS = 120.0
#: The correction averages at most this many of the latest trials (those since the robot last changed).
RESIDUAL_WINDOW = 8
#: The newest trial's residual departing from the earlier ones' by more than this (chi-square per degree of
#: freedom of their noise) is a change: the correction restarts from it.
CHANGE_LIMIT = 3.0
#: The smallest step towards the plan tried before the best table is played again.
MIN_STEP = 1.0 / 16.0
#: After this many consecutive trials in which the robot changed (step 2), the best so far is given up: it was
#: measured on a robot that is gone (a drift), and learning goes on from the latest trial.
CHANGES_TO_RESTART = 2
#: A refitted model explains a trial when its low-passed residual is within this many times the noise's; only
#: then is its prediction of the best table's score today trusted (step 4).
EXPLAINED_RATIO = 3.0
#: After this many consecutive trials the model did not predict (prediction ratio above EXPLAINED_RATIO), the plan
#: is replaced by the model-free step (:func:`model_free_step`) from the table just played.
FALLBACK_AFTER = 2
#: The model-free step's learning gain: the fraction of the measured error, over the trials' own static gain,
#: added to the table each trial.
FALLBACK_GAIN = 0.5
#: Noise-free trials are judged against a noise of this fraction of the reference's peak (a floor for σ).
SIGMA_FLOOR = 1e-3
#: Trial 1's knots stay below this fraction of the nominal pull-in voltage.
PULL_IN_MARGIN = 0.9
#: A trial worse than the best by more than this many noise σ (relative to max |y_d|) halves the step.
STEP_BACK_SIGMAS = 2.0
#: Integration step of the refit's simulations, s.
FIT_DT = 0.001
#: Each update's solve starts from the last update's solution and runs at most this many linearised steps and
#: polishing programmes (the first trial's runs best_input's full count): the next update goes on where this one
#: stopped, so the solve is spread over the trials and an update stays within its time.
WARM_ITERATIONS = 4
WARM_POLISH_STEPS = 1
#: Nor does the law run best_input's p-norm refinement (a few seconds on M), not even for the first trial: its
#: tables are the linearised steps' (``plan``'s floor, refined, can be lower: issue 25's better first trial is
#: to change trial 1 anyway).
REFINE_EVALUATIONS = 0
#: Nor its exact integer descent (seconds on S): the law's next trials lower the code-step error with its own
#: correction.
INTEGER_EVALUATIONS = 0
#: Trial 1's solve: the linearised steps and polish as best_input ran them before its refinement (12 and 2), so
#: that trial 1 is the table bench/learn_outside.py and bench/learn_model_update.py measured.
INITIAL_ITERATIONS = 12
INITIAL_POLISH_STEPS = 2
#: The refit's model evaluations per free parameter (and one) at most: about this many Jacobians, warm-started
#: from the last estimate (the next trial's refit goes on).
FIT_EVALUATIONS = 6


@dataclass
class ModelUpdateState:
    """What the law has learned so far (rebuilt by replaying its updates, as ``learn --resume`` does)."""

    params: DEAParams
    records: list[Record] = field(default_factory=list)
    residual: np.ndarray | None = None  # the correction applied to the target (shrunk by the noise)
    residual_raw: np.ndarray | None = None  # its running average before shrinking
    codes: np.ndarray | None = None  # the last solution, real-valued codes (warm start)
    trials: int = 0  # trials learned from
    sigmas: list[float] = field(default_factory=list)  # each kept record's noise σ estimate, cm
    since_change: int = 0  # the latest trials the correction averages (since the robot last changed)
    changes_in_row: int = 0  # consecutive trials in which the robot changed (step 2)
    restarts: int = 0  # how often the best so far was given up for a drifting robot (step 4)
    unexplained: int = 0  # consecutive trials the model did not predict (prediction ratio above EXPLAINED_RATIO)
    last_u: np.ndarray | None = None  # the previous trial's table (kV²) and displacement (cm): the secant gain
    last_y: np.ndarray | None = None
    optimism: float = 0.0  # noise-free trials: how much worse the last table scored than its model promised (MAER %)
    fitted: float = 0.0  # the newest trial's residual under the refitted model, in noise units (1: explained)
    change: float = 0.0  # the newest residual's departure from the earlier ones', in noise units (1: noise)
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


def knot_noise_gain(n: int, cutoff_hz: float, dt: float, draws: int = 64) -> np.ndarray:
    """The deviation, knot by knot, of white noise of unit deviation after :func:`~host_ilc.learning.filters.
    qfilter` on a trial of ``n`` knots: about the filter's gain inside the trial, more at its end (where the
    filter extends the trial by a line fitted to its last second), 0 at knot 0 (the rest state)."""
    white = np.random.default_rng(0).standard_normal((draws, n))
    out = np.std([qfilter(w, cutoff_hz, dt) for w in white], axis=0)
    # the estimate of each knot's deviation over `draws` draws, smoothed over neighbours (it varies slowly)
    k = max(1, int(round(0.5 / dt)))
    return np.convolve(np.pad(out, k, mode="edge"), np.ones(2 * k + 1) / (2 * k + 1), mode="valid")


def static_gain(
    u: np.ndarray, y: np.ndarray, u_prev: np.ndarray | None = None, y_prev: np.ndarray | None = None
) -> float:
    """The robot's gain from the squared voltage to the displacement (cm per kV²), from measured trials alone.

    With an earlier trial, the secant gain ``⟨Δy, Δu⟩ / ⟨Δu, Δu⟩`` of the change between the two (what the
    robot did when its table changed); where that is not positive (the tables barely differ, the noise
    dominates), the least-squares ratio ``⟨y, u⟩ / ⟨u, u⟩`` of this trial (the robot's static gain, its
    lag averaged out).  0 when the table is all zeros.
    """
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    if u_prev is not None and y_prev is not None:
        du, dy = u - np.asarray(u_prev, dtype=float), y - np.asarray(y_prev, dtype=float)
        den = float(du @ du)
        # a secant the noise does not dominate: the table moved by more than a tenth of its size
        if den > 0.01 * float(u @ u) and float(dy @ du) > 0:
            return float(dy @ du) / den
    den = float(u @ u)
    return float(y @ u) / den if den > 0 and float(y @ u) > 0 else 0.0


def model_free_step(
    u: np.ndarray, e: np.ndarray, gain: float, cutoff_hz: float, dt: float, u_max: float, rate: float = FALLBACK_GAIN
) -> np.ndarray:
    """The next table (kV² per knot) by a P-type learning step that uses no model: ``u + rate·Q(e)/gain``.

    Parameters
    ----------
    u : ndarray
        The table just played, kV² per knot.
    e : ndarray
        Its measured error ``y_d − y``, cm.
    gain : float
        The robot's static gain, cm per kV² (:func:`static_gain`, from the trials).
    cutoff_hz, dt : float
        The zero-phase low-pass ``Q`` (Hz) and the knot spacing (s).
    u_max : float
        The largest squared voltage the device plays, kV² (Vmax²).
    rate : float
        The fraction of the error corrected per trial, 0 < rate ≤ 1.

    Returns the table unchanged when ``gain`` is not positive (the trials do not show which way to go).
    """
    u = np.asarray(u, dtype=float)
    if not gain > 0:
        return u.copy()
    q = qfilter(np.asarray(e, dtype=float), cutoff_hz, dt)
    q[0] = 0.0
    return np.clip(u + rate * q / gain, 0.0, u_max)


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
        self.knot_noise_gain = knot_noise_gain(self.y_d.size, self.q_cutoff_hz, self.dt)
        # the level noise alone rarely exceeds anywhere in the trial: the expected largest of its filtered
        # samples' independent ones (the knots times the filter's noise power gain), in deviations
        dof = max(2.0, float(np.sum(self.knot_noise_gain**2)))
        self.residual_sigmas = math.sqrt(2.0 * math.log(2.0 * dof))
        sol = best_input(
            self.nominal,
            self.y_d,
            self.playback,
            max_iterations=INITIAL_ITERATIONS,
            polish_steps=INITIAL_POLISH_STEPS,
            refine_evaluations=REFINE_EVALUATIONS,
            integer_evaluations=INTEGER_EVALUATIONS,
        )
        self.state.codes = sol.codes.astype(float)
        volts = sol.volts
        pull_in = self.nominal.pull_in_voltage()
        if math.isfinite(pull_in) and PULL_IN_MARGIN * pull_in < self.playback.v_top:
            volts = np.minimum(volts, PULL_IN_MARGIN * pull_in)
        return volts**2

    def probe(self, t: np.ndarray, volts: np.ndarray, y: np.ndarray) -> dict:
        """Learn from a probe trial played before trial 1 (``learn --first-trial probe``): fit :data:`FREE` to it
        with the plant file as prior (±:data:`PRIOR_REL`), and move this law's nominal plant towards the fit by
        the weight ``1 − 1/E`` (``E``: how far the probe's residual under the plant file stands out of its noise,
        :func:`evidence`; a robot the plant file describes keeps it): trial 1's table is then the best on it, and
        the refits' prior is centred on it.

        Parameters
        ----------
        t : ndarray
            The probe's knot times, s.
        volts : ndarray
            The voltage it played at the knots (its output codes times the code step), kV.
        y : ndarray
            The measured displacement at the knots, cm.

        Returns the fitted parameters (identify's names) and the fit's percent on the probe.
        """
        rec = Record(np.asarray(t, float), np.asarray(volts, float), np.asarray(y, float), name="probe")
        try:
            res = fit([rec], self.nominal, self.free, starts=1, sim_dt=FIT_DT, v_max=self.playback.v_top,
                      allow_vmax=True, drop_weak=True, prior_rel=PRIOR_REL)  # fmt: skip
        except HostILCError as exc:
            raise HostILCError(f"the probe trial does not identify the robot ({exc}); play the plant's best table "
                               "instead with --first-trial optimum, or identify it first (host-ilc identify)") from None  # fmt: skip
        # as the refits: the model moves only as far as the probe's residual under it stands out of its noise
        # (a robot the plant file describes keeps the plant file's parameters)
        evidence = self._evidence(self.nominal, [rec], noise_sigma(rec.y))
        weight = 1.0 - 1.0 / evidence if evidence > 1.0 else 0.0
        self.file_plant = self.nominal
        self.nominal = shrink(self.nominal, res.params, self.free, weight)
        return {
            "params": {k: getattr(self.nominal, k) for k in self.free},
            "fit_percent": res.fit_estimation,
            "evidence": evidence,
            "weight": weight,
        }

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
        st.records.append(Record(t, codes * pb.kv_per_code, y, name=f"trial {st.trials + 1}"))
        st.trials += 1
        st.sigmas.append(noise_sigma(y))
        st.since_change += 1
        while len(st.records) > RESIDUAL_WINDOW:
            st.records.pop(0)
            st.sigmas.pop(0)
        st.since_change = min(st.since_change, len(st.records))
        sigma = float(np.median(st.sigmas[-st.since_change :]))
        score = maer(y_d, y)
        floor = SIGMA_FLOOR * float(np.max(np.abs(y_d)))
        noise_free = sigma <= floor
        if noise_free and st.history:  # how much worse than its model promised the last table played
            st.optimism = max(0.0, score - st.history[-1]["next_predicted_maer"])
        # 0. how well the model (with its correction) predicted this trial, before it learns from it
        planned = self._predict(st.params, codes, st.residual)
        missed = self._rms(y - planned)
        prediction = self._in_noise(missed, sigma)
        predicted_maer = maer(y_d, planned)
        # a model that has not predicted FALLBACK_AFTER trials in a row is not trusted to plan (noise-free trials are
        # judged against the noise floor here, so that a right model's last code step does not count)
        st.unexplained = st.unexplained + 1 if self._in_noise(missed, max(sigma, floor)) > EXPLAINED_RATIO else 0
        # 1. re-identify on the latest trials since the robot last changed (at most FIT_SECONDS of them); the model
        #    moves only as far as they stand out of their noise
        fit_records = [st.records[-1]]
        for rec in st.records[-st.since_change : -1][::-1]:
            if sum(r.t[-1] - r.t[0] for r in fit_records) + rec.t[-1] - rec.t[0] > FIT_SECONDS:
                break
            fit_records.insert(0, rec)
        st.evidence = self._evidence(st.params, fit_records, sigma)
        try:
            res = fit(
                fit_records,
                self.nominal,
                self.free,
                starts=1,
                sim_dt=FIT_DT,
                v_max=pb.v_top,
                allow_vmax=True,
                drop_weak=True,
                prior_rel=PRIOR_REL,
                warm=st.params,
                max_nfev=FIT_EVALUATIONS * (len(self.free) + 1),
            )
            # a model error that barely stands out of the noise moves the model only a little (noise alone: not at
            # all), so that the refit does not copy noise into a right model
            weight = 1.0 - 1.0 / st.evidence if st.evidence > 1.0 else 0.0
            st.params, st.fit_error = shrink(st.params, res.params, self.free, weight), None
            st.weight = weight
        except HostILCError as exc:  # the trials do not determine a parameter: keep the previous estimate
            st.fit_error, st.weight = str(exc), 0.0
        # how well the identified model (without a correction) explains the trial just played: noise-free trials
        # are judged against a floor of SIGMA_FLOOR of the reference's peak
        plant = pb.plant(st.params)
        st.fitted = self._ratio(y - pb.at_knots(pb.play(plant, codes).x), max(sigma, floor))
        # 2. what the identified model does not explain, in every trial since the robot last changed: their mean
        #    is the correction; a newest trial whose residual departs from the others' by more than their noise
        #    says the robot (or the mismatch at this input) changed: the correction restarts from it alone
        resid = []
        for rec in st.records[-st.since_change :]:
            d = qfilter(rec.y - pb.at_knots(pb.play(plant, pb.codes_of(rec.volts)).x), self.q_cutoff_hz, self.dt)
            d[0] = 0.0
            resid.append(d)
        st.change = self._change(resid, sigma)
        if st.change > CHANGE_LIMIT:
            resid = resid[-1:]
            st.since_change = 1
        st.changes_in_row = st.changes_in_row + 1 if st.change > CHANGE_LIMIT else 0
        avg = np.mean(resid, axis=0)
        st.residual_raw = avg
        # keep only what stands out of the noise: the mean's noise σ at each knot is the trials' σ times the
        # filter's noise gain there over √(trials averaged); the correction is shrunk by residual_sigmas of it
        spread = self.residual_sigmas * sigma * self.knot_noise_gain / math.sqrt(len(resid))
        st.residual = np.sign(avg) * np.maximum(np.abs(avg) - spread, 0.0)
        # 3. solve on the identified plant
        sol = best_input(
            st.params,
            y_d - st.residual,
            pb,
            start=st.codes,
            max_iterations=WARM_ITERATIONS,
            polish_steps=WARM_POLISH_STEPS,
            refine_evaluations=REFINE_EVALUATIONS,
            integer_evaluations=INTEGER_EVALUATIONS,
        )
        st.codes = sol.codes.astype(float)
        u_new = sol.volts**2
        # 3b. a model that keeps failing to predict the trials does not plan: a model-free step from the table just
        #     played, by the gain the trials themselves show
        resolution = (
            100.0 * self.residual_sigmas * sigma * float(np.median(self.knot_noise_gain)) / float(np.max(np.abs(y_d)))
        )
        fallback = st.unexplained >= FALLBACK_AFTER and sol.maer < resolution
        gain = static_gain(u, y, st.last_u, st.last_y) if fallback else None
        if fallback:
            u_new = model_free_step(u, y_d - y, gain, self.q_cutoff_hz, self.dt, pb.v_top**2, FALLBACK_GAIN)
        st.last_u, st.last_y = u.copy(), y.copy()
        # 4. the best table so far, judged on the robot as it is now: its measured MAER, or what the model (fitted
        #    to the latest trials) predicts it scores now where that is worse (a drifting robot ages it)
        margin = 100.0 * STEP_BACK_SIGMAS * sigma / float(np.max(np.abs(y_d)))
        if st.best_u is not None and st.fitted <= EXPLAINED_RATIO:  # only a model that explains the trial re-scores
            st.best_maer = max(st.best_maer, maer(y_d, self._predict(st.params, self._codes(st.best_u), st.residual)))
        if st.best_u is None or score < st.best_maer:
            st.best_maer, st.best_u = score, u.copy()
            st.step = min(1.0, 2.0 * st.step)
        elif st.changes_in_row >= CHANGES_TO_RESTART:
            # the robot changed in consecutive trials (it drifts): the best so far was measured on a robot that is
            # gone; learning goes on from this trial, with a full step
            st.best_maer, st.best_u, st.step = score, u.copy(), 1.0
            st.restarts += 1
        elif score > st.best_maer + margin:  # worse than the best by more than the noise: a shorter step
            st.step *= 0.5
        # 5. never a table the model predicts worse than the best so far: the step towards the plan is halved
        #    until the model predicts it no worse, else the best table plays again
        best_pred = maer(y_d, self._predict(st.params, self._codes(st.best_u), st.residual))
        # the shorter step starts from the best table, or from the one just played when the robot changed in this
        # trial (the best was measured on the robot as it was)
        anchor = u if st.change > CHANGE_LIMIT else st.best_u
        # noise-free trials: the promise must also beat the best's measured score by the model's optimism
        bar = min(best_pred, st.best_maer - st.optimism) if noise_free else best_pred
        s = st.step
        while True:
            nxt = np.clip(anchor + s * (u_new - anchor), 0.0, pb.v_top**2)
            next_pred = maer(y_d, self._predict(st.params, self._codes(nxt), st.residual))
            if next_pred <= bar or s < MIN_STEP:
                break
            s *= 0.5
        if next_pred > bar:
            nxt, next_pred, s = st.best_u.copy(), best_pred, 0.0
        st.history.append(
            {
                "measured_maer": score,
                "predicted_maer": predicted_maer,
                "prediction_ratio": prediction,
                "explained": prediction <= EXPLAINED_RATIO,
                "robot_changed": st.change > CHANGE_LIMIT,
                "noise_sigma_cm": sigma,
                "model_maer": sol.maer,
                # the floor on the plant identified so far (with its correction), as far as this update's warm solve
                # has gone: its best table's MAER against y_d (identified_floor solves it in full)
                "floor_maer": maer(y_d, sol.x + st.residual),
                "next_predicted_maer": next_pred,
                "step": st.step,
                "played_step": s,
                "change": st.change,
                "fitted_ratio": st.fitted,
                "optimism": st.optimism,
                "unexplained_in_row": st.unexplained,
                "model_free": fallback,
                "static_gain": gain,
                "resolution_maer": resolution,
                "changes_in_row": st.changes_in_row,
                "restarts": st.restarts,
                "trials_averaged": len(resid),
                "fit_trials": len(fit_records),
                "fit_error": st.fit_error,
                "evidence": st.evidence,
                "refit_weight": st.weight,
                "params": {k: getattr(st.params, k) for k in self.free},
            }
        )
        return nxt

    def identified_floor(self) -> BestInput | None:
        """The floor on the plant identified so far: the best table for ``y_d`` on the refitted parameters with
        the learned correction (the model the next trial is planned on), or None before the first update.

        It runs best_input's whole solve (with the p-norm refinement: seconds on M), warm from the last update's
        table, and never above a table the run has played (as the model predicts it); each update's own, shorter, solve is in the history as ``floor_maer`` (an upper bound that comes
        down over the trials).  The returned ``x`` and ``maer`` include the correction (the model's
        displacement, cm, and its MAER against ``y_d``, %).  The law's state is not changed (a resumed run
        replays to the same tables)."""
        st = self.state
        if self.y_d is None or st.trials == 0 or st.codes is None:
            return None
        residual = np.zeros_like(self.y_d) if st.residual is None else st.residual
        # the tables it has (those played, and the last update's plan): the floor is never above them
        known = [np.round(r.volts / self.playback.kv_per_code) for r in st.records] + [np.round(st.codes)]
        sol = best_input(st.params, self.y_d - residual, self.playback, start=st.codes.copy(), candidates=known)
        x = sol.x + residual
        return replace(sol, x=x, maer=maer(self.y_d, x))

    # ------------------------------------------------------------------ helpers
    def _codes(self, u: np.ndarray) -> np.ndarray:
        return self.playback.codes_of(np.sqrt(np.clip(u, 0.0, None)))

    def _predict(self, params: DEAParams, codes: np.ndarray, residual: np.ndarray | None) -> np.ndarray:
        """The model's displacement at the knots (cm) for a table of codes, with its correction."""
        pb = self.playback
        y_hat = pb.at_knots(pb.play(pb.plant(params), codes).x)
        return y_hat if residual is None else y_hat + residual

    def _ratio(self, err: np.ndarray, sigma: float) -> float:
        """How many noise σ the low-passed error ``err`` (cm at the knots) stands out by (its RMS over the
        filtered noise's): about 1 for noise alone; infinite for any error of noise-free trials."""
        return self._in_noise(self._rms(err), sigma)

    def _rms(self, err: np.ndarray) -> float:
        """The RMS of the low-passed error ``err`` (cm at the knots), cm."""
        q = qfilter(np.asarray(err, dtype=float), self.q_cutoff_hz, self.dt)
        return float(np.sqrt(np.mean(q**2)))

    def _in_noise(self, rms: float, sigma: float) -> float:
        """A low-passed RMS (cm) in units of the filtered noise of deviation ``sigma`` (see :meth:`_ratio`)."""
        if sigma <= 0:
            return math.inf if rms > 0 else 0.0
        return rms / (sigma * self.noise_gain)

    def _change(self, resid: list[np.ndarray], sigma: float) -> float:
        """How far the newest trial's residual departs from the mean of the earlier ones (filtered, cm), in units
        of what their noise alone gives (a chi-square per degree of freedom): 1 for noise, more for a change;
        0 when there is no earlier trial to compare with."""
        if len(resid) < 2:
            return 0.0
        older = np.mean(resid[:-1], axis=0)
        var = (sigma * self.noise_gain) ** 2 * (1.0 + 1.0 / (len(resid) - 1))
        ms = float(np.mean((resid[-1] - older) ** 2))
        if var <= 0:
            return math.inf if ms > 0 else 0.0
        return ms / var

    def _evidence(self, params: DEAParams, records: list[Record], sigma: float) -> float:
        """How far ``records`` stand out of their noise under ``params`` (see :func:`evidence`)."""
        pb = self.playback
        plant = pb.plant(params)
        res = [r.y - pb.at_knots(pb.play(plant, pb.codes_of(r.volts)).x) for r in records]
        return evidence(res, sigma, lambda x: qfilter(x, self.q_cutoff_hz, self.dt), self.noise_gain)

    def learning_column(self, n: int) -> np.ndarray:
        raise HostILCError(
            "the model-update law is not a fixed linear operator: it has no lifted form for host-ilc analyze; "
            "compare it in simulate or bench/learn_model_update.py instead"
        )
