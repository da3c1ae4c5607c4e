"""Before a measurement reaches the law: is it the DEA's displacement at all? (host_ilc.lab.plausible)"""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import IMPLAUSIBLE_STOP, LearnSettings, Plan, learn, replay, run_meta
from host_ilc.lab.plausible import LIMIT_CM, MIN_PREDICTED_CM, SCALE_BAND, implausible
from host_ilc.lab.rundir import RunDir
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.robot.params import DEAParams

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
DT = 0.04
T = np.arange(501) * DT
PREDICTED = 0.12 * np.sin(np.pi * T / T[-1]) ** 2  # cm: a stroke the model predicts


@pytest.mark.parametrize("scale", [0.25, 0.8, 1.0, 1.4, 4.0])
def test_a_robot_within_the_band_passes(scale):
    y = scale * PREDICTED + 0.002 * np.random.default_rng(1).standard_normal(T.size)
    assert implausible(y, DT, PREDICTED, preroll_cm=0.001) is None


@pytest.mark.parametrize(
    "y, preroll, match",
    [
        (PREDICTED + 20.0, 20.0, r"before knot 0 the measurement reads \+20\.000 cm.*zero=1"),
        (10.0 * PREDICTED, 0.0, r"\+10× what the model predicts.*a unit error \(a factor of 10.*scale=0\.1 for mm"),
        (0.01 * PREDICTED, 0.0, r"a factor of 0\.01"),
        (PREDICTED / 6.0, 0.0, r"\+0\.167×.*a foot's or the body's marker instead of the DEA's rim.*x="),
        (-PREDICTED, 0.0, r"-1× .*moves the other way.*sign"),
        (7.0 * PREDICTED, 0.0, r"\+7×.*check the units"),
        (np.where(T > 4, 3.0, 0.0), 0.0, r"reaches \+3\.000 cm at knot 101 \(t = 4\.04 s\), beyond the 2 cm"),
        (np.where(T == T[100], np.nan, PREDICTED), 0.0, r"not a number at 1 knot\(s\), the first knot 100 \(t = 4\.00"),
        (np.where(T > 19, np.inf, PREDICTED), 0.0, r"not a number at 25 knot\(s\)"),
    ],
)
def test_each_refusal_names_the_likely_cause_and_the_fix(y, preroll, match):
    why = implausible(y, DT, PREDICTED, preroll_cm=preroll)
    assert why is not None and "\n" not in why
    assert re.search(match, why), why


def test_the_scale_is_not_judged_on_a_table_that_barely_moves_the_model():
    small = PREDICTED * (0.5 * MIN_PREDICTED_CM / np.ptp(PREDICTED))
    assert implausible(10.0 * small, DT, small) is None  # noise-level prediction: no scale to compare
    assert implausible(10.0 * PREDICTED, DT, None) is None  # no prediction given
    assert implausible(10.0 * PREDICTED, DT, PREDICTED) is not None
    assert SCALE_BAND == (0.2, 5.0) and LIMIT_CM == 2.0


def test_a_creep_offset_below_the_stroke_limit_is_left_to_the_settle_check():
    assert implausible(PREDICTED + 0.05, DT, PREDICTED, preroll_cm=0.05) is None


class Scaled(SimMocapSource):
    """The simulated camera read with a wrong factor: millimetres taken for centimetres."""

    name = "scaled"

    def __init__(self, factor):
        self.factor = factor

    def collect(self, timing, link):
        m = super().collect(timing, link)
        return replace(m, x=m.x * self.factor, truth_at_knots=None)


