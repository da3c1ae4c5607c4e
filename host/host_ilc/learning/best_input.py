"""The best lookup table for a trajectory on a given plant, and what limits it (pure: arrays in, arrays out).

The problem: choose the LUT's knot codes ``c`` (integers in ``[0, top]``) so
that the robot's displacement at the knots, as the device plays the table
(:class:`~host_ilc.robot.playback.Playback`: integer interpolation to the
output rate, the Vmax code, the stick–slip plant), follows ``y_d`` with the
smallest MAER.  Its optimum is the *floor*: no input, learned or not, does
better on that plant.

Method
------
1. **Start** from the model's inverse along ``y_d`` (eq. 3–5 solved for the
   voltage with the reference's own displacement, velocity, acceleration
   and creep states), clamped to ``[0, Vmax]``.
2. **Sequential linear programming on real-valued codes**: at each step the
   error is linearised, ``e − J δ``, and the step ``δ`` that minimises its
   largest magnitude (what MAER measures) within a trust region and the
   code bounds ``[0, top]`` is a small linear programme (HiGHS, through
   :func:`scipy.optimize.linprog`).  A step is kept only if the exact plant
   confirms that the largest error fell; the trust region then doubles,
   otherwise it shrinks.
3. **The Jacobian** ``∂x(knot k)/∂c_l`` comes from the plant's sensitivity
   equations along its exact trajectory (not finite differences): while the
   robot slides, the linearisation of the zero-order-hold step including the
   ``α·x·V²`` coupling; while it sticks and stays stuck, displacement and
   velocity are frozen and only the creep springs relax.  Friction itself
   has zero derivative in both modes.  The sensitivities are propagated
   over each knot interval for all intervals at once (a loop over the
   ``steps`` slots of an interval, vectorised over the intervals), then
   chained knot to knot.  Events (the instants the robot sticks or breaks
   free) are not differentiated; every step is checked on the exact plant.
4. **The p-norm refinement.**  The linearised steps stop where the linear
   programme sees no descent within the trust region, which on M is not a
   minimum (an independent p-norm optimiser went on from there: issue 25).
   So L-BFGS-B then minimises the p-norm of the knot error, which tends to
   the largest error as p grows and unlike it is smooth, with p continued
   through :data:`PNORM_EXPONENTS` and :data:`PNORM_EVALUATIONS` plant runs
   in all, the gradient ``Jᵀ·w`` by the adjoint (:func:`gradient`: the
   interval sensitivities chained backwards, without forming ``J``).  The
   best point the exact plant scored is kept.
5. **Rounding to integer codes** knot by knot in time order, each knot
   rounded down or up by which keeps the error the Jacobian predicts for the
   next knots smaller (error feedback, as a noise shaper does), then scored
   on the exact plant; then single codes near the worst errors
   moved by one step where the Jacobian predicts a smaller largest error,
   each round kept only if the exact plant agrees.
6. **Where the code step limits the floor** (S): the real-valued codes also
   rounded by an exact beam search (:func:`beam_round`), and from both
   roundings an exact integer descent (:func:`integer_descent`: single codes
   and neighbour pairs moved near the worst errors while the p-norm of the
   exact error falls); the best table is kept.  On S this is 0.033 % where
   step 5 alone gives 0.043 %.
7. **Known tables** (``candidates``): the answer is never worse than a table
   given (a run's played tables: the floor is never above one it has).

The floor is only as true as the plant: on a robot whose friction or creep
differs from the model, so does its floor (:func:`describe` says so).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.interpolate
import scipy.optimize
import scipy.signal
import scipy.sparse

from host_ilc.learning.metrics import maer
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import PlantRun, VoltagePlant
from host_ilc.robot.playback import Playback

#: Most linearised minimax steps, and the trust region (codes) of the first; it doubles after a step that
#: lowers the largest error on the exact plant and shrinks fourfold after one that does not.
MAX_ITERATIONS = 6
START_RADIUS = 30.0
MIN_RADIUS = 0.05
#: Stop when a step promises less than this fraction of the largest error.
TOLERANCE = 1e-3
#: A step's programme holds the knots whose error is at least this fraction of the largest.
ROW_FRACTION = 0.5
#: At most about this many knots in a step's programme (thinned evenly beyond).
MAX_ROWS = 300
#: Then the p-norm refinement: L-BFGS-B on the p-norm of the knot error, ``p`` continued through these exponents
#: (each stage from the last one's answer; a p-norm tends to the largest error as p grows, and unlike it is
#: smooth, so a quasi-Newton method can follow the curvature the linearised steps cannot see), with at most
#: this many plant runs and Jacobians in all.
PNORM_EXPONENTS = (8, 32, 128, 512, 2048, 8192)
PNORM_EVALUATIONS = 120
#: Steps that then lower the mean error within the largest one (plus this fraction), and their trust region.
POLISH_STEPS = 1
POLISH_SLACK = 2e-3
POLISH_RADIUS = 20.0
#: A polishing programme drops the Jacobian's entries below this fraction of its largest (the exact plant checks
#: the step): on M a fifth of the nonzeros of 1e-3's, three times faster, and the same floors on the bench's cases.
POLISH_DROP = 3e-3
#: After rounding: rounds of single-step moves of integer codes (each checked on the exact plant), and the
#: moves per round.
INTEGER_ROUNDS = 3
INTEGER_MOVES = 40
#: Exact integer descent (:func:`integer_descent`): where the rounded table's largest error is within this many of
#: the largest error one code step at one knot makes (the code step limits the floor: S), codes are moved one
#: step at a knot, or one up and its neighbour one down, in the :data:`DESCENT_WINDOW_S` before each of the
#: :data:`DESCENT_PEAKS` worst errors, each move played exactly, while the p-norm of the error falls (p of
#: :data:`DESCENT_EXPONENTS` in turn: from smooth to nearly the largest error, as the refinement's continuation),
#: within :data:`INTEGER_EVALUATIONS` plays from each start (bench/best_input.py: 4 000 reach the reference's
#: table on its S-like cases within 1.01×, 2 000 do not on stairs, draw A).
DESCENT_GATE = 10.0
#: There the real-valued codes are also rounded by an exact beam search keeping this many partial tables
#: (:func:`beam_round`), and the descent runs from both roundings.
BEAM_WIDTH = 4
DESCENT_WINDOW_S = 0.5
DESCENT_PEAKS = 4
DESCENT_EXPONENTS = (8.0, 32.0, 128.0)
INTEGER_EVALUATIONS = 4000
#: Knots ahead that the rounding looks at.
ROUNDING_HORIZON = 3
#: A stretch of knots counts as limiting where |e| is at least this fraction of the largest error.
STRETCH_FRACTION = 0.5
#: A step's linear programme stops after this many simplex iterations per knot (the bench's programmes need at
#: most 1.4, most under 1): a degenerate programme, which the dual simplex can cycle on for minutes, is dropped
#: like a failed one (the step shrinks, the polish is skipped) instead of stalling the solve; an iteration
#: count, not a time, so that a solve is the same on a loaded machine (``learn --resume`` replays solves bit for
#: bit).
LP_ITERATIONS_PER_KNOT = 4
#: Predicted floors above this MAER (percent) make a trajectory out of reach (``learn`` refuses it without --force).
OUT_OF_REACH_PERCENT = 50.0


#: Each cause of a limited stretch: (what it means, the same in at most 46 characters).
CAUSES = {
    "vmax": ("Vmax: the robot cannot follow even at full voltage", "Vmax: too far or too fast even at full voltage"),
    "friction": (
        "friction on the way back: at 0 V the robot sticks before it returns",
        "friction: at 0 V it cannot come back faster",
    ),
    "dead-zone": (
        "the dead zone: the robot sticks below the voltage that breaks it free",
        "dead zone: stuck below its breakaway voltage",
    ),
    "resolution": (
        "the output resolution (one code step) and the knot spacing",
        "resolution: one code step, the knot spacing",
    ),
    "trade-off": (
        "given up on purpose: the table leads or lags here to lower a limited stretch's error",
        "trade-off: spread from a limited stretch",
    ),
}


@dataclass(frozen=True)
class Stretch:
    """A stretch of the trial where the floor's error is large, and why (times in s, error in cm)."""

    start_s: float
    end_s: float
    max_error_cm: float
    cause: str  # "vmax" | "friction" | "dead-zone" | "resolution" | "trade-off"

    @property
    def words(self) -> str:
        return CAUSES[self.cause][0]

    @property
    def brief(self) -> str:
        """The cause in at most 46 characters (a console line)."""
        return CAUSES[self.cause][1]

    def to_dict(self) -> dict:
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "max_error_cm": self.max_error_cm,
            "cause": self.cause,
            "why": self.words,
        }


