"""The model-updating law, the noise estimates beside the MAER, and learn's predicted floor
(host_ilc.learning.laws.model_update, learning.metrics, lab.learn)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from host_ilc.cli.main import main
from host_ilc.learning import best_input as bi
from host_ilc.learning.identify import Record, fit
from host_ilc.learning.laws import make_law
from host_ilc.learning.laws.model_update import ModelUpdateLaw
from host_ilc.learning.metrics import denoised_maer, maer, noise_sigma
from host_ilc.learning.robustness import draw_mismatch
from host_ilc.learning.simulate import simulate
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback
from host_ilc.robot.trajectory import y_m

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
P = DEAParams.preset("default")
PB = Playback()
DT = 1.0 / 25


def short_m(t):
    """M's first rise and its return to 0 in 8 s."""
    return np.where(t <= 4, y_m(t * 2.5), y_m(30 + (t - 4) * 2.5))


def grid(duration=8.0):
    t = np.arange(int(round(duration / DT)) + 1) * DT
    return t, short_m(t)


def test_noise_sigma_estimates_the_noise_of_a_moving_robot():
    t, y = grid(40.0)
    rng = np.random.default_rng(0)
    for sigma in (0.001, 0.005):
        est = noise_sigma(y + sigma * rng.standard_normal(y.size))
        assert est == pytest.approx(sigma, rel=0.1)
    assert noise_sigma(y) < 1e-4  # the motion itself is not taken for noise


def test_denoised_maer_is_nearer_the_true_one_than_the_measured():
    t, y_d = grid(40.0)
    y_true = y_d + 0.01 * np.sin(2 * np.pi * t / 10.0)  # a slow tracking error
    measured = y_true + 0.005 * np.random.default_rng(1).standard_normal(t.size)
    true = maer(y_d, y_true)
    assert abs(denoised_maer(y_d, measured, DT) - true) < 0.3 * abs(maer(y_d, measured) - true)


def test_identify_with_a_prior_keeps_what_the_data_does_not_excite():
    """A 20 % prior: a parameter the record barely depends on (c3 over 8 s) stays near the base, the others fit."""
    t, y_d = grid()
    true = P.replace(zeta=P.zeta * 1.15, beta=P.beta * 0.9)
    codes = bi.best_input(true, y_d, PB).codes
    x = PB.at_knots(PB.play(PB.plant(true), codes).x) + 0.002 * np.random.default_rng(2).standard_normal(t.size)
    res = fit([Record(t, codes * PB.kv_per_code, x)], P, ("zeta", "beta", "c3"), starts=1, allow_vmax=True,
              prior_rel=0.2)  # fmt: skip
    assert res.params.zeta == pytest.approx(true.zeta, rel=0.05)
    assert res.params.beta == pytest.approx(true.beta, rel=0.05)
    assert res.params.c3 == pytest.approx(P.c3, rel=0.2)
    with pytest.raises(Exception, match="prior_rel"):
        fit([Record(t, codes * PB.kv_per_code, x)], P, ("zeta",), allow_vmax=True, prior_rel=-1)


@pytest.mark.parametrize("seed", [1, 2])
def test_model_update_reaches_the_true_robots_floor_in_simulation(seed):
    t, y_d = grid()
    truth = draw_mismatch(P, 0.2, np.random.default_rng(seed))
    floor = bi.best_input(truth, y_d, PB).maer
    law = make_law("model-update", None, DT, P, playback=PB)
    res = simulate(P, law, t, y_d, 3, model="voltage", true_params=truth, noise_cm=0.002)
    assert law.domain == "v2"
    assert min(res.maer[1:]) <= 1.2 * floor, (res.maer, floor)
    # the tables it played are the device's: integer codes no higher than the top code
    assert all(np.all(it.volts <= PB.v_top + 1e-12) for it in res.iterations)


def test_the_learning_gain_takes_its_share_of_the_change_to_the_plan():
    """``--gain``: the next table is the table just played moved by the gain's share towards the plan."""
    t, y_d = grid()
    truth = P.replace(alpha=P.alpha * 1.1, beta=P.beta * 1.1)  # a stronger robot: the plan moves
    tables = []
    for gain in (1.0, 0.5):
        law = ModelUpdateLaw(P, DT, PB, gain=gain)
        u0 = law.initial_input(y_d)
        x0 = PB.at_knots(PB.play(PB.plant(truth), PB.codes_of(np.sqrt(u0))).x)
        tables.append((u0, law.update(u0, y_d - x0)))
    (u0, full), (_, half) = tables
    assert np.max(np.abs(full - u0)) > 0.1  # the plan moved
    assert half == pytest.approx(u0 + 0.5 * (full - u0), abs=1e-9)
    with pytest.raises(Exception, match="learning gain"):
        ModelUpdateLaw(P, DT, PB, gain=1.5)


