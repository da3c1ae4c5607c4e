import sys

import numpy as np
import pytest

# The simulated device runs in a thread beside the host link. With the default 5 ms GIL switch
# interval, a busy thread can hold back the device's timestamp by milliseconds, which is link
# behaviour no real UNO has; 0.1 ms keeps the simulated timing faithful for the real-time tests.
sys.setswitchinterval(1e-4)

from host_ilc.robot.params import DEAParams  # noqa: E402  (after the switch interval is set)


@pytest.fixture
def table1() -> DEAParams:
    return DEAParams.preset("paper-table1")


@pytest.fixture
def default_robot() -> DEAParams:
    return DEAParams.preset("default")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def pytest_collection_modifyitems(config, items):
    """Tests marked ``hardware`` need a real UNO: they run only when HOST_ILC_PORT names its port."""
    import os

    if os.environ.get("HOST_ILC_PORT"):
        return
    skip = pytest.mark.skip(reason="needs a real Arduino UNO: set HOST_ILC_PORT to its serial port")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
