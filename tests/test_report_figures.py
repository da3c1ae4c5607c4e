"""The report's figures show what a scientist checks, and the report refuses what it cannot show."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from host_ilc.cli import main  # noqa: E402
from host_ilc.lab.report import ReportError, RunReport, compare_figures, readable_log_axis  # noqa: E402
from host_ilc.learning.metrics import noise_floor, noise_maer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
NOISE = 0.002


def _learn(run_dir, *extra, noise=NOISE, trials=4):
    url = f"sim://?config={ROBOT}&speed=40&mocap_noise_cm={noise}"
    args = ["learn", "--law", "norm-optimal", "--port", url, "--config", str(ROBOT), "--trajectory", "S", "--trials", str(trials),
            "--run-dir", str(run_dir), "--target-maer", "2", "--json", *extra]  # fmt: skip
    assert main(args) == 0
    return run_dir


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _learn(tmp_path_factory.mktemp("report") / "run")


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    return _learn(tmp_path_factory.mktemp("report") / "gain-0.3", "--gain", "0.3", noise=0.0, trials=3)


def _legend(ax) -> list[str]:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def test_tracking_has_an_error_panel_maer_in_each_entry_and_the_best_itn(run):
    rep = RunReport.load(run)
    best = rep.best_itn()
    fig = rep.tracking_figure(rep.default_shown())
    top, bottom = fig.axes
    entries = [e for e in _legend(top) if e != "desired"]
    by = rep.maer_by_itn()
    assert entries and all("MAER" in e for e in entries)
    for e in entries:  # each entry's MAER is that ITN's
        itn = int(e.split(":")[0].split()[1])
        assert f"{by[itn]:.2f} %" in e
    assert any(e.startswith(f"ITN {best}:") and "(best)" in e for e in entries)
    # the error panel draws e = y_d - y of the shown ITNs
    tr = {t.iteration: t for t in rep.ok}[best]
    errors = [ln.get_ydata() for ln in bottom.get_lines() if len(ln.get_ydata()) == rep.t.size]
    assert any(np.allclose(e, rep.y_d - tr.y) for e in errors)
    assert top.get_title().startswith("S:") and "/" not in top.get_title()


def test_the_title_names_the_trajectory_file_not_its_path(tmp_path):
    ref = tmp_path / "deep" / "dir" / "my-step.csv"
    ref.parent.mkdir(parents=True)
    ref.write_text("t,y\n0,0\n2,0.05\n4,0.05\n")
    url = f"sim://?config={ROBOT}&speed=40"
    assert main(["learn", "--law", "norm-optimal", "--port", url, "--config", str(ROBOT), "--trajectory", str(ref), "--trials", "2",
                 "--run-dir", str(tmp_path / "r"), "--json"]) == 0  # fmt: skip
    rep = RunReport.load(tmp_path / "r")
    assert rep.tracking_figure(rep.default_shown()).axes[0].get_title().startswith("my-step.csv:")


def test_maer_axis_has_readable_ticks_target_and_noise_lines(run):
    rep = RunReport.load(run)
    fig = rep.maer_figure()
    ax = fig.axes[0]
    fig.canvas.draw()
    labels = set(_visible_labels(ax).values())
    assert {"2", "5", "10", "20", "50"} <= labels  # 1-2-5 steps, not only the decades
    entries = _legend(ax)
    assert any(e.startswith("target 2 %") for e in entries)
    floor, alone = noise_floor(NOISE, rep.y_d), noise_maer(NOISE, rep.y_d)
    levels = {round(float(ln.get_ydata()[0]), 9) for ln in ax.get_lines() if len(set(ln.get_ydata())) == 1}
    assert round(floor, 9) in levels and round(alone, 9) in levels and 2.0 in levels
    assert ax.get_xlabel() == "ITN"


def _visible_labels(ax) -> dict[float, str]:
    lo, hi = ax.get_ylim()
    return {
        t.get_position()[1]: t.get_text()
        for t in [*ax.get_yticklabels(), *ax.get_yticklabels(minor=True)]
        if t.get_text() and lo <= t.get_position()[1] <= hi
    }


@pytest.mark.parametrize("values", [[4.0, 6.0, 8.0], [2.0, 30.0, 90.0], [0.5, 5.0, 120.0]])
def test_a_log_maer_axis_labels_5_and_8_apart(values):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.semilogy(range(len(values)), values)
    readable_log_axis(ax, values)
    fig.canvas.draw()
    labels = _visible_labels(ax)
    assert "5" in labels.values()  # then 8 is told from 5 by where it sits between labels
    positions = sorted(labels)
    between = any(p < 8 < q for p, q in zip(positions, positions[1:], strict=False))
    assert len(positions) >= 3 and ("8" in labels.values() or between)
    plt.close(fig)


def test_voltage_draws_the_limits_and_marks_knots_held_at_vmax(tmp_path):
    run = tmp_path / "big"
    ref = tmp_path / "big.csv"
    ref.write_text("t,y\n0,0\n5,1.0\n10,1.5\n")  # far more than Vmax can give: clamped
    url = f"sim://?config={ROBOT}&speed=40"
    assert main(["learn", "--law", "norm-optimal", "--port", url, "--config", str(ROBOT), "--trajectory", str(ref),
                 "--trials", "2", "--run-dir", str(run), "--json", "--force"]) == 0  # fmt: skip
    rep = RunReport.load(run)
    clamp = rep.ok[-1].meta["clamp"]
    assert clamp["at_vmax"] > 0
    ax = rep.voltage_figure([rep.ok[-1].iteration]).axes[0]
    entries = _legend(ax)
    assert any(e.startswith("v_max") for e in entries) and any(e.startswith("below v_min") for e in entries)
    marks = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert marks and len(marks[0].get_xdata()) == clamp["at_vmax"]
    assert f"{clamp['at_vmax']} held at Vmax" in rep.text()  # and the report's text says so


def test_show_refuses_itns_the_run_does_not_have(run, capsys):
    assert main(["report", str(run), "--show", "0,1,99", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "no successful ITN 99" in err and "ITN 0 to" in err
    with pytest.raises(ReportError):
        RunReport.load(run).check_shown([42])


def test_report_overlays_runs(run, other, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["report", str(run), str(other), "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [Path(r["run_dir"]).name for r in data["runs"]] == ["run", "gain-0.3"]
    assert sorted(Path(p).name for p in data["figures"]) == ["compare-maer.png", "compare-tracking.png"]
    reports = [RunReport.load(run), RunReport.load(other)]
    compare_figures(reports, tmp_path / "again")
    assert main(["report", str(run), str(other), "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert "run" in text.splitlines()[0] and "gain-0.3" in text.splitlines()[0]
    assert f"{reports[1].maer_by_itn()[2]:.3f} %" in text


def test_resume_redoes_the_report_and_a_clean_finish_leaves_no_lock(tmp_path):
    run = tmp_path / "r"
    url = f"sim://?config={ROBOT}&speed=40"
    assert main(["learn", "--law", "norm-optimal", "--port", url, "--config", str(ROBOT), "--trajectory", "S", "--trials", "2",
                 "--run-dir", str(run), "--report", "--json"]) == 0  # fmt: skip
    assert not (run / ".lock").exists()
    before = (run / "report" / "maer.png").stat().st_mtime_ns
    assert main(["learn", "--run-dir", str(run), "--resume", "--trials", "3", "--json"]) == 0  # port from run.json
    assert (run / "report" / "maer.png").stat().st_mtime_ns > before
    assert RunReport.load(run).maer_by_itn().keys() == {0, 1, 2}


def test_a_run_stopped_in_its_first_trial_is_reported_without_a_crash(tmp_path, capsys):
    """Interrupted during ITN 0: no successful trial, but the report (and its figures) still come."""
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.learn import LearnSettings, Plan, run_meta
    from host_ilc.lab.rundir import RunDir
    from host_ilc.robot.params import DEAParams

    plan = Plan.build(LearnSettings(trajectory="S"), RobotConfig.from_toml(ROBOT), DEAParams.preset("default"))
    run = RunDir.create(tmp_path / "r", run_meta(plan, "sim://", "sim", None), ROBOT.read_text(),
                        plan.params.to_toml(), plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip
    run.unlock()
    assert main(["report", str(run.path)]) == 0
    out = capsys.readouterr().out
    assert "0 trials played" in out and (run.path / "report" / "maer.png").stat().st_size > 1000


def test_resume_from_elsewhere_uses_the_runs_port_and_redoes_a_report_it_was_asked_for(tmp_path, monkeypatch):
    """run.json keeps the port with absolute paths and the --report wish: resume from another directory works,
    and a run started with --report gets its report even if it was stopped before writing one."""
    monkeypatch.chdir(ROOT)
    run = tmp_path / "r"
    url = "sim://?config=examples/robot.toml&speed=40"  # relative, as a user types it
    assert main(["learn", "--law", "norm-optimal", "--port", url, "--config", "examples/robot.toml", "--trajectory", "S", "--trials", "1",
                 "--run-dir", str(run), "--report", "--json"]) == 0  # fmt: skip
    meta = json.loads((run / "run.json").read_text())
    assert f"config={ROOT / 'examples' / 'robot.toml'}" in meta["port"] and meta["report"] is True
    import shutil

    shutil.rmtree(run / "report")  # as if it had been stopped before the report
    monkeypatch.chdir(tmp_path)
    assert main(["learn", "--resume", "--run-dir", str(run), "--trials", "2", "--json"]) == 0
    assert (run / "report" / "maer.png").exists()
    assert json.loads((run / "run.json").read_text())["resumes"][-1]["port"] == meta["port"]


def test_on_hardware_the_ratio_is_the_denoised_maers_and_maer_png_draws_every_floor(run, tmp_path):
    """A run without the simulated robot's truth, as on hardware: the summary's final / floor is the denoised
    MAER's (the measured one is noise-dominated near the floor), and maer.png draws the denoised MAER, the
    predicted floor, the noise floor and noise alone, each named in the legend."""
    import shutil

    from host_ilc.cli.console import floor_summary
    from host_ilc.lab.learn import _over_floor

    hw = tmp_path / "hardware"
    shutil.copytree(run, hw)
    for path in (hw / "trials").glob("*/trial.json"):
        meta = json.loads(path.read_text())
        meta["true_maer"] = None  # what a real robot's trials hold: no truth
        path.write_text(json.dumps(meta))
    rep = RunReport.load(hw)
    assert not rep.true_maer_by_itn() and rep.denoised_maer_by_itn()  # the measured and the denoised only
    legend = _legend(rep.maer_figure().axes[0])
    for what in ("denoised MAER (the error below 1 Hz)", "floor on the nominal plant", "noise floor", "noise alone"):
        assert any(what in entry for entry in legend), (what, legend)
    row = {"maer": 3.0, "true_maer": None, "denoised_maer": 0.6}
    ratio = _over_floor(0.2, row)
    assert ratio == {"final_over_floor": pytest.approx(3.0), "over_floor_of": "denoised"}  # 0.6 / 0.2, not 3 / 0.2
    line = floor_summary({"floor_maer": 0.2, "floor_plant": "default", **ratio})[0]
    assert line.startswith("final / floor: 3.00× (the final denoised MAER (the error below 1 Hz) over")