def test_learn_refuses_a_measurement_ten_times_too_large_learns_nothing_and_resume_continues(tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    params = DEAParams.preset("default")
    settings = LearnSettings(trajectory="S", trials=2, law="model-update", gain=None, q_cutoff_hz=None)
    plan = Plan.build(settings, config, params)
    assert np.ptp(plan.predicted(plan.lut(plan.initial_input(), plan.initial_state())[1])) > MIN_PREDICTED_CM
    run = RunDir.create(tmp_path / "run", run_meta(plan, "sim://", "sim", None), ROBOT.read_text(),
                        plan.params.to_toml(), plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip
    url = f"sim://?config={ROBOT}&speed=40"
    lines = []
    with Link.open(url) as link:
        out = learn(link, Scaled(10.0), plan, run, say=lines.append)
        assert link.port.sim.device.outputs() == (0, 0)
    assert [r["status"] for r in out["trials"]] == ["failed"]  # refused at once: no replay of the same table
    assert out["stop"] == IMPLAUSIBLE_STOP
    refused = [line for line in lines if "REFUSED" in line]
    assert len(refused) == 1 and "a unit error (a factor of 10" in refused[0] and "scale=" in refused[0]
    meta = json.loads((run.trials_dir / out["trials"][0]["dir"] / "trial.json").read_text())
    assert meta["status"] == "failed" and "a unit error" in meta["reason"]
    # nothing was learned: the resumed run plays ITN 0 with the same input, and with the source fixed it learns
    plan2 = Plan.build(settings, config, params)
    prog = replay(plan2, RunDir.open(run.path))
    assert prog.iteration == 0 and np.array_equal(prog.u, plan2.initial_input())
    with Link.open(url) as link:
        out2 = learn(link, SimMocapSource(), plan2, RunDir.open(run.path), prog=prog, say=lines.append)
    assert [r["status"] for r in out2["trials"]] == ["failed", "ok", "ok"] and not math.isnan(out2["maer"][-1])


def test_zero_is_1_by_default_on_every_source(tmp_path):
    from host_ilc.measurement.natnet import NatNetOptions
    from host_ilc.measurement.sources import CsvSource

    assert CsvSource(f"csv:{tmp_path}?sync=s").zero is True
    assert CsvSource(f"csv:{tmp_path}?sync=s&zero=0").zero is False
    assert NatNetOptions.parse("natnet:h").zero is True


def test_a_refused_measurement_ends_learn_with_exit_status_1():
    from host_ilc.cli.console import stopped_badly

    assert stopped_badly(IMPLAUSIBLE_STOP)  # not a clean finish: the run needs --resume once the source is fixed
    assert not stopped_badly("ITN 9 done (10 trials)")


# ---------------------------------------------------------------- a robot that does not move is not a wrong axis
NOISE = 0.002


def test_a_measurement_within_the_noise_of_rest_is_a_still_robot_not_a_wrong_sign():
    from host_ilc.lab.plausible import did_not_move

    noise = np.random.default_rng(3).normal(0.0, NOISE, PREDICTED.size)
    scale = float(np.dot(noise, PREDICTED) / np.dot(PREDICTED, PREDICTED))
    assert not SCALE_BAND[0] <= scale <= SCALE_BAND[1]  # the scale check alone would refuse it
    assert implausible(noise, DT, PREDICTED, noise_cm=NOISE) is None
    assert did_not_move(noise, PREDICTED, NOISE).startswith("the robot did not move")
    assert did_not_move(np.zeros_like(PREDICTED), PREDICTED, 0.0) is not None  # a noise-free camera: exactly still
    # it moved, the other way: that is judged, and named as the sign
    assert did_not_move(-PREDICTED, PREDICTED, NOISE) is None
    assert "moves the other way" in implausible(-PREDICTED + noise, DT, PREDICTED, noise_cm=NOISE)
    assert did_not_move(noise, np.zeros_like(PREDICTED), NOISE) is None  # nothing predicted: nothing to miss


def test_accept_measurement_learns_from_what_the_check_refuses(tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    params = DEAParams.preset("default")
    settings = LearnSettings(trajectory="S", trials=2, law="model-update", gain=None, q_cutoff_hz=None,
                             first_trial="optimum", accept_measurement=True)  # fmt: skip
    plan = Plan.build(settings, config, params)
    run = RunDir.create(tmp_path / "run", run_meta(plan, "sim://", "sim", None), ROBOT.read_text(),
                        plan.params.to_toml(), plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip
    lines = []
    with Link.open(f"sim://?config={ROBOT}&speed=40") as link:
        out = learn(link, Scaled(10.0), plan, run, say=lines.append)
    assert [r["status"] for r in out["trials"]] == ["ok", "ok"]
    assert any("accepted (--accept-measurement), although" in line and "a unit error" in line for line in lines)


def _robot_plant(tmp_path, breakaway_kv: float) -> Path:
    """The default plant whose friction holds the robot until ``breakaway_kv`` (the model's: 1.8 kV)."""
    params = DEAParams.preset("default")
    path = tmp_path / "sticky.toml"
    path.write_text(replace(params, zeta=params.beta * breakaway_kv**2, name="sticky").to_toml())
    return path


def _learn_cli(tmp_path, plant: Path, trials: int):
    import subprocess
    import sys

    port = f"sim://?config={ROBOT}&speed=40&mocap_noise_cm={NOISE}&plant={plant}"
    return subprocess.run(
        [sys.executable, "-m", "host_ilc", "learn", "--port", port, "--config", str(ROBOT), "--trajectory", "S",
         "--law", "norm-optimal", "--trials", str(trials), "--run-dir", str(tmp_path / "run"), "--json"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_norm_optimal_learns_past_itn_1_on_a_robot_that_breaks_loose_above_the_model(tmp_path):
    out = _learn_cli(tmp_path, _robot_plant(tmp_path, 2.3), 4)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    trials = summary["trials"]
    assert [t["status"] for t in trials] == ["ok"] * 4, out.stderr
    assert "ITN 1: the robot did not move" in out.stderr  # said, kept, learned from
    assert trials[-1]["true_maer"] < 0.5 * trials[1]["true_maer"]  # and it moved afterwards


def test_a_robot_that_never_moves_stops_the_run_when_it_repeats(tmp_path):
    out = _learn_cli(tmp_path, _robot_plant(tmp_path, 10.0), 6)  # beyond any voltage: the high voltage is off
    assert out.returncode == 1, out.stderr
    summary = json.loads(out.stdout)
    assert summary["stop"].startswith("the robot did not move in 2 trials in a row")
    assert [t["itn"] for t in summary["trials"]] == [0, 1, 2]  # ITN 0 plays 0 V (nothing predicted), 1 and 2 still
