"""The model-updating law: one estimator of the robot and the camera, and the best table on its estimate.

The robot of trial ``k`` is modelled as ``y_k = f(θ, u_k) + r_k + v_k``: host-ilc's DEA model ``f`` with
parameters ``θ`` (:data:`FREE`), a smooth correction ``r_k`` for what the model's structure misses, and the
camera's noise ``v_k`` (white, deviation ``σ``, estimated from every trial's own samples).  The correction may
move from trial to trial by a random walk whose size ``q`` the trials themselves estimate (zero for a fixed
robot).  After each trial the law updates its estimate of the robot as it is now and moves the next table
towards the best table on it by the learning gain.  Nothing else decides: no trial's measured MAER accepts,
refuses or steps back a table.  ``docs/learn.md`` derives it; after each trial:

1. **The innovation**, before the law learns from the trial: the trial against what the estimate predicted for
   the table it played, ``ν = Q(y − ŷ)`` low-pass filtered (``q_cutoff_hz``: the noise spreads up to the knot
   rate, the robot's error moves at the reference's pace), its RMS over the filtered noise's (the *prediction
   ratio*: about 1 where the estimate predicted the trial).  Printed, kept; it decides nothing.
2. **The parameters** ``θ``: the maximum a posteriori fit to the latest trials (up to :data:`FIT_SECONDS`) and
   the probe, the plant file ±:data:`PRIOR_REL` as prior (identify's fit, warm-started, a few Jacobians an
   update).  Whether the robot is the plant file at all the data answers too: the fit's Bayes factor against
   the plant file (its χ² gain less the Occam factor of the prior, :func:`plant_file_odds`) is the posterior
   probability that it is not, and the estimate is the two hypotheses' average by it (in the logarithms): a
   robot the plant file describes keeps it, whatever the noise does; one it does not describe gets the fit.
3. **How fast the robot changes**: the residuals ``d_j = Q(y_j − f(θ̂, u_j))`` of the latest
   :data:`DRIFT_TRIALS` trials, and the random walk their variogram shows beyond the noise
   (:func:`random_walk`: the squared difference of two trials ``h`` apart is ``2 + q·h`` in noise units).  The
   Kalman filter of a random walk of that size in noise of unit variance weighs the newest trial by its
   steady-state gain ``K = (√(q² + 4q) − q)/2``, at least ``1/n`` (:func:`kalman_gain`), a trial ``j`` trials
   old by ``(1 − K)^j`` (:func:`trial_weights`): a fixed robot is learned from the average of its trials, a
   drifting one from its latest.
4. **The correction** ``r̂``: the weighted mean of the window's residuals, taken whole where the posterior says
   it lowers the MAER, else not at all (:func:`correction_share`: an empirical-Bayes size of the model's error
   against the noise the mean still carries): noise alone leaves no correction.
5. **The best table** is the one with the lowest MAER *on the estimate* (``f(θ̂, u_j) + r̂`` against ``y_d``),
   among the window's and the best so far: every trial's evidence, on the robot as it is now.
6. **The plan**: the best table on ``θ̂`` for the target ``y_d − r̂`` (:func:`~host_ilc.learning.best_input.
   best_input`), never one the estimate predicts worse than a table played (they are its candidates),
   warm-started, a bounded number of steps each update (the next goes on); the next table is the one just
   played moved the learning gain's share (``gain``, ``learn --gain``) of the way to it: the classical ILC gain,
   which keeps the iteration converging where the model's response to a change is off (a hysteretic robot).

Before trial 1 (``probe``, optional), ``learn --first-trial probe`` plays a probe trial first (a sweep, then
0 V: :func:`host_ilc.lab.learn.probe_signal`); the law estimates the robot on it as in step 2, and keeps it in
every later fit.  Trial 1's table is the best on that estimate, its knots capped at :data:`PULL_IN_MARGIN` of
the pull-in voltage where that is below Vmax.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.learning.best_input import BestInput, best_input
from host_ilc.learning.filters import qfilter, qfilter_rows
from host_ilc.learning.identify import Record, fit
from host_ilc.learning.metrics import maer, noise_sigma
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback

#: What the refit may move: every parameter but the mass and the stiffness k (with m, which a slow motion
#: hardly feels, k sets the force scale that displacement and voltage cannot tell) and the slow creep spring
#: k3 (a plain damper over a trial).
FREE = ("zeta", "alpha", "beta", "k1", "c1", "k2", "c2", "c3")
#: The plant file is taken as known to about this fraction (the fit's prior, identify's ``prior_rel``).
PRIOR_REL = 0.2
#: The fit uses the latest trials (and the probe), up to this many seconds of record: a bounded window, so that
#: an update takes as long on trial 20 as on trial 6.
FIT_SECONDS = 120.0
#: The correction averages at most this many of the latest trials.
RESIDUAL_WINDOW = 8
#: The drift ``q`` is measured on the latest this many trials' residuals (step 3, :func:`random_walk`).
DRIFT_TRIALS = 4
#: Noise-free trials are judged against a noise of this fraction of the reference's peak (a floor for σ).
SIGMA_FLOOR = 1e-4
#: Trial 1's knots stay below this fraction of the nominal pull-in voltage.
PULL_IN_MARGIN = 0.9
#: Integration step of the fit's simulations, s.
FIT_DT = 0.001
#: Each update's solve starts from the last update's solution and runs at most this many linearised steps and
#: polishing programmes: the next update goes on where this one stopped, so the solve is spread over the trials
#: and an update stays within its time.
WARM_ITERATIONS = 2
WARM_POLISH_STEPS = 0
#: The learning gain: each trial's table moves this share of the way to the plan (step 6).  Below 1 because the
#: model's response to a change is off where the robot is not the model (a hysteretic robot's plans promise 17.2 %
#: on M and play 18-19 % with 1, and a softening robot's plan, made on a robot that has moved on, overshoots);
#: not far below it because a robot that changes is followed with a lag of about 1/γ trials.  docs/learn.md says
#: what 0.75 and 0.85 did.
GAIN = 0.7
#: Plant runs of best_input's p-norm refinement per update: none (its full solve uses 120, a few seconds on M).
#: The linearised minimax steps alone stop above the floor where many knots are held at Vmax (a fourth creep
#: element on M, one seed in three: 26.75 % against 25.7 %); 12 runs an update bring that plan down to 25.74 %,
#: but also change the plans on S, where with this gain the cycling robot then jumps past its bound (docs/learn.md).
REFINE_EVALUATIONS = 0
#: Exact plays of best_input's integer descent per update where the code step limits the floor (S): the
#: descent goes on from the last table at the next update.
INTEGER_EVALUATIONS = 100
#: Trial 1's solve: the linearised steps and polish as best_input ran them before its refinement (12 and 2).
INITIAL_ITERATIONS = 12
INITIAL_POLISH_STEPS = 2
#: The fit's model evaluations per free parameter (and one) at most: about this many Jacobians, warm-started
#: from the last estimate (the next trial's fit goes on).
FIT_EVALUATIONS = 3


@dataclass
class ModelUpdateState:
    """What the law has learned so far (rebuilt by replaying its updates, as ``learn --resume`` does)."""

    params: DEAParams  # the estimate of the robot as it is now
    records: list[Record] = field(default_factory=list)  # the latest trials (oldest first), with their ITNs
    itns: list[int] = field(default_factory=list)
    sigmas: list[float] = field(default_factory=list)  # each kept record's noise σ estimate, cm
    probe: Record | None = None  # the probe trial, if one was played (weighed by its age, like a trial)
    residual: np.ndarray | None = None  # the correction applied to the target (shrunk by the noise)
    codes: np.ndarray | None = None  # the last solution, real-valued codes (warm start)
    trials: int = 0  # trials learned from
    drift: float = 0.0  # q̂: the robot's change per trial, in noise units (step 2)
    gain: float = 1.0  # K: the weight of the newest trial (its Kalman gain)
    n_eff: float = 1.0  # trials the correction averages, in effect ((Σw)² / Σw²)
    p_correction: float = 0.0  # the probability that the model misses something the trials show (step 4)
    p_changed: float = 1.0  # the posterior probability that the robot is not the plant file (step 3)
    best_itn: int | None = None  # the table with the lowest MAER on the estimate (step 6), its ITN and table
    best_u: np.ndarray | None = None
    fit_error: str | None = None
    history: list[dict] = field(default_factory=list)


def kalman_gain(q: float, n: int) -> float:
    """The weight of the newest of ``n`` trials: the steady-state Kalman gain of a random walk of variance ``q``
    per trial observed in noise of unit variance, ``(√(q² + 4q) − q) / 2``, at least ``1/n`` (the average of
    ``n`` trials of a fixed robot, whose gain falls as ``1/n``).  Infinite ``q`` (noise-free trials of a robot
    that changed): 1."""
    if not q < math.inf:
        return 1.0
    k = (math.sqrt(q * q + 4.0 * q) - q) / 2.0 if q > 0 else 0.0
    return min(1.0, max(k, 1.0 / max(n, 1)))


def random_walk(resid: np.ndarray, unit: float) -> float:
    """The variance per trial of the random walk that trials' residuals ``resid`` (one low-passed array per trial,
    oldest first, cm) show beyond their noise (of deviation ``unit`` cm per knot, after the low-pass), in units
    of its variance: the least-squares slope through the origin of their variogram, ``mean((d_j+h − d_j)²) / unit²
    − 2 = q·h`` over every pair ``h`` trials apart (a random walk's squared increments grow as the lag, two trials'
    noise adds 2), positive part.  0 for a fixed robot (within the estimate's noise), infinite for noise-free
    trials (``unit`` 0) that differ."""
    n = len(resid)
    num = den = 0.0
    for h in range(1, n):
        for j in range(n - h):
            ms = float(np.mean((resid[j + h] - resid[j]) ** 2))
            if unit <= 0:
                if ms > 0:
                    return math.inf
                continue
            num += (ms / unit**2 - 2.0) * h
            den += h * h
    return max(0.0, num / den) if den > 0 else 0.0


def trial_weights(n: int, gain: float) -> np.ndarray:
    """Weights of ``n`` trials, oldest first, for the newest's Kalman ``gain``: ``(1 − K)^age``, or 1 each when
    ``K = 1/n`` (a fixed robot's average)."""
    age = np.arange(n - 1, -1, -1, dtype=float)
    if gain <= 1.0 / max(n, 1) + 1e-12:
        return np.ones(n)
    return (1.0 - gain) ** age


def plant_file_odds(chi2_file: float, chi2_fit: float, prior_penalty: float, information: np.ndarray | None,
                    sigma: float, prior_rel: float) -> float:  # fmt: skip
    """The posterior probability that the robot is *not* the plant file, from the data's χ² under the plant file
    (``chi2_file``) and under the fit (``chi2_fit``, with its prior's penalty ``prior_penalty`` = the squared
    distance of its log-parameters from the plant file's in prior deviations), the data's ``information`` about
    the fitted log-parameters (``JᵀJ``, cm²) and the noise ``sigma`` (cm): the Laplace approximation of the Bayes
    factor, the χ² the fit gains over its Occam factor ``½ log det(I + Σ₀·JᵀJ/σ²)`` (the prior's volume over the
    posterior's), equal prior odds.  About 0 when the plant file explains the data to within its noise, 1 when
    it does not."""
    if not sigma > 0:
        return 1.0
    occam = 0.0
    if information is not None and information.size:
        prior_var = math.log(1.0 + prior_rel) ** 2
        sign, logdet = np.linalg.slogdet(np.eye(information.shape[0]) + prior_var * information / sigma**2)
        occam = 0.5 * logdet if sign > 0 else 0.0
    log_bf = 0.5 * (chi2_file - chi2_fit - prior_penalty) - occam
    return 1.0 / (1.0 + math.exp(-log_bf)) if log_bf > -700 else 0.0


def correction_share(mean: np.ndarray, spread: np.ndarray, dof: float) -> tuple[float, float]:
    """How much of the trials' mean residual ``mean`` (cm at the knots, low-passed) to take as the correction,
    given the deviation ``spread`` (cm, knot by knot) that noise alone leaves in it and the mean's ``dof``
    independent samples: ``(share, probability that taking it lowers the MAER)``.

    The residual is a correction of unknown size ``τ`` (per independent sample) plus the noise, whose size there
    is ``s`` (``spread``).  Taken whole, the correction leaves the noise ``s`` in the next table's error; left
    out, it leaves ``τ``; a share ``c`` leaves at worst ``(1 − c)·τ + c·s`` at the worst knot, so the MAER's
    loss wants all of it where ``τ > s`` and none where ``τ < s``.  The data's squared size in noise units
    ``X = mean((mean/spread)²)·dof`` is ``(1 + a)·χ²(dof)``, ``a = τ²/s²``; with the scale prior
    ``p(a) ∝ 1/(1 + a)`` on the total variance's ratio to the noise's, the posterior probability that ``a > 1``
    is ``P(k, X/4) / P(k, X/2)`` (``P`` the regularised lower incomplete gamma function, ``k = dof/2``).  The
    share is 1 where that probability exceeds ½ (the Bayes decision),
    else 0: noise alone (``X ≈ dof``) leaves no correction, not even a share of its noise (which on a
    trajectory whose floor is one code step costs more than the floor); a model error that stands out of the
    noise is taken whole."""
    from scipy.special import gammainc

    ok = spread > 0
    if np.any(mean[~ok] != 0):  # noise-free knots that differ: the correction is exact there
        return 1.0, 1.0
    x = float(np.mean((mean[ok] / spread[ok]) ** 2)) * dof if np.any(ok) else 0.0
    k = max(dof / 2.0, 0.5)
    whole = float(gammainc(k, x / 2.0))
    p = float(gammainc(k, x / 4.0)) / whole if whole > 0 else 0.0
    return (1.0 if p > 0.5 else 0.0), p


def knot_noise_gain(n: int, cutoff_hz: float, dt: float) -> np.ndarray:
    """The deviation, knot by knot, of white noise of unit deviation after :func:`~host_ilc.learning.filters.
    qfilter` on a trial of ``n`` knots, exactly (the norm of each row of the filter's matrix): about the filter's
    gain inside the trial, more at its end (where the filter extends the trial by a line fitted to its last
    second), 0 at knot 0 (the rest state, which the correction never moves)."""
    rows = qfilter_rows(np.eye(n), cutoff_hz, dt)  # row i: the response to a unit impulse at knot i
    gain = np.sqrt(np.sum(rows**2, axis=0))
    gain[0] = 0.0
    return gain


def shrink(old: DEAParams, new: DEAParams, names, weight: float) -> DEAParams:
    """``old`` moved towards ``new`` by ``weight`` (0: old, 1: new) in the logarithms of ``names``."""
    return old.replace(**{k: math.exp((1 - weight) * math.log(getattr(old, k)) + weight * math.log(getattr(new, k)))
                          for k in names})  # fmt: skip


class ModelUpdateLaw:
    """Estimate the robot after every trial, then play the best table on the estimate (see the module docstring).

    Parameters
    ----------
    params : DEAParams
        The plant file: the prior's centre, and the hypothesis that the robot is exactly it.
    dt : float
        Knot spacing, s.
    playback : Playback
        The device's pipeline the tables are played through.
    gain : float
        The learning gain, 0 < gain ≤ 1: the share of the change from the table just played to the plan that
        the next table takes (step 6; ``learn --gain``).
    q_cutoff_hz : float
        Cutoff of the innovations' and the correction's zero-phase low-pass, Hz.
    free : tuple of str
        Parameters the fit may move (identify's names).
    """

    name = "model-update"
    domain = "v2"

    def __init__(
        self,
        params: DEAParams,
        dt: float,
        playback: Playback,
        gain: float = GAIN,
        q_cutoff_hz: float = 1.0,
        free: tuple[str, ...] = FREE,
    ):
        if not (0 < gain <= 1):
            raise HostILCError(
                f"the model-update law's learning gain {gain!r}: give 0 < gain ≤ 1 (the share of the "
                f"change to the plan each trial takes; default {GAIN})"
            )
        self.nominal = params  # the plant file
        self.dt = float(dt)
        self.playback = playback
        self.gain = float(gain)
        self.q_cutoff_hz = float(q_cutoff_hz)
        self.free = tuple(free)
        self.y_d: np.ndarray | None = None
        self.state = ModelUpdateState(params)
        self.probed: dict | None = None  # the probe's fit, once applied
        # how much of white noise's deviation the zero-phase low-pass lets through
        white = np.random.default_rng(0).standard_normal(4096)
        self.noise_gain = float(np.std(qfilter(white, self.q_cutoff_hz, self.dt)[512:-512]))

    # ------------------------------------------------------------------ the LearningLaw interface
    def initial_input(self, y_d: np.ndarray) -> np.ndarray:
        """Trial 1's input: the best table on the estimate (the probe's, else the plant file; kV² per knot),
        capped below its pull-in voltage."""
        self.y_d = np.asarray(y_d, dtype=float)
        params, probe = self.state.params, self.state.probe
        self.state = ModelUpdateState(params, probe=probe)
        self.knot_noise_gain = knot_noise_gain(self.y_d.size, self.q_cutoff_hz, self.dt)
        # the filtered noise's independent samples in a trial (the knots times the filter's noise power gain)
        self.dof = max(2.0, float(np.sum(self.knot_noise_gain**2)))
        sol = best_input(
            params,
            self.y_d,
            self.playback,
            max_iterations=INITIAL_ITERATIONS,
            polish_steps=INITIAL_POLISH_STEPS,
            refine_evaluations=REFINE_EVALUATIONS,
            integer_evaluations=INTEGER_EVALUATIONS,
        )
        self.state.codes = sol.codes.astype(float)
        volts = sol.volts
        pull_in = params.pull_in_voltage()
        if math.isfinite(pull_in) and PULL_IN_MARGIN * pull_in < self.playback.v_top:
            volts = np.minimum(volts, PULL_IN_MARGIN * pull_in)
        return volts**2

    @property
    def file_plant(self) -> DEAParams | None:
        """The plant file, once a probe was applied (``learn`` asks: a resumed run does not probe again)."""
        return self.nominal if self.probed is not None else None

    def probe(self, t: np.ndarray, volts: np.ndarray, y: np.ndarray) -> dict:
        """Learn from a probe trial played before trial 1 (``learn --first-trial probe``): the estimate of step
        3 on it alone; it stays in the window as its oldest record.

        Parameters
        ----------
        t : ndarray
            The probe's knot times, s.
        volts : ndarray
            The voltage it played at the knots (its output codes times the code step), kV.
        y : ndarray
            The measured displacement at the knots, cm.

        Returns the estimate's parameters (identify's names), the fit's percent on the probe, and the
        posterior probability that the robot is not the plant file.
        """
        rec = Record(np.asarray(t, float), np.asarray(volts, float), np.asarray(y, float), name="probe")
        sigma = self._sigma([noise_sigma(rec.y)], rec.y)
        try:
            params, p_changed, fitted = self._estimate([rec], sigma, self.nominal, full=True)
        except HostILCError as exc:
            raise HostILCError(f"the probe trial does not identify the robot ({exc}); play the plant's best table "
                               "instead with --first-trial optimum, or identify it first (host-ilc identify)") from None  # fmt: skip
        self.state = ModelUpdateState(params, probe=rec, p_changed=p_changed)
        self.probed = {
            "params": {k: getattr(params, k) for k in self.free},
            "fit_percent": fitted,
            "p_changed": p_changed,
        }
        return self.probed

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
        itn = st.trials
        st.trials += 1
        # 1. the innovation: this trial against what the estimate predicted for its table, before learning from it
        planned = self._predict(st.params, codes, st.residual)
        predicted_maer = maer(y_d, planned)
        st.records.append(Record(t, codes * pb.kv_per_code, y, name=f"ITN {itn}"))
        st.itns.append(itn)
        st.sigmas.append(noise_sigma(y))
        while len(st.records) > RESIDUAL_WINDOW:
            for kept in (st.records, st.itns, st.sigmas):
                kept.pop(0)
        sigma = self._sigma(st.sigmas, y_d)
        unit = sigma * self.noise_gain  # the filtered noise's deviation
        innovation = self._rms(y - planned) / unit
        # 2. the parameters: the MAP fit to the latest trials and the probe, averaged with the plant file by the
        #    odds the data give (one robot for the whole window: the correction follows what moves, step 4)
        records = [*([st.probe] if st.probe is not None else []), *self._fit_window(st.records)]
        try:
            st.params, st.p_changed, _fit = self._estimate(records, sigma, st.params)
            st.fit_error = None
        except HostILCError as exc:  # the trials do not determine a parameter: keep the previous estimate
            st.fit_error = str(exc)
        # 3. how fast the robot changes: the residuals under the estimate, trial by trial, and the random walk their
        #    variogram shows beyond the noise
        plant = pb.plant(st.params)
        resid = np.array([self._smooth(r.y - pb.at_knots(pb.play(plant, pb.codes_of(r.volts)).x)) for r in st.records])
        st.drift = random_walk(resid[-DRIFT_TRIALS:], unit)
        n = len(st.records)
        st.gain = kalman_gain(st.drift, n)
        weights = trial_weights(n, st.gain)
        # 4. the correction: the weighted mean residual, taken where it stands out of the noise it still carries
        avg = weights @ resid / float(np.sum(weights))
        st.n_eff = float(np.sum(weights)) ** 2 / float(np.sum(weights**2))
        share, st.p_correction = correction_share(avg, sigma * self.knot_noise_gain / math.sqrt(st.n_eff), self.dof)
        st.residual = share * avg
        fitted = self._rms(y - pb.at_knots(pb.play(plant, codes).x) - st.residual) / unit
        # 5. the tables played, on the estimate of the robot as it is now: the best of them
        scored = {}
        for i, rec in zip(st.itns, st.records, strict=True):
            scored[i] = maer(y_d, self._predict(st.params, pb.codes_of(rec.volts), st.residual))
        if st.best_itn is not None and st.best_itn not in scored:
            scored[st.best_itn] = maer(y_d, self._predict(st.params, self._codes(st.best_u), st.residual))
        st.best_itn = min(scored, key=lambda i: (scored[i], -i))
        if st.best_itn == itn:
            st.best_u = u.copy()
        # 6. the plan: the best table on the estimate (never one it predicts worse than a table it has played), and
        #    the learning gain's share of the change towards it
        known = [pb.codes_of(r.volts) for r in st.records] + ([] if st.best_u is None else [self._codes(st.best_u)])
        sol = best_input(
            st.params,
            y_d - st.residual,
            pb,
            start=st.codes,
            max_iterations=WARM_ITERATIONS,
            polish_steps=WARM_POLISH_STEPS,
            refine_evaluations=REFINE_EVALUATIONS,
            integer_evaluations=INTEGER_EVALUATIONS,
            candidates=known,
        )
        st.codes = sol.codes.astype(float)
        plan = np.clip(sol.volts**2, 0.0, pb.v_top**2)
        nxt = np.clip(u + self.gain * (plan - u), 0.0, pb.v_top**2)
        next_maer = maer(y_d, self._predict(st.params, self._codes(nxt), st.residual))
        st.history.append(
            {
                "measured_maer": maer(y_d, y),
                "predicted_maer": predicted_maer,
                "prediction_ratio": innovation,
                "fitted_ratio": fitted,
                "estimated_maer": scored[itn],
                "best_itn": st.best_itn,
                "best_estimated_maer": scored[st.best_itn],
                "noise_sigma_cm": sigma,
                "drift": st.drift,
                "gain": st.gain,
                "trials_averaged": st.n_eff,
                "p_changed": st.p_changed,
                "p_correction": st.p_correction,
                "model_maer": sol.maer,
                # the floor on the plant estimated so far (with its correction), as far as this update's warm solve
                # has gone: its best table's MAER against y_d (identified_floor solves it in full)
                "floor_maer": maer(y_d, sol.x + st.residual),
                "next_predicted_maer": next_maer,
                "fit_trials": len(records),
                "fit_error": st.fit_error,
                "params": {k: getattr(st.params, k) for k in self.free},
            }
        )
        return nxt

    def identified_floor(self) -> BestInput | None:
        """The floor on the plant estimated so far: the best table for ``y_d`` on the estimate with its correction
        (the model the next trial is planned on), or None before the first update.

        It runs best_input's whole solve (with the p-norm refinement: seconds on M), warm from the last update's
        table, and never above a table the run has played (as the model predicts it); each update's own, shorter,
        solve is in the history as ``floor_maer`` (an upper bound that comes down over the trials).  The returned
        ``x`` and ``maer`` include the correction (the model's displacement, cm, and its MAER against ``y_d``, %).
        The law's state is not changed (a resumed run replays to the same tables)."""
        st = self.state
        if self.y_d is None or st.trials == 0 or st.codes is None:
            return None
        residual = np.zeros_like(self.y_d) if st.residual is None else st.residual
        # the tables it has (those played, and the last update's plan): the floor is never above them
        known = [np.round(r.volts / self.playback.kv_per_code) for r in st.records] + [np.round(st.codes)]
        sol = best_input(st.params, self.y_d - residual, self.playback, start=st.codes.copy(), candidates=known)
        x = sol.x + residual
        return replace(sol, x=x, maer=maer(self.y_d, x))

    # ------------------------------------------------------------------ the estimator
    def _sigma(self, sigmas: list[float], y_d: np.ndarray) -> float:
        """The camera's noise (cm): the median of the trials' estimates, at least :data:`SIGMA_FLOOR` of the peak."""
        return max(float(np.median(sigmas)), SIGMA_FLOOR * float(np.max(np.abs(y_d))))

    def _fit_window(self, records: list[Record]) -> list[Record]:
        """The newest trials up to :data:`FIT_SECONDS` (at least one; the probe comes on top)."""
        out = [records[-1]]
        total = records[-1].t[-1] - records[-1].t[0]
        for rec in records[-2::-1]:
            total += rec.t[-1] - rec.t[0]
            if total > FIT_SECONDS:
                break
            out.insert(0, rec)
        return out

    def _estimate(self, records: list[Record], sigma: float, warm: DEAParams, full: bool = False):
        """Step 2: ``(estimate, posterior probability that the robot is not the plant file, fit %)`` on the
        records (``full``: the fit's whole budget, as identify runs it, else a few Jacobians from ``warm``)."""
        pb = self.playback
        kw = {} if full else {"max_nfev": FIT_EVALUATIONS * (len(self.free) + 1)}
        res = fit(records, self.nominal, self.free, starts=1, sim_dt=FIT_DT, v_max=pb.v_top, allow_vmax=True,
                  drop_weak=True, prior_rel=PRIOR_REL, warm=warm, **kw)  # fmt: skip

        def chi2(params: DEAParams) -> float:
            plant = pb.plant(params)
            return (
                sum(float(np.sum((r.y - pb.at_knots(pb.play(plant, pb.codes_of(r.volts)).x)) ** 2)) for r in records)
                / sigma**2
            )

        z = np.array([math.log(getattr(res.params, k) / getattr(self.nominal, k)) for k in res.free])
        penalty = float(np.sum((z / math.log(1.0 + PRIOR_REL)) ** 2))
        p_changed = plant_file_odds(chi2(self.nominal), chi2(res.params), penalty, res.information, sigma, PRIOR_REL)
        fitted = float(np.mean(list(res.fit_estimation.values()))) if res.fit_estimation else math.nan
        return shrink(self.nominal, res.params, self.free, p_changed), p_changed, fitted

    # ------------------------------------------------------------------ helpers
    def _codes(self, u: np.ndarray) -> np.ndarray:
        return self.playback.codes_of(np.sqrt(np.clip(u, 0.0, None)))

    def _predict(self, params: DEAParams, codes: np.ndarray, residual: np.ndarray | None) -> np.ndarray:
        """The model's displacement at the knots (cm) for a table of codes, with its correction."""
        pb = self.playback
        y_hat = pb.at_knots(pb.play(pb.plant(params), codes).x)
        return y_hat if residual is None else y_hat + residual

    def _smooth(self, x: np.ndarray) -> np.ndarray:
        """The zero-phase low-pass of a trial signal (cm at the knots), 0 at knot 0 (the rest state)."""
        q = qfilter(np.asarray(x, dtype=float), self.q_cutoff_hz, self.dt)
        q[0] = 0.0
        return q

    def _rms(self, err: np.ndarray) -> float:
        """The RMS of the low-passed error ``err`` (cm at the knots), cm."""
        q = qfilter(np.asarray(err, dtype=float), self.q_cutoff_hz, self.dt)
        return float(np.sqrt(np.mean(q**2)))

    def learning_column(self, n: int) -> np.ndarray:
        raise HostILCError(
            "the model-update law is not a fixed linear operator: it has no lifted form for host-ilc analyze; "
            "compare it in simulate or bench/learn_trust.py instead"
        )
