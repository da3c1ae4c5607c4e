"""Voltage constraints: no law ever emits a voltage outside the limits (property-based)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from host_ilc.errors import LawError
from host_ilc.learning.constraints import VoltageLimits
from host_ilc.learning.laws import make_law
from host_ilc.robot.params import DEAParams
from host_ilc.robot.voltage import virtual_to_voltage

LIMITS = [VoltageLimits(3.4), VoltageLimits(3.4, 1.8), VoltageLimits(3.4, 1.8, 20.0), VoltageLimits(4.0, 0.0, 5.0)]
volts = arrays(
    np.float64,
    st.integers(2, 300),
    elements=st.one_of(st.floats(-10, 10), st.sampled_from([float("nan"), float("inf"), -float("inf")])),
)


@settings(max_examples=200, deadline=None)
@given(volts, st.sampled_from(LIMITS))
def test_projection_always_satisfies_every_constraint(v, limits):
    out = limits.project(v, 0.01)
    assert limits.violations(out, 0.01) == []
    assert np.all(out <= limits.v_max) and np.all(out >= 0)


@settings(max_examples=100, deadline=None)
@given(volts, st.sampled_from(LIMITS))
def test_projection_is_idempotent_and_never_raises_an_allowed_value(v, limits):
    once = limits.project(v, 0.01)
    assert np.array_equal(limits.project(once, 0.01), once)
    clipped = np.clip(np.nan_to_num(v, nan=0.0, posinf=limits.v_max, neginf=0.0), 0, limits.v_max)
    active = clipped >= limits.v_min  # outside the dead band, the projection only ever lowers
    assert np.all(once[active] <= clipped[active] + 1e-12)


def test_slew_limit_by_hand():
    lim = VoltageLimits(3.4, 1.8, slew_kv_per_s=10.0)  # 0.1 kV per 10 ms
    out = lim.project(np.array([0.0, 3.0, 3.0, 3.0, 0.0]), 0.01)
    # 0 and v_min count as one level (crossing the dead band is free), then ramps of 0.1 kV up and down
    assert out == pytest.approx([0.0, 1.9, 2.0, 1.9, 0.0])


def test_dead_band_snaps_to_nearer_end():
    out = VoltageLimits(3.4, 1.8).project(np.array([0.5, 0.95, 1.7, 2.5]), 0.01)
    assert out == pytest.approx([0.0, 1.8, 1.8, 2.5])


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["d2", "p", "pd", "inverse", "gradient", "norm-optimal", "adaptive"]),
    st.integers(0, 2**32 - 1),
    st.floats(1e-4, 1e3),
)
def test_no_law_ever_emits_a_voltage_outside_the_limits(name, seed, scale):
    """Random errors of any size, through any law, eq. 16 and the projection: the voltage stays legal."""
    params = DEAParams.preset("default")
    dt, n = 0.05, 200
    rng = np.random.default_rng(seed)
    law = make_law(name, None, dt, params)
    y_d = np.concatenate(([0.0], np.abs(rng.standard_normal(n)) * 0.1))
    u = law.initial_input(y_d) if hasattr(law, "initial_input") else np.zeros(n + 1)
    e = scale * rng.standard_normal(n + 1)
    u = law.update(u, e)
    x = np.abs(rng.standard_normal(n + 1)) * 0.3
    v = virtual_to_voltage(u, x, rng.standard_normal(n + 1), params).volts
    limits = VoltageLimits.from_params(params, slew_kv_per_s=50.0)
    out = limits.project(v, dt)
    assert limits.violations(out, dt) == []


@pytest.mark.parametrize(
    "kwargs, fragment",
    [(dict(v_max=0), "v_max"), (dict(v_max=3.4, v_min=3.4), "v_min"), (dict(v_max=3.4, slew_kv_per_s=0), "slew")],
)
def test_bad_limits(kwargs, fragment):
    with pytest.raises(LawError, match=fragment):
        VoltageLimits(**kwargs)
