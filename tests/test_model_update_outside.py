"""model-update on robots that are and are not its model (host_ilc.robot.dynamics): one estimator of the robot
and the camera decides everything, so that a fixed noisy robot does not get worse, a noise-free one does not
stall above its floor, a drifting or cycling one is followed with one trial's lag, and the best table is the
estimate's, not the noise's."""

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
ROBOTS = ROOT / "examples" / "robots"
P = DEAParams.preset("default")
PB = Playback.default(P.v_max)
DT = 1.0 / PB.knot_rate_hz
NOISE = 0.002


def reference(seconds: float = 10.0) -> np.ndarray:
    """A smooth rise to 0.1 cm over ``seconds`` (like S, whose floor is a code step): short, so that a test
    solves fast."""
    tau = np.arange(0.0, seconds + 1e-9, DT) / seconds
    return 0.1 * (3 * tau**2 - 2 * tau**3)


def learn_on(robot, y_d, itns, noise=NOISE, seed=0, probe=False):
    """The device's pipeline on a simulated robot, as learn plays it on sim:// (with its probe first, if asked):
    true MAER by ITN, the robot's state before each trial, and the law."""
    from host_ilc.lab.learn import probe_signal

    law = make_law("model-update", None, DT, P, playback=PB)
    state, rest = robot.initial_state(), math.inf
    rng = np.random.default_rng(seed)

    def play(codes):
        nonlocal state, rest
        x_slots, state = robot.trial(PB.slots(codes) * PB.kv_per_code, PB.dt_out, rest, state)
        rest = 1.0
        x = PB.at_knots(x_slots)
        return x, (x + noise * rng.standard_normal(x.size) if noise else x)

    if probe:
        exc = probe_signal(DT, PB.v_top, P)
        codes = PB.codes_of(exc.volts)
        _x, y = play(codes)
        law.probe(exc.t, codes * PB.kv_per_code, y)
    u = law.initial_input(y_d)
    true, states = [], []
    for _ in range(itns + 1):
        states.append(state)
        x, y = play(PB.codes_of(np.sqrt(np.clip(u, 0.0, PB.v_top**2))))
        true.append(maer(y_d, x))
        u = law.update(u, y_d - y)
    return true, states, law


def lag_bounds(robot, y_d, states, probe=False) -> list[float | None]:
    """Trial k−1's own best table played on trial k's robot (what knowing each plant one trial late gives); with
    a probe first, ITN k is the robot's trial k + 1."""
    lag = [None]
    for k in range(1, len(states)):
        codes = best_input(robot.params_at(k - 1 + probe), y_d, PB).codes
        x_slots, _ = robot.trial(PB.slots(codes) * PB.kv_per_code, PB.dt_out, 1.0, states[k])
        lag.append(maer(y_d, PB.at_knots(x_slots)))
    return lag


def test_a_noise_limited_run_does_not_get_worse_and_its_best_is_not_chosen_by_the_noise():
    """The README's case: the robot is the plant file and the camera's noise is far above the error left (its
    MAER is noise).  The issue measured the true MAER rising from ITN 0 (0.048 → 0.087 %, 0.043 → 0.204 %) and
    the run's "best" (the lowest measured MAER) being its worst true trial."""
    y_d = reference()
    for seed in (0, 2):
        true, _, law = learn_on(load_dynamics(None, P), y_d, 6, seed=seed, probe=True)
        assert max(true[1:]) <= 1.05 * true[0], (seed, true)
        best = law.state.best_itn
        assert true[best] <= 1.05 * min(true), (seed, best, true)
        h = law.state.history[-1]
        assert h["p_changed"] < 0.5 and h["p_correction"] < 0.5  # the plant file, no correction: nothing to learn
        assert h["trials_averaged"] >= 4  # a fixed robot is learned from the average of its trials


def test_a_noise_free_robot_of_the_models_structure_reaches_its_floor_and_stays():
    """The issue's stall: S on a robot of the model's structure, noise-free, stopped at 1.72× its floor with
    "next: the best table again" four times over.  Now within 1.2× of the robot's own floor by ITN 4 (and never
    worse than its best by more than a hair after it)."""
    y_d = reference()
    for seed in (11, 12):
        truth = draw_mismatch(P, 0.2, np.random.default_rng(seed))
        true, _, _law = learn_on(load_dynamics(None, truth), y_d, 6, noise=0.0, probe=True)
        floor = best_input(truth, y_d, PB).maer
        assert min(true[:5]) <= 1.2 * floor, (seed, true, floor)
        assert true[-1] <= 1.2 * floor, (seed, true, floor)


