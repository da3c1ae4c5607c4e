"""learn over NatNet with the default gait (feet holding) measures the DEA's displacement (issue 26, item 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta
from host_ilc.lab.rundir import RunDir
from host_ilc.measurement.base import Measurement, TrialTiming, align
from host_ilc.measurement.natnet import NatNetSource
from host_ilc.robot.params import DEAParams
from test_natnet import free_pair, transits

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"


def test_learn_over_natnet_with_the_default_gait_measures_the_simulated_displacement(tmp_path):
    """Two ITNs of a 4 s reference, the default gait switching feet 1 and 3 in and out: every trial learn saved
    is the simulated robot's own displacement (its camera's frames, aligned on the sync pulse, from knot 0),
    not the feet's distance, which a holding foot keeps still."""
    t = np.arange(0, 4.0 + 1e-9, 0.04)
    y_d = 0.08 * np.sin(np.pi * t / 4.0) ** 2
    traj = tmp_path / "bump.csv"
    traj.write_text("t,y\n" + "".join(f"{a:.2f},{b:.6f}\n" for a, b in zip(t, y_d, strict=True)))
    settings = LearnSettings(
        trajectory=str(traj), trials=2, law="model-update", gain=None, q_cutoff_hz=None, settle_tol_cm=0.0
    )  # fmt: skip  (NatNet gives no live frame to wait on: no settle check)
    config = RobotConfig.from_toml(ROBOT)
    plan = Plan.build(settings, config, DEAParams.preset("default"))
    assert any(mask & 0b101 for _k, mask in plan.feet)  # feet 1 or 3 hold in the trial
    run = RunDir.create(tmp_path / "run", run_meta(plan, "sim://", "natnet", None), ROBOT.read_text(),
                        plan.params.to_toml(), plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip
    port = free_pair()
    with Link.open(f"sim://?config={ROBOT}&natnet=127.0.0.1:{port}&mocap_offset_s=3.5") as link:
        source = NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0")
        own = []
        lines = []

        def say(line):
            lines.append(line)
            mocap = link.port.sim.device.mocap
            if line.startswith("ITN") and "MAER" in line:  # a trial just ended: keep what the robot's camera saw
                _n, tf, xf = mocap.frames(link.clock())
                own.append((tf, xf, mocap.sync_times[-1]))

        try:
            out = learn(link, source, plan, run, say=say)
            _frames, transit = transits(source.receiver, 3.5)  # s: how late a frame came, each
        finally:
            source.close()
    assert [r["status"] for r in out["trials"]] == ["ok", "ok"], lines
    assert transit.min() >= -1e-6 and transit.max() < 1.0  # the stream is on the mocap clock
    for k, (tf, xf, sync) in enumerate(own):
        trial = run.trials_dir / f"{k:04d}"
        meta = json.loads((trial / "trial.json").read_text())
        assert meta["alignment"] == "timestamps"  # NatNet has no sync pulse: its clock offset places the knots
        y = np.loadtxt(trial / "aligned.csv", delimiter=",", skiprows=1, usecols=2)
        knot_host = meta["knot0_host_s"] + plan.t  # the simulated device's clock has no drift: device s are host s
        ref, _ = align(Measurement(tf, xf, sync, "host"), TrialTiming(k, meta["start_us"], 25, knot_host, 0.0))
        ref = ref - ref[0]  # zero=1: from knot 0 on
        assert np.ptp(ref) > 0.02  # the DEA moved
        slope = np.max(np.abs(np.diff(xf) / np.diff(tf)))  # cm/s: the offset's error, at most a transit, times this
        assert y == pytest.approx(ref, abs=2e-3 * np.ptp(ref) + slope * transit.max() + 1e-5), k
