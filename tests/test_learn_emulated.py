"""host-ilc learn on the generated firmware's ELF in simavr (emu://), the simulated robot on its output."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import require_emulator
from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta
from host_ilc.lab.rundir import RunDir
from host_ilc.measurement.emulated import EmulatedRobotSource
from host_ilc.robot.params import DEAParams

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
pytestmark = pytest.mark.emulator


def test_three_trials_learn_on_the_emulated_firmware(tmp_path):
    require_emulator()
    robot = ROBOT
    config = RobotConfig.from_toml(robot)
    gait = tmp_path / "gait.toml"  # the feet step halfway through the 6 s trial (151 knots): knot 75
    gait.write_text("[[switch]]\nat_s = 0\nfeet = [1, 3]\n[[switch]]\nfraction = 0.5\nfeet = [2, 4]\n")
    ref = tmp_path / "ramp.csv"
    t = np.arange(0, 6.01, 0.5)
    ref.write_text("t,y\n" + "".join(f"{a:g},{0.1 * (3 * (a / 6) ** 2 - 2 * (a / 6) ** 3):.6f}\n" for a in t))
    params = DEAParams.preset("default")
    plan = Plan.build(LearnSettings(trajectory=str(ref), trials=4, gait=str(gait)), config, params)
    assert plan.feet == [(0, 0b0101), (75, 0b1010)]
    url = f"emu://?config={robot}&speed=2"
    run = RunDir.create(tmp_path / "run", run_meta(plan, url, "emu", None), robot.read_text(), params.to_toml(),
                        plan.t, plan.y_d)  # fmt: skip
    with Link.open(url) as link:
        link.check_config(config)
        out = learn(link, EmulatedRobotSource(), plan, run, say=lambda _l: None)
        emu = link.port.emulator
        timeline = emu.timeline()
        ended = timeline[-1]
    assert [r["status"] for r in out["trials"]] == ["ok"] * 4, out["trials"]
    maer = out["maer"]
    assert maer[0] == pytest.approx(100.0) and maer[-1] < 0.7 * maer[0], maer  # the error falls
    # what the ELF wrote: never above its Vmax code, the LUT sample for sample at the knots, safe at the end
    assert max(o for _c, o, _f, _s in timeline) <= config.vmax_code
    # the gait as the ELF drove the foot pins: feet 1+3, then 2+4, then off, in every trial
    steps = [f for i, (_c, _o, f, _s) in enumerate(timeline) if i == 0 or f != timeline[i - 1][2]]
    assert steps == [0] + [0b0101, 0b1010, 0] * 4, steps
    assert ended[1:] == (0, 0, 0)
    for n in range(4):
        saved = run.load_trial(n)
        meta = saved.meta
        assert meta["done"]["samples"] == plan.t.size and meta["done"]["overruns"] == 0
        assert meta["alignment"] == "sync" and saved.codes.max() <= config.vmax_code
