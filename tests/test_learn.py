"""host-ilc learn: the LUT as played, alignment, run directory, end to end on the simulated device, faults."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import sim_device_pty
from host_ilc.cli import main
from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnError, LearnSettings, Plan, input_to_lut, learn, replay, run_meta
from host_ilc.lab.rundir import RunDir, RunDirError
from host_ilc.measurement.base import Measurement, MeasurementError, TrialTiming, align
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.protocol.spec import DeviceState
from host_ilc.robot.gait import GaitError
from host_ilc.robot.params import DEAParams

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
#: The learning benchmark's trial count (bench/learning.py: ITN 0..10).
BENCH_TRIALS = 11


def sim_url(**opts) -> str:
    q = "&".join(f"{k}={v}" for k, v in {"config": ROBOT, "speed": 20, **opts}.items())
    return f"sim://?{q}"


@pytest.fixture
def config():
    return RobotConfig.from_toml(ROBOT)


@pytest.fixture
def params():
    return DEAParams.preset("default")


def new_run(tmp_path, plan, url="sim://", name="run"):
    return RunDir.create(tmp_path / name, run_meta(plan, url, "sim", None), ROBOT.read_text(), plan.params.to_toml(),
                         plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip


# ---------------------------------------------------------------- the LUT as the firmware plays it
@pytest.mark.parametrize("domain", ["u", "v2", "v"])
def test_lut_is_clamped_to_vmax_and_quantised(domain, config, params):
    rng = np.random.default_rng(1)
    u = rng.normal(0, 1e3 if domain == "u" else 20.0, 400)
    u[::50] = np.nan
    x = np.abs(rng.normal(0, 0.1, 400))
    v_max = min(params.v_max, config.vmax_code * config.kv_per_code)  # what Plan.v_max gives
    v_cmd, codes, v_played = input_to_lut(u, domain, params, config, v_max, (x, rng.normal(0, 0.1, 400)))
    assert codes.dtype.kind == "i" and codes.min() >= 0 and codes.max() <= config.vmax_code
    assert np.all(v_played <= config.v_max + 1e-12) and np.all(v_cmd <= v_max)
    assert np.all(np.abs(v_played - v_cmd) <= config.kv_per_code / 2 + 1e-12)  # nearest code
    assert codes.max() == config.vmax_code  # large inputs reach the clamp, not beyond
    assert np.all(codes[::50] == 0)  # a non-finite input plays 0 V


def test_trajectory_longer_than_the_table_is_refused(params):
    data = _toml(ROBOT)
    data["playback"]["lut_capacity"] = 300
    cfg = RobotConfig.from_mapping(data)
    with pytest.raises(LearnError, match="lut_capacity"):
        Plan.build(LearnSettings(trajectory="S"), cfg, params)


def test_the_default_gait_fits_a_short_trajectory_without_reflashing(config, params, tmp_path):
    ref = tmp_path / "short.csv"
    ref.write_text("t,y\n0,0\n1,0.004\n2,0.001\n")  # 2 s: rises, then falls
    plan = Plan.build(LearnSettings(trajectory=str(ref)), config, params)
    assert plan.feet == [(0, 0b0101), (25, 0b1010)]  # switched at the turn, 1 s at 25 Hz
    assert plan.gait.name == "default"


def test_a_gait_switch_beyond_the_trial_is_refused_naming_it(config, params, tmp_path):
    ref = tmp_path / "short.csv"
    ref.write_text("t,y\n0,0\n1,0.001\n2,0.004\n")
    gait = tmp_path / "late.toml"
    gait.write_text("[[switch]]\nat_s = 0\nfeet = [1, 3]\n[[switch]]\nat_s = 20\nfeet = [2, 4]\n")
    with pytest.raises(GaitError, match=r"late.toml: switch 2 \(at_s = 20 s\) falls outside the trial of trajectory"):
        Plan.build(LearnSettings(trajectory=str(ref), gait=str(gait)), config, params)


def _toml(path):
    import tomllib

    return tomllib.loads(Path(path).read_text())


# ---------------------------------------------------------------- alignment
def _timing(n=101, rate=25, start_host=100.0, speed=1.0):
    knot_host = start_host + np.arange(n) / rate / speed
    return TrialTiming(3, 1234, rate, knot_host, 1.7e9)


def test_sync_alignment_places_knot_zero_at_the_pulse():
    timing = _timing()
    t = np.arange(-0.5, 4.5, 1 / 120) + 5000.0  # a mocap clock 4900 s off the host's
    truth = lambda tt: 0.1 * np.sin(tt)  # noqa: E731
    sync_t = 5000.0 + 0.0123
    y, method = align(Measurement(t, truth(t - sync_t), sync_t, "host"), timing)
    assert method == "sync"
    assert y == pytest.approx(truth(np.arange(101) / 25), abs=2e-5)


def test_device_timebase_uses_knot_times_not_host_times():
    timing = _timing(speed=8.0)  # host times compressed 8×; device seconds are not
    t = np.arange(0, 4.2, 1 / 120)
    y, _ = align(Measurement(t, t * 0.01, 0.0, "device"), timing)
    assert y == pytest.approx(np.arange(101) / 25 * 0.01, abs=1e-9)


def test_the_clock_fit_that_places_a_trials_knots_has_pings_after_its_end(config):
    """The knots are placed by interpolating the device clock between pings, never by extrapolating it past
    the last one: a rate error ε would move the last knot by ε times the trial, into the fall of the
    displacement once the output is zeroed (a CI failure at speed 20: ε = 6e-4 from a first trial's pings)."""
    from host_ilc.lab.trial import TrialClock, run_trial

    with Link.open(sim_url()) as link:
        codes = np.full(2 * config.knot_rate_hz + 1, 100)
        res = run_trial(link, 0, codes, [], SimMocapSource(), TrialClock())
    assert res.status == "ok", res.reason
    last_ping = res.clock["host_epoch_s"] + res.clock["span_s"]
    assert last_ping > res.timing.knot_host[-1]


def test_timestamp_alignment_uses_the_host_offset():
    timing = _timing()
    t = np.arange(99.0, 105.0, 0.01) + 1.7e9
    y, method = align(Measurement(t, t - 1.7e9, None, "host", host_offset_s=1.7e9), timing)
    assert method == "timestamps"
    assert y == pytest.approx(timing.knot_host, abs=1e-6)


@pytest.mark.parametrize(
    "t, x, sync, match",
    [
        (np.arange(0.5, 4.5, 0.01), None, 0.0, "cover"),  # recording started late
        (np.arange(-0.5, 2.0, 0.01), None, 0.0, "cover"),  # stopped early
        (np.arange(0, 4.2, 0.01), None, None, "knot 0 cannot be placed"),
        (np.r_[np.arange(0, 1, 0.01), np.arange(1.5, 4.5, 0.01)], None, 0.0, "markers were lost"),
        (np.array([0.0, 0.0, 1.0]), None, 0.0, "do not increase"),
    ],
)
def test_alignment_errors_say_what_is_wrong(t, x, sync, match):
    x = np.zeros_like(t) if x is None else x
    with pytest.raises(MeasurementError, match=match):
        align(Measurement(t, x, sync, "host", origin="take.csv"), _timing())


# ---------------------------------------------------------------- CSV exports
def test_csv_export_with_metadata_bom_dropouts_and_sync(tmp_path):
    from host_ilc.measurement.sources import CsvSource

    t = np.arange(0, 5, 0.01)
    sync = ((t >= 0.503) & (t < 0.52)).astype(float) * 5.0
    lines = ["Format Version,1.23,Take Name,trial", "", "Frame,Time (Seconds),Z (mm),Sync"]
    for i, (tt, s) in enumerate(zip(t, sync, strict=True)):
        z = "" if i == 300 else f"{-10 * 0.02 * tt:.6f}"  # a lost marker
        lines.append(f"{i},{tt:.4f},{z},{s:g}")
    path = tmp_path / "take.csv"
    path.write_text("\ufeff" + "\n".join(lines) + "\n", encoding="utf-8")
    src = CsvSource(f"csv:{tmp_path}?time=Time (Seconds)&x=Z (mm)&scale=-0.1&sync=Sync&zero=0")  # as exported
    m = src.read(path)
    assert m.sync_t == pytest.approx(0.505, abs=0.003)  # between the frames at 0.50 and 0.51
    assert np.isnan(m.x[300]) and m.x[100] == pytest.approx(0.02 * 1.0)
    y, _ = align(m, _timing())
    assert y == pytest.approx(0.02 * (m.sync_t + np.arange(101) / 25), abs=1e-4)


@pytest.mark.parametrize(
    "text, spec, match",
    [
        ("time,y\n0,1\n", "", r"no header line with the columns 'time', 'x'"),
        ("time,x,sync\n0,0,0\n0.1,abc,0\n", "", r"line 3, column 'x': 'abc' is not a number"),
        ("time,x,sync\n0,0,1\n0.1,0,1\n0.2,0,0\n", "", "already high"),
        ("time,x,sync\n0,0,0\n0.1,0,0\n", "", "no sync pulse"),
    ],
)
def test_csv_export_errors_name_the_file_line_and_column(tmp_path, text, spec, match):
    from host_ilc.measurement.sources import CsvSource

    (tmp_path / "take.csv").write_text(text)
    with pytest.raises(MeasurementError, match=match):
        CsvSource(f"csv:{tmp_path}?sync=sync{spec}").read(tmp_path / "take.csv")


def test_csv_source_waits_for_the_export_and_says_where(tmp_path):
    from host_ilc.measurement.sources import CsvSource

    src = CsvSource(f"csv:{tmp_path}/trial{{trial:03d}}.csv?sync=sync&wait=0.2")
    with pytest.raises(MeasurementError, match=r"trial003\.csv"):
        src.collect(_timing(), None)
    with pytest.raises(MeasurementError, match="unknown option 'colour'"):
        CsvSource(f"csv:{tmp_path}?colour=red&sync=s")
    with pytest.raises(MeasurementError, match="place knot 0"):
        CsvSource(f"csv:{tmp_path}")


# ---------------------------------------------------------------- run directory
def test_a_run_directory_in_use_names_the_command_that_holds_it(tmp_path):
    """An identify run's lock says identify (the kind in its run.json), not learn."""
    run = RunDir.create(tmp_path / "id", {"kind": "identify"}, "", "", None, None)
    try:
        with pytest.raises(RunDirError, match=r"id is in use by another host-ilc identify; wait for it"):
            RunDir.open(run.path).lock()
    finally:
        run.unlock()
    again = RunDir.open(run.path)
    again.lock()  # free again
    again.unlock()


def test_trial_files_round_trip_losslessly_and_are_never_duplicated(tmp_path, config, params):
    plan = Plan.build(LearnSettings(trajectory="S"), config, params)
    run = new_run(tmp_path, plan)
    u = np.random.default_rng(0).normal(size=plan.t.size) * np.pi
    run.save_trial(0, {"status": "failed", "iteration": 0, "reason": "x"}, {"input.csv": {
        "t_s": plan.t, "u": u, "v_cmd_kv": u, "code": np.zeros_like(u), "v_played_kv": u}})  # fmt: skip
    saved = run.load_trial(0)
    assert np.array_equal(saved.u, u)  # bit for bit: resume replays the law from these
    with pytest.raises(RunDirError, match="duplicated"):
        run.save_trial(0, {"status": "ok", "iteration": 0}, {})
    (run.trials_dir / ".0001.tmp999").mkdir()
    assert run.clean_partial() == [".0001.tmp999"] and run.trial_numbers() == [0]
    with pytest.raises(RunDirError, match="in use by another host-ilc learn"):
        RunDir.open(run.path).lock()
    with pytest.raises(RunDirError, match="--resume"):
        new_run(tmp_path, plan)


# ---------------------------------------------------------------- end to end on the simulated device
def test_learning_on_the_simulated_device_reaches_the_target(tmp_path, config, params):
    settings = LearnSettings(trajectory="S", trials=BENCH_TRIALS, target_maer=5.0)
    plan = Plan.build(settings, config, params)
    run = new_run(tmp_path, plan)
    lines = []
    with Link.open(sim_url()) as link:
        link.check_config(config)
        out = learn(link, SimMocapSource(), plan, run, say=lines.append)
        device = link.port.sim.device
        log = list(device.output_log)
    assert out["itn_at_target"] is not None and out["itn_at_target"] <= BENCH_TRIALS - 1, out["maer"]
    assert out["maer"][-1] < 5.0 and out["maer"][0] > 50.0  # it learned: from u0 = 0 to the target
    assert out["stop"].startswith("the target MAER 5 % was reached")
    assert max(code for _t, code, _f in log) <= config.vmax_code
    assert log[-1][1:] == (0, 0)  # outputs zero and feet off after the run
    assert (
        len(lines) == out["trials_played"] and lines[0].startswith(f"ITN  0/{BENCH_TRIALS - 1}") and "MAER" in lines[0]
    )
    assert all(len(line) < 80 for line in lines)
    # the run directory has everything, readable without host-ilc
    rows = (run.path / "summary.csv").read_text().splitlines()
    assert rows[0] == "itn,attempt,status,maer_percent,clamped_knots,below_vmin_knots,dir"
    assert len(rows) == out["trials_played"] + 1 and rows[2].startswith("1,1,ok,") and rows[2].endswith(",0001")
    trial = json.loads((run.trials_dir / "0001" / "trial.json").read_text())
    assert trial["status"] == "ok" and trial["alignment"] == "sync" and trial["done"]["samples"] == plan.t.size
    assert trial["itn"] == 1 and trial["attempt"] == 1 and "trial" not in trial  # attempts count from 1
    assert [e["name"] for e in trial["events"]][0] == "TRIAL_STARTED" and trial["events"][-1]["name"] == "TRIAL_DONE"
    assert {e["sample"] for e in trial["events"] if e["name"] == "FOOT"} == {k for k, _ in plan.feet}
    for name in ("input.csv", "measured.csv", "aligned.csv"):
        assert (run.trials_dir / "0001" / name).stat().st_size > 0
    # replaying the saved trials restores the law exactly (what --resume does)
    again = replay(Plan.build(settings, config, params), RunDir.open(run.path))
    assert again.iteration == out["trials_played"] and again.itn_at_target == out["itn_at_target"]


class FaultAt:
    """Calls ``action`` once, ``after_s`` device seconds into trial number ``trial`` (the playing callback)."""

    def __init__(self, link, trial, after_s, action):
        self.link, self.trial, self.after_s, self.action = link, trial, after_s, action
        self.fired = False
        self.calls = 0

    def __call__(self, status):
        elapsed = status.elapsed_s
        if (
            status.phase == "playing"
            and not self.fired
            and len(self.link.port.sim.device.mocap.sync_times) == self.trial + 1
        ):
            if elapsed >= self.after_s:
                self.fired = True
                self.action(self.link.port.sim)


def _run_with_fault(tmp_path, config, params, action, trials=3, **url):
    plan = Plan.build(LearnSettings(trajectory="S", trials=trials), config, params)
    run = new_run(tmp_path, plan)
    link = Link.open(sim_url(**url))
    fault = FaultAt(link, 1, 5.0, action)
    try:
        out = learn(link, SimMocapSource(), plan, run, say=lambda _l: None, status=fault)
        device = link.port.sim.device
    finally:
        link.close()
    assert fault.fired
    return out, run, device


def test_device_reset_mid_trial_fails_the_trial_keeps_it_and_learning_continues(tmp_path, config, params):
    out, run, device = _run_with_fault(tmp_path, config, params, lambda sim: sim.reset())
    statuses = [r["status"] for r in out["trials"]]
    assert statuses == ["ok", "failed", "ok", "ok"]
    # ITN 1 failed once (trials/0001-failed1, attempt 1), its retry is trials/0001, attempt 2: one numbering,
    # the paper's ITN, and attempts counted from 1
    assert [(r["itn"], r["attempt"], r["dir"]) for r in out["trials"]] == [
        (0, 1, "0000"), (1, 1, "0001-failed1"), (1, 2, "0001"), (2, 1, "0002")
    ]  # fmt: skip
    failed = json.loads((run.trials_dir / "0001-failed1" / "trial.json").read_text())
    assert failed["fault"] == "DeviceReset" and "reset" in failed["reason"] and failed["itn"] == 1
    assert failed["attempt"] == 1
    assert json.loads((run.trials_dir / "0001" / "trial.json").read_text())["attempt"] == 2  # the next attempt
    assert [e["name"] for e in failed["events"]][:2] == ["TRIAL_STARTED", "FOOT"]  # what came before the reset
    assert (run.trials_dir / "0001-failed1" / "input.csv").exists()
    # the retry plays the same input again (the law learned nothing from the failed trial)
    assert np.array_equal(run.load_trial(1, 1).u, run.load_trial(1).u) and run.load_trial(1).iteration == 1
    assert [t.name for t in run.trials()] == ["0000", "0001-failed1", "0001", "0002"]
    assert device.boot_count >= 2 and device.outputs() == (0, 0)
    after_reset = [c for t, c, _f in device.output_log]
    assert max(after_reset) <= config.vmax_code


def test_corrupted_line_mid_trial_leaves_outputs_safe_and_learning_goes_on(tmp_path, config, params):
    def corrupt(sim):
        sim.to_device.corrupt = sim.to_host.corrupt = 0.05

        def heal():
            time.sleep(1.0)
            sim.to_device.corrupt = sim.to_host.corrupt = 0.0

        import threading

        threading.Thread(target=heal, daemon=True).start()

    out, run, device = _run_with_fault(tmp_path, config, params, corrupt)
    assert sum(r["status"] == "ok" for r in out["trials"]) == 3  # every ITN done, retrying if a trial failed
    assert out["stop"] == "ITN 2 done (3 trials)"
    for r in out["trials"]:
        if r["status"] == "failed":
            assert r["reason"]
    assert device.outputs() == (0, 0)


def test_unplug_mid_trial_stops_with_a_clear_message_and_the_device_goes_safe(tmp_path, config, params):
    out, run, device = _run_with_fault(tmp_path, config, params, lambda sim: sim.unplug())
    assert out["stop"].startswith("the port is gone") and "--resume" in out["stop"]
    assert [r["status"] for r in out["trials"]] == ["ok", "failed"]
    assert json.loads((run.trials_dir / "0001-failed1" / "trial.json").read_text())["fault"] == "PortError"
    # the device, no longer hearing the host, ends the trial itself (host silence) with safe outputs
    deadline = time.monotonic() + config.host_silence_s + 2
    while device.trial is not None and time.monotonic() < deadline:
        device.poll(time.monotonic())
        time.sleep(0.05)
    device.poll(time.monotonic())
    assert device.trial is None and device.outputs() == (0, 0)


# ---------------------------------------------------------------- the CLI, resume after kill
def _learn_cmd(run_dir, *extra):
    return [sys.executable, "-m", "host_ilc.cli", "learn", "--port", sim_url(speed=10), "--run-dir", str(run_dir),
            *extra]  # fmt: skip


def test_resume_after_kill_mid_trial_loses_and_duplicates_nothing(tmp_path):
    run_dir = tmp_path / "run"
    # norm-optimal: its inputs move continuously with the data, so a clean run's can be compared with a resumed
    # one's (model-update's tables are linear programmes' vertices; its exact replay is checked by --resume itself)
    args = ["--config", str(ROBOT), "--trajectory", "S", "--trials", "4", "--law", "norm-optimal"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(_learn_cmd(run_dir, *args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    deadline = time.monotonic() + 60
    while not (run_dir / "trials" / "0001").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read().decode()
        time.sleep(0.02)
    time.sleep(1.0)  # well inside trial 2 (2 s at speed 10)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert sorted(p.name for p in (run_dir / "trials").iterdir() if not p.name.startswith(".")) == ["0000", "0001"]
    first = {n: (run_dir / "trials" / f"000{n}" / "input.csv").read_bytes() for n in (0, 1)}
    done = subprocess.run(_learn_cmd(run_dir, "--resume", "--json"), capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert "resuming" in done.stderr and "ITN 0 to 1 saved; next ITN 2, last ITN 3" in done.stderr
    assert [r["itn"] for r in out["trials"]] == [0, 1, 2, 3] and [r["dir"] for r in out["trials"]] == [
        "0000", "0001", "0002", "0003"
    ]  # fmt: skip
    assert not (run_dir / ".lock").exists()  # a clean finish leaves no lock file
    assert all(r["status"] == "ok" for r in out["trials"])
    assert {n: (run_dir / "trials" / f"000{n}" / "input.csv").read_bytes() for n in (0, 1)} == first
    # an uninterrupted run makes the same inputs: the law's state was restored exactly
    clean = subprocess.run(_learn_cmd(tmp_path / "clean", *args, "--json"), capture_output=True, text=True, env=env)
    assert clean.returncode == 0, clean.stderr
    u_resumed = np.loadtxt(run_dir / "trials" / "0002" / "input.csv", delimiter=",", skiprows=1)[:, 1]
    u_clean = np.loadtxt(tmp_path / "clean" / "trials" / "0002" / "input.csv", delimiter=",", skiprows=1)[:, 1]
    assert u_resumed.shape == u_clean.shape
    # trial 1's measurement differs between the runs only by the timing of the frames; the inputs stay close
    assert np.max(np.abs(u_resumed - u_clean)) < 0.05 * np.max(np.abs(u_clean))


def test_cli_learn_refuses_bad_combinations(tmp_path, capsys):
    assert main(["learn", "--port", "sim://", "--trajectory", "S"]) == 2
    assert "--config" in capsys.readouterr().err
    assert main(["learn", "--port", "sim://", "--resume", "--run-dir", str(tmp_path), "--law", "d2"]) == 2
    assert "drop --law" in capsys.readouterr().err
    assert main(["learn", "--port", "sim://", "--resume", "--run-dir", str(tmp_path / "none")]) == 2
    assert "not a host-ilc run directory" in capsys.readouterr().err
    # a sim device not made from this configuration is refused, as a wrongly flashed UNO would be
    rc = main(
        ["learn", "--port", "sim://", "--config", str(ROBOT), "--trajectory", "S", "--run-dir", str(tmp_path / "r")]
    )
    assert rc == 2 and "another robot configuration" in capsys.readouterr().err
    assert main(["learn", "--port", "/dev/ttyNOPE", "--config", str(ROBOT), "--trajectory", "S"]) == 2
    assert "there is no such port" in capsys.readouterr().err  # the port first, not the measurement source
    master, slave = os.openpty()  # a port that exists: then learn asks where the displacement comes from
    try:
        assert main(["learn", "--port", os.ttyname(slave), "--config", str(ROBOT), "--trajectory", "S"]) == 2
        assert "--mocap csv:DIR" in capsys.readouterr().err
    finally:
        os.close(master)
        os.close(slave)


def test_cli_learn_and_report(tmp_path, capsys):
    run_dir = tmp_path / "run"
    rc = main(["learn", "--port", sim_url(speed=40), "--config", str(ROBOT), "--trajectory", "S", "--trials", "3",
               "--run-dir", str(run_dir)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0 and text.count("MAER") >= 3 and "stopped: ITN 2 done (3 trials)" in text
    assert main(["report", str(run_dir), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert set(rep["maer_by_itn"]) == {"0", "1", "2"} and rep["trials_failed"] == 0
    for p in rep["figures"]:
        assert Path(p).stat().st_size > 10_000 and Path(p).read_bytes()[:4] == b"\x89PNG"
    assert main(["report", str(run_dir), "--no-plot"]) == 0
    assert "ITN" in capsys.readouterr().out


def test_learn_on_a_sim_device_pty_with_csv_takes(tmp_path):
    """The simulated device on a pseudo-terminal, measured through CSV takes aligned by their sync column."""
    takes = tmp_path / "takes"
    run_dir = tmp_path / "run"
    with sim_device_pty(f"config={ROBOT}&speed=20", "--mocap-dir", str(takes), "--duration", "60") as (port, _):
        done = subprocess.run(
            [sys.executable, "-m", "host_ilc.cli", "learn", "--port", port, "--config", str(ROBOT), "--trajectory",
             "S", "--trials", "3", "--mocap", f"csv:{takes}?sync=sync&wait=10", "--run-dir", str(run_dir), "--json"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert [r["status"] for r in out["trials"]] == ["ok"] * 3, out["trials"]
    assert out["law"] == "model-update"  # learn's default: it plans ITN 0 on the nominal plant, at its floor
    # measured through the takes (frames interpolated to the knots, aligned by the sync column): every trial
    # tracks from the first (the old default law, from u0 = 0, is above 30 % after three trials)
    assert max(out["maer"]) < 2.0
    # one take for the probe trial (learn's default first trial on a preset plant) and one per ITN
    assert sorted(p.name for p in takes.iterdir()) == [f"take-000{k}.csv" for k in (1, 2, 3, 4)]
    assert (run_dir / "probe" / "aligned.csv").is_file()
    trial = json.loads((run_dir / "trials" / "0002" / "trial.json").read_text())
    assert trial["alignment"] == "sync" and trial["measurement"]["origin"].endswith("take-0004.csv")


@pytest.mark.slow
def _saved_trials(run_dir) -> int:
    trials = run_dir / "trials"
    return len([p for p in trials.iterdir() if not p.name.startswith(".")]) if trials.is_dir() else 0


def test_repeated_kills_at_random_moments_then_resume(tmp_path):
    """Killed at random moments (mid-trial, mid-save, between trials), resumed each time: trials 0..N-1, once each.

    Each kill comes at a random moment after the attempt has saved a trial of its own (progress is waited for,
    however long a loaded machine takes, never a fixed time), so every attempt is killed while it works and the
    outcome does not depend on how fast this machine is.
    """
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    rng = np.random.default_rng(7)
    first = ["--config", str(ROBOT), "--trajectory", "S", "--trials", "5"]
    kills = 0
    for attempt in range(4):
        before = _saved_trials(run_dir)
        if before >= 4:  # leave the last trial to the final resume
            break
        args = first if attempt == 0 else ["--resume"]
        proc = subprocess.Popen(_learn_cmd(run_dir, *args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        while _saved_trials(run_dir) <= before and proc.poll() is None:  # this attempt's first saved trial
            time.sleep(0.02)
        # then a random moment within about one trial (2.3 s at speed 10): the next trial's play, its save, or
        # the gap between two trials
        moment = time.monotonic() + float(rng.uniform(0.0, 2.5))
        while time.monotonic() < moment and proc.poll() is None:
            time.sleep(0.01)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
        err = proc.stderr.read().decode(errors="replace")
        assert proc.returncode in (0, -signal.SIGKILL), err  # never a crash of its own
    done = subprocess.run(_learn_cmd(run_dir, "--resume", "--json"), capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert kills >= 2
    assert [r["itn"] for r in out["trials"] if r["status"] == "ok"] == [0, 1, 2, 3, 4]
    assert not [p for p in (run_dir / "trials").iterdir() if p.name.startswith(".")]  # no half-written trial left
    for row in out["trials"]:
        assert json.loads((run_dir / "trials" / row["dir"] / "trial.json").read_text())["itn"] == row["itn"]


def test_a_plant_vmax_below_the_firmwares_is_never_exceeded_by_rounding(config, params):
    low = params.replace(v_max=3.0)
    v_cmd, codes, v_played = input_to_lut(np.full(10, 100.0), "v2", low, config, 3.0, None)
    assert v_played.max() <= 3.0 and v_played.max() > 3.0 - config.kv_per_code


def test_csv_source_never_takes_a_stale_or_used_export(tmp_path):
    from host_ilc.measurement.sources import CsvSource

    old = tmp_path / "trial000.csv"
    old.write_text("time,x,sync\n0,0,0\n0.1,0,1\n")
    os.utime(old, (time.time() - 86400, time.time() - 86400))  # yesterday's take
    src = CsvSource(f"csv:{tmp_path}/trial{{trial:03d}}.csv?sync=sync&wait=0.3")
    src.before_trial(0)
    with pytest.raises(MeasurementError, match="written after the trial was armed"):
        src.collect(_timing(), None)
    d = tmp_path / "dir"
    d.mkdir()
    src = CsvSource(f"csv:{d}?sync=sync&wait=0.3")
    src.before_trial(1)
    (d / "take.csv").write_text("time,x,sync\n0,0,0\n0.1,0,1\n")
    assert src._next_file(1).name == "take.csv"
    src.before_trial(2)
    with pytest.raises(MeasurementError, match="no motion-capture export for trial 2"):
        src._next_file(2)  # the same file again is not trial 2's


@pytest.mark.parametrize(
    "spec, match",
    [("csv:{d}/t{{trial:q}}.csv?sync=s", "not valid"), ("csv:{d}?sync=s&wait=nan", "finite"),
     ("csv:{d}?sync=s&threshold=inf", "finite")],
)  # fmt: skip
def test_csv_source_options_are_checked_up_front(tmp_path, spec, match):
    from host_ilc.measurement.sources import CsvSource

    with pytest.raises(MeasurementError, match=match):
        CsvSource(spec.format(d=tmp_path))


def test_a_source_that_raises_fails_the_trial_without_ending_the_run(tmp_path, config, params):
    class Broken(SimMocapSource):
        name = "broken"

        def collect(self, timing, link):
            raise ValueError("no frames")

    plan = Plan.build(LearnSettings(trajectory="S", trials=2, max_failures=2), config, params)
    run = new_run(tmp_path, plan)
    with Link.open(sim_url(speed=40)) as link:
        out = learn(link, Broken(), plan, run, say=lambda _l: None)
        assert link.port.sim.device.outputs() == (0, 0)
    assert [r["status"] for r in out["trials"]] == ["failed", "failed"] and "failed in a row" in out["stop"]
    assert [r["dir"] for r in out["trials"]] == ["0000-failed1", "0000-failed2"]
    meta = json.loads((run.trials_dir / "0000-failed1" / "trial.json").read_text())
    assert "'broken' failed: ValueError: no frames" in meta["reason"] and meta["done"]["reason"] == 0


def test_resume_plays_the_runs_own_trajectory_even_if_the_file_changed(tmp_path):
    ref = tmp_path / "ref.csv"
    ref.write_text("t,y\n0,0\n5,0.03\n10,0.1\n20,0.12\n")
    run_dir = tmp_path / "run"
    args = ["learn", "--port", sim_url(speed=40), "--config", str(ROBOT), "--trajectory", str(ref), "--run-dir",
            str(run_dir)]  # fmt: skip
    assert main([*args, "--trials", "1"]) == 0
    ref.write_text("t,y\n0,0\n5,0.01\n10,0.05\n20,0.06\n")  # edited after the run started
    assert main(["learn", "--port", sim_url(speed=40), "--run-dir", str(run_dir), "--resume", "--trials", "2"]) == 0
    frozen = np.loadtxt(run_dir / "trajectory.csv", delimiter=",", skiprows=1)[:, 1]
    second = np.loadtxt(run_dir / "trials" / "0001" / "aligned.csv", delimiter=",", skiprows=1)[:, 1]
    assert np.array_equal(second, frozen) and frozen.max() == pytest.approx(0.12)


def test_damaged_run_directories_give_errors_that_name_the_file(tmp_path, config, params):
    plan = Plan.build(LearnSettings(trajectory="S"), config, params)
    run = new_run(tmp_path, plan)
    (run.trials_dir / "00001").mkdir()
    with pytest.raises(RunDirError, match="00001 is not a trial directory"):
        run.trials()
    (run.trials_dir / "00001").rmdir()
    (run.trials_dir / "0000").mkdir()
    (run.trials_dir / "0000" / "trial.json").write_text('{"iteration": 0}')
    (run.trials_dir / "0000" / "input.csv").write_text("t_s,u,code,v_played_kv\n0,0,0,0\n")
    with pytest.raises(RunDirError, match="0000: trial.json or input.csv lacks 'status'"):
        run.trials()


def test_sigterm_mid_trial_aborts_at_once(tmp_path):
    """kill (SIGTERM) makes learn abort the trial itself, not leave it to the firmware's host-silence timeout."""
    import socket

    frames = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the camera's frames: the first trial is playing
    frames.bind(("127.0.0.1", 0))
    frames.settimeout(120.0)  # however loaded the machine: the frames come once the trial plays
    udp = f"127.0.0.1:{frames.getsockname()[1]}"
    with frames, sim_device_pty(f"config={ROBOT}&speed=1", "--duration", "180", "--mocap-udp", udp) as (port, _):
        proc = subprocess.Popen(
            [sys.executable, "-m", "host_ilc.cli", "learn", "--port", port, "--config", str(ROBOT), "--trajectory",
             "S", "--mocap", f"csv:{tmp_path}?sync=sync", "--run-dir", str(tmp_path / "run")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        moving = False
        while not moving:  # the camera films the robot at rest from the start: wait until it moves
            lines = frames.recv(65536).decode().split()
            moving = any(abs(float(line.split(",")[2])) > 1e-3 for line in lines)
        time.sleep(1.0)  # well inside the first (20 s) trial, which has begun to move the robot
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=10)
        assert proc.returncode == 130 and "--resume" in err
        with Link.open(port, hello_timeout=2.0) as dev:
            status = dev.status()
        # the host-silence timeout (2 s) has not passed since the kill, yet the trial is over and the outputs off
        assert status["state"] == DeviceState.READY and status["output_code"] == 0 and status["feet"] == 0, status


def test_clamping_is_reported_on_each_line_and_in_the_summary(tmp_path, capsys):
    """A trajectory beyond the robot's reach: the knots held at Vmax are counted on the console and in the files."""
    ref = tmp_path / "far.csv"
    ref.write_text("t,y\n0,0\n4,1.0\n8,1.5\n")
    run_dir = tmp_path / "run"
    # out of reach: refused before any trial, with the floor and its cause, unless --force
    assert main(["learn", "--port", sim_url(speed=40), "--config", str(ROBOT), "--trajectory", str(ref),
                 "--trials", "3", "--run-dir", str(run_dir)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "far.csv is out of reach" in err and "Vmax" in err and "--force" in err and not run_dir.exists()
    assert main(["learn", "--port", sim_url(speed=40), "--config", str(ROBOT), "--trajectory", str(ref),
                 "--trials", "3", "--run-dir", str(run_dir), "--force"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    summary = json.loads((run_dir / "summary.json").read_text())
    final = summary["final_clamp"]
    assert final["at_vmax"] > 0 and final["knots"] == 201
    assert "ITN 2/2  MAER" in text and f"Vmax {final['at_vmax']:>3}  0 V" in text
    assert f"ITN 2 held {final['at_vmax']} of 201 knots at Vmax" in text and "lower its amplitude" in text
    rows = (run_dir / "summary.csv").read_text().splitlines()
    assert rows[-1].split(",")[4] == str(final["at_vmax"])
    # the count is the LUT's: knots whose commanded voltage reached Vmax
    v_cmd = np.loadtxt(run_dir / "trials" / "0002" / "input.csv", delimiter=",", skiprows=1)[:, 2]
    assert final["at_vmax"] == int(np.count_nonzero(v_cmd >= final["v_max_kv"] - 1e-12))


def test_knots_the_law_asks_below_0_v_are_counted_and_explained(tmp_path, capsys):
    """A reference below the robot's rest: the law asks for negative squared voltage, played at 0 V."""
    ref = tmp_path / "below.csv"
    ref.write_text("t,y\n0,0\n2,-0.02\n4,-0.02\n5,0\n")
    run_dir = tmp_path / "run"
    assert main(["learn", "--port", sim_url(speed=40), "--config", str(ROBOT), "--trajectory", str(ref),
                 "--trials", "3", "--run-dir", str(run_dir), "--force", "--law", "norm-optimal"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    final = json.loads((run_dir / "summary.json").read_text())["final_clamp"]
    u = np.loadtxt(run_dir / "trials" / "0002" / "input.csv", delimiter=",", skiprows=1)[:, 1]
    assert final["below_zero"] == int(np.count_nonzero(u < 0)) > 0
    assert f"0 V {final['below_zero']:>3}" in text and "the law asked for less than 0 V" in text
