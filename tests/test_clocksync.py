"""Clock synchronisation: unwrapping, fit accuracy on synthetic pings, conversions, errors.

The synthetic link: the device clock reads ``D(t) = (t·(1 + d) + c)·10⁶`` µs
at host time ``t`` (truncated to 4 µs, wrapped to uint32, like ``micros()``);
each direction adds a 4 ms base latency plus exponential jitter of mean 1 ms.
Truth is computed from ``d`` and ``c`` alone, never from the code under test.
"""

import math

import numpy as np
import pytest

from host_ilc.device.clocksync import (
    TICK_US,
    WRAP_US,
    ClockFit,
    ClockSync,
    ClockSyncError,
    unwrap_one,
    unwrap_us,
)
from host_ilc.errors import HostILCError

T0 = 86_400.5  # host monotonic clock at the first ping: a day of uptime


def device_true_us(t, drift_ppm, offset_s):
    """True, unwrapped device clock (µs) at host time ``t`` (s)."""
    return (np.asarray(t, dtype=float) * (1 + drift_ppm * 1e-6) + offset_s) * 1e6


def wrap_offset(rng, drift_ppm, wrap_at):
    """A large offset (s) placing a counter wrap at host time ``wrap_at``."""
    turns = int(rng.integers(10, 1000))  # device clock ~12 h to ~50 days ahead
    return turns * WRAP_US * 1e-6 - wrap_at * (1 + drift_ppm * 1e-6)


def pings(rng, *, seconds=10.0, rate_hz=50.0, base_s=4e-3, jitter_s=1e-3, t0=T0):
    """Synthetic ping send times and one-way latencies: (t_send, up, down) arrays, s."""
    n = int(round(seconds * rate_hz))
    t_send = t0 + np.arange(n) / rate_hz + rng.uniform(0, 0.2e-3, n)
    up = base_s + rng.exponential(jitter_s, n)
    down = base_s + rng.exponential(jitter_s, n)
    return t_send, up, down


def stamp(t_send, up, down, drift_ppm, offset_s):
    """What the host records: (t_send, raw uint32 device µs, t_recv); the device stamps on arrival."""
    t_dev = t_send + up
    raw = (np.floor(device_true_us(t_dev, drift_ppm, offset_s) / TICK_US) * TICK_US).astype(np.int64) % WRAP_US
    return t_send, raw, t_dev + down


def wrapped_error_us(estimate_us, truth_us):
    """estimate − truth in µs, modulo the counter period (the branch is arbitrary)."""
    return (estimate_us - truth_us + WRAP_US / 2) % WRAP_US - WRAP_US / 2


def errors(fit: ClockFit, drift_ppm, offset_s, t_send, t_recv):
    """(offset error µs, drift error ppm, worst conversion error over the window µs)."""
    off_err = wrapped_error_us(fit.offset_s * 1e6, device_true_us(fit.host_epoch_s, drift_ppm, offset_s))
    grid = np.linspace(t_send.min(), t_recv.max(), 101)
    conv = wrapped_error_us(fit.host_to_device(grid) * 1e6, device_true_us(grid, drift_ppm, offset_s))
    return float(off_err), fit.drift_ppm - drift_ppm, float(np.max(np.abs(conv)))


def run_goal(seed, drift_ppm, method, outliers=None):
    rng = np.random.default_rng(seed)
    offset_s = wrap_offset(rng, drift_ppm, T0 + rng.uniform(2, 8))
    t_send, up, down = pings(rng)
    if outliers is not None:
        slow = rng.random(t_send.size) < 0.10
        if outliers == "up":
            up = up + 20e-3 * slow
        else:
            down = down + 20e-3 * slow
    t_send, raw, t_recv = stamp(t_send, up, down, drift_ppm, offset_s)
    assert np.any(np.diff(raw) < 0), "the window must contain a counter wrap"
    cs = ClockSync(method=method)
    cs.add_many(t_send, raw, t_recv)
    fit = cs.fit()
    return fit, errors(fit, drift_ppm, offset_s, t_send, t_recv)


GOAL_OFFSET_US = 100.0
GOAL_DRIFT_PPM = 10.0


