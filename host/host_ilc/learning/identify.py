"""System identification: fit the knowledge-based DEA model to recorded voltage and displacement.

Pure functions of arrays (the trials are recorded by :mod:`host_ilc.lab.trial`).
The model is :class:`~host_ilc.robot.plant.VoltagePlant`: eq. 5's force
``(α·x + β)·V²`` against the spring ``k``, three Maxwell creep elements
``(k_h, c_h)``, the mass ``m̃`` and Coulomb friction ``ζ``.  The voltage is
what the firmware played: the LUT's knots, linearly interpolated, simulated
on a grid of ``sim_dt`` seconds and sampled at the knots.

Fit: bounded nonlinear least squares (:func:`scipy.optimize.least_squares`)
on the logarithms of the free parameters (so each stays positive, within
a factor :data:`BOUND_FACTOR` of its start), from several starts, keeping
the best.  The creep time constants keep their order
``c1/k1 < c2/k2 < c3/k3`` exactly: the three Maxwell elements act in
parallel, so relabelling them by time constant leaves the motion unchanged,
and every evaluation does so (a fixed element may thereby change its label
if a free one's time constant crosses it).  Quality: fit % as MATLAB's
``compare`` reports it, ``100·(1 − ‖y − ŷ‖ / ‖y − mean(y)‖)``, on the
estimation and on separate validation records.  Uncertainty: the
covariance ``s²·(JᵀJ)⁻¹`` of the log-parameters at the optimum
(``s²`` the residual variance), reported as a relative standard deviation.

Not identifiable from displacement and voltage alone: the overall force
scale.  Multiplying every force parameter (m, ζ, k, α, β, k_h, c_h) by the
same factor leaves the motion unchanged, so at least one of them must be
fixed; host-ilc fixes the mass, which a lab weighs.  A creep element whose
time constant is much longer than the record (k3/c3: 300 s in the default
robot) acts as a plain damper there, so its spring is not identifiable
either; it is fixed by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from host_ilc.errors import HostILCError
from host_ilc.learning.metrics import noise_sigma
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant

FITTABLE = ("m", "zeta", "k", "alpha", "beta", "k1", "c1", "k2", "c2", "k3", "c3")
#: Free by default (see the module docstring for why m and k3 are fixed).
DEFAULT_FREE = ("zeta", "alpha", "beta", "k2", "c2")
#: Each free parameter stays within this factor of its starting value.
BOUND_FACTOR = 20.0
#: A free parameter whose relative standard deviation exceeds this is reported as not identifiable.
MAX_REL_STD = 0.5
#: Shortest record accepted, s, and fewest samples.
MIN_DURATION_S = 2.0
MIN_SAMPLES = 50


class IdentificationError(HostILCError, ValueError):
    """Data or settings that cannot identify the requested parameters (the message says why and what to do)."""


@dataclass
class Record:
    """One recorded trial: sample times ``t`` (s) with the measured displacement ``y`` (cm), and the voltage
    played (kV) at the knot times ``t_volts`` (the firmware interpolates linearly between them; by default
    the sample times are the knots)."""

    t: np.ndarray
    volts: np.ndarray
    y: np.ndarray
    name: str = "record"
    t_volts: np.ndarray | None = None

    @property
    def knots(self) -> np.ndarray:
        return self.t if self.t_volts is None else self.t_volts

    def check(self, v_max: float, allow_vmax: bool = False) -> None:
        """Refuse a record that cannot be fitted (the message names it and says why); ``allow_vmax`` accepts
        knots at Vmax, for records whose voltage is the one played (a learning law's trials), not a command
        the amplifier may have clipped."""
        t, v, y, tk = (np.asarray(a, dtype=float) for a in (self.t, self.volts, self.y, self.knots))
        if t.ndim != 1 or y.ndim != 1 or tk.ndim != 1 or v.ndim != 1:
            raise IdentificationError(f"{self.name}: time, voltage and displacement must be one-dimensional")
        if t.shape != y.shape or tk.shape != v.shape:
            raise IdentificationError(f"{self.name}: time, voltage and displacement differ in length")
        short = (
            f"{self.name}: too short ({t.size} samples); record at least {MIN_DURATION_S:g} s and {MIN_SAMPLES} "
            "samples (the paper's sweep runs 0.2 to 1 Hz: 30 s or more)"
        )
        if t.size < MIN_SAMPLES or tk.size < 2:
            raise IdentificationError(short)
        for what, a, times in (("time", t, t), ("displacement", y, t), ("voltage", v, tk), ("knot time", tk, tk)):
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                i = int(bad[0])
                at = f"t = {times[i]:.3f} s" if np.isfinite(times[i]) else f"sample {i}"
                raise IdentificationError(
                    f"{self.name}: {what} is not finite at {at}; remove or repeat the trial (lost markers?)"
                )
        if t[-1] - t[0] < MIN_DURATION_S:
            raise IdentificationError(short.replace(" samples)", f" samples over {t[-1] - t[0]:.2f} s)"))
        for what, a in (("time", t), ("knot time", tk)):
            if np.any(np.diff(a) <= 0):
                i = int(np.flatnonzero(np.diff(a) <= 0)[0])
                raise IdentificationError(f"{self.name}: {what} does not increase at t = {a[i + 1]:.4f} s")
        at_max = np.count_nonzero(v >= v_max - 1e-9)
        if at_max > 0.05 * v.size and not allow_vmax:
            raise IdentificationError(
                f"{self.name}: the voltage is saturated at Vmax = {v_max:g} kV for {100 * at_max / v.size:.0f} % of the "
                "record; the model cannot be told apart from the clamp there. Lower the amplitude or the offset"
            )
        if np.ptp(y) <= 0:
            raise IdentificationError(f"{self.name}: the displacement never changes; check the measurement")


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """MATLAB ``compare``'s fit: ``100·(1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`` (100 is perfect, may be negative)."""
    y = np.asarray(y, dtype=float)
    spread = float(np.linalg.norm(y - y.mean()))
    if spread == 0:
        raise IdentificationError("fit % is undefined for a constant displacement")
    return 100.0 * (1.0 - float(np.linalg.norm(y - np.asarray(yhat, dtype=float))) / spread)


def model_output(params: DEAParams, rec: Record, sim_dt: float = 0.005) -> np.ndarray:
    """The model's displacement (cm) at the record's times, for the voltage it played (linear between knots)."""
    t = np.asarray(rec.t, dtype=float)
    knots = np.asarray(rec.knots, dtype=float)
    n = int(math.floor((max(t[-1], knots[-1]) - knots[0]) / sim_dt + 1e-9)) + 2
    grid = knots[0] + np.arange(n) * sim_dt
    volts = np.interp(grid, knots, rec.volts)
    run = VoltagePlant(params, sim_dt, max_step=sim_dt, require_drivable=False).run(volts)
    return np.interp(t, grid, run.x)


@dataclass
class FitResult:
    """An identified plant and how good it is."""

    params: DEAParams
    free: tuple[str, ...]
    rel_std: dict[str, float]
    fit_estimation: dict[str, float]
    fit_validation: dict[str, float] = field(default_factory=dict)
    starts: int = 1
    nfev: int = 0
    cost: float = 0.0
    converged: bool = True
    #: The data's information about the free log-parameters at the optimum, per unit noise variance: ``JᵀJ``
    #: (cm², ``J`` the records' displacement per unit change of each free parameter's logarithm); ``information
    #: / σ²`` is the Gauss-Newton Hessian of the records' χ² (a learning law's Bayes factor needs it)
    information: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {
            "free": list(self.free),
            "params": {k: getattr(self.params, k) for k in FITTABLE},
            "rel_std_percent": {k: 100 * v for k, v in self.rel_std.items()},
            "fit_estimation_percent": self.fit_estimation,
            "fit_validation_percent": self.fit_validation,
            "starts": self.starts,
            "nfev": self.nfev,
            "converged": self.converged,
        }


def parse_free(text: str | None) -> tuple[str, ...]:
    """``--free k,alpha,…`` as a tuple, checked against :data:`FITTABLE`."""
    if text is None:
        return DEFAULT_FREE
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in FITTABLE]
    if unknown or not names:
        raise IdentificationError(
            f"--free {text!r}: {'unknown parameter ' + repr(unknown[0]) if unknown else 'name at least one'}; "
            f"choose from {', '.join(FITTABLE)}"
        )
    if len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise IdentificationError(f"--free {text!r}: {twice!r} is named twice; name each parameter once")
    force = {"m", "zeta", "k", "alpha", "beta", "k1", "c1", "k2", "c2", "k3", "c3"}
    if force <= set(names):
        raise IdentificationError(
            "--free: every force parameter is free, but their common scale cannot be identified from displacement "
            "and voltage (scaling them all together leaves the motion unchanged). Fix one: weigh the robot and "
            "leave m out of --free"
        )
    return names


