"""Tests of the virtual-input <-> voltage maps (paper eq. 5, 14 and 16).

Expectations are eq. 14/16 evaluated by hand here, with the mass converted
from kg to N·s²/cm (1 kg = 0.01 N·s²/cm).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from host_ilc.robot.params import DEAParams
from host_ilc.robot.voltage import VoltageCommand, active_force, virtual_to_voltage, voltage_to_virtual

DEFAULT = DEAParams.preset("default")
TABLE1 = DEAParams.preset("paper-table1")  # structurally valid, but beta < 0


def _m(p: DEAParams) -> float:
    return p.m * 0.01


def _sign(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


def eq16_by_hand(u: float, x: float, xdot: float, p: DEAParams) -> float:
    """V = sqrt((u m + zeta sign(xdot)) / (alpha x + beta)), unclamped; nan where not real/positive."""
    num = u * _m(p) + p.zeta * _sign(xdot)
    den = p.alpha * x + p.beta
    if num <= 0 or den <= 0:
        return math.nan
    return math.sqrt(num / den)


def eq14_by_hand(v: float, x: float, xdot: float, p: DEAParams) -> float:
    force = max((p.alpha * x + p.beta) * v * v, 0.0)
    return (force - p.zeta * _sign(xdot)) / _m(p)


# --------------------------------------------------------------------------- round trip


_X = st.floats(min_value=0.0, max_value=2.0)
_XDOT = st.floats(min_value=-5.0, max_value=5.0)
_U = st.floats(min_value=-200.0, max_value=600.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(_U, _X, _XDOT), min_size=1, max_size=30))
def test_round_trip_inside_voltage_range(samples):
    u, x, xdot = (np.array(col, dtype=float) for col in zip(*samples, strict=True))
    cmd = virtual_to_voltage(u, x, xdot, DEFAULT)
    assert isinstance(cmd, VoltageCommand)
    assert cmd.volts.shape == u.shape
    back = voltage_to_virtual(cmd.volts, x, xdot, DEFAULT)
    for i in range(len(u)):
        v_hand = eq16_by_hand(u[i], x[i], xdot[i], DEFAULT)
        if 0.0 < v_hand < DEFAULT.v_max:
            assert cmd.volts[i] == pytest.approx(v_hand, rel=1e-12)
            assert back[i] == pytest.approx(u[i], rel=1e-9, abs=1e-9)
        # whatever the case, eq. 14 of the applied voltage is what voltage_to_virtual reports
        assert back[i] == pytest.approx(eq14_by_hand(cmd.volts[i], x[i], xdot[i], DEFAULT), rel=1e-12, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(st.floats(min_value=0.05, max_value=3.39), _X, _XDOT)
def test_voltage_to_virtual_then_back(v, x, xdot):
    # start from a voltage: eq. 14 gives u, eq. 16 must recover the voltage
    u = eq14_by_hand(v, x, xdot, DEFAULT)
    assume(u * _m(DEFAULT) + DEFAULT.zeta * _sign(xdot) > 0)
    np.testing.assert_allclose(voltage_to_virtual(np.array([v]), np.array([x]), np.array([xdot]), DEFAULT), [u])
    cmd = virtual_to_voltage(np.array([u]), np.array([x]), np.array([xdot]), DEFAULT)
    assert cmd.volts[0] == pytest.approx(v, rel=1e-9)
    assert cmd.clamped_high == 0 and cmd.no_force == 0


def test_eq16_hand_values():
    p = DEFAULT
    m = 0.12 * 0.01
    # moving forward: friction must be overcome, so the numerator gains +zeta
    u, x, xdot = 150.0, 0.1, 0.2
    expected = math.sqrt((u * m + p.zeta) / (p.alpha * x + p.beta))
    cmd = virtual_to_voltage(np.array([u]), np.array([x]), np.array([xdot]), p)
    assert cmd.volts[0] == pytest.approx(expected, rel=1e-14)
    # moving backward: friction helps, the numerator loses zeta
    cmd = virtual_to_voltage(np.array([u]), np.array([x]), np.array([-0.2]), p)
    assert cmd.volts[0] == pytest.approx(math.sqrt((u * m - p.zeta) / (p.alpha * x + p.beta)), rel=1e-14)
    # at rest sign(0) = 0
    cmd = virtual_to_voltage(np.array([u]), np.array([x]), np.array([0.0]), p)
    assert cmd.volts[0] == pytest.approx(math.sqrt(u * m / (p.alpha * x + p.beta)), rel=1e-14)


# --------------------------------------------------------------------------- clamping


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1e4, 1e5), st.floats(-1.0, 3.0), st.floats(-10.0, 10.0)),
        min_size=1,
        max_size=40,
    ),
    st.sampled_from([DEFAULT, TABLE1]),
)
def test_clamping_and_counts(samples, p):
    u, x, xdot = (np.array(col, dtype=float) for col in zip(*samples, strict=True))
    cmd = virtual_to_voltage(u, x, xdot, p)
    assert np.all(cmd.volts >= 0.0) and np.all(cmd.volts <= p.v_max)
    high = 0
    no_force = 0
    for i in range(len(u)):
        num = u[i] * _m(p) + p.zeta * _sign(xdot[i])
        den = p.alpha * x[i] + p.beta
        if num > 0 and den > 0:
            v = math.sqrt(num / den)
            if v > p.v_max:
                high += 1
                assert cmd.volts[i] == p.v_max
            else:
                assert cmd.volts[i] == pytest.approx(v, rel=1e-12)
        else:
            assert cmd.volts[i] == 0.0
            if num != 0:  # a zero request is met exactly by V = 0 (see test_first_trial_at_rest)
                no_force += 1
    assert cmd.clamped_high == high
    assert cmd.no_force == no_force


def test_clamped_high_counts_samples_above_v_max():
    p = DEFAULT
    x = np.zeros(5)
    xdot = np.ones(5)
    # u that would need 2 v_max, 1.5 v_max, 0.5 v_max, exactly v_max, and 1.01 v_max (eq. 16 inverted by hand)
    factors = np.array([2.0, 1.5, 0.5, 1.0, 1.01])
    u = ((factors * p.v_max) ** 2 * p.beta - p.zeta) / _m(p)
    cmd = virtual_to_voltage(u, x, xdot, p)
    assert cmd.clamped_high == 3
    np.testing.assert_allclose(cmd.volts, np.minimum(factors, 1.0) * p.v_max, rtol=1e-12)
    assert cmd.no_force == 0


def test_non_positive_numerator_gives_zero_volts():
    p = DEFAULT
    x = np.full(4, 0.1)
    # u m < -zeta while moving forward asks to pull; a small positive u while moving backwards
    # (u m < zeta) is done by friction alone
    u = np.array([-1.5 * p.zeta / _m(p), -1e-6, 0.5 * p.zeta / _m(p), 0.999 * p.zeta / _m(p)])
    xdot = np.array([1.0, 0.0, -1.0, -0.5])
    assert np.all(u * _m(p) + p.zeta * np.sign(xdot) < 0)
    cmd = virtual_to_voltage(u, x, xdot, p)
    np.testing.assert_array_equal(cmd.volts, 0.0)
    assert cmd.no_force == 4
    assert cmd.clamped_high == 0


def test_actuator_that_cannot_push_gives_zero_volts():
    p = TABLE1
    assert p.beta < 0  # alpha x + beta <= 0 for x <= -beta/alpha
    x_cross = -p.beta / p.alpha
    x = np.array([0.0, 0.5 * x_cross, x_cross, 2.0 * x_cross])
    u = np.full(4, 500.0)
    xdot = np.ones(4)
    cmd = virtual_to_voltage(u, x, xdot, p)
    den = p.alpha * x + p.beta
    assert np.all(den[:3] <= 1e-15)
    np.testing.assert_array_equal(cmd.volts[:2], 0.0)
    assert cmd.volts[2] == 0.0 or den[2] > 0
    assert cmd.volts[3] == pytest.approx(math.sqrt((500.0 * _m(p) + p.zeta) / den[3]), rel=1e-12)
    assert cmd.no_force == (3 if den[2] <= 0 else 2)


def test_first_trial_at_rest():
    # paper: the first trial starts from u0 = 0 with the robot at rest -> V = 0, nothing to report
    n = 50
    zeros = np.zeros(n)
    for p in (DEFAULT, TABLE1):
        cmd = virtual_to_voltage(zeros, zeros, zeros, p)
        np.testing.assert_array_equal(cmd.volts, 0.0)
        assert cmd.clamped_high == 0
        assert cmd.no_force == 0
        np.testing.assert_array_equal(voltage_to_virtual(cmd.volts, zeros, zeros, p), 0.0)


# --------------------------------------------------------------------------- eq. 5


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, 10.0),
    st.floats(-2.0, 3.0),
    st.sampled_from([DEFAULT, TABLE1]),
)
def test_active_force_is_non_negative_eq5(v, x, p):
    f = float(active_force(np.array(v), np.array(x), p))
    raw = (p.alpha * x + p.beta) * v * v
    assert f >= 0.0
    if raw > 0:
        assert f == pytest.approx(raw, rel=1e-14)
    else:
        assert f == 0.0


def test_active_force_vectorised():
    p = TABLE1
    x = np.linspace(-0.5, 0.5, 11)
    v = np.linspace(0.0, 3.4, 11)
    expected = np.array([max((p.alpha * xi + p.beta) * vi * vi, 0.0) for xi, vi in zip(x, v, strict=True)])
    np.testing.assert_allclose(active_force(v, x, p), expected, rtol=1e-14, atol=0)
    assert np.any(expected == 0.0) and np.any(expected > 0.0)
