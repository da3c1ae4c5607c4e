"""Norm-optimal ILC: the O(n) Riccati/two-point-boundary solver equals the lifted normal equations."""

import numpy as np
import pytest

from host_ilc.errors import LawError
from host_ilc.learning.laws.norm_optimal import RiccatiSolver, solve_lifted, solve_riccati
from host_ilc.learning.lifted import lifted_matrix
from host_ilc.robot.model import StateSpace


@pytest.fixture(scope="module")
def gain0(default_robot_module):
    return default_robot_module.mass_model / default_robot_module.k


@pytest.fixture(scope="module")
def default_robot_module():
    from host_ilc.robot.params import DEAParams

    return DEAParams.preset("default")


@pytest.mark.parametrize("dt, n", [(0.01, 300), (0.001, 400), (0.05, 60)])
@pytest.mark.parametrize("s_rel, r_rel", [(1e-3, 0.0), (1e-6, 1e-4), (1e-1, 0.0), (0.0, 1e-2)])
def test_riccati_equals_lifted(default_robot_module, gain0, dt, n, s_rel, r_rel):
    model = StateSpace.from_params(default_robot_module).discretize(dt)
    rng = np.random.default_rng(n)
    e = np.concatenate(([0.0], 0.05 * rng.standard_normal(n)))
    u = 100 * rng.standard_normal(n + 1)
    ref = solve_lifted(model, e, u, 1.0, s_rel * gain0**2, r_rel * gain0**2)
    fast = solve_riccati(model, e, u, 1.0, s_rel * gain0**2, r_rel * gain0**2)
    assert np.max(np.abs(fast - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_lifted_solution_satisfies_the_normal_equations(default_robot_module, gain0):
    model = StateSpace.from_params(default_robot_module).discretize(0.02)
    n = 200
    rng = np.random.default_rng(1)
    e = np.concatenate(([0.0], rng.standard_normal(n)))
    u = rng.standard_normal(n + 1)
    q, s, r = 2.0, 1e-3 * gain0**2, 1e-4 * gain0**2
    du = solve_lifted(model, e, u, q, s, r)[:n]
    G = lifted_matrix(model, n)
    # gradient of J = q|e - G du|² + s|du|² + r|u + du|² vanishes at the optimum
    grad = -2 * q * G.T @ (e[1:] - G @ du) + 2 * s * du + 2 * r * (u[:n] + du)
    assert np.max(np.abs(grad)) <= 1e-9 * np.max(np.abs(2 * q * G.T @ e[1:]))


def test_converges_in_one_trial_on_an_exact_model(default_robot_module, gain0):
    """With a tiny input-change weight and no input weight, one update removes the error on the model."""
    dt, n = 0.02, 250
    model = StateSpace.from_params(default_robot_module).discretize(dt)
    t = np.arange(n + 1) * dt
    y_d = 0.1 * np.sin(np.pi * t / t[-1]) ** 2
    u = np.zeros(n + 1)
    e0 = y_d - model.simulate(u)
    u1 = u + solve_riccati(model, e0, u, 1.0, 1e-10 * gain0**2)
    e1 = y_d - model.simulate(u1)
    assert np.max(np.abs(e1)) < 1e-4 * np.max(np.abs(e0))


def test_larger_input_change_weight_learns_less(default_robot_module, gain0):
    model = StateSpace.from_params(default_robot_module).discretize(0.02)
    n = 200
    e = np.concatenate(([0.0], np.full(n, 0.1)))
    u = np.zeros(n + 1)
    small = np.linalg.norm(solve_riccati(model, e, u, 1.0, 1e-4 * gain0**2))
    large = np.linalg.norm(solve_riccati(model, e, u, 1.0, 1e-1 * gain0**2))
    assert large < small


def test_solver_is_reusable_and_rejects_bad_input(default_robot_module, gain0):
    model = StateSpace.from_params(default_robot_module).discretize(0.01)
    solver = RiccatiSolver(model, 1.0, 1e-3 * gain0**2)
    rng = np.random.default_rng(3)
    for n in (100, 150):  # one solver, several trial lengths
        e = np.concatenate(([0.0], rng.standard_normal(n)))
        u = np.zeros(n + 1)
        assert solver(e, u) == pytest.approx(solve_lifted(model, e, u, 1.0, 1e-3 * gain0**2), rel=1e-8, abs=1e-12)
    with pytest.raises(LawError, match="same length"):
        solver(np.zeros(5), np.zeros(6))


@pytest.mark.parametrize(
    "q, s, r, fragment",
    [
        (0.0, 1.0, 0.0, "q must be positive"),
        (1.0, 0.0, 0.0, "cannot both be 0"),
        (1.0, -1.0, 0.0, "≥ 0"),
        (1.0, float("nan"), 0.0, "finite"),
    ],
)
def test_bad_weights(default_robot_module, q, s, r, fragment):
    model = StateSpace.from_params(default_robot_module).discretize(0.01)
    with pytest.raises(LawError, match=fragment):
        RiccatiSolver(model, q, s, r)
    with pytest.raises(LawError, match=fragment):
        solve_lifted(model, np.zeros(10), np.zeros(10), q, s, r)
