"""speed and clock_ppm are checked once (host_ilc.device.rates) and refused alike on every way in.

``sim://``, ``emu://``, ``host-ilc emulate`` and the :class:`Emulator` itself: a NaN, an infinity, a negative
or vanishing speed and an impossible clock error are refused in one line naming the option, never accepted and
never passed to the C harness (whose usage text was the answer before). A baud rate of 0 is refused too.
"""

from __future__ import annotations

import pytest
from serial.serialutil import SerialException

from host_ilc.cli.main import main
from host_ilc.device.emulator import Emulator, EmulatorError
from host_ilc.device.link import Link, PortError
from host_ilc.device.rates import clock_ppm_problem, speed_problem
from host_ilc.device.simdevice import protocol_emu, protocol_sim
from host_ilc.device.simdevice.protocol_sim import SimURLError
from host_ilc.firmware.robotconfig import RobotConfig

BAD_SPEEDS = ["nan", "inf", "-inf", "1e-300", "-1", "1e9", "fast"]
BAD_PPMS = ["nan", "inf", "1e308", "-200000", "x"]


@pytest.mark.parametrize("value", BAD_SPEEDS)
def test_bad_speed_refused_alike_everywhere(value, capsys):
    reason = speed_problem(value, unthrottled=True)
    assert reason is not None and "speed=" in reason
    with pytest.raises(SerialException, match=r"option speed=.* must be a number from 0\.001 to 1000"):
        protocol_emu.parse_url(f"emu://?config=robot.toml&speed={value}")
    with pytest.raises(SimURLError, match=r"option speed=.*(must be a number from 0\.001 to 1000|not a number)"):
        protocol_sim.parse_url(f"sim://?speed={value}")
    with pytest.raises(EmulatorError, match=r"speed=.* must be a number"):
        Emulator(RobotConfig.from_toml("examples/robot.toml"), speed=value)
    with pytest.raises(SystemExit) as stop:
        main(["emulate", "--config", "examples/robot.toml", "--speed", value])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "argument --speed:" in err and "Usage" not in err and len(err.splitlines()) == 2


@pytest.mark.parametrize("value", BAD_PPMS)
def test_bad_clock_ppm_refused_alike_everywhere(value, capsys):
    assert clock_ppm_problem(value) is not None
    with pytest.raises(SerialException, match=r"option clock_ppm=.* must be a number from -100000 to 100000"):
        protocol_emu.parse_url(f"emu://?config=robot.toml&clock_ppm={value}")
    with pytest.raises(SimURLError, match=r"option clock_ppm=.*(must be a number from -100000 to 100000|not a number)"):
        protocol_sim.parse_url(f"sim://?clock_ppm={value}")
    with pytest.raises(EmulatorError, match=r"clock_ppm=.* must be a number"):
        Emulator(RobotConfig.from_toml("examples/robot.toml"), clock_ppm=value)
    with pytest.raises(SystemExit) as stop:
        main(["emulate", "--config", "examples/robot.toml", "--clock-ppm", value])
    assert stop.value.code == 2 and "argument --clock-ppm:" in capsys.readouterr().err


@pytest.mark.parametrize("speed", ["1", "0.001", "1000", "2.5"])
def test_good_values_pass_everywhere(speed):
    assert speed_problem(speed) is None and clock_ppm_problem("-1300") is None
    assert protocol_emu.parse_url(f"emu://?config=r.toml&speed={speed}&clock_ppm=1300")[1:3] == (float(speed), 1300.0)
    config, _link = protocol_sim.parse_url(f"sim://?speed={speed}&clock_ppm=-1300")
    assert config.speed == float(speed) and config.clock_ppm == -1300.0


def test_speed_zero_is_unthrottled_for_the_emulator_only():
    """emu:// and emulate take 0 (as fast as the host can); the simulated device has no such mode."""
    assert speed_problem("0", unthrottled=True) is None
    assert protocol_emu.parse_url("emu://?config=r.toml&speed=0")[1] == 0.0
    with pytest.raises(SimURLError, match="speed=0"):
        protocol_sim.parse_url("sim://?speed=0")


@pytest.mark.parametrize("baud", ["0", "-9600", "250001", "fast"])
def test_info_refuses_a_baud_rate_no_firmware_runs_at(baud, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["info", "--port", "sim://", "--baud", baud])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "argument --baud:" in err and "250000" in err


@pytest.mark.parametrize("baud", [0, -1, 2.5, True])
def test_link_open_refuses_a_baud_rate_that_is_not_one(baud):
    with pytest.raises(PortError, match=r"baud=.* is not a baud rate"):
        Link.open("sim://", baud=baud)