def test_a_cycling_robot_is_followed_with_one_trials_lag_and_does_not_jump():
    """Stiffness ±4 % over 7 trials (examples/robots/cycling.toml): the issue measured jumps to 3-4× the lag bound
    (3.84 → 16.0 % at ITN 2).  Each trial stays within twice the best so far plus its own lag bound, and the
    true MAER summed over ITN 1–8 within 1.3× the summed lag bound."""
    robot = load_dynamics(str(ROBOTS / "cycling.toml"), P, seed=0)
    y_d = reference()
    true, states, law = learn_on(robot, y_d, 8, probe=True)
    lag = lag_bounds(robot, y_d, states, probe=True)
    for k in range(1, len(true)):
        assert true[k] <= 2.0 * min(true[:k]) + lag[k], (k, true, lag)
    assert sum(true[1:9]) <= 1.3 * sum(lag[1:9]), (true, lag)
    assert max(h["gain"] for h in law.state.history[2:]) > 0.5  # the drift it measured weighs the newest trial


def test_a_softening_robot_is_followed_not_diverged_from():
    """A robot whose stiffness falls and actuation rises over the trials (Mullins-like,
    examples/robots/softening.toml) made an earlier law end 26× worse than its first trial.  Each trial is
    within the noise plus one trial's drift of the best so far, and the last ones within 2× of the lag bound."""
    robot = load_dynamics(str(ROBOTS / "softening.toml"), P, seed=3)
    y_d = reference()
    true, states, law = learn_on(robot, y_d, 6)
    lag = lag_bounds(robot, y_d, states)
    margin = 100.0 * 2.0 * NOISE / float(np.max(y_d))
    for k in range(2, len(true)):
        assert true[k] <= min(true[:k]) + margin + lag[k], (k, true, lag)
    assert max(true[k] / lag[k] for k in (4, 5, 6)) <= 2.0, (true, lag)
    # better than not learning: ITN 0's table played again on the last trial's robot
    codes0 = PB.codes_of(np.sqrt(make_law("model-update", None, DT, P, playback=PB).initial_input(y_d)))
    again = maer(y_d, PB.at_knots(robot.trial(PB.slots(codes0) * PB.kv_per_code, PB.dt_out, 1.0, states[-1])[0]))
    assert true[-1] < 0.5 * again, (true, again)
    assert max(h["prediction_ratio"] for h in law.state.history) > 3  # the law saw its model stop predicting


def test_the_prediction_ratio_is_about_one_where_the_model_is_right_and_large_where_it_is_not():
    y_d = reference()
    _, _, right = learn_on(load_dynamics(None, P), y_d, 3)
    ratios = [h["prediction_ratio"] for h in right.state.history[1:]]
    assert all(0.5 < r < 2.0 for r in ratios), ratios
    creep = load_dynamics(str(ROBOTS / "fourth-creep.toml"), P)
    _, _, wrong = learn_on(creep, y_d, 1)
    assert wrong.state.history[0]["prediction_ratio"] > 5  # the nominal plan on a robot with a fourth creep element
    # its trial 1 is the nominal plant's best table as the law solves it
    plan = best_input(P, y_d, PB, max_iterations=mu.INITIAL_ITERATIONS, polish_steps=mu.INITIAL_POLISH_STEPS,
                      refine_evaluations=0, integer_evaluations=mu.INTEGER_EVALUATIONS)  # fmt: skip
    assert wrong.state.history[0]["predicted_maer"] == pytest.approx(plan.maer, rel=0.3)


def test_a_fixed_robot_outside_the_model_is_learned_from_the_average_of_its_trials():
    """The fourth creep element is what the model misses: the estimate learns it (the fit and, where it stands
    out of the noise, the correction), and the robot, which does not change, is learned from the average of its
    trials."""
    y_d = reference()
    true, _, law = learn_on(load_dynamics(str(ROBOTS / "fourth-creep.toml"), P), y_d, 6)
    assert law.state.history[-1]["trials_averaged"] >= 4
    assert true[-1] < 0.1 * true[0], true


def test_learn_says_what_the_estimate_is():
    """The lines under each ITN come from the law's own history (not re-derived)."""
    from host_ilc.lab.learn import prediction_text

    class Law:
        class state:  # noqa: N801 - a stand-in for the law's state
            history = [
                {"predicted_maer": 0.04, "prediction_ratio": 1.2, "estimated_maer": 0.034, "best_itn": 3,
                 "best_estimated_maer": 0.034, "drift": 0.0, "gain": 0.2, "trials_averaged": 5.0, "p_changed": 0.0,
                 "p_correction": 0.1}
            ]  # fmt: skip

    text = prediction_text(Law)
    assert "off by 1.2× the noise" in text and "estimate 0.034 %" in text and "plant file; 5 trials averaged" in text
    Law.state.history[-1].update(drift=40.0, gain=0.93, trials_averaged=1.1, p_changed=1.0, p_correction=1.0)
    text = prediction_text(Law)
    assert "fit + correction" in text and "drift seen: newest weighs 0.93" in text
    assert all(len(line) < 70 for line in text.splitlines())
