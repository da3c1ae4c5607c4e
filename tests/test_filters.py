"""The zero-phase Q-filter and its trial-edge handling."""

import numpy as np
import pytest

from host_ilc.errors import LawError
from host_ilc.learning.filters import qfilter, qfilter_gain


def test_zero_phase_and_magnitude_in_the_interior():
    dt, n = 0.01, 4001
    t = np.arange(n) * dt
    for f in (0.2, 1.0, 3.0):
        x = np.sin(2 * np.pi * f * t)
        y = qfilter(x, 1.0, dt)
        mid = slice(n // 4, 3 * n // 4)
        # zero phase: the output is the input scaled, no shift (least-squares fit of y = g·x + h·x_quadrature)
        xq = np.cos(2 * np.pi * f * t)
        coef, *_ = np.linalg.lstsq(np.column_stack((x[mid], xq[mid])), y[mid], rcond=None)
        assert abs(coef[1]) < 1e-3 * max(abs(coef[0]), 1e-6) + 1e-9
        assert coef[0] == pytest.approx(qfilter_gain(1.0, dt, [f])[0], rel=1e-3)


def test_passband_and_stopband():
    dt = 0.01
    g = qfilter_gain(1.0, dt, [0.05, 1.0, 10.0])
    assert g[0] == pytest.approx(1.0, abs=1e-4)
    assert g[1] == pytest.approx(0.5, rel=1e-6)  # -3 dB one way, -6 dB two ways
    assert g[2] < 1e-3


def test_start_is_anchored_at_rest_not_at_a_noisy_first_sample():
    dt, n = 0.01, 2001
    x = np.zeros(n)
    x[0] = 1.0  # one noisy sample at t = 0 (the input cannot influence it)
    ours = qfilter(x, 0.5, dt)
    careless = __import__("scipy.signal", fromlist=["filtfilt"]).filtfilt(
        *__import__("scipy.signal", fromlist=["butter"]).butter(2, 0.5 * 2 * dt), x
    )
    # default odd padding about x[0] spreads that sample into a bias over the first seconds
    assert np.abs(careless[1:200]).max() > 0.5
    assert np.abs(ours[1:200]).max() < 0.02


def test_accumulating_filtered_noise_does_not_grow_the_start():
    """The failure the issue warns about: a law summing Q(noise) trial after trial."""
    dt, n, trials = 0.01, 1001, 200
    rng = np.random.default_rng(0)
    acc = np.zeros(n)
    for _ in range(trials):
        noise = 0.01 * rng.standard_normal(n)
        acc += qfilter(noise, 0.5, dt)
    start, middle = np.abs(acc[:50]).mean(), np.abs(acc[400:600]).mean()
    assert start < 2 * middle  # no extra growth at the trial start


def test_end_continues_value_and_slope():
    dt, n = 0.01, 1001
    t = np.arange(n) * dt
    x = 0.3 * t  # a ramp: odd extension about the end value keeps it a ramp
    y = qfilter(x, 1.0, dt)
    # a 3 cm ramp comes out within 1e-4 cm at the end: no droop from a wrong continuation
    assert np.abs(y[-200:] - x[-200:]).max() < 1e-4
    assert np.abs(y[:200] - x[:200]).max() < 1e-4


@pytest.mark.parametrize(
    "cutoff, order, fragment",
    [(0, 2, "between 0"), (60, 2, "Nyquist"), (float("nan"), 2, "number"), ("1", 2, "number"), (1.0, 7, "order")],
)
def test_bad_settings(cutoff, order, fragment):
    with pytest.raises(LawError, match=fragment):
        qfilter(np.zeros(100), cutoff, 0.01, order)


def test_a_noisy_last_sample_is_not_passed_through():
    dt, n = 0.01, 1001
    x = np.zeros(n)
    x[-1] = 1.0  # one noisy sample at the very end
    y = qfilter(x, 1.0, dt)
    assert abs(y[-1]) < 0.05