def fit(
    records: list[Record],
    base: DEAParams,
    free: tuple[str, ...] = DEFAULT_FREE,
    validation: list[Record] | None = None,
    starts: int = 4,
    sim_dt: float = 0.005,
    seed: int = 0,
    v_max: float | None = None,
    allow_vmax: bool = False,
    drop_weak: bool = False,
    prior_rel: float | None = None,
    warm: DEAParams | None = None,
    max_nfev: int | None = None,
) -> FitResult:
    """Fit the free parameters of ``base`` to the estimation ``records`` (see the module docstring).

    ``drop_weak`` fits again without the parameters the data does not determine (at the edge of their range
    or too uncertain), keeping them at ``base``'s values, instead of raising (a learning law's refit, whose
    trials excite what they excite); it raises only when no free parameter is left.

    ``prior_rel`` makes the fit a maximum a posteriori estimate: each free parameter's logarithm gets a
    Gaussian prior about ``base``'s value with standard deviation ``log(1 + prior_rel)`` (0.2: base is known
    to about ±20 %), weighed against the data by the records' noise (:func:`~host_ilc.learning.metrics.
    noise_sigma`).  A parameter the data barely determines then stays near ``base`` instead of wandering,
    and none is refused as weak.  ``warm`` starts the search there (a previous estimate) instead of at
    ``base``.  ``max_nfev`` caps each start's model evaluations (default 60 per free parameter and one): a
    learning law's warm refit, which the next trial's refit continues, needs far fewer.

    Raises
    ------
    IdentificationError
        Bad records, or a free parameter the data cannot determine (relative
        standard deviation above :data:`MAX_REL_STD`): the message names it
        and says to use a richer excitation or to fix it.
    """
    if not records:
        raise IdentificationError("no estimation records to fit")
    ceiling = base.v_max if v_max is None else min(v_max, base.v_max)  # the highest voltage the device can play
    for rec in [*records, *(validation or [])]:
        rec.check(ceiling, allow_vmax)
    free = tuple(free)
    start = np.log([getattr(base, k) for k in free])
    lo, hi = start - math.log(BOUND_FACTOR), start + math.log(BOUND_FACTOR)
    scale = max(float(np.std(np.concatenate([r.y for r in records]))), 1e-6)
    n_data = sum(r.y.size for r in records)
    if prior_rel is not None:
        if not (prior_rel > 0 and math.isfinite(prior_rel)):
            raise IdentificationError(f"prior_rel {prior_rel!r} must be a positive fraction, e.g. 0.2")
        noise = max(float(np.median([noise_sigma(r.y) for r in records])), 1e-3 * scale)
        prior_w = (noise / scale) / math.log(1.0 + prior_rel)
    z_warm = start if warm is None else np.clip(np.log([getattr(warm, k) for k in free]), lo + 1e-9, hi - 1e-9)

    def relabelled(z) -> tuple[DEAParams, dict[int, int]]:
        """The parameters for ``z`` and where each creep element's label went (old index -> new index)."""
        values = {k: getattr(base, k) for k in FITTABLE}
        values.update({k: float(math.exp(v)) for k, v in zip(free, z, strict=True)})
        # the three Maxwell elements act in parallel: relabelling them by time constant leaves the motion
        # unchanged and keeps c1/k1 < c2/k2 < c3/k3 (equal constants are split by a hair)
        order = sorted((1, 2, 3), key=lambda h: (values[f"c{h}"] / values[f"k{h}"], h))
        pairs = [(values[f"k{h}"], values[f"c{h}"] / values[f"k{h}"]) for h in order]
        for h, (kh, tau) in enumerate(pairs, start=1):
            values[f"k{h}"], values[f"c{h}"] = kh, tau * (1.0 + 1e-9 * h) * kh
        return base.replace(**values, name="identified"), {old: new for new, old in enumerate(order, start=1)}

    def params_of(z) -> DEAParams:
        return relabelled(z)[0]

    def residual(z) -> np.ndarray:
        try:
            p = params_of(z)
        except HostILCError:
            return np.full(n_data + (0 if prior_rel is None else len(free)), 1e3)
        res = np.concatenate([(model_output(p, r, sim_dt) - r.y) / scale for r in records])
        if prior_rel is not None:
            res = np.concatenate([res, prior_w * (z - start)])
        return np.where(np.isfinite(res), res, 1e3)

    rng = np.random.default_rng(seed)
    best = None
    nfev = 0
    for i in range(starts):
        z0 = z_warm if i == 0 else np.clip(start + rng.uniform(-0.7, 0.7, start.size), lo + 1e-9, hi - 1e-9)
        cap = 60 * (start.size + 1) if max_nfev is None else int(max_nfev)
        sol = least_squares(residual, z0, bounds=(lo, hi), x_scale=1.0, diff_step=1e-3, max_nfev=cap)
        nfev += sol.nfev
        if best is None or sol.cost < best.cost:
            best = sol
    p, moved = relabelled(best.x)
    jac = best.jac if prior_rel is not None else best.jac[:n_data]  # a prior's rows count as information
    dof = max(n_data - len(free), 1)
    s2 = float(np.sum(best.fun[:n_data] ** 2)) / dof
    # pseudo-inverse: a direction the data does not determine shows up as a huge or non-positive variance
    var = np.diag(s2 * np.linalg.pinv(jac.T @ jac))
    rel = np.where(var > 0, np.sqrt(np.abs(var)), np.inf)
    at_bound = [k for k, z, a, b in zip(free, best.x, lo, hi, strict=True) if min(z - a, b - z) < 1e-3]
    weak_now = [k for k, r in zip(free, rel, strict=True) if not r <= MAX_REL_STD and prior_rel is None]
    if drop_weak and (at_bound or weak_now) and len(set(at_bound + weak_now)) < len(free):
        keep = tuple(k for k in free if k not in at_bound and k not in weak_now)
        return fit(
            records,
            base,
            keep,
            validation,
            starts,
            sim_dt,
            seed,
            v_max,
            allow_vmax,
            drop_weak,
            prior_rel,
            warm,
            max_nfev,
        )
    if at_bound:
        raise IdentificationError(
            f"the fit pushed {', '.join(at_bound)} to the edge of its range (×{BOUND_FACTOR:g} of the start): the "
            "starting plant is far off or the data does not determine it. Start from a closer plant (--plant) or "
            f"fix {'it' if len(at_bound) == 1 else 'them'} (leave {', '.join(at_bound)} out of --free)"
        )

    def label(name: str) -> str:  # where a creep parameter ended up after relabelling
        return f"{name[0]}{moved[int(name[1])]}" if name[0] in "kc" and name[1:] in ("1", "2", "3") else name

    free_out = tuple(label(k) for k in free)
    rel_std = {label(k): float(v) for k, v in zip(free, rel, strict=True)}
    free = free_out
    weak = [k for k in free if not rel_std[k] <= MAX_REL_STD and prior_rel is None]
    if weak:
        detail = ", ".join(f"{k} (±{100 * rel_std[k]:.0f} %)" if math.isfinite(rel_std[k]) else k for k in weak)
        raise IdentificationError(
            f"the excitation is too weak to identify {detail}: the records barely depend on "
            f"{'it' if len(weak) == 1 else 'them'}. Use the sweep (--signal sweep) with a larger amplitude or a longer "
            f"record, or fix {'it' if len(weak) == 1 else 'them'} (leave {', '.join(weak)} out of --free)"
        )
    names = _unique([r.name for r in [*records, *(validation or [])]])
    fits = [fit_percent(r.y, model_output(p, r, sim_dt)) for r in [*records, *(validation or [])]]
    est = dict(zip(names[: len(records)], fits[: len(records)], strict=True))
    val = dict(zip(names[len(records) :], fits[len(records) :], strict=True))
    info = (best.jac[:n_data] * scale).T @ (best.jac[:n_data] * scale)
    return FitResult(p, free, rel_std, est, val, starts, nfev, float(best.cost), converged=bool(best.status > 0),
                     information=info)  # fmt: skip


def _unique(names: list[str]) -> list[str]:
    """Names made unique by a counter where they repeat (three records of the same sweep)."""
    out = []
    for i, n in enumerate(names):
        out.append(f"{n} #{names[: i + 1].count(n)}" if names.count(n) > 1 else n)
    return out
