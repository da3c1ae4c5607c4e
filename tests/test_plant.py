"""Tests of the nonlinear voltage-driven plant (paper eq. 3a-5) and measured_velocity.

References are computed independently: scipy's solve_ivp on the full
nonlinear ODE, closed-form static equilibria of eq. 3a-5, and creep time
constants from the zeros of the quasi-static compliance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P
from scipy.integrate import solve_ivp

from host_ilc.errors import ParameterError, VoltageDriveError
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import MAX_INTERNAL_STEP, PlantRun, VoltagePlant, measured_velocity


@pytest.fixture
def default() -> DEAParams:
    return DEAParams.preset("default")


def fast_creep(p: DEAParams) -> DEAParams:
    """The default robot with a 1 s third creep time constant (c3/k3 = 1.01 s > c2/k2 = 0.33 s)."""
    q = p.replace(c3=0.04)
    taus = q.time_constants()
    assert taus[0] < taus[1] < taus[2]
    return q


def _m(p: DEAParams) -> float:
    return p.m * 0.01  # kg -> N·s²/cm


def ode_reference(p: DEAParams, volts: np.ndarray, dt: float) -> np.ndarray:
    """x at each sample from solve_ivp of eq. 3a-5 without friction, voltage held per sample."""
    assert p.zeta == 0.0
    m = _m(p)
    ks, cs = p.spring_stiffness, p.dashpot_damping

    def rhs(_t, X, v2):
        x1, x2, x3, x, v = X
        fa = max((p.alpha * x + p.beta) * v2, 0.0)
        return [
            v - ks[0] / cs[0] * x1,
            v - ks[1] / cs[1] * x2,
            v - ks[2] / cs[2] * x3,
            v,
            (-p.k * x - ks[0] * x1 - ks[1] * x2 - ks[2] * x3 + fa) / m,
        ]

    X = np.zeros(5)
    out = np.empty(len(volts))
    for j, vj in enumerate(volts):
        out[j] = X[3]
        sol = solve_ivp(rhs, (j * dt, (j + 1) * dt), X, args=(vj * vj,), method="DOP853", rtol=1e-10, atol=1e-13)
        assert sol.success
        X = sol.y[:, -1]
    return out


def slowest_rate(p: DEAParams, volts: float) -> float:
    """Slowest (quasi-static) decay rate in 1/s of the linearised plant at constant voltage.

    Linearised about an operating point with F_active > 0, the static spring
    becomes k - alpha V²; the slow modes are the zeros of
    E(s) = (k - alpha V²) + sum_h k_h c_h s/(k_h + c_h s).
    """
    ks, cs = p.spring_stiffness, p.dashpot_damping
    dens = [np.array([kh, ch]) for kh, ch in zip(ks, cs, strict=True)]
    total = (p.k - p.alpha * volts**2) * P.polymul(P.polymul(dens[0], dens[1]), dens[2])
    for h in range(3):
        others = [dens[i] for i in range(3) if i != h]
        total = P.polyadd(total, P.polymul(np.array([0.0, ks[h] * cs[h]]), P.polymul(*others)))
    roots = P.polyroots(total)
    assert np.all(roots.real < 0)
    return float(-np.max(roots.real))


def maxwell_deformations(p: DEAParams, x: np.ndarray, dt: float) -> np.ndarray:
    """x_h from eq. 3c, x_h' = x' - x_h/tau_h, solved exactly for x piecewise linear between samples."""
    out = np.zeros((3, len(x)))
    for h, (kh, ch) in enumerate(zip(p.spring_stiffness, p.dashpot_damping, strict=True)):
        tau = ch / kh
        r = math.exp(-dt / tau)
        for j in range(len(x) - 1):
            out[h, j + 1] = r * out[h, j] + (x[j + 1] - x[j]) / dt * tau * (1.0 - r)
    return out


# --------------------------------------------------------------------------- construction


def test_table1_cannot_be_driven_with_voltage():
    with pytest.raises(VoltageDriveError):
        VoltagePlant(DEAParams.preset("paper-table1"), 0.01)
    assert issubclass(VoltageDriveError, ParameterError)


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_invalid_dt_raises(default, dt):
    with pytest.raises(ValueError):
        VoltagePlant(default, dt)


def test_run_returns_one_value_per_sample(default):
    volts = np.linspace(0.0, 3.0, 37)
    run = VoltagePlant(default, 0.01).run(volts)
    assert isinstance(run, PlantRun)
    for arr in (run.x, run.xdot, run.volts, run.force, run.stuck):
        assert arr.shape == (37,)
    assert run.stuck.dtype == bool
    # x, xdot are the state before the sample's voltage acts: the first is rest
    assert run.x[0] == 0.0 and run.xdot[0] == 0.0
    # force record is eq. 5 at the recorded state
    expected = np.maximum((default.alpha * run.x + default.beta) * run.volts**2, 0.0)
    np.testing.assert_allclose(run.force, expected, rtol=1e-14, atol=0)


# --------------------------------------------------------------------------- no friction


def test_frictionless_plant_matches_nonlinear_ode(default):
    p = default.replace(zeta=0.0)
    dt = 1e-3
    t = np.arange(2000) * dt
    volts = 3.0 + 0.36 * np.sin(2 * np.pi * 0.5 * t)  # the paper's identification signal, 0.5 Hz
    run = VoltagePlant(p, dt).run(volts)
    assert not run.stuck.any()
    ref = ode_reference(p, volts, dt)
    span = np.ptp(ref)
    assert span > 0.05
    # the module docstring promises < 1e-3 of the response at the default 1 ms internal step
    assert np.max(np.abs(run.x - ref)) < 1e-3 * span
    # and a finer internal step converges onto the ODE
    fine = VoltagePlant(p, dt, max_step=1e-5).run(volts)
    assert np.max(np.abs(fine.x - ref)) < 2e-5 * span


@pytest.mark.parametrize("volts", [2.0, 3.0, 3.4])
def test_frictionless_static_equilibrium(default, volts):
    p = fast_creep(default).replace(zeta=0.0)
    dt = 0.01
    rate = slowest_rate(p, volts)
    T = 25.0 / rate  # residual ~ e^-25 of the creep amplitude
    assert T < 200
    n = int(T / dt)
    run = VoltagePlant(p, dt).run(np.full(n, volts))
    # fully crept: x_h = 0, k x = (alpha x + beta) V²
    x_eq = p.beta * volts**2 / (p.k - p.alpha * volts**2)
    assert run.x[-1] == pytest.approx(x_eq, rel=1e-6)
    assert abs(run.xdot[-1]) < 1e-6 * x_eq * rate
    assert run.force[-1] == pytest.approx(p.k * x_eq, rel=1e-6)


# --------------------------------------------------------------------------- friction


def test_just_below_v_min_robot_stays_exactly_at_rest(default):
    p = default
    v = 0.995 * p.v_min
    assert p.beta * v**2 < p.zeta  # by hand: the force at rest does not beat friction
    run = VoltagePlant(p, 0.01).run(np.full(3000, v))
    assert np.all(run.x == 0.0)
    assert np.all(run.xdot == 0.0)
    assert run.stuck.all()
    np.testing.assert_allclose(run.force, p.beta * v**2, rtol=1e-14)


def test_just_above_v_min_robot_moves(default):
    p = default
    v = 1.005 * p.v_min
    assert p.beta * v**2 > p.zeta
    run = VoltagePlant(p, 0.01).run(np.full(3000, v))
    assert run.stuck[0]
    assert not run.stuck.all()
    assert run.x.max() > 0.0
    assert run.x.min() >= 0.0  # friction never pushes it backwards past the start


def test_rising_branch_with_friction_reaches_crept_equilibrium(default):
    p = fast_creep(default)
    v = p.v_max
    dt = 0.01
    n = int(25.0 / slowest_rate(p, v) / dt)
    run = VoltagePlant(p, dt).run(np.full(n, v))
    # sliding forward, fully crept: (alpha x + beta) V² - k x - zeta = 0
    x_eq = (p.beta * v**2 - p.zeta) / (p.k - p.alpha * v**2)
    assert x_eq == pytest.approx(0.3, rel=1e-9)  # the default preset is derived so (params.derive_alpha_beta)
    assert run.x[-1] == pytest.approx(x_eq, rel=1e-5)
    # creep-limited approach from below: it never passes the crept equilibrium
    assert run.x.max() <= x_eq * (1 + 1e-9)


def test_rising_branch_with_slow_creep_still_short_of_equilibrium(default):
    # Table-1 creep (c3/k3 ~ 300 s): after 60 s the k3 spring still holds back part of the stroke.
    p = default
    v = p.v_max
    run = VoltagePlant(p, 0.01).run(np.full(6000, v))
    x_eq = (p.beta * v**2 - p.zeta) / (p.k - p.alpha * v**2)
    # at t = 60 s, x is bracketed by the crept equilibrium and by the equilibrium with the k3 spring
    # un-relaxed (static stiffness k + k3): creep has not finished
    x_k3_stiff = (p.beta * v**2 - p.zeta) / (p.k + p.k3 - p.alpha * v**2)
    assert x_k3_stiff * (1 - 1e-3) < run.x[-1] < x_eq


def test_after_voltage_drop_robot_stands_still(default):
    p = default
    dt = 1e-3
    n_on, n_off = 3000, 40000
    volts = np.concatenate([np.full(n_on, p.v_max), np.zeros(n_off)])
    run = VoltagePlant(p, dt).run(volts)
    assert run.x[n_on] > 0.1  # it did move
    sliding = np.flatnonzero(~run.stuck)
    last_slide = sliding[-1]
    rest = slice(last_slide + 1, None)
    # stands still for (at least) the last 5 s: exact zero velocity, constant x, no chatter
    assert last_slide < len(volts) - 5000
    assert run.stuck[rest].all()
    assert np.all(run.xdot[rest] == 0.0)
    assert np.all(run.x[rest] == run.x[-1])
    # ... and the static-friction condition |k x + sum k_h x_h| <= zeta holds all along the rest
    xh = maxwell_deformations(p, run.x, dt)
    spring = p.k * run.x + np.asarray(p.spring_stiffness) @ xh
    assert np.all(np.abs(spring[rest]) <= p.zeta + 1e-5)
    # once the Maxwell springs have relaxed, the static spring alone is within the friction band
    assert abs(p.k * run.x[-1]) <= p.zeta


def test_creep_back_after_long_hold_ends_at_friction_band(default):
    # Fully crept at 3.4 kV, then released: the robot slides back, creep-limited, toward the
    # edge of the friction band k x = zeta (approached from above, since x_h < 0 while sliding back).
    p = fast_creep(default)
    dt = 0.01
    n = int(25.0 / slowest_rate(p, p.v_max) / dt)
    n_off = int(25.0 / slowest_rate(p, 0.0) / dt)
    volts = np.concatenate([np.full(n, p.v_max), np.zeros(n_off)])
    run = VoltagePlant(p, dt).run(volts)
    x_edge = p.zeta / p.k
    assert run.x[-1] == pytest.approx(x_edge, rel=1e-5)
    assert run.x[-1] >= x_edge * (1 - 1e-12)
    tail = slice(n + n_off // 2, None)
    # no chatter: no forward motion, velocity of one sign, practically zero at the end
    assert np.all(run.xdot[tail] <= 0.0)
    assert np.all(np.diff(run.x[tail]) <= 1e-15)
    assert abs(run.xdot[-1]) < 1e-9


# --------------------------------------------------------------------------- clamping


def test_voltage_above_v_max_is_clamped(default):
    plant = VoltagePlant(default, 0.01)
    t = np.arange(300) * 0.01
    base = 2.0 + 1.5 * np.sin(2 * np.pi * 0.4 * t)
    high = np.where(base > default.v_max, 10.0, base)
    at_max = np.minimum(base, default.v_max)
    assert np.any(high == 10.0)
    r_high = plant.run(high)
    r_max = plant.run(at_max)
    np.testing.assert_array_equal(r_high.volts, at_max)
    for name in ("x", "xdot", "force", "stuck"):
        np.testing.assert_array_equal(getattr(r_high, name), getattr(r_max, name))


@pytest.mark.parametrize("zeta", [None, 0.0])
def test_negative_and_nan_voltage_mean_zero(default, zeta):
    p = default if zeta is None else default.replace(zeta=zeta)
    plant = VoltagePlant(p, 0.01)
    bad = np.array([-3.0, np.nan, -np.inf, -1e-9] * 25)
    run = plant.run(bad)
    np.testing.assert_array_equal(run.volts, 0.0)
    np.testing.assert_array_equal(run.x, 0.0)
    np.testing.assert_array_equal(run.force, 0.0)
    # mixed: the bad samples act exactly like zero volts
    good = 3.0 + 0.3 * np.sin(np.arange(100) * 0.1)
    mixed = good.copy()
    mixed[::3] = np.nan
    mixed[1::7] = -2.0
    zeroed = good.copy()
    zeroed[::3] = 0.0
    zeroed[1::7] = 0.0
    np.testing.assert_array_equal(plant.run(mixed).x, plant.run(zeroed).x)


_COMMANDS = st.lists(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(min_value=-1.0, max_value=12.0),
    ),
    min_size=0,
    max_size=40,
)


@settings(max_examples=60, deadline=None)
@given(_COMMANDS)
def test_applied_voltage_is_always_within_range(commands):
    p = DEAParams.preset("default")
    run = VoltagePlant(p, 0.01).run(np.array(commands, dtype=float))
    assert run.volts.shape == (len(commands),)
    assert np.all(run.volts >= 0.0)
    assert np.all(run.volts <= p.v_max)
    for c, v in zip(commands, run.volts, strict=True):
        if math.isnan(c) or c <= 0.0:
            assert v == 0.0
        elif c >= p.v_max:
            assert v == p.v_max
        else:
            assert v == c
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.xdot))
    assert np.all(run.force >= 0.0)


# --------------------------------------------------------------------------- refinement


def _stick_slip_profile(dt: float, duration: float = 20.0) -> np.ndarray:
    t = np.arange(int(round(duration / dt))) * dt
    # two strokes 0 -> 3.4 kV -> 0; each spends time below v_min (stick) and slides above it
    return 3.4 * np.sin(np.pi * t / 10.0) ** 2


def test_internal_step_refinement_agrees(default):
    dt = 0.01
    volts = _stick_slip_profile(dt)
    coarse = VoltagePlant(default, dt).run(volts)
    fine = VoltagePlant(default, dt, max_step=1e-4).run(volts)
    assert VoltagePlant(default, dt).substeps == round(dt / MAX_INTERNAL_STEP)
    assert coarse.stuck.any() and not coarse.stuck.all()  # really stick-slip
    assert np.count_nonzero(np.diff(coarse.stuck.astype(int))) >= 4
    span = np.ptp(fine.x)
    assert span > 0.05
    assert np.max(np.abs(coarse.x - fine.x)) < 1e-3 * span
    assert np.max(np.abs(coarse.xdot - fine.xdot)) < 1e-2 * np.ptp(fine.xdot)


@pytest.mark.slow
def test_internal_step_refinement_is_first_order(default):
    dt = 0.01
    volts = _stick_slip_profile(dt)
    runs = {h: VoltagePlant(default, dt, max_step=h).run(volts).x for h in (1e-3, 1e-4, 1e-5)}
    e_coarse = np.max(np.abs(runs[1e-3] - runs[1e-5]))
    e_mid = np.max(np.abs(runs[1e-4] - runs[1e-5]))
    assert e_mid < 0.25 * e_coarse


# --------------------------------------------------------------------------- measured_velocity


def test_measured_velocity_of_quadratic():
    dt = 0.01
    t = np.arange(200) * dt
    a, b, c = 0.7, -0.3, 0.05
    x = a * t**2 + b * t + c
    v = measured_velocity(x, dt)
    exact = 2 * a * t + b
    assert v.shape == x.shape
    # central differences inside and second-order one-sided ends: exact for a quadratic everywhere
    np.testing.assert_allclose(v, exact, rtol=0, atol=1e-10)


def test_measured_velocity_short_inputs():
    np.testing.assert_array_equal(measured_velocity(np.array([1.5]), 0.01), [0.0])
    assert measured_velocity(np.array([]), 0.01).shape == (0,)
    np.testing.assert_allclose(measured_velocity(np.array([0.0, 0.02]), 0.01), [2.0, 2.0])
