"""The last step a user takes: ``pio run -t upload`` through the UNO's bootloader, here an emulated UNO.

``host-ilc emulate --bootloader`` boots Optiboot like a real UNO; ``host-ilc firmware flash --offline`` runs
PlatformIO's upload (avrdude's ``arduino`` protocol) through its pseudo-terminal; after the reset the new
firmware answers with its configuration's hashes.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, require_emulator, require_pio
from host_ilc.device.emulator import BOOT_START, OPTIBOOT_SRC, Emulator, EmulatorError, build_optiboot
from host_ilc.device.link import Link
from host_ilc.errors import HostILCError
from host_ilc.firmware.robotconfig import RobotConfig

pytestmark = pytest.mark.emulator

ROBOT = ROOT / "examples" / "robot.toml"
HOST_ILC = Path(sys.executable).with_name("host-ilc")


def _require():
    require_pio()
    require_emulator()
    if not Path("/usr/bin/avrdude").exists():
        pytest.skip("avrdude is not installed (apt-get install avrdude)")


def hex_extent(path: Path) -> tuple[int, int]:
    """(lowest, highest + 1) address of an Intel HEX file's data records."""
    lo, hi, base = 1 << 32, 0, 0
    for line in path.read_text().split():
        n, addr, kind = int(line[1:3], 16), int(line[3:7], 16), int(line[7:9], 16)
        if kind == 0:
            lo, hi = min(lo, base + addr), max(hi, base + addr + n)
        elif kind in (2, 4):
            base = int(line[9:13], 16) << (4 if kind == 2 else 16)
    return lo, hi


def test_optiboot_fits_the_boot_section_and_debians_prebuilt_one_does_not():
    require_emulator()
    lo, hi = hex_extent(build_optiboot())
    assert lo == BOOT_START and hi <= 0x8000
    debian = OPTIBOOT_SRC.with_name("optiboot_atmega328.hex")
    if debian.exists():  # the measured reason for building it: the prebuilt one runs past the flash
        assert hex_extent(debian)[1] > 0x8000


def test_the_harness_refuses_a_bootloader_beyond_the_flash_naming_the_line(tmp_path):
    require_emulator()
    from host_ilc.device.emulator import build_harness

    bad = tmp_path / "big.hex"
    bad.write_text(":107FF0000000000000000000000000000000000081\n:108000000000000000000000000000000000000070\n"
                   ":00000001FF\n")  # fmt: skip
    done = subprocess.run([str(build_harness()), "--bootloader", str(bad), "--max-seconds", "0.01"],
                          capture_output=True, text=True, timeout=30)  # fmt: skip
    assert done.returncode == 1 and "big.hex line 2: data at 0x8000 is beyond the flash" in done.stderr


def test_an_empty_uno_with_optiboot_waits_for_an_upload():
    """Power-on with nothing flashed: Optiboot hands over to the empty flash, and no HELLO comes."""
    require_emulator()
    with Emulator(RobotConfig.from_toml(ROBOT), bootloader=True) as emu:
        assert emu.elf is None
        with pytest.raises(HostILCError, match="no HELLO"):
            Link.open(emu.port, hello_timeout=2.0)


def _flash(port: str, config: Path) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    done = subprocess.run([str(HOST_ILC), "firmware", "flash", "--offline", "--project", str(ROOT), "--port", port,
                           "--config", str(config)], capture_output=True, text=True, timeout=300)  # fmt: skip
    return done, time.monotonic() - t0


def test_pio_upload_through_the_emulated_bootloader_then_the_new_firmware_answers(tmp_path):
    _require()
    emu = subprocess.Popen([str(HOST_ILC), "emulate", "--config", str(ROBOT), "--bootloader", "--duration", "240"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        port = emu.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), emu.stderr.read()
        first, seconds = _flash(port, ROBOT)
        assert first.returncode == 0, first.stdout + first.stderr
        m = re.search(r"(\d+) bytes of flash verified", first.stdout)
        assert m and int(m.group(1)) > 4000, first.stdout
        # what a user runs next: opening the port resets it (Optiboot, then the new firmware), which must report
        # the configuration's hashes
        info = subprocess.run([str(HOST_ILC), "info", "--port", port, "--config", str(ROBOT), "--json"],
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert info.returncode == 0, info.stderr
        config = RobotConfig.from_toml(ROBOT)
        assert f"{config.config_hash:08x}" in info.stdout or str(config.config_hash) in info.stdout, info.stdout
        # flash another configuration over it: the board now reports that one, and refuses the first
        changed = tmp_path / "robot.toml"
        changed.write_text(ROBOT.read_text().replace("v_max = 3.4 ", "v_max = 3.0 "))
        second, _ = _flash(port, changed)
        assert second.returncode == 0, second.stdout + second.stderr
        with Link.open(port) as link:
            link.check_config(RobotConfig.from_toml(changed))
            with pytest.raises(HostILCError, match="another robot configuration"):
                link.check_config(RobotConfig.from_toml(ROBOT))
        print(f"upload and verify through the emulated Optiboot: {seconds:.1f} s")
    finally:
        emu.terminate()
        emu.wait(timeout=20)


def test_an_elf_that_is_not_there_is_named():
    require_emulator()
    with pytest.raises((EmulatorError, HostILCError, OSError)):
        Emulator(RobotConfig.from_toml(ROBOT), elf=Path("/nonexistent/firmware.elf"))