def test_the_correction_is_left_out_for_noise_and_taken_whole_for_a_model_error():
    """correction_share: noise alone (its squared size about its degrees of freedom) leaves no correction, not
    even a share; an error that stands out of the noise is taken whole; the probability says which."""
    from host_ilc.learning.laws.model_update import correction_share

    rng = np.random.default_rng(7)
    spread, dof = np.full(400, 1e-3), 32.0
    shares = [correction_share(1e-3 * rng.standard_normal(400), spread, dof) for _ in range(50)]
    assert all(share == 0.0 for share, _p in shares) and max(p for _s, p in shares) < 0.5
    error = 3e-3 * np.sin(np.linspace(0, np.pi, 400))  # three times the noise's deviation
    share, p = correction_share(error + 1e-3 * rng.standard_normal(400), spread, dof)
    assert share == 1.0 and p > 0.99
    assert correction_share(np.zeros(400), np.zeros(400), dof) == (0.0, 0.0)  # noise-free and nothing to correct
    assert correction_share(error, np.zeros(400), dof) == (1.0, 1.0)  # noise-free: the correction is exact


def test_the_plant_file_is_kept_while_the_data_cannot_tell_it_from_the_fit():
    """plant_file_odds: the Bayes factor of the fit against the plant file, with the prior's Occam factor: a fit
    that gains only the χ² noise gives it (about p/2 for p parameters) keeps the plant file; one that explains
    the data far better does not."""
    from host_ilc.learning.laws.model_update import plant_file_odds

    info = np.eye(8) * (0.05**2) * 500  # each log-parameter seen by 500 samples of 0.05 cm sensitivity
    sigma = 0.002
    assert plant_file_odds(108.0, 100.0, 0.5, info, sigma, 0.2) < 0.01  # χ² gain 8: noise's
    assert plant_file_odds(800.0, 100.0, 2.0, info, sigma, 0.2) > 0.99  # a gain no noise gives
    assert plant_file_odds(1.0, 0.0, 0.0, info, 0.0, 0.2) == 1.0  # noise-free: any difference decides


def test_the_drift_and_the_trials_weights_follow_from_the_residuals():
    """random_walk: zero for noise alone, the step variance for a random walk; kalman_gain and trial_weights:
    a fixed robot's trials weigh alike (its gain 1/n), a drifting one's newest weighs most."""
    from host_ilc.learning.laws.model_update import kalman_gain, random_walk, trial_weights

    rng = np.random.default_rng(3)
    unit, n = 1e-3, 2000
    noise = unit * rng.standard_normal((6, n))
    assert random_walk(noise, unit) < 0.2
    walk = np.cumsum(2.0 * unit * rng.standard_normal((6, n)), axis=0)  # a random walk of variance 4 a trial
    assert random_walk(walk + noise, unit) == pytest.approx(4.0, rel=0.25)
    assert random_walk(np.zeros((3, n)), 0.0) == 0.0 and random_walk(walk, 0.0) == float("inf")
    assert kalman_gain(0.0, 5) == pytest.approx(0.2) and kalman_gain(float("inf"), 5) == 1.0
    assert kalman_gain(4.0, 8) == pytest.approx((np.sqrt(32.0) - 4.0) / 2.0)
    assert np.array_equal(trial_weights(5, 0.2), np.ones(5))
    w = trial_weights(4, 0.75)
    assert w[-1] == 1.0 and w == pytest.approx([0.25**3, 0.25**2, 0.25, 1.0])


def test_model_update_has_no_lifted_form_and_says_so():
    law = make_law("model-update", None, DT, P)
    with pytest.raises(Exception, match="no lifted form"):
        law.learning_column(10)