# --------------------------------------------------------------- the goal
@pytest.mark.parametrize("method", ["auto", "huber", "bounds"])
@pytest.mark.parametrize("drift_ppm", [1300.0, -2021.0])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_goal_offset_and_drift(seed, drift_ppm, method):
    fit, (off_err, drift_err, conv_err) = run_goal(seed, drift_ppm, method)
    print(f"{method} {drift_ppm:+.0f} ppm seed {seed}: offset {off_err:+.1f} µs, drift {drift_err:+.2f} ppm")
    assert abs(off_err) < GOAL_OFFSET_US
    assert abs(drift_err) < GOAL_DRIFT_PPM
    assert conv_err < GOAL_OFFSET_US
    assert fit.samples_in_window == 500
    assert 0 < fit.samples_used < 500
    assert fit.rtt_min_s > 8e-3  # two 4 ms base latencies
    assert fit.span_s == pytest.approx(10.0, abs=0.05)
    assert fit.residual_rms_s < 1e-3
    assert fit.method == ("bounds" if method == "auto" else method)  # clean data: auto keeps the interval fit


@pytest.mark.parametrize("method", ["auto", "huber", "bounds"])
@pytest.mark.parametrize("direction", ["up", "down"])
@pytest.mark.parametrize("seed", [4, 5])
def test_goal_with_heavy_outliers(seed, direction, method):
    """10 % of pings 20 ms late in one direction: the minimum-RTT filter drops them."""
    fit, (off_err, drift_err, conv_err) = run_goal(seed, 1300.0, method, outliers=direction)
    print(f"{method} outliers {direction} seed {seed}: offset {off_err:+.1f} µs, drift {drift_err:+.2f} ppm")
    assert abs(off_err) < GOAL_OFFSET_US
    assert abs(drift_err) < GOAL_DRIFT_PPM
    assert conv_err < GOAL_OFFSET_US


def test_auto_sets_aside_an_interval_fit_spoiled_by_too_fast_pings():
    """2 % of pings with t_send read 0.5–2 ms late (so they look faster than possible): auto falls back to Huber."""
    rng = np.random.default_rng(14)
    drift_ppm, offset_s = 1300.0, 3.0
    t_send, raw, t_recv = stamp(*pings(rng), drift_ppm, offset_s)
    t_send = t_send + (rng.random(t_send.size) < 0.02) * rng.uniform(0.5e-3, 2e-3, t_send.size)
    cs = ClockSync()
    cs.add_many(t_send, raw, t_recv)
    bounds = errors(cs.fit(method="bounds"), drift_ppm, offset_s, t_send, t_recv)
    fit = cs.fit()
    auto = errors(fit, drift_ppm, offset_s, t_send, t_recv)
    print(
        f"too-fast pings: bounds offset {bounds[0]:+.1f} µs; auto ({fit.method}) {auto[0]:+.1f} µs, {auto[1]:+.2f} ppm"
    )
    assert abs(bounds[0]) > 200  # the interval fit is pulled by the impossible pings
    assert fit.method == "huber"
    assert abs(auto[0]) < GOAL_OFFSET_US and abs(auto[1]) < 20


def test_unfiltered_outliers_would_fail():
    """The test's outliers are harsh: a plain least-squares fit of every ping misses the goal."""
    rng = np.random.default_rng(4)
    drift_ppm, offset_s = 1300.0, 1.5
    t_send, up, down = pings(rng)
    up = up + 20e-3 * (rng.random(t_send.size) < 0.10)
    t_send, raw, t_recv = stamp(t_send, up, down, drift_ppm, offset_s)
    mid = (t_send + t_recv) / 2
    _slope, intercept = np.polyfit(mid - mid[0], unwrap_us(raw) - (mid - mid[0]) * 1e6, 1)
    assert abs(wrapped_error_us(intercept, device_true_us(mid[0], drift_ppm, offset_s))) > GOAL_OFFSET_US


# ------------------------------------------------------------- refreshing
def test_window_follows_a_changed_clock():
    """A device reset mid-session (new offset and rate): the recent window fits the new clock."""
    rng = np.random.default_rng(7)
    cs = ClockSync(window_s=10.0)
    first = stamp(*pings(rng, seconds=20.0), 1300.0, 5.0)
    later = stamp(*pings(rng, seconds=10.0, t0=T0 + 30.0), -500.0, 100.0)
    cs.add_many(*first)
    cs.add_many(*later)
    fit = cs.fit()
    assert fit.samples_in_window == 500
    off_err, drift_err, _ = errors(fit, -500.0, 100.0, later[0], later[2])
    assert abs(off_err) < GOAL_OFFSET_US and abs(drift_err) < GOAL_DRIFT_PPM
    with pytest.raises(ClockSyncError, match="drift"):
        cs.fit(window_s=math.inf)  # both clocks in one line: nonsense, caught by the drift limit


