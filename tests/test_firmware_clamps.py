"""Each of the firmware's Vmax clamps holds on its own, in the exact ELF run in simavr.

The firmware clamps the output code in three places: playback's ``write_outputs`` (``hilc_playback.c``), the
platform's ``hilc_platform_output`` (``hilc_main.cpp``, PWM and MCP4725) and, for the DAC, ``dac_write``. The
normal paths never reach them (the device refuses a table above Vmax at upload), and each one masks the others,
so each is tested alone: the firmware is built with the *other* clamps cut out of the generated sources, a
verified table is corrupted in RAM to Vmax + 1 and to all ones (as flipped cells would be; the harness's
``poke``), and the
played output must still never exceed the Vmax code. A build with every clamp cut is the control: there the
corrupted cells reach the amplifier, so the test can see a clamp that is missing.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from host_ilc.device.emulator import Emulator, EmulatorProbe, missing_tools
from host_ilc.device.link import Link
from host_ilc.firmware import build as build_module
from host_ilc.firmware.robotconfig import RobotConfig

pytestmark = [
    pytest.mark.emulator,
    pytest.mark.slow,
    pytest.mark.skipif(bool(missing_tools()), reason="needs gcc-avr, arduino-core-avr and simavr"),
]

ROOT = Path(__file__).resolve().parents[1]

#: clamp -> (generated file, the function whose first statement is the clamp)
CLAMPS = {
    "playback": ("hilc_playback.c", r"static void write_outputs\(uint16_t code, uint8_t feet\) \{"),
    "platform": ("hilc_main.cpp", r'extern "C" void hilc_platform_output\(uint16_t code\) \{'),
    "dac_write": ("hilc_main.cpp", r"static uint8_t dac_write\(uint16_t code\) \{"),
}
CLAMP_LINE = r"\n\s*if \(code > HILC_VMAX_CODE\) code = HILC_VMAX_CODE;[^\n]*"


def cut(out_dir: Path, clamp: str) -> None:
    """Remove ``clamp``'s line from the generated sources in ``out_dir`` (and insist that it was there)."""
    name, head = CLAMPS[clamp]
    path = out_dir / name
    text, n = re.subn(f"({head}){CLAMP_LINE}", r"\1", path.read_text())
    assert n == 1, f"the {clamp} clamp is no longer the first line of its function in {name}: update this test"
    path.write_text(text)


def build_without(config: RobotConfig, cuts: set[str], out: Path, monkeypatch) -> Path:
    real = build_module.generate_firmware

    def generate_and_cut(cfg, out_dir):
        result = real(cfg, out_dir)
        for clamp in cuts:
            cut(Path(out_dir), clamp)
        return result

    monkeypatch.setattr(build_module, "generate_firmware", generate_and_cut)
    try:
        return build_module.build(config, out).elf
    finally:
        monkeypatch.setattr(build_module, "generate_firmware", real)


def played_with_corrupted_table(config: RobotConfig, elf: Path) -> tuple[int, list[int]]:
    """(Vmax code, every output code played) for a verified ramp whose knots were then set to Vmax + 1 and to
    all ones, alternately."""
    with Emulator(config, elf=elf) as emu, Link.open(emu.port, baud=config.baud, retries=8) as link:
        vmax = link.info.vmax_code
        codes = np.linspace(vmax // 4, vmax, 12).round().astype(int)
        link.upload_lut(codes)
        link.upload_feet([])
        address, size = emu.symbol("lut")
        bits = config.resolution_bits
        corrupt = [vmax + 1 if i % 2 else (1 << bits) - 1 for i in range(codes.size)]  # just above, and all ones
        packed = sum(code << (i * bits) for i, code in enumerate(corrupt))  # the firmware's packing, LSB first
        nbytes = -(-codes.size * bits // 8)
        assert nbytes <= size
        emu.poke(address, packed.to_bytes(nbytes, "little"))
        lead = 200_000
        while True:  # a loaded host may take longer than the lead: then a longer one
            try:
                link.arm((link.device_now_us() + lead) & 0xFFFFFFFF)
                break
            except Exception as exc:  # noqa: BLE001 - START_IN_PAST only, re-raised otherwise
                if "START_IN_PAST" not in str(exc) or lead > 3_000_000:
                    raise
                lead *= 2
        link.wait_event("TRIAL_DONE", timeout=30)
        played = [code for _t, code, _feet in EmulatorProbe(emu).output_log()]
    return vmax, played


CASES = [
    # (configuration, clamps cut, the clamp left alone, or None for the control with every clamp cut)
    ("robot.toml", {"platform"}, "playback"),
    ("robot.toml", {"playback"}, "platform"),
    ("robot.toml", {"playback", "platform"}, None),
    ("robot-mcp4725.toml", {"platform", "dac_write"}, "playback"),
    ("robot-mcp4725.toml", {"playback", "dac_write"}, "platform"),
    ("robot-mcp4725.toml", {"playback", "platform"}, "dac_write"),
    ("robot-mcp4725.toml", {"playback", "platform", "dac_write"}, None),
]


@pytest.mark.parametrize(
    ("robot", "cuts", "alone"), CASES, ids=[f"{r[6:-5] or 'pwm'}-{a or 'none'}" for r, _c, a in CASES]
)
def test_each_vmax_clamp_holds_alone(robot, cuts, alone, tmp_path, monkeypatch):
    config = RobotConfig.from_toml(ROOT / "examples" / robot)
    elf = build_without(config, cuts, tmp_path / "fw", monkeypatch)
    vmax, played = played_with_corrupted_table(config, elf)
    assert played[-1] == 0  # the trial ends at zero whatever it played
    if alone is None:
        assert max(played) > vmax, "the corrupted cells did not reach the output: this test could not fail"
    else:
        assert max(played) == vmax, f"with only the {alone} clamp, the output reached {max(played)} > {vmax}"
