"""The settle check (host_ilc.lab.settle): the robot at rest near zero before a trial."""

from __future__ import annotations

import re

import numpy as np
import pytest

from host_ilc.lab.settle import WINDOW_S, not_at_rest, preroll_offset, wait_for_rest
from host_ilc.measurement.base import Measurement, TrialTiming


def timing(knot0: float = 10.0, n: int = 26) -> TrialTiming:
    return TrialTiming(1, 0, 25, knot0 + np.arange(n) / 25.0, 0.0)


def test_the_preroll_offset_is_the_mean_before_knot_0_only():
    t = np.arange(9.0, 11.0, 1 / 120)
    x = np.where(t < 10.0, 0.02, 0.1)  # at 0.02 cm before the sync, moving after it
    meas = Measurement(t, x, sync_t=10.0)
    assert preroll_offset(meas, timing(), "sync") == pytest.approx(0.02)
    assert preroll_offset(Measurement(t[t >= 10.0], x[t >= 10.0], sync_t=10.0), timing(), "sync") is None
    # placed by timestamps: the source's offset from the host clock says where knot 0 is
    shifted = Measurement(t + 5.0, x, sync_t=None, host_offset_s=5.0)
    assert preroll_offset(shifted, timing(), "timestamps") == pytest.approx(0.02)
    # a lost marker (nan) is left out, not averaged in
    x_nan = x.copy()
    x_nan[10] = np.nan
    assert preroll_offset(Measurement(t, x_nan, sync_t=10.0), timing(), "sync") == pytest.approx(0.02)


def test_not_at_rest_names_the_offset_the_tolerance_and_the_fix():
    assert not_at_rest(0.002, 0.003) is None
    assert not_at_rest(None, 0.003) is None
    assert not_at_rest(0.5, 0.0) is None  # the check is off
    why = not_at_rest(-0.0312, 0.003)
    assert "-0.0312 cm" in why and "0.003 cm" in why and "--rest" in why and "--settle-tol" in why
    assert "after a rest" not in why  # unknown: not said
    assert "the robot did not start at rest after a rest of 2.0 s:" in not_at_rest(-0.0312, 0.003, 2.04)


class Creeping:
    """A robot relaxing towards ``end`` with time constant ``tau`` s, filmed at 120 Hz with noise."""

    def __init__(self, x0, end, tau, noise=0.0):
        self.now, self.x0, self.end, self.tau = 0.0, x0, end, tau
        self.rng = np.random.default_rng(0)
        self.noise = noise

    def clock(self):
        return self.now

    def sleep(self, s):
        self.now += s

    def latest(self):
        t = np.floor(self.now * 120) / 120
        x = self.end + (self.x0 - self.end) * np.exp(-t / self.tau)
        return t, x + self.noise * self.rng.standard_normal()


def test_wait_for_rest_waits_for_a_creeping_robot_and_gives_up_on_a_stuck_one():
    robot = Creeping(0.05, 0.0, 2.0, noise=0.002)
    got = wait_for_rest(robot.latest, robot.clock, robot.sleep, 0.003, 60.0)
    assert got["settled"] and abs(got["x_cm"]) <= 0.003
    # it waited until the creep had come within the tolerance: 0.05·exp(−t/2) ≤ ~0.003 needs t ≳ 5.6 s
    assert 4.0 < got["waited_s"] < 12.0
    stuck = Creeping(0.05, 0.035, 2.0)  # friction holds it 0.035 cm off zero
    got = wait_for_rest(stuck.latest, stuck.clock, stuck.sleep, 0.003, 20.0)
    assert not got["settled"] and got["waited_s"] >= 20.0 and abs(got["x_cm"] - 0.035) < 1e-3
    at_rest = Creeping(0.0, 0.0, 1.0, noise=0.002)
    got = wait_for_rest(at_rest.latest, at_rest.clock, at_rest.sleep, 0.003, 60.0)
    assert got["settled"] and got["waited_s"] <= 2 * WINDOW_S  # about a window of frames, no more


def test_a_robot_that_is_still_moving_has_not_settled_even_inside_the_tolerance():
    """Crossing zero on its way (an overshoot) is not rest: the two halves of the window must agree."""

    class Swinging(Creeping):
        def latest(self):
            t = np.floor(self.now * 120) / 120
            return t, 0.02 * np.sin(2 * np.pi * t / 4.0) * np.exp(-t / 6.0)

    robot = Swinging(0, 0, 1)
    got = wait_for_rest(robot.latest, robot.clock, robot.sleep, 0.003, 60.0)
    assert got["settled"] and got["waited_s"] > 8.0


def test_learn_refuses_a_trial_that_starts_off_rest_and_learns_with_the_check_off(tmp_path, capsys):
    """A robot that carries its creep from trial to trial (friction holds it off zero after a trial played back
    to back): learn waits, says it did not settle, refuses the trial (nothing learned, the same input again,
    saved as a failed attempt) and stops with the fix; --settle-tol 0 plays on."""
    import json
    from pathlib import Path

    from host_ilc.cli.main import main

    root = Path(__file__).resolve().parents[1]
    config = root / "examples" / "robot.toml"
    robot = root / "examples" / "robots" / "carried-creep.toml"
    port = f"sim://?config={config}&speed=40&mocap_noise_cm=0.002&robot={robot}"
    base = ["learn", "--port", port, "--config", str(config), "--trajectory", "S", "--trials", "2",
            "--settle-timeout", "1", "--max-failures", "1", "--first-trial", "optimum"]  # fmt: skip
    assert main([*base, "--run-dir", str(tmp_path / "checked")]) != 0
    out = capsys.readouterr().out
    assert "did not settle within 1 s" in out
    assert (
        re.search(
            r"the robot did not start at rest after a rest of \d+\.\d s: in the 0\.5 s before knot 0 it was at \+0\.0",
            out,
        )
        and "--settle-tol" in out
    )
    summary = json.loads((tmp_path / "checked" / "summary.json").read_text())
    assert [r["status"] for r in summary["trials"]] == ["ok", "failed"]
    assert summary["trials"][1]["itn"] == 1  # ITN 1 is played again on --resume: nothing was learned from it
    assert main([*base, "--run-dir", str(tmp_path / "unchecked"), "--settle-tol", "0"]) == 0
    summary = json.loads((tmp_path / "unchecked" / "summary.json").read_text())
    assert [r["status"] for r in summary["trials"]] == ["ok", "ok"]
