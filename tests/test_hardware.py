"""On a real UNO with the host-ilc firmware: set HOST_ILC_PORT (e.g. /dev/ttyACM0). Skipped otherwise.

Nothing here drives the amplifier above a few percent of Vmax, and every test ends with ABORT.
"""

import os

import numpy as np
import pytest

from host_ilc.link import Link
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
