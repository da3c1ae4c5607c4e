"""`host-ilc info` against the simulated device, in-process and over a pseudo-terminal."""

import json
import os
import subprocess
import sys
import time

import pytest

from host_ilc.cli import main
from host_ilc.device.link import Link, PortError
from host_ilc.protocol import SPEC_HASH


def test_info_json_over_sim_url(capsys):
    code = main(["info", "--port", "sim://?latency_ms=1", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["spec_hash"] == f"{SPEC_HASH:08x}"
    assert data["vmax_code"] > 0 and data["lut_capacity"] >= 1000
    assert data["vmax_kv"] == pytest.approx(data["vmax_code"] * data["kv_per_code"])


def test_info_with_sync_reports_offset_and_drift(capsys):
    code = main(["info", "--port", "sim://?clock_ppm=1300&clock_offset_us=5000000", "--sync-seconds", "1", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    # 1 s of pings pins the drift only to a few hundred ppm (the 10 s goal is in test_clock_sync_goal.py)
    assert data["drift_ppm"] == pytest.approx(1300, abs=500)
    assert "offset_s" in data


def test_info_bad_port_says_what_to_check(capsys):
    code = main(["info", "--port", "/dev/does-not-exist"])
    assert code == 2
    err = capsys.readouterr().err
    assert "cannot open serial port '/dev/does-not-exist'" in err and "plugged in" in err


def test_link_open_bad_sim_option():
    with pytest.raises(PortError, match="unknown sim:// option 'clockppm'; did you mean 'clock_ppm'"):
        Link.open("sim://?clockppm=3")


@pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals as on Linux")
def test_sim_device_on_a_pty_works_from_another_process():
    proc = subprocess.Popen(
        [sys.executable, "-m", "host_ilc", "sim-device", "--duration", "20", "--options", "latency_ms=1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/"), path
        assert os.path.exists(path)
        out = subprocess.run(
            [sys.executable, "-m", "host_ilc", "info", "--port", path, "--json"],
            capture_output=True,
            text=True,
            timeout=20,
        )
        assert out.returncode == 0, out.stderr
        assert json.loads(out.stdout)["spec_hash"] == f"{SPEC_HASH:08x}"
        with Link.open(path) as dev:  # and a full request/response session
            t0 = dev.ping().device_us
            time.sleep(0.05)
            assert (dev.ping().device_us - t0) % (1 << 32) > 40_000
            assert dev.status()["state"] == 0
    finally:
        proc.terminate()
        proc.wait(timeout=5)
