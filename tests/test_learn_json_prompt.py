"""``learn --prompt --json``: standard output is the JSON's alone (the prompts go to stderr); ``report --html``
numbers attempts as trial.json, summary.csv and the live view do (from 1)."""

from __future__ import annotations

import json
import os
import pty
import shutil
import subprocess
import sys
from pathlib import Path

from host_ilc.cli import main

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
PORT = f"sim://?config={ROBOT}&speed=40"


def test_prompts_go_to_stderr_and_stdout_is_the_json_alone(tmp_path):
    master, slave = pty.openpty()  # stdin a terminal, as --prompt needs; stdout and stderr pipes
    proc = subprocess.Popen(
        [sys.executable, "-m", "host_ilc.cli", "learn", "--port", PORT, "--config", str(ROBOT), "--trajectory", "S",
         "--duration", "4", "--trials", "2", "--law", "norm-optimal", "--prompt", "--json", "--run-dir",
         str(tmp_path / "run")],
        stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    os.close(slave)
    os.write(master, b"\n\n")  # one Enter per prompt, ahead of them (the terminal keeps them)
    out, err = proc.communicate(timeout=300)
    os.close(master)
    assert proc.returncode == 0, err
    summary = json.loads(out)  # the whole of stdout
    assert [t["status"] for t in summary["trials"]] == ["ok", "ok"]
    assert err.count("reset the robot to its start, then press Enter") == 2


def test_report_html_numbers_attempts_from_one_as_the_trial_files_do(tmp_path):
    run_dir = tmp_path / "run"
    assert main(["learn", "--port", PORT, "--config", str(ROBOT), "--trajectory", "S", "--duration", "4",
                 "--trials", "2", "--law", "norm-optimal", "--run-dir", str(run_dir)]) == 0  # fmt: skip
    # ITN 1 as it is after a failed first attempt: trials/0001-failed1 (attempt 1), then trials/0001 (attempt 2)
    trials = run_dir / "trials"
    shutil.copytree(trials / "0001", trials / "0001-failed1")
    failed = json.loads((trials / "0001-failed1" / "trial.json").read_text(encoding="utf-8"))
    failed.update(status="failed", reason="the robot did not start at rest (made here)", attempt=1)
    (trials / "0001-failed1" / "trial.json").write_text(json.dumps(failed), encoding="utf-8")
    ok = json.loads((trials / "0001" / "trial.json").read_text(encoding="utf-8"))
    ok["attempt"] = 2
    (trials / "0001" / "trial.json").write_text(json.dumps(ok), encoding="utf-8")
    assert main(["report", str(run_dir), "--html"]) == 0
    page = next(run_dir.rglob("*.html")).read_text(encoding="utf-8")
    data = json.loads(page.split('<script id="hilc-data" type="application/json">', 1)[1].split("</script>", 1)[0])
    rows = [(r["itn"], r["attempt"], r["status"]) for r in data["state"]["rows"]]
    assert rows == [(0, 1, "ok"), (1, 1, "failed"), (1, 2, "ok")], rows
    # the trials' own numbering in the page's selector and titles: the attempts before each (shown + 1)
    assert [(t["itn"], t["attempt"]) for t in data["trials"]] == [(0, 0), (1, 0), (1, 1)]
