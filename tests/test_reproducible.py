"""A seeded simulation is the same run every time, whatever the machine's load.

Each command runs twice, as a user runs it (the CLI in a subprocess), beside two CPU hogs, and every file the
two runs wrote is compared: each CSV byte for byte, each JSON field for field but those that carry the host's
clock (:data:`host_ilc.lab.rundir.CLOCK_FIELDS`), and learn's console lines.  The host's timing (pings, the ARM
lead, the law's update time, thread scheduling) differs between the two; nothing of it may reach the camera's
samples, its noise, the alignment or the robot's rest (the simulated device's lab time).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from host_ilc.lab.rundir import clock_free

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "robot.toml"

pytestmark = pytest.mark.slow


@contextlib.contextmanager
def hogs(n: int):
    """``n`` processes that spin a CPU each while the body runs."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def host_ilc(cwd: Path, *args: str) -> str:
    """Run ``host-ilc ARGS`` in ``cwd``; its standard output."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    out = subprocess.run(
        [sys.executable, "-m", "host_ilc.cli", *args], cwd=cwd, env=env, capture_output=True, text=True,
        timeout=900,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def run_twice(tmp_path: Path, *args: str) -> tuple[Path, Path, list[str]]:
    """The command run twice, each in a directory of its own (``a``, ``b``) with ``--run-dir run``, beside two
    CPU hogs; the two run directories and the two outputs."""
    outs = []
    with hogs(2):
        for name in ("a", "b"):
            (tmp_path / name).mkdir(exist_ok=True)
            shutil.copy(CONFIG, tmp_path / name / "robot.toml")
            outs.append(host_ilc(tmp_path / name, *args, "--config", "robot.toml", "--run-dir", "run"))
    return tmp_path / "a" / "run", tmp_path / "b" / "run", outs


def assert_same_files(a: Path, b: Path) -> int:
    """Every file under ``a`` is under ``b`` with the same content (JSON without the host's clock); how many."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != ".lock")
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name != ".lock")
    for rel in files:
        if rel.suffix == ".json":
            ja = clock_free(json.loads((a / rel).read_text().replace(str(a.parent), "RUN")))
            jb = clock_free(json.loads((b / rel).read_text().replace(str(b.parent), "RUN")))
            assert ja == jb, f"{rel} differs between two runs of the same seeded command"
        elif rel.suffix != ".png":
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), f"{rel} differs between two runs"
    return len(files)


def test_a_seeded_learn_with_its_probe_is_the_same_run_beside_two_cpu_hogs(tmp_path):
    # a robot that carries its creep from trial to trial, relaxing as it rests: its rest must be the lab's (the gap
    # and --rest), not the host's clock (--settle-tol 0: friction holds it 0.03 cm off zero after the probe)
    robot = ROOT / "examples" / "robots" / "carried-creep.toml"
    port = f"sim://?config=robot.toml&speed=20&mocap_noise_cm=0.002&seed=7&robot={robot}"
    a, b, (out_a, out_b) = run_twice(
        tmp_path, "learn", "--port", port, "--trajectory", "S", "--trials", "3", "--rest", "0.5", "--settle-tol", "0"
    )
    assert (a / "probe" / "aligned.csv").is_file()  # the probe is part of what repeats
    assert assert_same_files(a, b) >= 20
    assert out_a.replace(str(a), "RUN") == out_b.replace(str(b), "RUN")  # the console too, line for line
    summary = json.loads((a / "summary.json").read_text())
    assert [r["status"] for r in summary["trials"]] == ["ok"] * 3 and summary["final_true_maer"] > 0


def test_a_seeded_crawl_is_the_same_walk_beside_two_cpu_hogs(tmp_path):
    """The issue's exact hairpin (0,0 → 0.6,0 → 0,0) took 40, 75, 40, 40 and 106 cycles in five runs of one
    command, and the learned step differed (0.0417–0.0444 cm)."""
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "hairpin.csv").write_text("x,y\n0,0\n0.6,0\n0,0\n")
    port = "sim://?config=robot.toml&speed=20&mocap_noise_cm=0.001&seed=3"
    a, b, _outs = run_twice(tmp_path, "crawl", "--port", port, "--path", "hairpin.csv", "--runs", "2")
    assert assert_same_files(a, b) >= 30  # the step's learn run, every cycle's record, the runs' summaries
    assert len(sorted((a / "runs" / "02" / "cycles").glob("*.json"))) > 5


def test_the_runs_best_trial_is_the_one_its_summary_names(tmp_path):
    """``crawl --from-run`` takes the learn run's best trial as its summary chose it (on the estimate), not the
    lowest measured MAER, which on a robot below the camera's noise is the noise's choice; a run whose summary
    does not say how it chose falls back to the lowest measured."""
    from types import SimpleNamespace

    from host_ilc.lab.rundir import RunDir

    ok = [SimpleNamespace(number=n, maer=m) for n, m in enumerate([5.2, 3.8, 6.1, 4.4])]
    run = RunDir(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"best_itn": 2, "best_basis": "estimate"}))
    assert run.best_trial(ok).number == 2
    (tmp_path / "summary.json").write_text(json.dumps({"best_itn": 2}))  # an older run's summary
    assert run.best_trial(ok).number == 1
    (tmp_path / "summary.json").write_text("{not json")
    assert run.best_trial(ok).number == 1
