"""Learning domains: virtual acceleration u, squared voltage V², voltage V."""

import numpy as np
import pytest

from host_ilc.errors import LawError
from host_ilc.learning.laws import DOMAIN_X_REF, domain_gain, make_law
from host_ilc.learning.simulate import simulate
from host_ilc.robot.trajectory import builtin


def test_domain_gains_by_hand(default_robot):
    p = default_robot
    x = DOMAIN_X_REF
    per_v2 = (p.alpha * x + p.beta) / p.mass_model
    assert domain_gain(p, "v2") == pytest.approx(per_v2)
    v_ref = np.sqrt((p.k * x + p.zeta) / (p.alpha * x + p.beta))
    assert domain_gain(p, "v") == pytest.approx(per_v2 * 2 * v_ref)
    with pytest.raises(LawError, match="cannot push"):
        domain_gain(p.replace(beta=-1.0), "v2")


@pytest.mark.parametrize("domain", ["v2", "v"])
def test_domain_laws_play_their_signal_as_voltage(default_robot, domain):
    dt = 0.05
    t, y_d = builtin("S").sample(dt)
    law = make_law("adaptive", None, dt, default_robot, domain=domain)
    assert law.domain == domain
    res = simulate(default_robot, law, t, y_d, 6, model="voltage")
    for it in res.iterations:
        expected = (
            np.sqrt(np.clip(it.u, 0, default_robot.v_max**2))
            if domain == "v2"
            else np.clip(it.u, 0, default_robot.v_max)
        )
        assert it.volts == pytest.approx(expected)
        assert it.volts.max() <= default_robot.v_max
    if domain == "v2":  # the V² domain (force ∝ V²) learns; the crude V linearisation need not within 6 trials
        assert res.iterations[-1].maer < 0.5 * res.iterations[0].maer


def test_model_based_domain_model_is_scaled(default_robot):
    law = make_law("norm-optimal", None, 0.05, default_robot, domain="v2")
    base = make_law("norm-optimal", None, 0.05, default_robot)
    assert law.model.Bd == pytest.approx(base.model.Bd * domain_gain(default_robot, "v2"))


def test_linear_model_only_has_the_u_domain(default_robot):
    t, y_d = builtin("S").sample(0.1)
    law = make_law("p", None, 0.1, default_robot, domain="v2")
    with pytest.raises(ValueError, match="voltage model"):
        simulate(default_robot, law, t, y_d, 2, model="linear")


def test_unknown_domain(default_robot):
    with pytest.raises(LawError, match="domain"):
        make_law("p", None, 0.1, default_robot, domain="current")
