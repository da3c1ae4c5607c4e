"""Tests for the deliberate bugs that mutation testing of the safety and core code found surviving.

Each test names the mutant it kills. They reach the clamps and checks directly, where the normal paths never
let a bad value through (the host refuses it first), as a corrupted memory cell or another host would.
"""

from __future__ import annotations

import ctypes
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from host_ilc.device.link import Link
from host_ilc.errors import HostILCError
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab import rundir as rundir_module
from host_ilc.lab.learn import LearnSettings, Plan, quantise, run_meta
from host_ilc.lab.rundir import RunDir
from host_ilc.lab.trial import TrialClock, run_trial
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.protocol.spec import DoneReason
from host_ilc.robot.params import DEAParams

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
HAVE_CC = bool(shutil.which("cc") or shutil.which("gcc"))


@pytest.fixture
def config():
    return RobotConfig.from_toml(ROBOT)


def ramp(vmax: int, n: int = 12) -> np.ndarray:
    return np.linspace(vmax // 4, vmax, n).round().astype(int)


def arm_soon(link, lead_us: int = 60_000) -> None:
    """Arm ``lead_us`` from now, doubling the lead after START_IN_PAST (a loaded host), up to 4 s."""
    from host_ilc.device.link import DeviceError
    from host_ilc.protocol.spec import ErrorCode

    while True:
        try:
            link.arm((link.device_now_us() + lead_us) & 0xFFFFFFFF)
            return
        except DeviceError as err:
            if err.code != ErrorCode.START_IN_PAST or lead_us > 2_000_000:
                raise
            lead_us *= 2


def play_to_the_end(link, n: int) -> None:
    link.upload_feet([])
    arm_soon(link)
    link.wait_event("TRIAL_DONE", timeout=5 + 2 * n / link.info.knot_rate_hz)


# ---------------------------------------------------------------- the device's own Vmax clamps
@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler for native://")
def test_the_firmware_core_clamps_a_corrupted_table_cell(config):
    """Mutant: write_outputs without its `if (code > HILC_VMAX_CODE)` clamp (hilc_playback.c.j2)."""
    with Link.open(f"native://?config={ROBOT}") as link:
        vmax = link.info.vmax_code
        codes = ramp(vmax)
        link.upload_lut(codes)
        device = link.port.sim.device
        device.lib.hilc_table_set.argtypes = [ctypes.c_uint16, ctypes.c_uint16]
        top = (1 << config.resolution_bits) - 1
        for i in (3, 7, 11):  # a cell corrupted after verification, as a flipped bit in RAM would
            device.lib.hilc_table_set(i, top)
        assert device.table()[3] == top > vmax
        play_to_the_end(link, codes.size)
        played = [code for _t, code, _f in device.output_log]
    assert max(played) == vmax  # the corrupted knots play at Vmax, never above it
    assert played[-1] == 0


def test_the_simulated_device_clamps_what_it_plays_and_what_drives_its_robot():
    """Mutants: SimDevice._prepare without np.minimum(..., vmax_code), and _set_outputs without its min()."""
    with Link.open("sim://?speed=4") as link:
        vmax = link.info.vmax_code
        codes = ramp(vmax)
        link.upload_lut(codes)
        device = link.port.sim.device
        with link.port.sim._cond:
            device.lut[[3, 7]] = vmax + 200  # corrupted after verification
        link.upload_feet([])
        arm_soon(link)
        with link.port.sim._cond:
            assert device.trial.out_codes.max() == vmax  # what the simulated robot is driven with
        link.wait_event("TRIAL_DONE", timeout=10)
        assert max(code for _t, code, _f in device.output_log) == vmax
        with link.port.sim._cond:
            device._set_outputs(time.monotonic(), vmax + 1, 0)  # the last clamp, called directly
            assert device.output_code == vmax
            device.safe(time.monotonic())


def test_quantise_never_exceeds_the_firmwares_vmax_code(config):
    """Mutant: quantise without min(config.vmax_code, ...) (a plant Vmax above the firmware's)."""
    codes, played = quantise(np.full(10, 100.0), config, v_max=10 * config.v_max)
    assert codes.max() == config.vmax_code and played.max() <= config.v_max


# ---------------------------------------------------------------- a trial the device ended early
def test_a_trial_the_device_ended_early_is_a_failed_trial(config):
    """Mutant: run_trial treating TRIAL_DONE with reason HOST_SILENT as ok."""
    params = DEAParams.preset("default")
    plan = Plan.build(LearnSettings(trajectory="S"), config, params)
    with Link.open(f"sim://?config={ROBOT}&speed=10") as link:
        transport = link.port.sim

        def silence_ends_it(elapsed, _duration):
            if elapsed > 2.0:
                with transport._cond:
                    if transport.device.trial is not None:
                        transport.device._finish(time.monotonic(), DoneReason.HOST_SILENT)

        codes, _ = quantise(np.full(plan.t.size, 2.5), config, config.v_max)
        res = run_trial(link, 0, codes, [], SimMocapSource(), TrialClock(), on_playing=silence_ends_it)
    assert res.status == "failed"
    assert "HOST_SILENT" in res.reason


# ---------------------------------------------------------------- the run directory
def test_a_failed_trial_write_leaves_no_trial_directory_and_the_run_resumes(tmp_path, config, monkeypatch):
    """Mutant: save_trial writing into trials/NNNN in place instead of renaming a finished directory."""
    params = DEAParams.preset("default")
    plan = Plan.build(LearnSettings(trajectory="S"), config, params)
    run = RunDir.create(tmp_path / "run", run_meta(plan, "sim://", "sim", None), ROBOT.read_text(),
                        params.to_toml(), plan.t, plan.y_d)  # fmt: skip
    real = rundir_module.write_text

    def full_disk(path, text):
        if Path(path).name == "trial.json":
            raise OSError(28, "No space left on device")
        return real(path, text)

    monkeypatch.setattr(rundir_module, "write_text", full_disk)
    u = np.zeros(plan.t.size)
    with pytest.raises(OSError):
        run.save_trial(0, {"status": "ok", "iteration": 0}, {"input.csv": {"t_s": plan.t, "u": u}})
    assert not (run.trials_dir / "0000").exists()
    assert run.trial_numbers() == []
    monkeypatch.setattr(rundir_module, "write_text", real)
    again = RunDir.open(run.path)
    assert [p.startswith(".0000.tmp") for p in again.clean_partial()] == [True]
    again.save_trial(0, {"status": "failed", "iteration": 0, "reason": "x"}, {"input.csv": {
        "t_s": plan.t, "u": u, "v_cmd_kv": u, "code": u, "v_played_kv": u}})  # fmt: skip
    assert again.trial_numbers() == [0]


def test_resume_refuses_an_edited_input_and_names_the_file(tmp_path, capsys):
    """Mutant: replay (--resume) not comparing the law's replayed input with the saved input.csv."""
    from host_ilc.cli import main

    run_dir = tmp_path / "run"
    url = f"sim://?config={ROBOT}&speed=40"
    assert main(["learn", "--port", url, "--config", str(ROBOT), "--trajectory", "S", "--run-dir", str(run_dir),
                 "--trials", "2"]) == 0  # fmt: skip
    capsys.readouterr()
    path = run_dir / "trials" / "0001" / "input.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[120].split(",")
    row[header.index("u")] = repr(float(row[header.index("u")]) * 1.001 + 1e-6)
    lines[120] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    assert main(["learn", "--port", url, "--run-dir", str(run_dir), "--resume", "--trials", "3"]) == 2
    err = capsys.readouterr().err
    assert "trials/0001" in err and "saved input differs" in err
    assert not (run_dir / "trials" / "0002").exists()  # nothing was played on the edited run


def test_errors_from_the_run_directory_are_the_users_to_fix():
    assert issubclass(rundir_module.RunDirError, HostILCError)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler for native://")
def test_the_native_output_log_keeps_every_change_past_65536():
    """The native shim's output log stopped silently at 65 536 entries; it grows now (or fails loudly)."""
    from host_ilc.device.native import NativeDevice

    device = NativeDevice(RobotConfig.from_toml(ROBOT))
    lib = device.lib
    lib.hilc_platform_output.argtypes = [ctypes.c_uint16]
    lib.hilc_platform_feet.argtypes = [ctypes.c_uint8]
    n = 70_000
    for i in range(n):  # the platform as the core calls it: the output, then the feet; each a change
        lib.shim_set_time(i * 1000)
        lib.hilc_platform_output(1 + i % 2)
        lib.hilc_platform_feet(0)
    log = device.output_log
    assert len(log) == n + 1  # the boot entry, then every change
    assert [code for _t, code, _f in log[-3:]] == [1 + (n - 3) % 2, 1 + (n - 2) % 2, 1 + (n - 1) % 2]
    assert not lib.shim_log_failed()