def test_short_refresh_window_and_reset():
    rng = np.random.default_rng(8)
    cs = ClockSync()
    t_send, raw, t_recv = stamp(*pings(rng, seconds=20.0), 1300.0, 2.0)
    cs.add_many(t_send, raw, t_recv)
    fit = cs.fit(window_s=1.0)  # as Link.sync does: one second at 50 Hz
    assert fit.samples_in_window in (50, 51)
    assert fit.host_epoch_s >= t_send[-1] - 1.01
    off_err, drift_err, _ = errors(fit, 1300.0, 2.0, t_send, t_recv)
    assert abs(off_err) < 1000 and abs(drift_err) < 1000  # a 1 s window gives µs-level sync, not ppm
    assert cs.n_samples == 1000
    cs.reset()
    assert cs.n_samples == 0
    assert cs  # no __len__: an empty ClockSync stays truthy, as Link.sync's ``clock_sync or ClockSync()`` needs
    with pytest.raises(ClockSyncError, match="only 0 ping"):
        cs.fit()


def test_add_equals_add_many_and_returns_unwrapped():
    rng = np.random.default_rng(9)
    offset_s = wrap_offset(rng, 1300.0, T0 + 1.0)
    t_send, raw, t_recv = stamp(*pings(rng, seconds=2.0), 1300.0, offset_s)
    one, many = ClockSync(), ClockSync()
    singles = [one.add(a, int(b), c) for a, b, c in zip(t_send, raw, t_recv, strict=True)]
    batch = np.concatenate(
        [many.add_many(t_send[:37], raw[:37], t_recv[:37]), many.add_many(t_send[37:], raw[37:], t_recv[37:])]
    )
    np.testing.assert_array_equal(singles, batch)
    np.testing.assert_array_equal(batch, unwrap_us(raw))
    assert one.fit() == many.fit()


def test_long_gap_between_pings_is_unwrapped_with_host_time():
    """Two bursts 3 h apart (2.5 counter periods): unwrapping by elapsed host time keeps one line."""
    rng = np.random.default_rng(10)
    cs = ClockSync()
    for start in (T0, T0 + 3 * 3600.0):
        cs.add_many(*stamp(*pings(rng, seconds=2.0, t0=start), 1300.0, 7.0))
    fit = cs.fit()
    assert fit.span_s == pytest.approx(3 * 3600 + 2, abs=0.1)
    assert abs(fit.drift_ppm - 1300.0) < 0.1  # a 3 h baseline pins the rate
    truth = device_true_us(fit.host_epoch_s, 1300.0, 7.0)
    assert abs(wrapped_error_us(fit.offset_s * 1e6, truth)) < GOAL_OFFSET_US


# ------------------------------------------------------------ conversions
@pytest.mark.parametrize("method", ["huber", "bounds"])
def test_conversions_round_trip(method):
    fit, _ = run_goal(11, -2021.0, method)
    host = fit.host_epoch_s + np.linspace(-3600.0, 3600.0, 1001)
    np.testing.assert_allclose(fit.device_to_host(fit.host_to_device(host)), host, rtol=0, atol=1e-9)
    device = fit.host_to_device(host)
    np.testing.assert_allclose(fit.host_to_device(fit.device_to_host(device)), device, rtol=0, atol=1e-9)
    assert fit.host_to_device(fit.host_epoch_s) == pytest.approx(fit.offset_s, abs=1e-12)
    assert fit.rate == 1 + fit.drift_ppm * 1e-6
    # raw uint32 µs: exact to the rounding of one µs, across wraps, scalar or array
    near = fit.host_epoch_s + 5.0
    local = near + np.linspace(-1800.0, 1800.0, 501)
    raw = fit.host_to_device_us(local)
    assert raw.min() >= 0 and raw.max() < WRAP_US
    np.testing.assert_allclose(fit.device_us_to_host(raw, near), local, rtol=0, atol=0.51e-6)
    assert float(fit.device_us_to_host(int(raw[0]), near)) == pytest.approx(local[0], abs=0.51e-6)


def test_clockfit_is_frozen():
    fit, _ = run_goal(12, 1300.0, "huber")
    with pytest.raises(AttributeError):
        fit.offset_s = 0.0


# -------------------------------------------------------------- unwrapping
def test_unwrap_across_wraps():
    true = 4_294_000_000 + np.arange(0, 20_000_000_000, 7_000_000, dtype=np.int64)  # ~4.6 periods
    raw = (true % WRAP_US).astype(np.uint32)
    assert np.sum(np.diff(raw.astype(np.int64)) < 0) == true[-1] // WRAP_US == 5
    out = unwrap_us(raw)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, true)  # the first raw sample is its own branch here


