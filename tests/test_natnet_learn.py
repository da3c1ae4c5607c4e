"""``learn`` over NatNet as the README tells a user to run it: the defaults, the probe, six trials, on the simulated
device served on a pseudo-terminal (``sim-device --natnet``) and in-process (``sim://?natnet=``), each trial's MAER
within the camera's noise of the same run measured without NatNet."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import sim_device_pty
from test_natnet import free_pair

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "robot.toml"
NOISE_CM = 0.002  # the README's camera
OPTIONS = f"config={CONFIG}&speed=10&mocap_noise_cm={NOISE_CM}"
TRIALS = 6

pytestmark = pytest.mark.slow


def learn(tmp_path: Path, name: str, port: str, *mocap: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "host_ilc", "learn", "--port", port, "--config", str(CONFIG), *mocap,
         "--trajectory", "S", "--trials", str(TRIALS), "--run-dir", str(tmp_path / name), "--json"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert (tmp_path / name / "probe" / "trial.json").is_file(), out.stderr  # the probe was played and kept
    assert summary["first_trial"] == "probe"
    assert [(t["itn"], t["status"]) for t in summary["trials"]] == [(i, "ok") for i in range(TRIALS)], out.stderr
    assert summary["trials_failed"] == 0, out.stderr  # no trial refused (not at rest, implausible) on the way
    return summary


def noise_band(summary: dict) -> tuple[float, float]:
    """Where a trial's MAER lies when the camera's noise is all that is left: max |noise| over the knots / max |y_d|
    (drawn here), from its 0.1 % quantile with the noise a knot keeps between two frames at the least (σ/√2, half
    way) to its 99.9 % quantile with a frame's (σ as configured), widened by three times the floor (the true error
    a good run keeps)."""
    trajectory = np.loadtxt(Path(summary["run_dir"]) / "trajectory.csv", delimiter=",", skiprows=1)
    y_d = trajectory[:, 1]
    draws = np.random.default_rng(0).normal(0.0, 1.0, (4000, y_d.size))
    maer = 100.0 * np.max(np.abs(draws), axis=1) / np.max(np.abs(y_d))
    lo = np.quantile(maer, 0.001) * NOISE_CM / np.sqrt(2.0)
    hi = np.quantile(maer, 0.999) * NOISE_CM
    true = 3.0 * summary["floor_maer"]
    return lo - true, hi + true


def test_learn_over_natnet_on_sim_device_and_in_process_is_within_the_noise_of_sim(tmp_path):
    plain = learn(tmp_path, "sim", f"sim://?{OPTIONS}")
    lo, hi = noise_band(plain)
    assert all(lo <= m <= hi for m in plain["maer"]), (plain["maer"], lo, hi)  # the band holds where it must

    port = free_pair()
    with sim_device_pty(OPTIONS, "--natnet", f"127.0.0.1:{port}") as (pts, _server):
        served = learn(tmp_path, "served", pts, "--mocap", f"natnet:127.0.0.1:{port}")
    port = free_pair()
    inproc = learn(tmp_path, "inproc", f"sim://?{OPTIONS}&natnet=127.0.0.1:{port}", "--mocap",
                   f"natnet:127.0.0.1:{port}")  # fmt: skip
    for summary in (served, inproc):
        assert all(lo <= m <= hi for m in summary["maer"]), (summary["run_dir"], summary["maer"], lo, hi)
        # below 1 Hz the noise is mostly gone: the same learning as without NatNet, to the noise left there
        assert summary["final_denoised_maer"] <= 2 * max(plain["final_denoised_maer"], plain["best_denoised_maer"])
