"""The simulation loop: paper indexing, hand iteration, voltage path through eq. 16."""

import numpy as np
import pytest

from host_ilc.learning.analysis import iteration_matrix
from host_ilc.learning.laws import D2Law
from host_ilc.learning.metrics import maer
from host_ilc.learning.simulate import simulate
from host_ilc.robot.model import StateSpace
from host_ilc.robot.plant import VoltagePlant, measured_velocity
from host_ilc.robot.trajectory import builtin
from host_ilc.robot.voltage import virtual_to_voltage


def test_maer_is_table2_footnote():
    y_d = np.array([0.0, 0.1, 0.25, 0.2])
    y = np.array([0.0, 0.12, 0.2, 0.2])
    # e_max = 0.05, y_d,max = 0.25 -> 20 %
    assert maer(y_d, y) == pytest.approx(20.0)
    with pytest.raises(ValueError):
        maer(np.zeros(3), np.zeros(3))


def test_linear_loop_equals_hand_iteration(table1):
    dt = 0.05
    t, y_d = builtin("S").sample(dt)
    law = D2Law(0.5, dt)
    res = simulate(table1, law, t, y_d, iterations=4)
    assert [it.index for it in res.iterations] == [0, 1, 2, 3, 4]
    assert np.all(res.iterations[0].u == 0)  # u0 = 0, the zeroth iteration
    assert res.iterations[0].maer == pytest.approx(100.0)
    model = StateSpace.from_params(table1).discretize(dt)
    u = np.zeros_like(y_d)
    for it in res.iterations:
        assert it.u == pytest.approx(u, abs=1e-12)
        y = model.simulate(u)
        assert it.y == pytest.approx(y, abs=1e-14)
        assert it.maer == pytest.approx(maer(y_d, y))
        edd = np.diff(np.concatenate(([0.0], y_d - y)), 2) / dt**2  # samples 0..N-1, with e[-1] = 0
        u = u + 0.5 * np.concatenate((edd, edd[-1:]))
    assert res.maer == [it.maer for it in res.iterations[1:]]


def test_errors_evolve_by_the_iteration_matrix(table1):
    dt = 0.1
    t, y_d = builtin("M").sample(dt)
    law = D2Law(1.0, dt)
    res = simulate(table1, law, t, y_d, iterations=3)
    T = iteration_matrix(law, StateSpace.from_params(table1).discretize(dt), t.size - 1)
    for a, b in zip(res.iterations, res.iterations[1:], strict=False):
        assert b.e[1:] == pytest.approx(T @ a.e[1:], rel=1e-8, abs=1e-12)


def test_voltage_model_uses_previous_trial_measurement(default_robot):
    dt = 0.02
    t, y_d = builtin("S").sample(dt)
    law = D2Law(1e5, dt)  # u = γ·ÿ_d must beat friction (u·m > ζ) for the robot to move
    res = simulate(default_robot, law, t, y_d, iterations=3, model="voltage")
    assert np.all(res.iterations[0].volts == 0)  # u0 = 0 at rest -> V = 0
    plant = VoltagePlant(default_robot, dt)
    for prev, cur in zip(res.iterations, res.iterations[1:], strict=False):
        expected = virtual_to_voltage(cur.u, prev.y, measured_velocity(prev.y, dt), default_robot).volts
        assert cur.volts == pytest.approx(expected)
        assert cur.y == pytest.approx(plant.run(cur.volts).x)
        assert cur.volts.max() <= default_robot.v_max
    assert np.max(res.iterations[-1].y) > 0  # the robot did move


def test_keep_drops_signals_but_not_maer(table1):
    dt = 0.1
    t, y_d = builtin("S").sample(dt)
    res = simulate(table1, D2Law(0.05, dt), t, y_d, iterations=5, keep=lambda k: k == 5)
    assert len(res.maer) == 5
    assert res.iterations[2].y.size == 0 and res.iterations[5].y.size == t.size


def test_bad_arguments(table1):
    t, y_d = builtin("S").sample(0.1)
    with pytest.raises(ValueError, match="model"):
        simulate(table1, D2Law(0.05, 0.1), t, y_d, 2, model="quantum")
    with pytest.raises(ValueError, match="iterations"):
        simulate(table1, D2Law(0.05, 0.1), t, y_d, 0)
