"""CLI smoke tests and error paths (the CLI is thin: these check wiring and messages)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from host_ilc.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_simulate_json_has_per_iteration_maer(capsys):
    code, out, _ = run(
        capsys,
        "simulate",
        "--trajectory",
        "M",
        "--law",
        "d2",
        "--gain",
        "0.05",
        "--iterations",
        "6",
        "--dt",
        "0.1",
        "--json",
    )
    assert code == 0
    data = json.loads(out)
    assert len(data["maer"]) == 6
    assert data["maer_iteration0"] == pytest.approx(100.0)  # u0 = 0
    assert all(isinstance(v, float) and v > 0 for v in data["maer"])
    assert data["table2"] == {"5": data["maer"][4]}
    assert data["law"] == "d2" and data["model"] == "linear" and data["trajectory"] == "M"


def test_simulate_text_prints_table2_row(capsys):
    code, out, _ = run(capsys, "simulate", "--trajectory", "S", "--law", "d2", "--iterations", "10", "--dt", "0.1")
    assert code == 0
    lines = out.splitlines()
    itn = next(line for line in lines if line.startswith("ITN"))
    assert itn.split()[1:] == ["5", "10"]
    assert any(line.startswith("MAER %") for line in lines)


def test_simulate_out_dir_writes_csv_json_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, _ = run(
        capsys,
        "simulate",
        "--trajectory",
        "S",
        "--iterations",
        "3",
        "--dt",
        "0.1",
        "--out",
        str(out),
        "--model",
        "voltage",
    )
    assert code == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            "iteration_000.csv",
            "iteration_001.csv",
            "iteration_002.csv",
            "iteration_003.csv",
            "maer.csv",
            "summary.json",
            "tracking.png",
            "maer.png",
        ]
    )
    header = (out / "iteration_002.csv").read_text().splitlines()[0]
    assert header == "t,y_d,u,y,e,volts"
    data = np.loadtxt(out / "iteration_002.csv", delimiter=",", skiprows=1)
    assert data.shape == (201, 6)
    assert np.all(data[:, 5] <= 3.4) and np.all(data[:, 5] >= 0)
    summary = json.loads((out / "summary.json").read_text())
    maer_rows = (out / "maer.csv").read_text().splitlines()[1:]
    assert [float(r.split(",")[1]) for r in maer_rows[1:]] == pytest.approx(summary["maer"])
    assert (out / "tracking.png").read_bytes()[:4] == b"\x89PNG"


def test_analyze_json(capsys):
    code, out, _ = run(
        capsys, "analyze", "--law", "d2", "--gain", "0.05", "--trajectory", "M", "--dt", "0.05", "--json"
    )
    assert code == 0
    data = json.loads(out)
    assert data["samples"] == 800
    assert data["verdict"] in {"monotonic", "eventual", "diverges"}
    assert data["spectral_radius"] < 1 < data["norm_2"]


def test_analyze_text_says_it_in_words(capsys):
    code, out, _ = run(capsys, "analyze", "--law", "d2", "--trajectory", "S", "--dt", "0.05")
    assert code == 0
    assert "verdict: eventual" in out
    assert "only eventually" in out


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["simulate", "--trajectory", "nope.csv", "--iterations", "2"], "neither S, M nor an existing CSV"),
        (
            ["simulate", "--trajectory", "S", "--iterations", "2", "--model", "voltage", "--plant", "paper-table1"],
            "no stable operating point",
        ),
        (["simulate", "--trajectory", "S", "--iterations", "2", "--dt", "0.3"], "not a whole number of samples"),
        (["simulate", "--trajectory", "S", "--iterations", "2", "--plant", "missing.toml"], "does not exist"),
        (["analyze", "--trajectory", "M", "--plant", "marsrover"], "does not exist"),
    ],
)
def test_user_errors_exit_2_with_message(capsys, argv, fragment):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert fragment in err
    assert "Traceback" not in err and out == ""


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--trajectory", "S", "--iterations", "0"],
        ["simulate", "--trajectory", "S", "--iterations", "3", "--gain", "-1"],
    ],
)
def test_argparse_rejects_bad_numbers(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "must" in capsys.readouterr().err


def test_plant_show_roundtrips_and_check_reports(tmp_path, capsys):
    code, out, _ = run(capsys, "plant", "show", "default")
    assert code == 0
    path = tmp_path / "mine.toml"
    path.write_text(out)
    code, out, _ = run(capsys, "plant", "check", str(path))
    assert code == 0 and "voltage drive in [1.8, 3.4] kV: ok" in out
    code, out, _ = run(capsys, "plant", "check", "paper-table1", "--json")
    assert code == 0
    data = json.loads(out)
    assert "no stable operating point" in data["voltage_drive"]


def test_console_entry_point_runs():
    proc = subprocess.run([sys.executable, "-m", "host_ilc", "--help"], capture_output=True, text=True, check=True)
    assert "simulate" in proc.stdout and "analyze" in proc.stdout


def test_analyze_reports_robustness_for_every_law(capsys):
    code, out, _ = run(capsys, "analyze", "--law", "adaptive", "--trajectory", "S", "--dt", "0.05", "--json")
    assert code == 0
    rob = json.loads(out)["robustness"]
    assert rob["band_hz"] == 1.0 and rob["monotonic_margin"] > 0
    assert set(rob["tolerated_mismatch"]) == {"stiffness", "creep springs", "damping", "mass"}
    code, out, _ = run(capsys, "analyze", "--law", "d2", "--gain", "0.05", "--trajectory", "S", "--dt", "0.05")
    assert "not monotonic even on the nominal model" in out


def test_simulate_target_maer_and_mismatch(capsys):
    code, out, _ = run(
        capsys,
        "simulate", "--trajectory", "M", "--law", "adaptive", "--iterations", "10", "--dt", "0.05",
        "--mismatch", "0.3", "--noise", "0.005", "--seed", "4", "--target-maer", "2", "--json",
    )  # fmt: skip
    assert code == 0
    data = json.loads(out)
    assert data["trials_to_target"] is not None and data["trials_to_target"] <= 5
    assert data["maer"][-1] < 2.0 <= max([data["maer_iteration0"], *data["maer"][:-1]])
    assert len(data["maer_measured"]) == len(data["maer"])
