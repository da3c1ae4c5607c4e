"""Lifted model and convergence analysis, on cases with known answers."""

import math

import numpy as np
import pytest

import host_ilc.learning.analysis as analysis_mod
from host_ilc.errors import AnalysisError
from host_ilc.learning.analysis import analyze, induced_norm, iteration_column, iteration_matrix
from host_ilc.learning.laws import D2Law
from host_ilc.learning.lifted import ToeplitzOperator, lifted_column, lifted_matrix
from host_ilc.robot.model import DiscreteModel, StateSpace


def unit_delay(b: float, dt: float) -> DiscreteModel:
    """y[j+1] = b·u[j]: lifted G = b·I (h1 = b, every later Markov parameter 0)."""
    return DiscreteModel(Ad=np.zeros((1, 1)), Bd=np.array([b]), C=np.array([1.0]), dt=dt)


class Proportional:
    """Δu[j] = l0·e[j+1] (a test law with a one-tap learning column)."""

    name = "p-test"

    def __init__(self, gain, dt):
        self.gain, self.dt = gain, dt

    def learning_column(self, n):
        col = np.zeros(n)
        col[0] = self.gain
        return col


def test_lifted_matrix_reproduces_simulation(table1, rng):
    model = StateSpace.from_params(table1).discretize(0.01)
    n = 300
    u = rng.standard_normal(n + 1)
    y = model.simulate(u)
    G = lifted_matrix(model, n)
    assert np.allclose(np.triu(G, 1), 0)
    assert G[0, 0] == pytest.approx(model.C @ model.Bd)  # first affected output is y[1]
    assert y[0] == 0.0
    assert G @ u[:n] == pytest.approx(y[1:], rel=1e-9, abs=1e-15)


def test_iteration_matrix_predicts_the_next_trial_exactly(table1, rng):
    dt, n = 0.02, 200
    model = StateSpace.from_params(table1).discretize(dt)
    law = D2Law(gain=0.5, dt=dt)
    y_d = np.concatenate(([0.0], 0.1 * np.sin(np.linspace(0, 3, n)) ** 2))
    u = 50 * rng.standard_normal(n + 1)
    e0 = y_d - model.simulate(u)
    e1 = y_d - model.simulate(law.update(u, e0))
    T = iteration_matrix(law, model, n)
    assert e1[1:] == pytest.approx(T @ e0[1:], rel=1e-8, abs=1e-12)


def test_proportional_on_unit_delay_known_answers():
    # T = (1 - b·l0)·I exactly: spectral radius = 2-norm = frequency max = |1 - b·l0|
    model = unit_delay(b=2.0, dt=0.1)
    rep = analyze(Proportional(0.3, 0.1), model, samples=40)
    assert rep.spectral_radius == pytest.approx(0.4)
    assert rep.norm_2 == pytest.approx(0.4)
    assert rep.freq_max == pytest.approx(0.4)
    assert rep.verdict == "monotonic"
    assert "decrease monotonically" in rep.explanation
    # halving at the fundamental: 0.4^k = 0.5
    assert rep.trials_to_halve_fundamental == pytest.approx(math.log(0.5) / math.log(0.4))
    bad = analyze(Proportional(1.5, 0.1), model, samples=40)  # |1 - 3| = 2
    assert bad.spectral_radius == pytest.approx(2.0)
    assert bad.verdict == "diverges"
    assert "grow" in bad.explanation


def test_d2_on_unit_delay_matches_closed_form():
    # T(z) = 1 - c(1 - z^-1)^2 with c = b·γ/dt²; on the unit circle
    # |T|² = 1 + 8cq - 16c(1-c)q² (q = sin²(ω/2)), whose maximum is 1/(1-c) at q = 1/(4(1-c)).
    b, gamma, dt = 0.002, 0.5, 0.1  # c = 0.1
    c = b * gamma / dt**2
    rep = analyze(D2Law(gamma, dt), unit_delay(b, dt), samples=1000)
    assert rep.diagonal == pytest.approx(1 - c)
    assert rep.spectral_radius == pytest.approx(abs(1 - c))
    assert rep.freq_max == pytest.approx(1 / math.sqrt(1 - c), rel=1e-6)
    q_star = 1 / (4 * (1 - c))
    assert rep.freq_max_hz == pytest.approx(2 * math.asin(math.sqrt(q_star)) / (2 * math.pi * dt), rel=2e-3)
    # a finite section of a Toeplitz operator never exceeds the symbol's maximum, and approaches it
    assert rep.norm_2 <= rep.freq_max + 1e-12
    assert rep.norm_2 > rep.freq_max - 1e-3
    assert rep.verdict == "eventual"


def test_power_iteration_norm_matches_dense(table1, monkeypatch):
    dt, n = 0.01, 1200
    model = StateSpace.from_params(table1).discretize(dt)
    col = iteration_column(D2Law(0.05, dt), model, n)
    dense = float(np.linalg.norm(ToeplitzOperator(col).dense(), 2))
    monkeypatch.setattr(analysis_mod, "DENSE_LIMIT", 10)
    sym = analyze(D2Law(0.05, dt), model, samples=n)
    estimate = induced_norm(col, start_omega_dt=2 * np.pi * sym.freq_max_hz * dt)
    assert estimate <= dense * (1 + 1e-12)  # a Rayleigh quotient is a lower bound
    assert estimate == pytest.approx(dense, rel=1e-4)


def test_toeplitz_operator_matches_dense(rng):
    col = rng.standard_normal(300)
    op = ToeplitzOperator(col)
    dense = op.dense()
    x = rng.standard_normal(300)
    assert op.matvec(x) == pytest.approx(dense @ x)
    assert op.rmatvec(x) == pytest.approx(dense.T @ x)


def test_paper_d2_law_on_table1_is_not_monotonic(table1):
    """The reproduction note's claim, computed: γ = 0.05 on M converges only eventually and learns nothing slow."""
    dt = 0.01
    model = StateSpace.from_params(table1).discretize(dt)
    rep = analyze(D2Law(0.05, dt), model, samples=4000)
    h1 = lifted_column(model, 1)[0]
    assert rep.spectral_radius == pytest.approx(abs(1 - 0.05 * h1 / dt**2))
    assert rep.spectral_radius < 1 < rep.norm_2
    assert rep.verdict == "eventual"
    # frequency response at the fundamental (0.025 Hz) from the continuous model: 1 + γ ω² G(jω) > 1
    w = 2 * np.pi / 40
    g = StateSpace.from_params(table1).frequency_response(np.array([w]))[0]
    assert rep.factor_at_fundamental == pytest.approx(abs(1 + 0.05 * w**2 * g), rel=1e-6)
    assert rep.factor_at_fundamental > 1
    assert math.isinf(rep.trials_to_halve_fundamental)


def test_analysis_rejects_mismatched_dt(table1):
    model = StateSpace.from_params(table1).discretize(0.01)
    with pytest.raises(AnalysisError, match="differs"):
        analyze(D2Law(0.05, 0.02), model, samples=100)