@dataclass
class BestInput:
    """The solver's answer.

    Attributes
    ----------
    codes : ndarray of int
        The LUT, one code per knot.
    volts : ndarray
        Its knot voltages, kV.
    x : ndarray
        The plant's displacement at the knots when the device plays it, cm.
    maer : float
        Its MAER, percent: the floor on this plant.
    continuous_maer : float
        The MAER of the best real-valued codes (before rounding), percent.
    stretches : list of Stretch
        Where the error is large and why.
    iterations : int
        Linearised minimax steps run.
    seconds : float
        Wall time of the solve.
    """

    codes: np.ndarray
    volts: np.ndarray
    x: np.ndarray
    maer: float
    continuous_maer: float
    stretches: list[Stretch] = field(default_factory=list)
    iterations: int = 0
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {
            "floor_maer_percent": self.maer,
            "continuous_maer_percent": self.continuous_maer,
            "iterations": self.iterations,
            "seconds": self.seconds,
            "stretches": [s.to_dict() for s in self.stretches],
            "codes": [int(c) for c in self.codes],
        }


# --------------------------------------------------------------------------- the pipeline on real-valued codes
def run_codes(plant: VoltagePlant, pb: Playback, codes: np.ndarray, integer: bool) -> PlantRun:
    """The plant's run for knot codes: exactly as the device plays integers, or the interpolation unrounded."""
    if integer:
        return pb.play(plant, np.asarray(codes, dtype=np.int64))
    return plant.run(pb.slot_volts(codes))


