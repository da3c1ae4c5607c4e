"""A port that cannot be used is reported as what it is: missing, refused, busy, no serial device, a mistyped
sim:// or emu:// option, or a simulated device without the configuration it was meant to have."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
import serial

from host_ilc.cli import main
from host_ilc.device import link as link_module
from host_ilc.device.link import ConfigMismatch, Link, PortError, check_port
from host_ilc.device.simdevice.protocol_emu import parse_url as parse_emu_url
from host_ilc.device.simdevice.protocol_sim import SimURLError, parse_url
from host_ilc.firmware.robotconfig import RobotConfig

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
BOARD_ADVICE = ("dialout", "plugged in", "UNO")

posix_only = pytest.mark.skipif(os.name != "posix", reason="device paths as on Linux and macOS")


def opening(url: str) -> str:
    with pytest.raises(PortError) as err:
        Link.open(url, hello_timeout=0.5)
    return str(err.value)


def checking(url: str) -> str:
    with pytest.raises(PortError) as err:
        check_port(url)
    return str(err.value)


# ---------------------------------------------------------------- device paths
@posix_only
def test_a_port_that_does_not_exist_says_so_and_points_to_host_ilc_ports(tmp_path):
    url = str(tmp_path / "ttyUSB9")
    for message in (opening(url), checking(url)):
        assert f"cannot open serial port {url!r}: there is no such port" in message
        assert "host-ilc ports" in message and "plugged in" in message
        assert "sim://" in message and "emu://" in message  # how to work without a board
        assert "dialout" not in message  # no permission checklist for a missing port


@posix_only
@pytest.mark.parametrize("kind", ["regular file", "directory"])
def test_a_path_that_is_no_serial_device_says_what_it_is(tmp_path, kind):
    url = tmp_path / "port"
    if kind == "directory":
        url.mkdir()
    else:
        url.write_text("not a UNO\n")
    for message in (opening(str(url)), checking(str(url))):
        assert f"it is a {kind}, not a serial device" in message and "host-ilc ports" in message
        assert "dialout" not in message and "no such port" not in message


@pytest.mark.skipif(not os.path.exists("/dev/null"), reason="needs /dev/null")
def test_a_device_that_is_no_terminal_is_no_serial_port():
    message = opening("/dev/null")
    assert "it is a device but not a serial port" in message and "dialout" not in message


@pytest.mark.parametrize(
    "code, fragments",
    [
        (errno.EACCES, ("permission denied", "dialout", "sudo usermod -aG dialout $USER", "groups", "log out")),
        (errno.EBUSY, ("busy", "another program holds it", "serial monitor")),
    ],
)
def test_refused_and_busy_ports_give_their_own_checklist(monkeypatch, code, fragments):
    def refuse(url, **_kwargs):
        raise serial.SerialException(code, f"could not open port {url}: [Errno {code}] {os.strerror(code)}")

    monkeypatch.setattr(link_module.serial, "serial_for_url", refuse)
    message = opening("/dev/ttyACM0")
    assert message.startswith("cannot open serial port '/dev/ttyACM0': ")
    for fragment in fragments:
        assert fragment in message
    assert "no such port" not in message


@posix_only
def test_check_port_sees_a_port_this_user_may_not_open(monkeypatch):
    monkeypatch.setattr(link_module.os, "access", lambda path, mode: False)
    message = checking("/dev/null")  # a character device; root may open anything, so os.access is faked
    assert "permission denied" in message and "dialout" in message


def test_check_port_opens_nothing_and_lets_a_good_url_through(monkeypatch):
    def never(*_args, **_kwargs):
        raise AssertionError("check_port must not open the port (it would reset an UNO)")

    monkeypatch.setattr(link_module.serial, "serial_for_url", never)
    check_port(f"sim://?config={ROBOT}&speed=10")
    check_port(f"emu://?config={ROBOT}&speed=2")
    check_port("socket://localhost:7777")  # other pyserial URLs are left to opening


def test_another_failure_keeps_the_general_checklist(monkeypatch):
    def odd(url, **_kwargs):
        raise serial.SerialException(f"could not open port {url}: something unheard of")

    monkeypatch.setattr(link_module.serial, "serial_for_url", odd)
    monkeypatch.setattr(link_module.os, "stat", lambda path: os.stat_result((0o020666,) + (0,) * 9))  # a tty
    message = opening("/dev/ttyACM0")
    assert "something unheard of" in message and "plugged in" in message and "host-ilc ports" in message


# ---------------------------------------------------------------- sim:// and emu:// options
def test_a_mistyped_sim_option_names_the_near_one_and_lists_them_all():
    with pytest.raises(SimURLError) as err:
        parse_url("sim://?sped=10")
    assert "unknown sim:// option 'sped'; did you mean 'speed'?" in str(err.value)
    message = opening("sim://?sped=10")
    assert "unknown sim:// option 'sped'; did you mean 'speed'?" in message
    assert "clock_ppm" in message and "mocap_noise_cm" in message and "config" in message  # the list of options
    assert not any(advice in message for advice in BOARD_ADVICE), message
    assert checking("sim://?sped=10") == message


def test_an_option_like_none_gets_the_list_without_a_guess():
    message = opening("sim://?zzzz=1")
    assert "unknown sim:// option 'zzzz' (sim:// options: " in message and "did you mean" not in message


def test_a_mistyped_emu_option_names_the_near_one():
    with pytest.raises(serial.SerialException, match="unknown emu:// option 'clock_pm'; did you mean 'clock_ppm'"):
        parse_emu_url(f"emu://?config={ROBOT}&clock_pm=3")
    message = opening(f"emu://?config={ROBOT}&sped=2")  # refused before anything is built or emulated
    assert (
        "unknown emu:// option 'sped'; did you mean 'speed'?" in message and "clock_ppm, config, elf, speed" in message
    )
    assert not any(advice in message for advice in BOARD_ADVICE), message


def test_sim_device_command_names_a_mistyped_option(capsys):
    assert main(["sim-device", "--options", "latncy_ms=4", "--duration", "0.1"]) == 2
    assert "did you mean 'latency_ms'?" in capsys.readouterr().err


# ---------------------------------------------------------------- simulated devices and --config
def test_a_sim_url_without_config_says_so_and_shows_the_url_to_use():
    config = RobotConfig.from_toml(ROBOT)
    with Link.open("sim://?speed=10&latency_ms=1") as dev, pytest.raises(ConfigMismatch) as err:
        dev.check_config(config)
    message = str(err.value)
    assert "the simulated device reports the default configuration unless it is given config=PATH" in message
    assert f"--port 'sim://?config={ROBOT}&speed=10&latency_ms=1'" in message
    assert "firmware flash" not in message


def test_a_sim_url_with_another_config_names_both():
    other = ROOT / "examples" / "robot-mcp4725.toml"
    with Link.open(f"sim://?config={other}") as dev, pytest.raises(ConfigMismatch) as err:
        dev.check_config(RobotConfig.from_toml(ROBOT))
    message = str(err.value)
    assert f"made from config={other}" in message and f"--port 'sim://?config={ROBOT}'" in message
    assert "firmware flash" not in message


def test_a_real_device_with_another_config_still_says_flash(monkeypatch):
    config = RobotConfig.from_toml(ROBOT)
    with Link.open("sim://") as dev:
        monkeypatch.setattr(dev.port, "_port", "/dev/ttyACM0")  # as a board's port reads
        with pytest.raises(ConfigMismatch, match="host-ilc firmware flash --config"):
            dev.check_config(config)


def test_info_with_config_on_a_bare_sim_url(capsys):
    assert main(["info", "--port", "sim://", "--config", str(ROBOT)]) == 2
    err = capsys.readouterr().err
    assert "reports the default configuration unless it is given config=PATH" in err
    assert f"sim://?config={ROBOT}" in err


# ---------------------------------------------------------------- the commands name the port first
@posix_only
def test_identify_names_a_missing_port_not_the_measurement(tmp_path, capsys):
    port = str(tmp_path / "ttyUSB9")
    assert main(["identify", "--port", port, "--config", str(ROBOT), "--run-dir", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "there is no such port" in err and "--mocap" not in err
    assert not (tmp_path / "run").exists()


@posix_only
def test_learn_names_a_missing_port_not_the_measurement(tmp_path, capsys):
    port = str(tmp_path / "ttyUSB9")
    argv = ["learn", "--port", port, "--config", str(ROBOT), "--trajectory", "S", "--run-dir", str(tmp_path / "r")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "there is no such port" in err and "--mocap" not in err, err


def test_learn_names_a_mistyped_sim_option_without_the_board_checklist(tmp_path, capsys):
    argv = ["learn", "--port", "sim://?sped=10", "--config", str(ROBOT), "--trajectory", "S",
            "--run-dir", str(tmp_path / "r")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "did you mean 'speed'?" in err and not (tmp_path / "r").exists(), err
    assert not any(advice in err for advice in BOARD_ADVICE), err
