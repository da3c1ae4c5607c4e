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