def inverse_codes(params: DEAParams, pb: Playback, y_d: np.ndarray) -> np.ndarray:
    """Real-valued knot codes from the model's inverse along ``y_d`` (cm at the knots), within ``[0, top]``."""
    n = y_d.size
    t_k = np.arange(n) / pb.knot_rate_hz
    t_s = np.arange((n - 1) * pb.steps + 1) * pb.dt_out
    spline = scipy.interpolate.CubicSpline(t_k, y_d)
    x, xd, xdd = spline(t_s), spline(t_s, 1), spline(t_s, 2)
    dt = pb.dt_out
    creep = np.zeros_like(x)
    for kh, ch in zip(params.spring_stiffness, params.dashpot_damping, strict=True):
        r = math.exp(-kh * dt / ch)
        drive = np.concatenate([[0.0], (1.0 - r) * (ch / kh) * np.diff(x) / dt])
        creep += kh * scipy.signal.lfilter([1.0], [1.0, -r], drive)  # x_h[j] = r x_h[j-1] + drive[j]
    spring = params.k * x + creep
    moving = np.abs(xd) > 1e-6
    force = params.mass_model * xdd + spring + params.zeta * np.sign(xd) * moving
    force = np.where(moving, force, np.clip(spring, 0.0, None))
    den = params.alpha * x + params.beta
    v2 = np.where(den > 0, np.clip(force, 0.0, None) / np.where(den > 0, den, 1.0), 0.0)
    volts = np.sqrt(v2[:: pb.steps])
    return np.clip(volts / pb.kv_per_code, 0.0, pb.top_code)


def _interval_sensitivities(plant: VoltagePlant, pb: Playback, run: PlantRun):
    """Over each knot interval ``i``: the state's sensitivity to the state at its start (``phi[i]``, 5×5) and
    to the codes of its two knots (``ga[i]``, ``gb[i]``), from the sensitivity equations (module docstring,
    step 3).  ``run`` must be at the output rate with one plant step per slot."""
    if plant.substeps != 1:
        raise ValueError("the Jacobian needs one plant step per output slot (output rate ≥ 1 kHz)")
    p = plant.params
    ad = np.array(plant._ad)
    bd = np.array(plant._bd)
    relax = np.array([*plant._relax, 1.0, 0.0])
    steps = pb.steps
    n_slots = run.x.size
    n = (n_slots - 1) // steps + 1
    m = n - 1  # knot intervals
    j_all = np.arange(m * steps).reshape(m, steps)
    x = run.x[j_all]
    volts = run.volts[j_all]
    w = volts**2
    den = p.alpha * x + p.beta
    push = den * w > 0.0
    coupling = np.where(push, p.alpha * w / p.mass_model, 0.0)
    gain_in = np.where(push & (volts < p.v_max), den * 2.0 * volts * pb.kv_per_code / p.mass_model, 0.0)
    stuck_next = np.append(run.stuck[1:], run.stuck[-1])[j_all]
    frozen = run.stuck[j_all] & stuck_next & (np.append(run.x[1:], run.x[-1])[j_all] == x)

    phi = np.broadcast_to(np.eye(5), (m, 5, 5)).copy()
    ga = np.zeros((m, 5))
    gb = np.zeros((m, 5))
    for s in range(steps):
        a = coupling[:, s]
        fz = frozen[:, s]
        g = gain_in[:, s]
        tau = s / steps
        for arr, kind in ((phi, "m"), (ga, "a"), (gb, "b")):
            if kind == "m":
                moved = ad @ arr + bd[None, :, None] * (a[:, None, None] * arr[:, 3:4, :])
                arr[:] = np.where(fz[:, None, None], arr * relax[None, :, None], moved)
            else:
                moved = arr @ ad.T + bd[None, :] * (a * arr[:, 3])[:, None]
                moved += bd[None, :] * (g * ((1.0 - tau) if kind == "a" else tau))[:, None]
                arr[:] = np.where(fz[:, None], arr * relax[None, :], moved)
    return phi, ga, gb


def jacobian(plant: VoltagePlant, pb: Playback, run: PlantRun) -> np.ndarray:
    """``∂x(knot k)/∂c_l`` (cm per code) of the run of real-valued codes, from the sensitivity equations.

    See the module docstring (step 3).  ``run`` must be at the output rate with one plant step per slot.
    """
    phi, ga, gb = _interval_sensitivities(plant, pb, run)
    m = phi.shape[0]
    n = m + 1
    jac = np.zeros((n, n))
    state = np.zeros((5, n))
    for i in range(m):
        hi = i + 2
        st = phi[i] @ state[:, :hi]
        st[:, i] += ga[i]
        st[:, i + 1] += gb[i]
        state[:, :hi] = st
        jac[i + 1, :hi] = st[3]
    return jac


def gradient(plant: VoltagePlant, pb: Playback, run: PlantRun, weight: np.ndarray) -> np.ndarray:
    """``Jᵀ·weight`` (per code) without forming ``J`` (:func:`jacobian`): the sensitivities chained backwards
    from the last knot (an adjoint), for a cost whose derivative by the knot displacements is ``weight``."""
    phi, ga, gb = _interval_sensitivities(plant, pb, run)
    m = phi.shape[0]
    w = np.asarray(weight, dtype=float)
    out = np.zeros(m + 1)
    mu = np.zeros(5)
    for k in range(m, 0, -1):  # mu_k = w_k e3 + phi[k]ᵀ mu_{k+1}
        mu = phi[k].T @ mu if k < m else mu
        mu[3] += w[k]
        out[k - 1] += mu @ ga[k - 1]
        out[k] += mu @ gb[k - 1]
    return out