def test_unwrap_tolerates_small_backward_steps_and_reference():
    true = np.array([WRAP_US - 8, WRAP_US - 4, WRAP_US + 12, WRAP_US + 4, WRAP_US + 20], dtype=np.int64)
    raw = true % WRAP_US
    np.testing.assert_array_equal(unwrap_us(raw), true)
    shifted = true + 3 * WRAP_US
    np.testing.assert_array_equal(unwrap_us(raw, reference=float(shifted[0]) + 1e6), shifted)
    np.testing.assert_array_equal(unwrap_us(raw, reference=float(shifted[0]) - 2.1e9), shifted)
    assert unwrap_us([]).shape == (0,)


def test_unwrap_one():
    assert unwrap_one(10, near_us=WRAP_US - 100.0) == WRAP_US + 10
    assert unwrap_one(WRAP_US - 10, near_us=5.0) == -10
    assert unwrap_one(123, near_us=5 * WRAP_US + 1e6) == 5 * WRAP_US + 123
    assert unwrap_one(np.uint32(7), near_us=7.0) == 7.0
    # the half-open branch: values from ⌊near⌋ − 2³¹ (inclusive) to ⌊near⌋ + 2³¹ (exclusive)
    assert unwrap_one(0, near_us=2.0**31) == 0
    assert unwrap_one(1 << 31, near_us=0.0) == -(1 << 31)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ([1, -1], "outside the uint32 range"),
        ([1, WRAP_US], "outside the uint32 range"),
        ([1.0, 2.5], "whole number"),
        ([1.0, np.nan], "whole number"),
        (["a", "b"], "integers"),
    ],
)
def test_unwrap_rejects_bad_counters(bad, match):
    with pytest.raises(ClockSyncError, match=match):
        unwrap_us(bad)


def test_unwrap_rejects_bad_shapes_and_references():
    with pytest.raises(ClockSyncError, match="one-dimensional"):
        unwrap_us([[1, 2], [3, 4]])
    with pytest.raises(ClockSyncError, match="finite"):
        unwrap_us([1, 2], reference=math.inf)
    with pytest.raises(ClockSyncError, match="finite"):
        unwrap_one(1, near_us=math.nan)
    with pytest.raises(ClockSyncError, match=r"sample_us = -3 is outside"):
        unwrap_one(-3, near_us=0.0)


# ----------------------------------------------------------------- errors
def test_error_is_value_error_and_host_ilc_error():
    assert issubclass(ClockSyncError, ValueError) and issubclass(ClockSyncError, HostILCError)


def test_too_few_samples():
    cs = ClockSync()
    cs.add(1.0, 1_000_000, 1.01)
    cs.add(1.1, 1_100_000, 1.11)
    with pytest.raises(ClockSyncError, match=r"only 2 ping\(s\).*at least 3"):
        cs.fit()
    cs.add(1.2, 1_200_000, 1.21)
    fit = cs.fit()
    assert fit.samples_used == 3
    assert fit.drift_ppm == pytest.approx(0.0, abs=1e-6)
    assert fit.host_epoch_s == pytest.approx(1.005)  # the first midpoint
    assert fit.offset_s == pytest.approx(1.0, abs=1e-12)  # the device read 1.0 s then


def test_window_with_too_few_samples_names_the_window():
    cs = ClockSync(window_s=0.05)
    cs.add_many([1.0, 1.1, 1.2], [1_000_000, 1_100_000, 1_200_000], [1.01, 1.11, 1.21])
    with pytest.raises(ClockSyncError, match=r"only 1 ping\(s\) in the window of the last 0.05 s"):
        cs.fit()
    assert cs.fit(window_s=1.0).samples_in_window == 3


@pytest.mark.parametrize(
    ("ping", "match"),
    [
        ((1.0, 5, 1.0), "round trip .* not positive"),
        ((1.0, 5, 0.99), "t_recv = 0.99 is before t_send = 1.0"),
        ((math.nan, 5, 1.0), "t_send = nan is not finite"),
        ((1.0, 5, math.inf), "t_recv = inf is not finite"),
        ((1.0, math.nan, 1.1), "device_us = nan is not a whole number"),
        ((1.0, 2.5, 1.1), "whole number"),
        ((1.0, -1, 1.1), "outside the uint32 range"),
        ((1.0, 1 << 32, 1.1), "outside the uint32 range"),
    ],
)
def test_add_rejects_bad_pings(ping, match):
    cs = ClockSync()
    with pytest.raises(ClockSyncError, match=match):
        cs.add(*ping)
    assert cs.n_samples == 0


