"""The nonlinear, voltage-driven DEA plant (paper eq. 3a–5).

::

    m̃ ẍ = −k x − Σ k_h x_h + F_active − ζ·sign(ẋ)        (3a, 3b)
    k_h x_h = c_h (ẋ − ẋ_h),  h = 1, 2, 3                   (3c)
    F_active = max((α x + β) V², 0)                         (5)

The voltage is held constant over each sample (zero-order hold, as the
firmware's lookup-table playback does) and clamped to ``[0, v_max]``, the
amplifier's range.

**Coulomb friction and standing still.**  ``sign(ẋ)`` alone would make the
robot chatter around ẋ = 0.  The plant instead sticks: while the robot is at
rest it stays at rest as long as the net spring-plus-actuator force is at
most ζ in magnitude (the Maxwell springs keep relaxing meanwhile, which is
how creep can later break it loose); when the force exceeds ζ it slides,
with friction opposing the motion; when the velocity would reverse within a
step, the robot stops there and the stick test runs again.

**Integration.**  Each internal step applies the exact zero-order-hold
solution of the linear part (eq. 10–11) to the input ``(F_active − ζ s)/m̃``
evaluated at the start of the step.  The only approximation is that the
displacement dependence of ``F_active`` (the α·x·V² term) is frozen over a
step; with the default internal step of at most 1 ms its effect is below
1e-3 of the response (tested against an adaptive ODE solver).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

from host_ilc.robot import plant_kernel
from host_ilc.robot.model import StateSpace
from host_ilc.robot.params import DEAParams

#: Longest internal integration step in s.
MAX_INTERNAL_STEP = 1e-3


@dataclass(frozen=True)
class PlantRun:
    """What one trial of the voltage-driven plant produced.

    Attributes
    ----------
    x : ndarray
        Displacement in cm at each sample, before that sample's voltage acts.
    xdot : ndarray
        Velocity in cm/s at each sample.
    volts : ndarray
        The voltage actually applied (kV), after clamping to [0, v_max].
    force : ndarray
        F_active in N at each sample.
    stuck : ndarray of bool
        Whether the robot was standing still (static friction) at each sample.
    """

    x: np.ndarray
    xdot: np.ndarray
    volts: np.ndarray
    force: np.ndarray
    stuck: np.ndarray


class VoltagePlant:
    """The voltage-driven plant of one parameter set.

    Parameters
    ----------
    params : DEAParams
        Validated parameters; :meth:`DEAParams.check_voltage_drive` is run
        here and raises, in plain words, if they cannot be driven with voltage.
    dt : float
        Sample time of the voltage input in s.
    max_step : float
        Longest internal integration step in s.
    require_drivable : bool
        Refuse parameters without a stable operating point up to ``v_max``
        (default).  Simulations of a *true* plant drawn with a mismatch pass
        False: such a robot exists, and driving it near its pull-in voltage
        is exactly what a robust law must survive.
    """

    def __init__(
        self, params: DEAParams, dt: float, max_step: float = MAX_INTERNAL_STEP, require_drivable: bool = True
    ):
        if require_drivable:
            params.check_voltage_drive()
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"sample time dt = {dt!r} s must be positive")
        self.params = params
        self.dt = float(dt)
        self.substeps = max(1, math.ceil(self.dt / max_step - 1e-9))
        h = self.dt / self.substeps
        disc = StateSpace.from_params(params).discretize(h)
        self._ad = tuple(tuple(float(v) for v in row) for row in disc.Ad)
        self._bd = tuple(float(v) for v in disc.Bd)
        self._relax = tuple(
            math.exp(-kh * h / ch) for kh, ch in zip(params.spring_stiffness, params.dashpot_damping, strict=True)
        )

    def run(self, volts: np.ndarray) -> PlantRun:
        """Play a voltage sequence (kV, one value per sample) from rest.

        Runs the compiled loop (:mod:`host_ilc.robot.plant_kernel`) where the host has a C compiler, else
        the Python loop below; both give the same doubles."""
        return self.run_from(volts, self.rest())[0]

    def rest(self) -> tuple[tuple[float, ...], bool]:
        """The state at rest: ``(x1, x2, x3, x, ẋ)`` all 0, held by friction where there is any."""
        return (0.0, 0.0, 0.0, 0.0, 0.0), self.params.zeta > 0

    def run_from(self, volts: np.ndarray, start) -> tuple[PlantRun, tuple[tuple[float, ...], bool]]:
        """Play a voltage sequence (kV, one value per sample) from the state ``start`` (:meth:`rest`, or the end
        state of an earlier run); the run and the state after its last sample.  Runs split anywhere give the
        same doubles as one run."""
        p = self.params
        v_cmd = np.ascontiguousarray(np.clip(np.nan_to_num(np.asarray(volts, dtype=float), nan=0.0), 0.0, p.v_max))
        lib = plant_kernel.load()
        if lib is not None:
            return self._run_compiled(lib, v_cmd, start)
        return self._run_python(v_cmd, start)

    def advance(self, volts: np.ndarray, start) -> tuple[np.ndarray, bool]:
        """The state after playing ``volts`` (kV per sample, already within ``[0, v_max]``) from ``start`` (as
        :meth:`run_from` gives it, or its own answer): :meth:`run_from`'s end state, without the run, for a solver
        that scores many short continuations (``state[3]`` is the displacement, cm)."""
        lib = plant_kernel.load()
        if lib is None:
            _run, (state, stuck) = self._run_python(np.asarray(volts, dtype=float), start)
            return np.array(state), stuck
        self._constants_of()
        n = volts.shape[0]
        buf = getattr(self, "_buf", None)
        if buf is None or buf[0].shape[0] < n:
            buf = self._buf = (np.empty(n), np.empty(n), np.empty(n), np.empty(n, dtype=np.uint8))
        state = np.array(start[0], dtype=float)
        stuck = ctypes.c_int(1 if start[1] else 0)
        self._call(lib, np.ascontiguousarray(volts, dtype=float), n, state, stuck, buf)
        return state, bool(stuck.value)

    def _constants_of(self) -> tuple[np.ndarray, ...]:
        """The compiled loop's constants, once per plant (a solver runs many)."""
        if getattr(self, "_constants", None) is None:
            p = self.params
            self._constants = tuple(
                np.ascontiguousarray(a, dtype=float)
                for a in (
                    self._ad,
                    self._bd,
                    self._relax,
                    [p.k, p.k1, p.k2, p.k3, p.alpha, p.beta, p.zeta, p.mass_model],
                )
            )
        return self._constants

    def _call(self, lib, v_cmd, n, state, stuck, out) -> None:
        dp = ctypes.POINTER(ctypes.c_double)
        ad, bd, relax, par = self._constants_of()
        out_x, out_v, out_f, out_s = out
        lib.hilc_plant_run(
            v_cmd.ctypes.data_as(dp), n, self.substeps, ad.ctypes.data_as(dp), bd.ctypes.data_as(dp),
            relax.ctypes.data_as(dp), par.ctypes.data_as(dp), state.ctypes.data_as(dp), ctypes.byref(stuck),
            out_x.ctypes.data_as(dp), out_v.ctypes.data_as(dp), out_f.ctypes.data_as(dp),
            out_s.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)),
        )  # fmt: skip

    def _run_compiled(self, lib, v_cmd: np.ndarray, start) -> tuple[PlantRun, tuple[tuple[float, ...], bool]]:
        n = v_cmd.shape[0]
        out = (np.empty(n), np.empty(n), np.empty(n), np.empty(n, dtype=np.uint8))
        state = np.array(start[0], dtype=float)
        stuck = ctypes.c_int(1 if start[1] else 0)
        self._call(lib, v_cmd, n, state, stuck, out)
        out_x, out_v, out_f, out_s = out
        return PlantRun(out_x, out_v, v_cmd, out_f, out_s.astype(bool)), (tuple(state.tolist()), bool(stuck.value))

    def _run_python(self, v_cmd: np.ndarray, start) -> tuple[PlantRun, tuple[tuple[float, ...], bool]]:
        p = self.params
        n = v_cmd.shape[0]
        out_x = np.empty(n)
        out_v = np.empty(n)
        out_f = np.empty(n)
        out_s = np.empty(n, dtype=bool)
        (
            (a00, a01, a02, a03, a04),
            (a10, a11, a12, a13, a14),
            (a20, a21, a22, a23, a24),
            (
                a30,
                a31,
                a32,
                a33,
                a34,
            ),
            (a40, a41, a42, a43, a44),
        ) = self._ad
        b0, b1, b2, b3, b4 = self._bd
        r1, r2, r3 = self._relax
        k, k1, k2, k3 = p.k, p.k1, p.k2, p.k3
        alpha, beta, zeta, mass = p.alpha, p.beta, p.zeta, p.mass_model
        friction = zeta > 0
        sub = self.substeps
        (x1, x2, x3, x, v), stuck = start
        stuck = bool(stuck)
        for j in range(n):
            vv = float(v_cmd[j])
            v2 = vv * vv
            fa = (alpha * x + beta) * v2
            out_x[j] = x
            out_v[j] = v
            out_f[j] = fa if fa > 0.0 else 0.0
            out_s[j] = stuck
            for _ in range(sub):
                fa = (alpha * x + beta) * v2
                if fa < 0.0:
                    fa = 0.0
                if stuck:
                    fnet = fa - k * x - k1 * x1 - k2 * x2 - k3 * x3
                    if -zeta <= fnet <= zeta:
                        x1 *= r1
                        x2 *= r2
                        x3 *= r3
                        continue
                    s = 1.0 if fnet > 0.0 else -1.0
                    stuck = False
                elif friction:
                    s = 1.0 if v > 0.0 else -1.0
                else:
                    s = 0.0
                u = (fa - zeta * s) / mass
                n0 = a00 * x1 + a01 * x2 + a02 * x3 + a03 * x + a04 * v + b0 * u
                n1 = a10 * x1 + a11 * x2 + a12 * x3 + a13 * x + a14 * v + b1 * u
                n2 = a20 * x1 + a21 * x2 + a22 * x3 + a23 * x + a24 * v + b2 * u
                n3 = a30 * x1 + a31 * x2 + a32 * x3 + a33 * x + a34 * v + b3 * u
                n4 = a40 * x1 + a41 * x2 + a42 * x3 + a43 * x + a44 * v + b4 * u
                x1, x2, x3, x, v = n0, n1, n2, n3, n4
                if friction and v * s < 0.0:
                    v = 0.0
                    stuck = True
        return PlantRun(out_x, out_v, v_cmd, out_f, out_s), ((x1, x2, x3, x, v), stuck)


def measured_velocity(x: np.ndarray, dt: float) -> np.ndarray:
    """Velocity (cm/s) estimated from measured displacement (cm), as a lab would.

    Central differences inside the trial, second-order one-sided differences
    at its two ends (exact for a quadratic everywhere).
    """
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, edge_order=2 if x.size >= 3 else 1)
