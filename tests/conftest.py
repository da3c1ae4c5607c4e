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
