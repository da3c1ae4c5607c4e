"""ITN 0 plays what the summary says it played, for every law: ``optimum`` the floor's table on --plant in each
learning domain, ``zero`` 0 V (the default for the laws without a first input of their own)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from host_ilc.cli import main
from host_ilc.lab.reach import predict_floor
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
PORT = f"sim://?config={ROBOT}&speed=40"


def itn0(run_dir: Path) -> tuple[dict, np.ndarray]:
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    table = np.loadtxt(run_dir / "trials" / "0000" / "input.csv", delimiter=",", skiprows=1)
    return summary, table[:, 3].astype(int)  # t_s, u, v_cmd_kv, code, v_played_kv


def floor_codes(run_dir: Path) -> np.ndarray:
    """The floor's table on the default plant for the run's trajectory, solved here."""
    from host_ilc.firmware.robotconfig import RobotConfig

    config = RobotConfig.from_toml(ROBOT)
    params = DEAParams.preset("default")
    y_d = np.loadtxt(run_dir / "trajectory.csv", delimiter=",", skiprows=1)[:, 1]
    return predict_floor(params, y_d, Playback.of(config, params.v_max)).codes


@pytest.mark.parametrize(("law", "domain"), [("norm-optimal", "v2"), ("norm-optimal", "v"), ("d2", "u"),
                                             ("inverse", "v2")])  # fmt: skip
def test_first_trial_optimum_plays_the_floors_table_in_every_domain(tmp_path, law, domain):
    run_dir = tmp_path / "run"
    assert main(["learn", "--port", PORT, "--config", str(ROBOT), "--trajectory", "S", "--law", law,
                 "--domain", domain, "--first-trial", "optimum", "--trials", "1", "--run-dir", str(run_dir)]) == 0  # fmt: skip
    summary, codes = itn0(run_dir)
    assert summary["first_trial"] == "optimum"
    want = floor_codes(run_dir)
    # v and v2 carry the table's voltages exactly; the u domain through eq. 16 and back, to one code step
    assert np.max(np.abs(codes - want)) <= (0 if domain != "u" else 1), (codes, want)
    assert summary["trials"][0]["true_maer"] <= 1.5 * summary["floor_maer"] + 0.05  # the floor, as predicted


def test_a_law_without_a_first_input_plays_zero_by_default_and_says_so(tmp_path):
    run_dir = tmp_path / "run"
    assert main(["learn", "--port", PORT, "--config", str(ROBOT), "--trajectory", "S", "--law", "norm-optimal",
                 "--trials", "1", "--run-dir", str(run_dir)]) == 0  # fmt: skip
    summary, codes = itn0(run_dir)
    assert summary["first_trial"] == "zero" and not codes.any()


def test_first_trial_zero_is_refused_for_a_law_that_starts_from_its_plant(tmp_path, capsys):
    assert main(["learn", "--port", PORT, "--config", str(ROBOT), "--trajectory", "S", "--law", "model-update",
                 "--first-trial", "zero", "--run-dir", str(tmp_path / "r")]) == 2  # fmt: skip
    assert "--first-trial zero plays 0 V at ITN 0" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_run_that_recorded_optimum_for_a_zero_first_trial_resumes_as_zero(tmp_path):
    """Runs made before ITN 0 played the optimum for these laws say ``optimum`` and played 0 V: they resume."""
    run_dir = tmp_path / "run"
    args = ["learn", "--port", PORT, "--config", str(ROBOT), "--trajectory", "S", "--law", "norm-optimal",
            "--trials", "1", "--run-dir", str(run_dir)]  # fmt: skip
    assert main(args) == 0
    meta_path = run_dir / "run.json"
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    meta["settings"]["first_trial"] = "optimum"  # as the earlier version wrote it
    meta_path.write_text(json.dumps(meta), encoding="utf-8")
    assert main(["learn", "--resume", "--run-dir", str(run_dir), "--trials", "2"]) == 0
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    assert summary["first_trial"] == "zero" and [t["status"] for t in summary["trials"]] == ["ok", "ok"]
