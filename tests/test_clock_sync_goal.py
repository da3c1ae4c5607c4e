"""Acceptance: clock sync against the simulated device with a known clock error and latency.

Goal (protocol issue): after 10 s of pings, offset error ≤ 100 µs and drift error ≤ 10 ppm.
Runs in real time (10 s per case), hence ``slow``.
"""

import pytest

from host_ilc.link import Link

WRAP = 1 << 32


@pytest.mark.slow
@pytest.mark.parametrize("ppm, offset_us", [(1300.0, 4_000_000_000), (-2021.0, 123_456)])
def test_offset_within_100us_and_drift_within_10ppm_after_10s(ppm, offset_us):
    url = f"sim://?clock_ppm={ppm}&clock_offset_us={offset_us}&latency_ms=4&jitter_ms=1&seed=11"
    with Link.open(url) as dev:
        fit = dev.sync(seconds=10.0, rate_hz=50.0)
        device = dev.port.sim.device
        rate = 1.0 + ppm * 1e-6
        errors = []
        for host_t in (fit.host_epoch_s, fit.host_epoch_s + fit.span_s / 2, fit.host_epoch_s + fit.span_s):
            truth_us = offset_us + (host_t - device.boot_host) * rate * 1e6
            err = (int(fit.host_to_device_us(host_t)) - truth_us + WRAP / 2) % WRAP - WRAP / 2
            errors.append(abs(err))
    print(
        f"clock sync at {ppm:+.0f} ppm: offset errors {[round(e, 1) for e in errors]} us, drift error {fit.drift_ppm - ppm:+.2f} ppm, {fit.samples_used} pings used"
    )
    assert max(errors) <= 100.0
    assert abs(fit.drift_ppm - ppm) <= 10.0
    assert fit.samples_used >= 50
