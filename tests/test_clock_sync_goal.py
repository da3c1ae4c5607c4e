"""Acceptance: clock sync against the simulated device with a known clock error and latency.

Goal (protocol issue): after 10 s of pings, offset error ≤ 100 µs and drift error ≤ 10 ppm.
Runs in real time (10 s per case), hence ``slow``; each case runs in a fresh Python process so that
threads left by other tests cannot delay the simulated device's timestamps.
"""

import json
import subprocess
import sys

import pytest

MEASURE = r"""
import json, sys
sys.setswitchinterval(1e-4)
from host_ilc.device.link import Link
ppm, offset_us = float(sys.argv[1]), int(sys.argv[2])
WRAP = 1 << 32
url = f"sim://?clock_ppm={ppm}&clock_offset_us={offset_us}&latency_ms=4&jitter_ms=1&seed=11"
with Link.open(url) as dev:
    fit = dev.sync(seconds=10.0, rate_hz=50.0)
    device = dev.port.sim.device
    rate = 1.0 + ppm * 1e-6
    errors = []
    for host_t in (fit.host_epoch_s, fit.host_epoch_s + fit.span_s / 2, fit.host_epoch_s + fit.span_s):
        truth_us = offset_us + (host_t - device.boot_host) * rate * 1e6
        errors.append(abs((int(fit.host_to_device_us(host_t)) - truth_us + WRAP / 2) % WRAP - WRAP / 2))
print(json.dumps({"offset_errors_us": errors, "drift_error_ppm": fit.drift_ppm - ppm, "used": fit.samples_used,
                  "method": fit.method, "residual_rms_s": fit.residual_rms_s}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("ppm, offset_us", [(1300.0, 4_000_000_000), (-2021.0, 123_456)])
def test_offset_within_100us_and_drift_within_10ppm_after_10s(ppm, offset_us):
    proc = subprocess.run(
        [sys.executable, "-c", MEASURE, str(ppm), str(offset_us)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    print(f"clock sync at {ppm:+.0f} ppm: {result}")
    assert max(result["offset_errors_us"]) <= 100.0
    assert abs(result["drift_error_ppm"]) <= 10.0
    assert result["used"] >= 50