def test_learn_with_model_update_prints_the_floor_and_resumes(tmp_path, capsys):
    ref = tmp_path / "short-m.csv"
    t, y_d = grid()
    ref.write_text("t,y\n" + "".join(f"{a:.2f},{b:.9f}\n" for a, b in zip(t, y_d, strict=True)))
    run_dir = tmp_path / "run"
    port = f"sim://?config={ROBOT}&speed=40&mocap_noise_cm=0.002"
    args = ["learn", "--port", port, "--config", str(ROBOT), "--trajectory", str(ref), "--law", "model-update",
            "--run-dir", str(run_dir)]  # fmt: skip
    assert main([*args, "--trials", "2"]) == 0
    text = capsys.readouterr().out
    assert "predicted floor" in text and "on plant default" in text
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["floor_nominal_maer"] == pytest.approx(bi.best_input(P, y_d, PB).maer)
    assert summary["final_over_floor"] == pytest.approx(summary["final_true_maer"] / summary["floor_maer"])
    assert "final / floor" in text
    row = summary["trials"][-1]
    assert row["noise_sigma_cm"] == pytest.approx(0.002, rel=0.25) and row["denoised_maer"] > 0
    # resume replays the law's refits and solves bit for bit and plays on
    assert main(["learn", "--resume", "--run-dir", str(run_dir), "--trials", "3"]) == 0
    summary = json.loads((run_dir / "summary.json").read_text())
    # three ITNs learned; a loaded host can add a refused attempt (the sim camera's recording a frame short),
    # which learn plays again and counts apart
    assert summary["final_itn"] == 2
    assert summary["trials_played"] == 3 + summary["trials_failed"]


def test_a_right_model_is_not_pulled_around_by_noise():
    """The nominal robot, noisy trials: the law keeps playing at the floor (the refits barely move the model)."""
    t, y_d = grid()
    law = make_law("model-update", None, DT, P, playback=PB)
    res = simulate(P, law, t, y_d, 3, model="voltage", noise_cm=0.005)
    floor = bi.best_input(P, y_d, PB).maer
    assert max(res.maer) <= 1.05 * floor
    assert max(h["p_changed"] for h in law.state.history) < 0.5  # noise alone does not move it off the plant file


def test_identify_estimates_zeta_from_the_return_phases_of_a_learn_run(tmp_path, capsys):
    """The floor on M-like trajectories is friction on the way back: identify --from a learn run recovers ζ from
    those return phases (the knots the run held at Vmax are the voltage as played, so they are accepted)."""
    true = tmp_path / "true.toml"
    true.write_text(P.replace(zeta=P.zeta * 1.3, name="true").to_toml())
    ref = tmp_path / "rise-and-return.csv"
    t, y_d = grid()
    ref.write_text("t,y\n" + "".join(f"{a:.2f},{b:.9f}\n" for a, b in zip(t, y_d, strict=True)))
    run_dir = tmp_path / "run"
    port = f"sim://?config={ROBOT}&speed=40&mocap_noise_cm=0.002&plant={true}"
    assert main(["learn", "--port", port, "--config", str(ROBOT), "--trajectory", str(ref), "--trials", "3",
                 "--run-dir", str(run_dir), "--json"]) == 0  # fmt: skip
    out = tmp_path / "identified.toml"
    assert main(["identify", "--from", str(run_dir), "--free", "zeta,alpha,beta", "--no-plot", "--out", str(out),
                 "--json"]) == 0  # fmt: skip
    capsys.readouterr()
    assert DEAParams.from_toml(out).zeta == pytest.approx(P.zeta * 1.3, rel=0.05)


def test_simulate_prints_both_floors_and_refuses_an_out_of_reach_trajectory(tmp_path, capsys):
    far = tmp_path / "far.csv"
    far.write_text("t,y\n0,0\n4,1.0\n8,1.5\n")
    assert main(["simulate", "--trajectory", str(far), "--model", "voltage", "--iterations", "1", "--no-plot"]) == 2
    assert "out of reach" in capsys.readouterr().err
    ref = tmp_path / "short-m.csv"
    t, y_d = grid()
    ref.write_text("t,y\n" + "".join(f"{a:.2f},{b:.9f}\n" for a, b in zip(t, y_d, strict=True)))
    assert main(["simulate", "--trajectory", str(ref), "--model", "voltage", "--law", "model-update", "--iterations",
                 "2", "--mismatch", "0.2", "--seed", "1", "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    truth = draw_mismatch(P, 0.2, np.random.default_rng(1))
    # the knots as simulate reads them from the file (its 9 decimals): the solver's refinement follows a path
    # that a change in the 10th decimal can move
    from host_ilc.robot.trajectory import load

    y_k = load(str(ref)).sample(1.0 / PB.knot_rate_hz)[1]
    assert out["floor_maer_nominal"] == pytest.approx(bi.best_input(P, y_k, PB).maer, rel=1e-9)
    assert out["floor_maer_true"] == pytest.approx(bi.best_input(truth, y_k, PB).maer, rel=1e-9)
    assert out["final_over_floor"] == pytest.approx(out["maer"][-1] / out["floor_maer_true"])
