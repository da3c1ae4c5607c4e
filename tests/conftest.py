import numpy as np
import pytest

from host_ilc.params import DEAParams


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
