"""The paper's D² law (eq. 17) and its lifted form."""

import numpy as np
import pytest

from host_ilc.errors import LawError
from host_ilc.learning.laws import D2Law, make_law, second_difference
from host_ilc.learning.laws.base import LearningLaw, learning_matrix


def test_second_difference_hand_computed():
    e = np.array([0.0, 1.0, 4.0, 9.0, 16.0])  # e = j², dt = 0.5
    dt = 0.5
    # j=0: (e1 - 2 e0 + e[-1]=0)/dt² = 1/0.25 = 4
    # j=1..3: (e[j+1] - 2e[j] + e[j-1]) = 2 for a parabola -> 8
    # j=4 repeats j=3
    assert second_difference(e, dt) == pytest.approx([4.0, 8.0, 8.0, 8.0, 8.0])


def test_d2_update_is_eq17_by_hand():
    law = D2Law(gain=0.1, dt=0.5)
    u = np.array([1.0, 2.0, 3.0, 4.0])
    e = np.array([0.0, 0.5, -0.5, 0.25])
    edd = [
        (0.5 - 0.0 + 0.0) / 0.25,
        (-0.5 - 1.0 + 0.0) / 0.25,
        (0.25 + 1.0 + 0.5) / 0.25,
    ]
    edd.append(edd[-1])
    expected = u + 0.1 * np.array(edd)
    assert law.update(u, e) == pytest.approx(expected)


def test_update_agrees_with_lifted_learning_matrix(rng):
    n = 12
    law = D2Law(gain=0.3, dt=0.02)
    lmat = learning_matrix(law, n)
    # lower-triangular Toeplitz with first column gain*[1,-2,1]/dt²
    assert np.allclose(np.triu(lmat, 1), 0)
    assert lmat[0, 0] == pytest.approx(0.3 / 0.02**2)
    assert lmat[1, 0] == pytest.approx(-2 * 0.3 / 0.02**2)
    assert lmat[2, 0] == pytest.approx(0.3 / 0.02**2)
    e = np.concatenate(([0.0], rng.standard_normal(n)))  # e[0] = 0: start at rest
    du = law.update(np.zeros(n + 1), e)
    assert du[:n] == pytest.approx(lmat @ e[1:], rel=1e-12)


def test_zero_error_leaves_input_unchanged(rng):
    law = D2Law(gain=0.05, dt=0.01)
    u = rng.standard_normal(50)
    assert np.array_equal(law.update(u, np.zeros(50)), u)


@pytest.mark.parametrize("gain", [0, -0.05, float("nan"), float("inf"), True, "0.05"])
def test_bad_gain_rejected_with_advice(gain):
    with pytest.raises(LawError, match="gain"):
        D2Law(gain=gain, dt=0.01)


def test_bad_dt_and_shapes_rejected():
    with pytest.raises(LawError, match="dt"):
        D2Law(gain=0.05, dt=0)
    with pytest.raises(LawError, match="lengths differ"):
        D2Law(0.05, 0.01).update(np.zeros(5), np.zeros(6))


def test_make_law_unknown_name():
    with pytest.raises(LawError, match="unknown law 'pid'"):
        make_law("pid", 0.1, 0.01)
    assert isinstance(make_law("d2", 0.1, 0.01), LearningLaw)


def test_d2_with_q_filter_filters_the_change(rng):
    from host_ilc.learning.filters import qfilter

    e = np.concatenate(([0.0], rng.standard_normal(300)))
    u = rng.standard_normal(301)
    plain = D2Law(0.05, 0.01).update(np.zeros(301), e)
    filtered = D2Law(0.05, 0.01, q_cutoff_hz=2.0).update(u, e)
    assert filtered == pytest.approx(u + qfilter(plain, 2.0, 0.01))
    with pytest.raises(LawError, match="Toeplitz"):
        D2Law(0.05, 0.01, q_cutoff_hz=2.0).learning_column(10)
    with pytest.raises(LawError, match="Nyquist"):
        D2Law(0.05, 0.01, q_cutoff_hz=80.0)
