"""PlatformIO is the build: ``pio run`` of the project's own platformio.ini, offline, checked against
``host-ilc firmware build`` symbol for symbol, and its ELF emulated."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT, require_emulator, require_pio
from host_ilc.firmware.build import FLASH_BYTES, OWN_WARNINGS, build, size
from host_ilc.firmware.robotconfig import SRAM_BYTES, RobotConfig

pytestmark = pytest.mark.emulator  # needs Debian's AVR toolchain; the full suite (and CI) runs it

CONFIGS = {"uno": ROOT / "examples" / "robot.toml", "uno-mcp4725": ROOT / "examples" / "robot-mcp4725.toml"}
LTO_SUFFIX = re.compile(r"\.(lto_priv|constprop|isra|part|cold)\.\d+")


def symbols(elf: Path) -> dict[tuple[str, str], int]:
    """``{(name, kind): size}`` of the ELF's sized symbols, with the suffixes LTO adds removed."""
    out = subprocess.run(["avr-nm", "-S", "--size-sort", str(elf)], capture_output=True, text=True, check=True).stdout
    found: dict[tuple[str, str], int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            _addr, sz, kind, name = parts
            key = (LTO_SUFFIX.sub("", name), kind.lower())
            found[key] = found.get(key, 0) + int(sz, 16)
    return found


def test_platformio_ini_is_the_one_users_flash_with():
    """The project's platformio.ini stays plain: no local paths, no platform_packages (the overlay adds those)."""
    ini = configparser.ConfigParser()
    ini.read(ROOT / "platformio.ini")
    for section in ini.sections():
        assert "platform_packages" not in ini[section]
        assert "symlink://" not in " ".join(ini[section].values())
    assert ini["env:uno"]["platform"] == "atmelavr"
    # the project's warning flags are host-ilc firmware build's, for our sources only
    assert ini["env:uno"]["build_src_flags"].split() == OWN_WARNINGS
    assert "-W" not in ini["env:uno"]["build_flags"]


def test_flash_extra_holds_platformio_and_scons():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert {re.split(r"[<>=~]", d)[0] for d in extras["flash"]} == {"platformio", "scons"}
    assert "host-ilc[flash]" in extras["dev"]  # the test command (CI) installs it


@pytest.mark.parametrize("env", list(CONFIGS))
def test_pio_elf_matches_the_in_house_build_symbol_for_symbol(pio_elves, env, tmp_path):
    pio = pio_elves[env]
    own = build(RobotConfig.from_toml(CONFIGS[env]), tmp_path / "gcc")
    flash, sram = size(pio.elf)
    assert flash <= FLASH_BYTES and sram <= SRAM_BYTES - 256  # the same budget check
    assert (flash, sram) == (own.flash_bytes, own.sram_bytes)
    a, b = symbols(pio.elf), symbols(own.elf)
    assert set(a) == set(b), (sorted(set(a) - set(b)), sorted(set(b) - set(a)))
    assert {k: a[k] for k in a if a[k] != b[k]} == {}
    assert len(a) > 50 and any(name.startswith("hilc_") for name, _kind in a)


@pytest.mark.parametrize("env", list(CONFIGS))
def test_the_projects_flags_reach_our_sources_and_not_the_arduino_core(pio_elves, env):
    lines = [line for line in pio_elves[env].log.splitlines() if "avr-g" in line and " -c " in line]
    ours = [line for line in lines if re.search(r"firmware/hilc_\w+\.(c|cpp)$", line.split()[-1])]
    core = [line for line in lines if "framework-arduino-avr/cores/" in line.split()[-1]]
    assert ours and core
    assert all(all(flag in line.split() for flag in OWN_WARNINGS) and "-g" in line.split() for line in ours)
    assert not any("-Wextra" in line.split() or "-Werror" in line.split() for line in core)


def test_offline_for_real_no_network_namespace(tmp_path):
    """The whole build, from an empty core directory, with no network at all (``unshare -n``)."""
    require_pio()
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-n", "true"]).returncode != 0:
        pytest.skip("unshare -n is not available here (needs root or user namespaces)")
    exe = Path(sys.executable).with_name("host-ilc")
    for env, config in CONFIGS.items():
        cmd = ["unshare", "-n", str(exe), "firmware", "build", "--with", "pio", "--env", env, "--project", str(ROOT),
               "--config", str(config), "--out", str(tmp_path / "b"), "--core-dir", str(tmp_path / "core")]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
        assert (tmp_path / "b" / env / "firmware.elf").exists() and "offline" in done.stdout


def test_the_pre_build_script_regenerates_from_the_configuration(tmp_path):
    """Change a value in the configuration, rebuild with pio: the ELF reports the new configuration."""
    require_pio()
    from host_ilc.device.emulator import Emulator, check_identity
    from host_ilc.errors import HostILCError
    from host_ilc.firmware.pio import build as pio_build

    require_emulator()
    changed = tmp_path / "robot.toml"
    changed.write_text(CONFIGS["uno"].read_text().replace("v_max = 3.4 ", "v_max = 2.9 "))
    new = RobotConfig.from_toml(changed)
    old = RobotConfig.from_toml(CONFIGS["uno"])
    assert new.vmax_code < old.vmax_code
    done = pio_build("uno", ROOT, core_dir=tmp_path / "core", robot_config=changed, build_dir=tmp_path / "b")
    with Emulator(new, elf=done.elf) as emu:
        check_identity(emu)  # its HELLO: the changed configuration's hash and Vmax code
    with Emulator(old, elf=done.elf) as emu, pytest.raises(HostILCError, match="another robot configuration"):
        check_identity(emu)  # and refused for the configuration it was not built from


def test_emu_urls_and_emulate_take_a_prebuilt_elf_and_refuse_another_configurations(pio_elves, tmp_path):
    from host_ilc.device.link import Link

    require_emulator()
    elf = pio_elves["uno"].elf
    with Link.open(f"emu://?config={CONFIGS['uno']}&elf={elf}") as link:
        link.check_config(RobotConfig.from_toml(CONFIGS["uno"]))
        assert link.port.emulator.elf == elf
    with pytest.raises(Exception, match="another robot configuration"):
        Link.open(f"emu://?config={CONFIGS['uno-mcp4725']}&elf={elf}")
    exe = Path(sys.executable).with_name("host-ilc")
    done = subprocess.run([str(exe), "emulate", "--config", str(CONFIGS["uno-mcp4725"]), "--elf", str(elf),
                           "--duration", "5"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and "another robot configuration" in done.stderr and done.stdout == ""