def test_add_many_names_the_bad_ping_and_records_nothing():
    cs = ClockSync()
    with pytest.raises(ClockSyncError, match="ping 2: t_recv"):
        cs.add_many([1.0, 2.0, 3.0], [1, 2, 3], [1.1, 2.1, 2.9])
    with pytest.raises(ClockSyncError, match="same length"):
        cs.add_many([1.0, 2.0], [1, 2, 3], [1.1, 2.1, 3.1])
    with pytest.raises(ClockSyncError, match=r"device_us\[1\] = 4294967296"):
        cs.add_many([1.0, 2.0], [1, 1 << 32], [1.1, 2.1])
    assert cs.n_samples == 0


def test_degenerate_sessions():
    cs = ClockSync()
    cs.add_many([1.0, 1.0, 1.0], [1, 2, 3], [1.1, 1.1, 1.1])
    with pytest.raises(ClockSyncError, match="share one host time"):
        cs.fit()
    cs.reset()
    cs.add_many([1.0, 2.0, 3.0], [7, 7, 7], [1.1, 2.1, 3.1])
    with pytest.raises(ClockSyncError, match="did not advance"):
        cs.fit()


def test_wrong_units_are_caught_by_the_drift_limit():
    """Device time passed in ms instead of µs: a rate of 0.001, not a ±0.5 % resonator."""
    rng = np.random.default_rng(13)
    t_send, raw, t_recv = stamp(*pings(rng, seconds=2.0), 0.0, 1.0)
    cs = ClockSync()
    cs.add_many(t_send, raw // 1000, t_recv)
    with pytest.raises(ClockSyncError, match="drift .* ppm exceeds 10000 ppm: pass the device counter in µs"):
        cs.fit()


def test_bounds_rejects_impossible_intervals():
    """A stamp outside its ping's [t_send, t_recv] by far more than the base latency allows."""
    t_send = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    t_recv = t_send + 0.010
    device = np.round((t_send + 0.005) * 1e6).astype(np.int64)
    device[2] += 20_000  # stamped 15 ms after the reply arrived
    cs = ClockSync(method="bounds")
    cs.add_many(t_send, device, t_recv)
    with pytest.raises(ClockSyncError, match="no straight line .* use method='huber'"):
        cs.fit()
    fit = cs.fit(method="huber")  # Huber down-weights the glitch
    assert abs(fit.drift_ppm) < 10.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window_s": 0.0}, "window_s"),
        ({"window_s": math.nan}, "window_s"),
        ({"method": "theil"}, "method = 'theil' is unknown; use one of auto, huber, bounds"),
        ({"quantile": 0.0}, "quantile"),
        ({"quantile": 1.5}, "quantile"),
        ({"bin_s": -1.0}, "bin_s"),
        ({"sigma_floor_s": 0}, "sigma_floor_s"),
        ({"max_drift_ppm": math.nan}, "max_drift_ppm"),
    ],
)
def test_bad_settings(kwargs, match):
    with pytest.raises(ClockSyncError, match=match):
        ClockSync(**kwargs)


def test_bad_fit_arguments():
    cs = ClockSync()
    cs.add_many([1.0, 2.0, 3.0], [1_000_000, 2_000_000, 3_000_000], [1.1, 2.1, 3.1])
    with pytest.raises(ClockSyncError, match="method"):
        cs.fit(method="lsq")
    with pytest.raises(ClockSyncError, match="window_s"):
        cs.fit(window_s=-1.0)


def test_a_failed_interval_programme_leaves_auto_on_the_huber_fit(monkeypatch):
    """HiGHS once gave up on the interval fit's programme (an unknown status) in a crawl on a loaded host, and
    the crawl stopped. ``auto`` now keeps the Huber fit then; only ``bounds``, which asks for that fit, fails."""
    import scipy.optimize

    class GaveUp:
        status, x, message = 4, None, "HiGHS Status 15: model_status is Unknown"

    monkeypatch.setattr(scipy.optimize, "linprog", lambda *a, **k: GaveUp())
    fit, (off_err, drift_err, _conv) = run_goal(1, 1300.0, "auto")
    assert fit.method == "huber"
    assert abs(off_err) < GOAL_OFFSET_US and abs(drift_err) < GOAL_DRIFT_PPM
    with pytest.raises(ClockSyncError, match="interval fit failed"):
        run_goal(1, 1300.0, "bounds")
