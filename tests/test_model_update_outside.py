"""model-update on robots that are not its model (host_ilc.robot.dynamics): it checks its model against every
trial, follows a drifting robot instead of diverging, never plays a table its model predicts worse than the
best, and does not get worse on noise-free trials."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import host_ilc.learning.laws.model_update as mu
from host_ilc.learning.best_input import best_input
from host_ilc.learning.laws import make_law
from host_ilc.learning.metrics import maer
from host_ilc.learning.robustness import draw_mismatch
from host_ilc.robot.dynamics import load_dynamics
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback

ROOT = Path(__file__).resolve().parents[1]
P = DEAParams.preset("default")
PB = Playback.default(P.v_max)
DT = 1.0 / PB.knot_rate_hz
NOISE = 0.002


def reference(seconds: float = 10.0) -> np.ndarray:
    """A smooth rise to 0.1 cm over ``seconds`` (like S, whose floor is a code step: 0.06 % here): short, so
    that a test solves fast."""
    tau = np.arange(0.0, seconds + 1e-9, DT) / seconds
    return 0.1 * (3 * tau**2 - 2 * tau**3)


def learn_on(robot, y_d, itns, noise=NOISE, seed=0):
    """The device's pipeline on a simulated robot, as bench/learn_outside.py plays it: true MAER by ITN, the
    robot's state before each trial, and the law."""
    law = make_law("model-update", None, DT, P, playback=PB)
    u = law.initial_input(y_d)
    state, rest = robot.initial_state(), math.inf
    rng = np.random.default_rng(seed)
    true, states = [], []
    for _ in range(itns + 1):
        states.append(state)
        codes = PB.codes_of(np.sqrt(np.clip(u, 0.0, PB.v_top**2)))
        x_slots, state = robot.trial(PB.slots(codes) * PB.kv_per_code, PB.dt_out, rest, state)
        rest = 0.0
        x = PB.at_knots(x_slots)
        true.append(maer(y_d, x))
        u = law.update(u, y_d - (x + noise * rng.standard_normal(x.size) if noise else x))
    return true, states, law


def test_a_softening_robot_is_followed_not_diverged_from():
    """The issue's divergence: a robot whose stiffness falls and actuation rises over the trials (Mullins-like,
    examples/robots/softening.toml) made the law end 26× worse than its first trial.  Now each trial is within
    the noise plus one trial's drift of the best so far, and the last ones within 2× of the lag bound (trial
    k−1's own best table played on trial k's robot: what knowing each plant one trial late gives)."""
    robot = load_dynamics(str(ROOT / "examples" / "robots" / "softening.toml"), P, seed=3)
    y_d = reference()
    true, states, law = learn_on(robot, y_d, 6)
    history = law.state.history
    lag = [None]
    for k in range(1, len(states)):
        codes = best_input(robot.params_at(k - 1), y_d, PB).codes
        x_slots, _ = robot.trial(PB.slots(codes) * PB.kv_per_code, PB.dt_out, 0.0, states[k])
        lag.append(maer(y_d, PB.at_knots(x_slots)))
    margin = 100.0 * 2.0 * NOISE / float(np.max(y_d))
    for k in range(2, len(true)):
        assert true[k] <= min(true[:k]) + margin + lag[k], (k, true, lag)
    assert max(true[k] / lag[k] for k in (4, 5, 6)) <= 2.0, (true, lag)
    # better than not learning: ITN 0's table played again on the last trial's robot
    codes0 = PB.codes_of(np.sqrt(make_law("model-update", None, DT, P, playback=PB).initial_input(y_d)))
    again = maer(y_d, PB.at_knots(robot.trial(PB.slots(codes0) * PB.kv_per_code, PB.dt_out, 0.0, states[-1])[0]))
    assert true[-1] < 0.5 * again, (true, again)
    assert max(h["prediction_ratio"] for h in history) > 3  # the law saw that its model stopped predicting
    assert law.state.restarts >= 1  # and gave up a best measured on a robot that is gone


def test_the_prediction_ratio_is_about_one_where_the_model_is_right_and_large_where_it_is_not():
    y_d = reference()
    _, _, right = learn_on(load_dynamics(None, P), y_d, 3)
    ratios = [h["prediction_ratio"] for h in right.state.history[1:]]
    assert all(0.5 < r < 2.0 for r in ratios), ratios
    hyst = load_dynamics(str(ROOT / "examples" / "robots" / "fourth-creep.toml"), P)
    _, _, wrong = learn_on(hyst, y_d, 1)
    assert wrong.state.history[0]["prediction_ratio"] > 5  # the nominal plan on a robot with a fourth creep element
    # its trial 1 is the nominal plant's best table as the law solves it (without plan's refinement and descent)
    plan = best_input(P, y_d, PB, max_iterations=mu.INITIAL_ITERATIONS, polish_steps=mu.INITIAL_POLISH_STEPS,
                      refine_evaluations=0, integer_evaluations=0)  # fmt: skip
    assert wrong.state.history[0]["predicted_maer"] == pytest.approx(plan.maer, rel=0.3)


def test_noise_free_trials_do_not_get_worse():
    """σ̂ = 0: the step-back margin is nothing, and the law plays a new table only where its model's promise
    beats the best measured score by the model's last shortfall (today's runs went 0.0625 → 0.0798 % on S)."""
    y_d = reference()
    for seed in (11, 12):
        truth = draw_mismatch(P, 0.2, np.random.default_rng(seed))
        true, _, law = learn_on(load_dynamics(None, truth), y_d, 6, noise=0.0)
        floor = best_input(truth, y_d, PB).maer
        for k in range(2, len(true)):
            assert true[k] <= min(true[:k]) * 1.02 + 1e-9, (seed, true)
        assert true[-1] <= 3.0 * floor, (seed, true, floor)


