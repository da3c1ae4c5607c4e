"""`host-ilc firmware generate`: deterministic headers that compile for the UNO."""

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from host_ilc.cli import main
from host_ilc.firmware.codegen import render_config_header
from host_ilc.firmware.robotconfig import RobotConfig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "robot.toml"


def test_generate_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["firmware", "generate", "--config", str(EXAMPLE), "--out", str(a)]) == 0
    assert main(["firmware", "generate", "--config", str(EXAMPLE), "--out", str(b)]) == 0
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    assert {"config.h", "protocol.h", "hilc_frame.c", "hilc_device.c", "hilc_main.cpp"} <= set(names)
    for name in names:  # every generated file, byte for byte, with a do-not-edit banner and no timestamp
        text = (a / name).read_text()
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
        assert "DO NOT EDIT" in text.splitlines()[0] or "DO NOT EDIT" in text[:400], name
        assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text), name
    out = capsys.readouterr().out
    assert "SRAM estimate 2034 of 2048 B" in out


def test_config_header_carries_the_checked_values():
    cfg = RobotConfig.from_toml(EXAMPLE)
    text = render_config_header(cfg)
    assert f"#define HILC_CONFIG_HASH 0x{cfg.config_hash:08X}UL" in text
    assert f"#define HILC_VMAX_CODE {cfg.vmax_code}u" in text
    assert "#define HILC_TIMER2_OCR 249u" in text
    assert "DO NOT EDIT" in text.splitlines()[0]


def test_bad_config_exits_2_with_the_key(tmp_path, capsys):
    bad = tmp_path / "robot.toml"
    bad.write_text(EXAMPLE.read_text().replace("pins = [2, 3, 4, 5]", "pins = [2, 3, 4, 10]"))
    assert main(["firmware", "generate", "--config", str(bad), "--out", str(tmp_path / "fw")]) == 2
    assert "Timer1 PWM pin" in capsys.readouterr().err


def _compile(tmp_path, compiler, flags):
    main(["firmware", "generate", "--config", str(EXAMPLE), "--out", str(tmp_path)])
    (tmp_path / "t.c").write_text(
        '#include "config.h"\n#include "protocol.h"\n'
        "int main(void) { return (int)(HILC_VMAX_CODE + HILC_LUT_BYTES + HILC_MSG_PING + HILC_FEET_CAPACITY); }\n"
    )
    return subprocess.run(
        [compiler, "-std=gnu99", "-Wall", "-Wextra", "-Werror", *flags, "-c", "t.c", "-o", "t.o"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )


@pytest.mark.skipif(shutil.which("avr-gcc") is None, reason="needs Debian's gcc-avr")
def test_headers_compile_for_the_atmega328p(tmp_path):
    proc = _compile(tmp_path, "avr-gcc", ["-mmcu=atmega328p", "-DF_CPU=16000000L", "-Os"])
    assert proc.returncode == 0, proc.stderr


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
def test_config_skew_is_a_compile_error(tmp_path):
    proc = _compile(tmp_path, "cc", ["-DHILC_EXPECT_CONFIG_HASH=0x1UL"])
    assert proc.returncode != 0 and "host-ilc firmware generate" in proc.stderr


@pytest.mark.skipif(
    shutil.which("avr-gcc") is None or not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir(),
    reason="needs Debian's gcc-avr, avr-libc and arduino-core-avr",
)
def test_firmware_builds_and_fits_the_uno(tmp_path, capsys):
    assert main(["firmware", "build", "--config", str(EXAMPLE), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    flash, sram = (int(v) for v in __import__("re").findall(r"(\d+) of", out)[:2])
    assert 0 < flash <= 32_256 and 0 < sram <= 2048 - 256
    assert (tmp_path / "firmware.hex").read_text().startswith(":")
    nm = subprocess.run(["avr-nm", str(tmp_path / "firmware.elf")], capture_output=True, text=True, check=True).stdout
    assert "__vector_7" in nm  # Timer2 compare match: the output-rate interrupt


def test_flash_without_platformio_says_what_to_do(monkeypatch, capsys):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert main(["firmware", "flash", "--port", "/dev/ttyACM0"]) == 2
    err = capsys.readouterr().err
    assert "needs PlatformIO" in err and "avrdude" in err


def test_flash_passes_the_robot_config_to_platformio(tmp_path, monkeypatch, capsys):
    fake = tmp_path / "pio"
    record = tmp_path / "pio.txt"
    fake.write_text(f'#!/bin/sh\necho "$@" "|$HOST_ILC_ROBOT_CONFIG" > {record}\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path}:{os.environ['PATH']}")
    dac = ROOT / "examples" / "robot-mcp4725.toml"
    assert main(["firmware", "flash", "--port", "/dev/ttyACM0", "--config", str(dac), "--env", "uno-mcp4725",
                 "--project", str(ROOT)]) == 0  # fmt: skip
    args, config = record.read_text().strip().split("|")
    assert "-e uno-mcp4725 -t upload --upload-port /dev/ttyACM0" in args and config == str(dac.resolve())
    assert "config hash" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(EXAMPLE.read_text().replace("v_max = 3.4", "v_max = 9"))
    assert main(["firmware", "flash", "--port", "/dev/ttyACM0", "--config", str(bad), "--project", str(ROOT)]) == 2
    assert "v_max" in capsys.readouterr().err


def test_platformio_ini_runs_the_generator_before_building():
    ini = (ROOT / "platformio.ini").read_text()
    assert "[env:uno]" in ini and "platform = atmelavr" in ini and "framework = arduino" in ini
    assert "extra_scripts = pre:tools/pio_generate.py" in ini
    # every env's robot configuration exists and is valid
    import re

    for path in re.findall(r"custom_robot_config = (\S+)", ini):
        RobotConfig.from_toml(ROOT / path)
    script = (ROOT / "tools" / "pio_generate.py").read_text()
    assert '"firmware",' in script and '"generate",' in script


def test_dac_firmware_generates_and_fits_the_uno(tmp_path, capsys):
    dac = ROOT / "examples" / "robot-mcp4725.toml"
    assert main(["firmware", "generate", "--config", str(dac), "--out", str(tmp_path / "gen")]) == 0
    text = (tmp_path / "gen" / "hilc_main.cpp").read_text()
    assert "OCR1A" not in text and "dac_service" in text and "Wire." not in text  # polled TWI, no Wire library
    if not shutil.which("avr-gcc"):
        pytest.skip("needs gcc-avr")
    assert main(["firmware", "build", "--config", str(dac), "--out", str(tmp_path / "fw")]) == 0
    assert "static RAM" in capsys.readouterr().out
