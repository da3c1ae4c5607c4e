"""Tests of the linear state-space model (paper eq. 6-12) and its ZOH discretisation.

Every expectation is derived independently of host_ilc.robot.model: from the
matrices written out by hand from eq. 10-12, from the quasi-static compliance
E(s) = k + sum_h k_h c_h s / (k_h + c_h s), from scipy's expm / solve_ivp, or
from plain matrix powers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from numpy.polynomial import polynomial as P
from scipy.integrate import solve_ivp

from host_ilc.robot.model import DiscreteModel, StateSpace, linear_model
from host_ilc.robot.params import DEAParams
from host_ilc.robot.units import KG_IN_N_S2_PER_CM


@pytest.fixture(params=["default", "paper-table1"])
def params(request) -> DEAParams:
    return DEAParams.preset(request.param)


@pytest.fixture
def default() -> DEAParams:
    return DEAParams.preset("default")


def _m_model(p: DEAParams) -> float:
    """Mass in N·s²/cm, computed here from the kg value: 1 kg = 1 N·s²/m = 0.01 N·s²/cm."""
    return p.m * 0.01


def _compliance_numerator(p: DEAParams, k_static: float | None = None) -> np.ndarray:
    """Coefficients (ascending powers of s) of E(s)·prod_h (k_h + c_h s).

    E(s) = k + sum_h k_h c_h s / (k_h + c_h s) is the quasi-static (massless)
    force per unit displacement of the spring + three Maxwell elements.
    """
    k = p.k if k_static is None else k_static
    ks, cs = p.spring_stiffness, p.dashpot_damping
    dens = [np.array([kh, ch]) for kh, ch in zip(ks, cs, strict=True)]
    total = k * P.polymul(P.polymul(dens[0], dens[1]), dens[2])
    for h in range(3):
        others = [dens[i] for i in range(3) if i != h]
        total = P.polyadd(total, P.polymul(np.array([0.0, ks[h] * cs[h]]), P.polymul(*others)))
    return total


def _transfer_by_hand(p: DEAParams, s: complex) -> complex:
    """Y/U from eq. 3a-3c with u = F/m: m s² X = -E(s) X + m U  ->  Y/U = m / (m s² + E(s))."""
    m = _m_model(p)
    e = p.k + sum(kh * ch * s / (kh + ch * s) for kh, ch in zip(p.spring_stiffness, p.dashpot_damping, strict=True))
    return m / (m * s * s + e)


# --------------------------------------------------------------------------- A, B, C


def test_mass_conversion_constant():
    assert KG_IN_N_S2_PER_CM == 0.01
    assert DEAParams.preset("default").mass_model == pytest.approx(0.12 * 0.01, rel=1e-15)


def test_matrices_are_eq_10_to_12(params):
    ss = StateSpace.from_params(params)
    p = params
    m = _m_model(p)
    A, B, C = ss.A, ss.B, ss.C
    assert A.shape == (5, 5) and B.shape == (5,) and C.shape == (5,)
    expected = np.zeros((5, 5))
    # rows 1-3: x_h' = x' - (k_h/c_h) x_h  (eq. 3c)
    expected[0, 0] = -p.k1 / p.c1
    expected[1, 1] = -p.k2 / p.c2
    expected[2, 2] = -p.k3 / p.c3
    expected[0:4, 4] = 1.0
    # row 5: m x'' = -k x - sum k_h x_h + m u  (eq. 3a/3b with u = F/m)
    expected[4, 0] = -p.k1 / m
    expected[4, 1] = -p.k2 / m
    expected[4, 2] = -p.k3 / m
    expected[4, 3] = -p.k / m
    for i in range(5):
        for j in range(5):
            assert A[i, j] == pytest.approx(expected[i, j], rel=1e-14, abs=0.0), (i, j)
    np.testing.assert_array_equal(B, [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(C, [0, 0, 0, 1, 0])
    # the mass enters in N·s²/cm, not kg: with kg the bottom row would be 100x smaller
    assert A[4, 3] == pytest.approx(-p.k / (p.m * 0.01), rel=1e-14)
    assert linear_model(p).A == pytest.approx(A)


def test_cb_zero_cab_one(params):
    ss = StateSpace.from_params(params)
    assert ss.C @ ss.B == 0.0
    assert ss.C @ ss.A @ ss.B == pytest.approx(1.0, rel=1e-15)


def test_static_gain_is_m_over_k(params):
    ss = StateSpace.from_params(params)
    expected = _m_model(params) / params.k
    assert ss.static_gain() == pytest.approx(expected, rel=1e-12)
    # direct argument: at rest with constant u, x_h = 0 and k x = m u
    x_rest = np.linalg.solve(ss.A, -ss.B * 1.0)
    np.testing.assert_allclose(x_rest[:3], 0.0, atol=1e-15)
    assert x_rest[4] == pytest.approx(0.0, abs=1e-15)
    assert x_rest[3] == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------- creep


def test_slow_eigenvalues_are_zeros_of_quasi_static_compliance(default):
    light = default.replace(m=1e-9)
    ev = np.linalg.eigvals(StateSpace.from_params(light).A)
    roots = np.sort(P.polyroots(_compliance_numerator(light)).real)
    assert np.all(roots < 0)
    # the three zeros interlace the Maxwell relaxation rates -k_h/c_h
    rates = sorted(-kh / ch for kh, ch in zip(light.spring_stiffness, light.dashpot_damping, strict=True))
    assert rates[0] < roots[0] < rates[1] < roots[1] < rates[2] < roots[2] < 0
    # with a tiny mass, two eigenvalues are huge (inertia), three are the creep zeros
    slow = np.sort(ev[np.abs(ev) < 1e3].real)
    assert slow.shape == (3,)
    assert np.all(np.abs(ev[np.abs(ev) < 1e3].imag) < 1e-9)
    np.testing.assert_allclose(slow, roots, rtol=1e-6)
    fast = ev[np.abs(ev) >= 1e3]
    assert fast.shape == (2,)
    # fast pair ~ ±j sqrt((k + sum k_h)/m)
    omega = math.sqrt((light.k + sum(light.spring_stiffness)) / _m_model(light))
    np.testing.assert_allclose(np.abs(fast), omega, rtol=1e-6)


def test_slow_eigenvalues_approach_compliance_zeros_as_mass_vanishes(default):
    roots = np.sort(P.polyroots(_compliance_numerator(default)).real)
    errors = []
    for m in (1e-3, 1e-5, 1e-7):
        ev = np.linalg.eigvals(StateSpace.from_params(default.replace(m=m)).A)
        slow = np.sort(ev[np.argsort(np.abs(ev))[:3]].real)
        errors.append(np.max(np.abs(slow - roots) / np.abs(roots)))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-6


def test_clamped_displacement_relaxes_with_maxwell_time_constants(params):
    ss = StateSpace.from_params(params)
    A = ss.A
    # the Maxwell block is diagonal, decoupled from x, and driven only by the velocity
    block = A[:3, :3]
    np.testing.assert_array_equal(block, np.diag(np.diag(block)))
    np.testing.assert_array_equal(A[:3, 3], 0.0)
    taus = [ch / kh for kh, ch in zip(params.spring_stiffness, params.dashpot_damping, strict=True)]
    np.testing.assert_allclose(-1.0 / np.diag(block), taus, rtol=1e-14)
    # direct argument: clamp x (velocity 0) and let the springs relax for t = tau_h
    x0 = np.array([1.0, 2.0, -0.5])
    for h, tau in enumerate(taus):
        after = scipy.linalg.expm(block * tau) @ x0
        assert after[h] == pytest.approx(x0[h] / math.e, rel=1e-12)


# --------------------------------------------------------------------------- ZOH


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_ad_is_expm_and_bd_is_integral(default, dt):
    ss = StateSpace.from_params(default)
    d = ss.discretize(dt)
    assert isinstance(d, DiscreteModel) and d.dt == dt
    np.testing.assert_allclose(d.Ad, scipy.linalg.expm(ss.A * dt), rtol=1e-12, atol=1e-14)
    # A is invertible: Bd = A^-1 (Ad - I) B
    bd = np.linalg.solve(ss.A, (scipy.linalg.expm(ss.A * dt) - np.eye(5)) @ ss.B)
    np.testing.assert_allclose(d.Bd, bd, rtol=1e-9, atol=1e-12 * np.max(np.abs(bd)))
    np.testing.assert_array_equal(d.C, ss.C)


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_zoh_matches_fine_integration(default, dt):
    ss = StateSpace.from_params(default)
    d = DiscreteModel.zoh(ss, dt)
    rng = np.random.default_rng(7)
    u = rng.uniform(-500.0, 1500.0, size=8)  # cm/s²
    x_ref = np.zeros(5)
    x_zoh = np.zeros(5)
    for uj in u:
        sol = solve_ivp(
            lambda _t, X, uu=uj: ss.A @ X + ss.B * uu,
            (0.0, dt),
            x_ref,
            method="DOP853",
            rtol=1e-11,
            atol=1e-16,
        )
        assert sol.success
        x_ref = sol.y[:, -1]
        x_zoh = d.Ad @ x_zoh + d.Bd * uj
        scale = np.max(np.abs(x_ref))
        np.testing.assert_allclose(x_zoh, x_ref, rtol=0, atol=1e-8 * scale)
    # the output sequence of simulate() is the same trajectory, one sample late
    y = d.simulate(np.append(u, 0.0))
    assert y[-1] == pytest.approx(x_ref[3], rel=1e-8)


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf"), -float("inf")])
def test_invalid_dt_raises(default, bad):
    ss = StateSpace.from_params(default)
    with pytest.raises(ValueError):
        DiscreteModel.zoh(ss, bad)
    with pytest.raises(ValueError):
        ss.discretize(bad)


# --------------------------------------------------------------------------- Markov parameters


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_markov_parameters_are_matrix_powers(default, dt):
    d = StateSpace.from_params(default).discretize(dt)
    n = 60
    h = d.markov(n)
    assert h.shape == (n,)
    assert h[0] == 0.0
    expected = [0.0] + [d.C @ np.linalg.matrix_power(d.Ad, i - 1) @ d.Bd for i in range(1, n)]
    np.testing.assert_allclose(h, expected, rtol=1e-10, atol=1e-14 * np.max(np.abs(expected)))
    # impulse response of the recursion
    impulse = np.zeros(n)
    impulse[0] = 1.0
    np.testing.assert_allclose(d.simulate_loop(impulse), expected, rtol=1e-10, atol=1e-14 * np.max(np.abs(h)))


def test_markov_small_n(default):
    d = StateSpace.from_params(default).discretize(0.01)
    assert d.markov(0).shape == (0,)
    np.testing.assert_array_equal(d.markov(1), [0.0])


def test_first_markov_parameter_is_double_integrator_limit(default):
    # C Bd = sum_j dt^(j+1)/(j+1)! C A^j B = dt²/2 (CAB = 1, CB = 0) + dt^3/6 CA²B + dt^4/24 CA³B + ...
    # with CA²B = 0 and CA³B = -(k + k1 + k2 + k3)/m (hand expansion of eq. 10).
    p = default
    ca3b = -(p.k + p.k1 + p.k2 + p.k3) / _m_model(p)
    ratios = []
    for dt in (1e-2, 1e-3, 1e-4):
        h1 = StateSpace.from_params(p).discretize(dt).markov(2)[1]
        ratios.append(h1 / dt**2)
        if dt <= 1e-3:
            assert h1 / dt**2 == pytest.approx(0.5 + dt**2 / 24 * ca3b, rel=1e-3 * (dt / 1e-3))
    deviations = [abs(r - 0.5) for r in ratios]
    assert deviations[0] > deviations[1] > deviations[2]
    assert deviations[2] < 1e-4


# --------------------------------------------------------------------------- simulation


@pytest.mark.parametrize("dt", [0.01, 0.001])
@pytest.mark.parametrize("with_x0", [False, True])
def test_simulate_equals_loop_and_convolution(default, dt, with_x0):
    d = StateSpace.from_params(default).discretize(dt)
    rng = np.random.default_rng(2024)
    n = 5000
    u = rng.normal(0.0, 300.0, size=n)
    x0 = rng.normal(0.0, 0.1, size=5) if with_x0 else None
    y_fast = d.simulate(u, x0)
    y_loop = d.simulate_loop(u, x0)
    assert y_fast.shape == (n,) and np.isrealobj(y_fast)
    scale = np.max(np.abs(y_loop))
    assert scale > 0
    np.testing.assert_allclose(y_fast, y_loop, rtol=0, atol=1e-10 * scale)
    # independent: y = (free response) + h * u, with h from matrix powers
    h = np.zeros(n)
    v = d.Bd.copy()
    for i in range(1, n):
        h[i] = d.C @ v
        v = d.Ad @ v
    y_conv = np.convolve(u, h)[:n]
    if x0 is not None:
        free = np.empty(n)
        xs = np.asarray(x0, dtype=float).copy()
        for j in range(n):
            free[j] = d.C @ xs
            xs = d.Ad @ xs
        y_conv = y_conv + free
    np.testing.assert_allclose(y_fast, y_conv, rtol=0, atol=1e-10 * scale)


def test_simulate_first_sample_unaffected_by_input(default):
    d = StateSpace.from_params(default).discretize(0.01)
    u = np.zeros(10)
    u[0] = 1000.0
    y = d.simulate(u)
    assert y[0] == 0.0
    assert y[1] > 0.0
    x0 = np.array([0.0, 0.0, 0.0, 0.2, 0.0])
    assert d.simulate(np.zeros(3), x0)[0] == pytest.approx(0.2, rel=1e-12)


def test_simulate_constant_input_reaches_static_gain(default):
    dt = 0.1
    d = StateSpace.from_params(default).discretize(dt)
    # slowest mode: zero of E(s) nearest the origin (time constant ~ 300 s for the default robot)
    slow = np.max(P.polyroots(_compliance_numerator(default)).real)
    n = int(40 / (-slow) / dt)
    y = d.simulate(np.full(n, 100.0))
    assert y[-1] == pytest.approx(100.0 * _m_model(default) / default.k, rel=1e-8)


# --------------------------------------------------------------------------- frequency response


def test_frequency_response_matches_hand_transfer_function(default):
    ss = StateSpace.from_params(default)
    omega = np.logspace(-4, 5, 40)
    g = ss.frequency_response(omega)
    expected = np.array([_transfer_by_hand(default, 1j * w) for w in omega])
    np.testing.assert_allclose(g, expected, rtol=1e-9)


def test_frequency_response_limits(default):
    ss = StateSpace.from_params(default)
    dc = _m_model(default) / default.k
    g0 = ss.frequency_response(1e-9)
    assert g0.shape == (1,)
    assert g0[0].real == pytest.approx(dc, rel=1e-6)
    assert abs(g0[0].imag) < 1e-6 * dc
    assert ss.frequency_response(np.array([1e-9]))[0].real == pytest.approx(ss.static_gain(), rel=1e-6)
    # CAB = 1, CB = 0: G(jw) -> 1/(jw)² = -1/w²; correction ~ (k + sum k_h)/(m w²)
    for w in (1e4, 1e5, 1e6):
        gw = ss.frequency_response([w])[0]
        bound = 2 * (default.k + sum(default.spring_stiffness)) / (_m_model(default) * w**2)
        assert abs(gw * w**2 + 1.0) < bound