def test_a_plan_its_model_predicts_worse_than_the_best_is_not_played(monkeypatch):
    """Whatever the solver proposes, the law plays no table its model predicts worse than the best so far."""
    y_d = reference()
    law = make_law("model-update", None, DT, P, playback=PB)
    u0 = law.initial_input(y_d)
    x0 = PB.at_knots(PB.play(PB.plant(P), PB.codes_of(np.sqrt(u0))).x)

    class Terrible:
        codes = np.zeros(y_d.size, dtype=np.int64)
        volts = np.full(y_d.size, PB.v_top)  # every knot at Vmax
        x = np.zeros(y_d.size)  # what it claims the plant does
        maer = 0.0

    monkeypatch.setattr(mu, "best_input", lambda *a, **k: Terrible())
    u1 = law.update(u0, y_d - x0)
    h = law.state.history[-1]
    assert h["played_step"] == 0.0 and np.array_equal(u1, law.state.best_u)
    assert h["next_predicted_maer"] <= maer(y_d, x0) + 1e-6


def test_static_gain_is_measured_from_the_trials():
    """The model-free step's gain comes from the trials alone: the secant of two trials (exact for a linear
    robot, whatever offset it carries), else the trial's own least-squares ratio; 0 for an all-zero table."""
    u1 = 4.0 + 3.0 * np.sin(np.linspace(0.0, 3.0, 200))
    gain, offset = 0.021, 0.004  # cm per kV², and a displacement the table does not explain (carried creep)
    y1 = gain * u1 + offset
    u2 = 1.3 * u1
    y2 = gain * u2 + offset
    assert mu.static_gain(u2, y2, u1, y1) == pytest.approx(gain, rel=1e-9)
    alone = mu.static_gain(u2, y2)  # no earlier trial: the ratio, biased by the offset, in the right direction
    assert gain < alone < 1.2 * gain
    # a secant the noise would dominate (tables a hair apart) is not used
    assert mu.static_gain(u1 * (1 + 1e-6), y1 + 1e-3, u1, y1) == pytest.approx(
        mu.static_gain(u1 * (1 + 1e-6), y1 + 1e-3)
    )
    assert mu.static_gain(np.zeros(50), np.zeros(50)) == 0.0


def test_the_model_free_step_removes_a_share_of_a_smooth_error_within_the_output_range():
    """On a robot whose displacement is its static gain times the table, the step removes ``rate`` of an error
    inside the filter's band, and never leaves [0, Vmax²]."""
    n, gain, top = 251, 0.02, PB.v_top**2
    t = np.arange(n) * DT
    y_d = 0.1 * np.sin(np.pi * t / t[-1]) ** 2
    u = 0.5 * y_d / gain  # half the table the reference needs
    e = y_d - gain * u
    nxt = mu.model_free_step(u, e, gain, 1.0, DT, top, rate=0.5)
    e_next = y_d - gain * nxt
    assert np.max(np.abs(e_next)) <= 0.6 * np.max(np.abs(e))
    assert np.max(np.abs(e_next)) >= 0.4 * np.max(np.abs(e))  # a share, not all of it
    huge = mu.model_free_step(u, 1e3 * np.sign(e - 0.02), gain, 1.0, DT, top)
    assert np.all(huge >= 0.0) and np.all(huge <= top)
    assert np.array_equal(mu.model_free_step(u, e, 0.0, 1.0, DT, top), u)  # no gain measured: the table stays


def test_a_drifting_robot_whose_floor_is_below_the_noise_gets_the_model_free_step(monkeypatch):
    """On a slow drift (examples/robots/drift.toml) of a reference whose floor (a code step) is far below what
    one trial's noise lets the correction see, the model stops predicting the trials and its plans, exact for a
    robot that is gone, do worse than the model-free step the law falls back to."""
    robot = load_dynamics(str(ROOT / "examples" / "robots" / "drift.toml"), P, seed=1)
    y_d = reference()
    with_step, _, law = learn_on(robot, y_d, 8)
    used = [h["model_free"] for h in law.state.history]
    assert any(used), law.state.history[-1]
    first = used.index(True) + 1  # the first trial the model-free step played
    monkeypatch.setattr(mu, "FALLBACK_AFTER", 10**6)
    without, _, other = learn_on(robot, y_d, 8)
    assert not any(h["model_free"] for h in other.state.history)
    # over the trials since the law fell back, the model-free steps did better than the plans would have
    assert np.mean(with_step[first:]) < np.mean(without[first:]), (with_step, without)


def test_the_model_free_step_is_not_taken_on_the_models_own_robot():
    """A robot of the model's structure (a ±20 % draw) is predicted by the refitted model: never a fallback."""
    truth = draw_mismatch(P, 0.2, np.random.default_rng(5))
    robot = load_dynamics(None, truth, seed=0)
    _, _, law = learn_on(robot, reference(), 5)
    assert not any(h["model_free"] for h in law.state.history), [h["prediction_ratio"] for h in law.state.history]


def test_learn_says_when_the_next_table_is_a_model_free_step():
    """The line under each ITN names the fallback, from the law's own history (not re-derived)."""
    from host_ilc.lab.learn import prediction_text

    class Law:
        class state:  # noqa: N801 - a stand-in for the law's state
            history = [
                {"predicted_maer": 0.04, "prediction_ratio": 8.0, "explained": False, "robot_changed": True,
                 "trials_averaged": 1, "played_step": 1.0, "model_free": True}
            ]  # fmt: skip

    assert "model-free step" in prediction_text(Law)
    Law.state.history[-1]["model_free"] = False
    assert "model-free" not in prediction_text(Law)