# --------------------------------------------------------------------------- the solver
def minimax_step(jac: np.ndarray, e: np.ndarray, codes: np.ndarray, top: float, radius: float, rows: np.ndarray):
    """The linearised minimax step: ``δ`` minimising ``max_k |e_k − (J δ)_k|`` over ``rows``, each
    ``|δ_l| ≤ radius`` and ``0 ≤ c + δ ≤ top`` (a linear programme, HiGHS).  Returns ``(δ, predicted max)``,
    or ``None`` when the programme fails."""
    n = codes.size
    ja = scipy.sparse.csr_matrix(jac[rows])
    one = scipy.sparse.csr_matrix(-np.ones((rows.size, 1)))
    a_ub = scipy.sparse.vstack([scipy.sparse.hstack([-ja, one]), scipy.sparse.hstack([ja, one])]).tocsc()
    b_ub = np.concatenate([-e[rows], e[rows]])
    res = scipy.optimize.linprog(
        np.append(np.zeros(n), 1.0),
        A_ub=a_ub,
        b_ub=b_ub,
        bounds=_bounds(codes, top, radius, [(0.0, np.inf)]),
        method="highs",
        options={"maxiter": LP_ITERATIONS_PER_KNOT * n},
    )
    if res.status != 0 or res.x is None:
        return None
    return res.x[:n], float(res.x[-1])


def polish_step(jac: np.ndarray, e: np.ndarray, codes: np.ndarray, top: float, radius: float, cap: float):
    """The linearised step that lowers the mean error ``mean_k |e_k − (J δ)_k|`` while keeping every knot's
    within ``cap`` (cm): among the tables with the floor's largest error, one that tracks well elsewhere too.
    Jacobian entries below :data:`POLISH_DROP` of the largest are dropped for speed (the exact plant checks
    the step).
    Returns ``δ`` or ``None``."""
    n = codes.size
    ja = scipy.sparse.csr_matrix(np.where(np.abs(jac) > POLISH_DROP * np.abs(jac).max(), jac, 0.0))
    eye = scipy.sparse.identity(n, format="csr")
    # variables: δ (n), s (n);  |e − J δ| ≤ s ≤ cap
    a_ub = scipy.sparse.vstack([scipy.sparse.hstack([-ja, -eye]), scipy.sparse.hstack([ja, -eye])]).tocsc()
    b_ub = np.concatenate([-e, e])
    res = scipy.optimize.linprog(
        np.append(np.zeros(n), np.full(n, 1.0 / n)),
        A_ub=a_ub,
        b_ub=b_ub,
        bounds=_bounds(codes, top, radius, [(0.0, cap)] * n),
        method="highs-ds",
        options={"maxiter": LP_ITERATIONS_PER_KNOT * n},
    )
    if res.status != 0 or res.x is None:
        return None
    return res.x[:n]


def pnorm(e: np.ndarray, p: float) -> tuple[float, np.ndarray]:
    """``‖e‖_p`` and its derivative by ``e``, computed relative to ``max |e|`` so that a large ``p`` does not
    overflow; ``(0, 0)`` for an error of exactly zero."""
    e = np.asarray(e, dtype=float)
    top_e = float(np.max(np.abs(e)))
    if top_e <= 0:
        return 0.0, np.zeros_like(e)
    ratio = np.abs(e) / top_e
    total = float(np.sum(ratio**p))
    return top_e * total ** (1.0 / p), (ratio / total ** (1.0 / p)) ** (p - 1.0) * np.sign(e)


