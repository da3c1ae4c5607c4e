"""On a real UNO with the host-ilc firmware: set HOST_ILC_PORT (e.g. /dev/ttyACM0). Skipped otherwise.

Nothing here drives the amplifier above a few percent of Vmax, and every test ends with ABORT.
"""

import os

import numpy as np
import pytest

from host_ilc.device.link import Link
from host_ilc.protocol import SPEC_HASH

pytestmark = pytest.mark.hardware


@pytest.fixture
def dev():
    with Link.open(os.environ["HOST_ILC_PORT"]) as link:
        yield link


def test_handshake_and_clock(dev):
    assert dev.info.spec_hash == SPEC_HASH
    fit = dev.sync(seconds=3.0)
    assert abs(fit.drift_ppm) < 5000  # a ceramic resonator is within ±0.5 %


def test_small_table_plays_and_ends_safe(dev):
    codes = np.round(np.linspace(0, 0.05, 26) * dev.info.vmax_code).astype(int)  # at most 5 % of Vmax
    dev.upload_lut(codes)
    dev.upload_feet([])
    fit = dev.sync(seconds=1.0)
    dev.arm(int(fit.host_to_device_us(dev.clock() + 0.3)))
    done = dev.wait_event("TRIAL_DONE", timeout=10)
    assert done["reason"] == 0 and done["samples"] == codes.size
    status = dev.status()
    assert status["output_code"] == 0 and status["feet"] == 0


@pytest.mark.skipif(
    not (os.environ.get("HOST_ILC_MOCAP") and os.environ.get("HOST_ILC_CONFIG")),
    reason="set HOST_ILC_CONFIG (robot.toml) and HOST_ILC_MOCAP (e.g. 'csv:/takes?x=distance(robot:EA1,robot:EA3)&zero=1', a Motive export)",
)
def test_one_trial_is_measured_and_aligned_by_the_lab_motion_capture(dev):
    """A 2 s trial at 5 % of Vmax (below actuation: the robot stays put) through the lab's own measurement source."""
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.trial import TrialClock, run_trial
    from host_ilc.measurement.sources import open_source

    dev.check_config(RobotConfig.from_toml(os.environ["HOST_ILC_CONFIG"]))
    codes = np.round(np.linspace(0, 0.05, 2 * dev.info.knot_rate_hz + 1) * dev.info.vmax_code).astype(int)
    source = open_source(os.environ["HOST_ILC_MOCAP"], os.environ["HOST_ILC_PORT"])
    res = run_trial(dev, 0, codes, [], source, TrialClock())
    assert res.status == "ok", res.reason
    assert res.y.size == codes.size and np.all(np.isfinite(res.y))
    status = dev.status()
    assert status["output_code"] == 0 and status["feet"] == 0
