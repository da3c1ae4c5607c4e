"""P/PD (with Q-filter), model-inverse, gradient and norm-optimal laws on the linear model."""

import numpy as np
import pytest

from host_ilc.errors import LawError
from host_ilc.learning.filters import qfilter
from host_ilc.learning.laws.base import learning_matrix
from host_ilc.learning.laws.model_based import MAX_DENSE_INVERSE, GradientLaw, InverseLaw, NormOptimalLaw, PDLaw, PLaw
from host_ilc.learning.laws.norm_optimal import solve_lifted
from host_ilc.learning.lifted import lifted_matrix
from host_ilc.robot.model import StateSpace


@pytest.fixture
def model(default_robot):
    return StateSpace.from_params(default_robot).discretize(0.02)


@pytest.fixture
def y_d():
    t = np.arange(501) * 0.02
    return 0.1 * np.sin(np.pi * t / t[-1]) ** 2


def test_p_and_pd_by_hand():
    e = np.array([0.0, 1.0, 3.0, 2.0])
    u = np.array([5.0, 5.0, 5.0, 5.0])
    assert PLaw(2.0, 0.5).update(u, e) == pytest.approx([7.0, 11.0, 9.0, 9.0])
    # PD: γ(e[j+1] + Td (e[j+1]-e[j])/dt), Td = 0.5, dt = 0.5 -> γ(2e[j+1] - e[j])
    assert PDLaw(2.0, 0.5, 0.5).update(u, e) == pytest.approx([5 + 2 * 2, 5 + 2 * 5, 5 + 2 * 1, 5 + 2 * 1])


@pytest.mark.parametrize("law", [PLaw(0.7, 0.1), PDLaw(0.7, 0.1, 0.25)])
def test_learning_column_matches_update(law, rng):
    n = 20
    e = np.concatenate(([0.0], rng.standard_normal(n)))
    du = law.update(np.zeros(n + 1), e)
    assert du[:n] == pytest.approx(learning_matrix(law, n) @ e[1:])


def test_q_filter_is_applied_to_the_change(rng):
    e = np.concatenate(([0.0], rng.standard_normal(400)))
    u = rng.standard_normal(401)
    law = PLaw(3.0, 0.01, q_cutoff_hz=2.0)
    raw = PLaw(3.0, 0.01).update(np.zeros(401), e)
    assert law.update(u, e) == pytest.approx(u + qfilter(raw, 2.0, 0.01))
    with pytest.raises(LawError, match="Toeplitz"):
        law.learning_column(10)


def test_inverse_converges_in_one_trial_on_the_exact_model(model, y_d):
    law = InverseLaw(model)
    u = np.zeros_like(y_d)
    e0 = y_d - model.simulate(u)
    e1 = y_d - model.simulate(law.update(u, e0))
    assert np.abs(e1).max() < 1e-9 * np.abs(e0).max()


def test_inverse_with_half_gain_halves_the_error(model, y_d):
    u = np.zeros_like(y_d)
    e0 = y_d - model.simulate(u)
    e1 = y_d - model.simulate(InverseLaw(model, gain=0.5).update(u, e0))
    assert e1[1:] == pytest.approx(0.5 * e0[1:], rel=1e-6, abs=1e-12)


def test_inverse_refuses_huge_dense_problems(model):
    n = MAX_DENSE_INVERSE + 1
    with pytest.raises(LawError, match="dense"):
        InverseLaw(model).update(np.zeros(n + 1), np.zeros(n + 1))


def test_gradient_is_monotonic_on_the_model_and_uses_the_true_norm(model, y_d):
    law = GradientLaw(model, gain=1.0)
    n = y_d.size - 1
    _, sigma2 = law._op(n)
    assert sigma2 == pytest.approx(np.linalg.norm(lifted_matrix(model, n), 2) ** 2, rel=1e-6)
    u = np.zeros_like(y_d)
    norms = []
    for _ in range(8):
        e = y_d - model.simulate(u)
        norms.append(np.linalg.norm(e))
        u = law.update(u, e)
    assert all(b < a for a, b in zip(norms, norms[1:], strict=False))


def test_norm_optimal_law_is_the_lifted_optimum(model, default_robot, rng):
    g0 = default_robot.mass_model / default_robot.k
    law = NormOptimalLaw(model, g0, s_rel=1e-3, r_rel=1e-4, gain=0.8)
    n = 300
    e = np.concatenate(([0.0], 0.05 * rng.standard_normal(n)))
    u = 50 * rng.standard_normal(n + 1)
    expected = u + 0.8 * solve_lifted(model, e, u, 1.0, 1e-3 * g0**2, 1e-4 * g0**2)
    assert law.update(u, e) == pytest.approx(expected, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda m: PLaw(0, 0.02), "gain"),
        (lambda m: PLaw(-1, 0.02), "gain"),
        (lambda m: PDLaw(1, 0.02, -0.1), "derivative time"),
        (lambda m: PLaw(1, 0.02, q_cutoff_hz=30), "Nyquist"),
        (lambda m: NormOptimalLaw(m, 0.0), "static gain"),
        (lambda m: NormOptimalLaw(m, 1.0, s_rel=0.0, r_rel=0.0), "cannot both be 0"),
    ],
)
def test_bad_settings_are_clear(model, make, fragment):
    with pytest.raises(LawError, match=fragment):
        make(model)


def test_shape_mismatch(model):
    with pytest.raises(LawError, match="equal-length"):
        InverseLaw(model).update(np.zeros(5), np.zeros(6))