def pnorm_refine(plant, pb, y_d, codes, top, exponents=PNORM_EXPONENTS, evaluations=PNORM_EVALUATIONS):
    """Real-valued codes lowering the largest error by minimising the p-norm of the knot error (see
    :data:`PNORM_EXPONENTS`), the gradient by the adjoint (:func:`gradient`).  Returns
    ``(codes, run, largest error in cm)`` of the best point the exact plant scored, the start included."""
    start = np.clip(np.asarray(codes, dtype=float), 0.0, top)
    run = run_codes(plant, pb, start, False)
    best = (float(np.max(np.abs(y_d - pb.at_knots(run.x)))), start, run)
    left = int(evaluations)
    c = start
    scale = max(best[0], 1e-12)
    for stage, p in enumerate(exponents):
        if left <= 0:
            break
        budget = max(1, left // (len(exponents) - stage))  # the evaluations left, shared by the stages left

        def objective(cc, p=p):
            nonlocal best
            r = run_codes(plant, pb, cc, False)
            e = y_d - pb.at_knots(r.x)
            top_e = float(np.max(np.abs(e)))
            if top_e < best[0]:
                best = (top_e, cc.copy(), r)
            if top_e <= 0:
                return 0.0, np.zeros_like(cc)
            norm, weight = pnorm(e, p)
            # relative to the start's largest error: about 1, so that the optimiser's tolerances mean the same on
            # every trajectory (they stop nothing here: the evaluation budget does)
            return norm / scale, -gradient(plant, pb, r, weight) / scale

        res = scipy.optimize.minimize(
            objective, c, jac=True, method="L-BFGS-B", bounds=[(0.0, top)] * c.size,
            options={"maxfun": budget, "maxiter": budget, "ftol": 1e-12, "gtol": 1e-12},
        )  # fmt: skip
        left -= int(res.nfev)
        c = np.clip(res.x, 0.0, top)
    return best[1], best[2], best[0]


def _bounds(codes, top, radius, extra):
    lo = np.maximum(-radius, -codes)
    hi = np.minimum(radius, top - codes)
    return [*zip(lo, hi, strict=True), *extra]


def _round(codes, jac, e_cont, top):
    """Integer codes, each knot rounded in time order down or up by the error the Jacobian predicts next."""
    n = codes.size
    out = np.floor(codes)
    pred = e_cont.copy()  # predicted error after the roundings chosen so far
    for i in range(n):
        lo, hi = math.floor(codes[i]), math.ceil(codes[i])
        if lo == hi:
            out[i] = lo
            continue
        ahead = slice(i + 1, min(n, i + 1 + ROUNDING_HORIZON))
        col = jac[ahead, i]
        best = None
        for cand in (lo, hi):
            if cand < 0 or cand > top:
                continue
            trial = pred[ahead] - col * (cand - codes[i])
            score = float(np.max(np.abs(trial))) if trial.size else abs(cand - codes[i])
            if best is None or score < best[0]:
                best = (score, cand)
        out[i] = best[1]
        pred -= jac[:, i] * (out[i] - codes[i])
    return np.clip(out, 0, top).astype(np.int64)


def _integer_search(codes, jac, e, top, window, moves=INTEGER_MOVES):
    """Integer codes changed by ±1 at single knots, in the second before the worst errors, while the error the
    Jacobian predicts (``e − J δ``) has a smaller maximum; None when no move helps."""
    codes = codes.copy()
    pred = e.copy()
    changed = False
    for _ in range(moves):
        worst = float(np.max(np.abs(pred)))
        best = None
        for w in np.argsort(-np.abs(pred))[:3]:
            for k in range(max(0, int(w) - window), int(w) + 1):
                for step in (1, -1):
                    if not 0 <= codes[k] + step <= top:
                        continue
                    score = float(np.max(np.abs(pred - jac[:, k] * step)))
                    if score < worst - 1e-15 and (best is None or score < best[0]):
                        best = (score, k, step)
        if best is None:
            break
        _score, k, step = best
        codes[k] += step
        pred -= jac[:, k] * step
        changed = True
    return codes if changed else None


def integer_descent(plant, pb: Playback, y_d, codes, evaluations, exponents=DESCENT_EXPONENTS):
    """Integer codes improved on the exact pipeline alone: the move (one code step at one knot, or one up at a
    knot and one down at the next) that lowers the p-norm of the error most, among those in the
    :data:`DESCENT_WINDOW_S` before each of the :data:`DESCENT_PEAKS` largest errors, each played exactly, until
    none does or ``evaluations`` plays are spent; p runs through ``exponents``.  The p-norm moves along the
    plateaus of the largest error that single moves cannot lower.  Returns ``(codes, largest error cm, plays)``.
    """
    window = max(1, round(DESCENT_WINDOW_S * pb.knot_rate_hz))
    top = pb.top_code
    codes = np.asarray(codes, dtype=np.int64).copy()
    e = y_d - pb.at_knots(pb.play(plant, codes).x)
    best, best_codes = float(np.max(np.abs(e))), codes.copy()
    used = 0
    for p in exponents:
        scale = float(np.max(np.abs(e)))
        if scale <= 0:
            break
        current = float(np.sum((np.abs(e) / scale) ** p))
        while used < evaluations:
            peaks: list[int] = []
            for k in np.argsort(-np.abs(e)):
                if all(abs(int(k) - q) > window for q in peaks):
                    peaks.append(int(k))
                    if len(peaks) >= DESCENT_PEAKS:
                        break
            knots = sorted({j for k in peaks for j in range(max(0, k - window), k + 1)})
            move = None
            for j in knots:
                for d in (-1, 1):
                    for pair in (False, True):
                        if pair and j + 1 >= codes.size:
                            continue
                        cand = codes.copy()
                        cand[j] += d
                        if pair:
                            cand[j + 1] -= d
                        if cand[j] < 0 or cand[j] > top or (pair and not 0 <= cand[j + 1] <= top):
                            continue
                        used += 1
                        e_c = y_d - pb.at_knots(pb.play(plant, cand).x)
                        with np.errstate(over="ignore"):  # a much worse move scores inf: refused
                            score = float(np.sum((np.abs(e_c) / scale) ** p))
                        if score < current:
                            move, current, e_move = cand, score, e_c
            if move is None:
                break
            codes, e = move, e_move
            if (m := float(np.max(np.abs(e)))) < best:
                best, best_codes = m, codes.copy()
    return best_codes, best, used


def beam_round(plant, pb: Playback, y_d, codes, width=BEAM_WIDTH) -> np.ndarray:
    """Real-valued knot codes rounded in time order, each down or up, keeping the ``width`` partial tables whose
    largest error so far is smallest, each scored exactly (the table up to the knot, played: the displacement at
    a knot does not depend on later codes).  Each partial table's plant state is carried from knot to knot, so a
    knot costs one knot's slots per candidate, not the table's (without an analogue chain, whose filter state the
    device's pipeline does not carry: then each partial table is played whole)."""
    if pb.amplifier is not None:
        return _beam_round_whole(plant, pb, y_d, codes, width)
    top = pb.top_code
    steps = pb.steps
    ramp = np.arange(steps)  # slot_codes' interpolation within one knot, exact integers
    v_cap = plant.params.v_max  # what the plant's run clips its input to
    # a beam: (largest error so far, codes, plant state at its last knot)
    beams = [(0.0, np.zeros(0, dtype=np.int64), plant.rest())]
    for i in range(codes.size):
        scored = []
        for j, cand in _extensions([c for _w, c, _s in beams], codes[i], top):
            worst, _c, state = beams[j]
            if i == 0:
                x, after = 0.0, state  # knot 0: the robot at rest
            else:  # the slots from knot i-1 to knot i: the firmware's interpolation of the two codes
                a, d = int(cand[-2]), int(cand[-1]) - int(cand[-2])
                slots = a + np.sign(d) * ((abs(d) * ramp + steps // 2) // steps)
                after = plant.advance(np.minimum(slots * pb.kv_per_code, v_cap), state)
                x = float(after[0][3])
            scored.append((max(worst, abs(float(y_d[i]) - x)), cand, after))
        scored.sort(key=lambda z: z[0])
        beams = scored[:width]
    return beams[0][1]


def _extensions(partials: list[np.ndarray], code: float, top: int):
    """Each partial table of a beam extended by the code's floor and ceiling within ``[0, top]``, each distinct
    table once: ``(index of its partial, table)``, in the beam's order."""
    seen = set()
    for j, c in enumerate(partials):
        for v in sorted({math.floor(code), math.ceil(code)}):
            if not 0 <= v <= top:
                continue
            cand = np.append(c, np.int64(v))
            key = cand.tobytes()
            if key not in seen:
                seen.add(key)
                yield j, cand


def _beam_round_whole(plant, pb: Playback, y_d, codes, width=BEAM_WIDTH) -> np.ndarray:
    """:func:`beam_round` playing each partial table whole (a pipeline with an analogue chain)."""
    top = pb.top_code
    beams = [np.zeros(0, dtype=np.int64)]
    for i in range(codes.size):
        scored = []
        for _j, cand in _extensions(beams, codes[i], top):
            x = pb.at_knots(pb.play(plant, cand).x)[: i + 1]
            scored.append((float(np.max(np.abs(y_d[: i + 1] - x))), cand))
        scored.sort(key=lambda z: z[0])
        beams = [c for _s, c in scored[:width]]
    return beams[0]


def best_input(
    params: DEAParams,
    y_d: np.ndarray,
    playback: Playback,
    start: np.ndarray | None = None,
    max_iterations: int = MAX_ITERATIONS,
    tolerance: float = TOLERANCE,
    row_fraction: float = ROW_FRACTION,
    polish_steps: int = POLISH_STEPS,
    refine_evaluations: int = PNORM_EVALUATIONS,
    candidates: Sequence[np.ndarray] = (),
    integer_evaluations: int = INTEGER_EVALUATIONS,
) -> BestInput:
    """The LUT codes that track ``y_d`` (cm at the knots) best on the plant ``params`` through ``playback``.

    Parameters
    ----------
    params : DEAParams
        The plant (a nominal, an identified or a true one).
    y_d : ndarray
        Desired displacement at the knot times ``k / knot_rate_hz``, cm.
    playback : Playback
        The device's pipeline (knot and output rates, code step, top code).
    start : ndarray, optional
        Real-valued knot codes to start from (a previous solution: a warm
        start) where they track better than the model's inverse along
        ``y_d``, the default start.
    max_iterations : int
        Most linearised steps.
    tolerance : float
        Stop when a step is predicted to lower the largest error by less than
        this fraction of it.
    row_fraction : float
        Knots whose error is below this fraction of the largest are left out
        of a step's programme (each step is checked on every knot).
    polish_steps : int
        Linear programmes run after the minimax steps to lower the mean error
        within the largest (:data:`POLISH_STEPS`; a warm start from a polished
        table needs fewer).
    refine_evaluations : int
        Plant runs (with a Jacobian each) the p-norm refinement may use
        (:data:`PNORM_EVALUATIONS`; 0 skips it).
    integer_evaluations : int
        Exact plays the integer descent may use where the code step limits the floor
        (:data:`INTEGER_EVALUATIONS`; 0 skips it).
    candidates : sequence of ndarray, optional
        Integer code tables known on this plant (the tables a run played): each is played exactly, and the
        answer is the best of the solve's and theirs, so the floor is never reported above a table one has.
    """
    y_d = np.asarray(y_d, dtype=float)
    if y_d.ndim != 1 or y_d.size < 2:
        raise ValueError("y_d must hold at least two knots")
    key = None
    options = (max_iterations, tolerance, row_fraction, polish_steps, refine_evaluations, integer_evaluations)
    if start is None:  # the same cold problem twice (the floor, then a law's first trial) is solved once
        key = (repr(params), y_d.tobytes(), playback, *options)
        if key in _SOLVED:
            return _best_of(copy.deepcopy(_SOLVED[key]), params, y_d, playback, candidates)
    result = _solve(params, y_d, playback, start, *options)
    if key is not None:
        _SOLVED[key] = copy.deepcopy(result)
        while len(_SOLVED) > 4:
            _SOLVED.pop(next(iter(_SOLVED)))
    return _best_of(result, params, y_d, playback, candidates)


def _best_of(result: BestInput, params, y_d, pb: Playback, candidates) -> BestInput:
    """``result``, or the candidate table that plays better on the plant (exactly, as the device plays it)."""
    plant = None
    for cand in candidates:
        cand = np.asarray(cand)
        if cand.shape != y_d.shape:
            raise ValueError(f"a candidate table holds {cand.size} codes for {y_d.size} knots")
        ints = np.clip(np.round(cand), 0, pb.top_code).astype(np.int64)
        plant = plant or pb.plant(params)
        run = pb.play(plant, ints)
        x = pb.at_knots(run.x)
        score = maer(y_d, x)
        if score < result.maer:
            y_max = float(np.max(np.abs(y_d)))
            resolution_cm = float(np.max(np.abs(jacobian(plant, pb, run)).sum(axis=1)))
            result = replace(
                result,
                codes=ints,
                volts=ints * pb.kv_per_code,
                x=x,
                maer=score,
                continuous_maer=min(result.continuous_maer, 100.0 * float(np.max(np.abs(y_d - x))) / y_max),
                stretches=stretches(pb, y_d, ints, run, resolution_cm),
            )
    return result


_SOLVED: dict = {}


def _solve(
    params,
    y_d,
    playback,
    start,
    max_iterations,
    tolerance,
    row_fraction,
    polish_steps,
    refine_evaluations,
    integer_evaluations,
) -> BestInput:
    t0 = time.perf_counter()
    pb = playback
    plant = pb.plant(params)
    top = float(pb.top_code)

    def play(c, integer=False):
        run = run_codes(plant, pb, c, integer)
        return run, pb.at_knots(run.x)

    codes = inverse_codes(params, pb, y_d)
    run, x = play(codes)
    emax = float(np.max(np.abs(y_d - x)))
    if start is not None:  # a warm start, unless the model's inverse is already better (a start far off sticks)
        warm = np.clip(np.asarray(start, float), 0.0, top)
        run_w, x_w = play(warm)
        e_w = float(np.max(np.abs(y_d - x_w)))
        if e_w < emax:
            codes, run, x, emax = warm, run_w, x_w, e_w
    radius = START_RADIUS
    its = 0
    jac = jacobian(plant, pb, run)
    resolution_cm = float(np.max(np.abs(jac).sum(axis=1)))  # what one code step on every knot moves the robot
    while its < max_iterations and radius > MIN_RADIUS and emax > 0.1 * resolution_cm:
        e = y_d - x
        rows = np.flatnonzero(np.abs(e) >= row_fraction * emax)
        if rows.size > MAX_ROWS:  # neighbouring knots' errors move together: every other one, and the largest
            rows = np.union1d(rows[:: math.ceil(rows.size / MAX_ROWS)], [int(np.argmax(np.abs(e)))])
        its += 1
        step = minimax_step(jac, e, codes, top, radius, rows)
        if step is None:
            radius /= 4.0
            continue
        delta, predicted = step
        cand = codes + delta
        run_c, x_c = play(cand)
        e_c = float(np.max(np.abs(y_d - x_c)))
        if e_c < emax:
            gain = (emax - predicted) / emax
            codes, run, x, emax = cand, run_c, x_c, e_c
            radius *= 2.0
            if gain < tolerance:
                break
            jac = jacobian(plant, pb, run)
        else:
            radius /= 4.0
    if refine_evaluations > 0 and emax > 0.1 * resolution_cm:
        codes, run, e_r = pnorm_refine(plant, pb, y_d, codes, top, evaluations=refine_evaluations)
        if e_r < emax:
            x, emax = pb.at_knots(run.x), e_r
    cap = emax * (1.0 + POLISH_SLACK)
    mean = float(np.mean(np.abs(y_d - x)))
    for _ in range(polish_steps if emax > 0 else 0):
        jac = jacobian(plant, pb, run)
        delta = polish_step(jac, y_d - x, codes, top, max(radius, POLISH_RADIUS), cap)
        if delta is None:
            break
        cand = codes + delta
        run_c, x_c = play(cand)
        e_c = np.abs(y_d - x_c)
        if float(np.max(e_c)) <= cap * (1.0 + POLISH_SLACK) and float(np.mean(e_c)) < mean:
            codes, run, x, mean = cand, run_c, x_c, float(np.mean(e_c))
            emax = float(np.max(e_c))
    y_max = float(np.max(np.abs(y_d)))
    cont = 100.0 * emax / y_max if y_max > 0 else float("nan")
    jac = jacobian(plant, pb, run)
    ints = _round(codes, jac, y_d - x, pb.top_code)
    run_i, x_i = play(ints, integer=True)
    # rounding to nearest as a check: keep whichever the exact plant prefers
    near = np.clip(np.round(codes), 0, pb.top_code).astype(np.int64)
    run_n, x_n = play(near, integer=True)
    if np.max(np.abs(y_d - x_n)) < np.max(np.abs(y_d - x_i)):
        ints, run_i, x_i = near, run_n, x_n
    for _ in range(INTEGER_ROUNDS):  # codes moved one step where the Jacobian says the largest error falls
        cand = _integer_search(ints, jac, y_d - x_i, pb.top_code, pb.knot_rate_hz)
        if cand is None:
            break
        run_c, x_c = play(cand, integer=True)
        if not np.max(np.abs(y_d - x_c)) < np.max(np.abs(y_d - x_i)):
            break
        ints, run_i, x_i = cand, run_c, x_c
    if integer_evaluations > 0 and np.max(np.abs(y_d - x_i)) <= DESCENT_GATE * float(np.max(np.abs(jac))):
        # the code step limits the floor: descend on the exact pipeline from this rounding and from an exact beam
        # rounding of the real-valued codes (each finds minima the other misses), and keep the better
        for start in (ints, beam_round(plant, pb, y_d, codes)):
            cand, e_c, _plays = integer_descent(plant, pb, y_d, start, integer_evaluations)
            if e_c < np.max(np.abs(y_d - x_i)):
                ints = cand
                run_i = pb.play(plant, ints)
                x_i = pb.at_knots(run_i.x)
    result = BestInput(
        codes=ints,
        volts=ints * pb.kv_per_code,
        x=x_i,
        maer=maer(y_d, x_i),
        continuous_maer=cont,
        iterations=its,
    )
    result.stretches = stretches(pb, y_d, ints, run_i, resolution_cm)
    result.seconds = time.perf_counter() - t0
    return result


# --------------------------------------------------------------------------- why the floor is what it is
def stretches(pb: Playback, y_d: np.ndarray, codes: np.ndarray, run: PlantRun, resolution_cm: float) -> list[Stretch]:
    """The stretches of knots whose error is at least :data:`STRETCH_FRACTION` of the largest, each with its cause.

    Causes, by what the plant does on the stretch: the robot behind the
    reference with its knots at the top code (``vmax``); ahead of it with the
    voltage at 0 (``friction``: it cannot come back faster); behind it,
    stuck, with a voltage between 0 and the one that breaks it free
    (``dead-zone``); an error within ``resolution_cm`` (what one code step on
    every knot moves the robot) is ``resolution`` whatever the plant does
    there; any other is a
    ``trade-off``: a minimax optimum spreads the error of its limited
    stretches over the knots that can carry it.
    """
    x = pb.at_knots(run.x)
    e = y_d - x
    emax = float(np.max(np.abs(e)))
    if emax <= 0:
        return []
    big = np.abs(e) >= STRETCH_FRACTION * emax
    sign = np.sign(e)
    stuck = pb.at_knots(run.stuck)
    lookback = pb.knot_rate_hz  # a knot held at Vmax up to 1 s before a stretch still explains its lag
    out = []
    k = 0
    n = e.size
    while k < n:
        if not big[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and big[j + 1] and sign[j + 1] == sign[k]:
            j += 1
        worst = float(np.max(np.abs(e[k : j + 1])))
        behind = sign[k] > 0
        at_top = bool(np.any(codes[max(0, k - lookback) : j + 1] >= pb.top_code))
        at_zero = bool(np.any(codes[max(0, k - 1) : j + 1] == 0))
        dead = np.mean(stuck[k : j + 1] & (codes[k : j + 1] > 0)) >= 0.5
        if worst <= resolution_cm:  # one code step everywhere would move it more: nothing else limits it
            cause = "resolution"
        elif behind and at_top:
            cause = "vmax"
        elif not behind and at_zero:
            cause = "friction"
        elif behind and dead:
            cause = "dead-zone"
        else:
            cause = "trade-off"
        out.append(Stretch(k / pb.knot_rate_hz, j / pb.knot_rate_hz, worst, cause))
        k = j + 1
    return merge(out)


def merge(items: list[Stretch], gap_s: float = 0.5) -> list[Stretch]:
    """Neighbouring stretches of the same cause, less than ``gap_s`` apart, as one."""
    out: list[Stretch] = []
    for s in items:
        if out and out[-1].cause == s.cause and s.start_s - out[-1].end_s <= gap_s:
            last = out[-1]
            out[-1] = Stretch(last.start_s, s.end_s, max(last.max_error_cm, s.max_error_cm), s.cause)
        else:
            out.append(s)
    return out


def describe(result: BestInput, plant_label: str, limit: int = 3) -> list[str]:
    """Lines for a console: the floor, its biggest stretches and why, and the caveat that it is the model's."""
    lines = [
        f"predicted floor {result.maer:.3f} % MAER on plant {plant_label} (the best any table can do there; "
        "only as true as the plant: a real robot's friction or creep moves it)"
    ]
    for s in sorted(result.stretches, key=lambda s: -s.max_error_cm)[:limit]:
        lines.append(f"  {s.start_s:6.2f}–{s.end_s:6.2f} s  error up to {s.max_error_cm:.4f} cm: {s.words}")
    return lines
