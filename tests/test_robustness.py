"""Mismatch draws and the (strict, unfiltered) robustness analysis."""

import numpy as np
import pytest

from host_ilc.errors import ParameterError
from host_ilc.learning.analysis import lifted_learning_operator, robustness
from host_ilc.learning.laws import make_law
from host_ilc.learning.laws.base import learning_matrix
from host_ilc.learning.robustness import draw_mismatch
from host_ilc.robot.params import REQUIRED_KEYS


def test_draws_scale_every_parameter_within_the_band(default_robot):
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = draw_mismatch(default_robot, 0.3, rng)
        ratios = np.array([getattr(p, k) / getattr(default_robot, k) for k in REQUIRED_KEYS])
        assert np.all(ratios >= 0.7 - 1e-12) and np.all(ratios <= 1.3 + 1e-12)
        assert len(set(np.round(ratios, 12))) > 1  # independent, not one common factor
    with pytest.raises(ParameterError, match="mismatch"):
        draw_mismatch(default_robot, 1.5, rng)


def test_probed_operator_equals_the_toeplitz_one(default_robot):
    law = make_law("pd", 500.0, 0.05, default_robot)
    assert lifted_learning_operator(law, 40) == pytest.approx(learning_matrix(law, 40))


def test_gradient_law_tolerates_mismatch_and_d2_does_not(default_robot):
    grad = robustness(lambda dt: make_law("gradient", 1.0, dt, default_robot), default_robot, 10.0, 0.05)
    assert grad["norm_2"] < 1 and grad["monotonic_margin"] > 0
    assert grad["tolerated_mismatch"]["mass"]["increase"] > 0.3
    d2 = robustness(lambda dt: make_law("d2", 0.05, dt, default_robot), default_robot, 10.0, 0.05)
    assert d2["norm_2"] >= 1 and all(v == {"decrease": 0.0, "increase": 0.0} for v in d2["tolerated_mismatch"].values())
