"""Build the generated firmware with Debian's AVR toolchain and Arduino core (no PlatformIO needed).

The flags are the Arduino core's own for the uno (``hardware/arduino/avr/platform.txt`` and
``boards.txt`` of the ``arduino-core-avr`` package), which PlatformIO's atmelavr builder mirrors:
``-Os -flto -ffunction-sections -fdata-sections -mmcu=atmega328p -DF_CPU=16000000L
-DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR``, C as gnu11, C++ as gnu++11 with ``-fno-exceptions
-fno-threadsafe-statics -fpermissive``, linked with ``-flto -fuse-linker-plugin -Wl,--gc-sections``.
gcc-avr 5.4 cannot compile the core's WString.cpp without ``DECIMAL_DIG``; it is defined from the
compiler's ``__DECIMAL_DIG__``.  Our own sources are compiled with ``-Wall -Wextra -Werror``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from host_ilc.errors import HostILCError
from host_ilc.firmware.codegen import CORE_UNITS, generate_firmware
from host_ilc.firmware.robotconfig import SRAM_BYTES, STACK_RESERVE_BYTES, RobotConfig

ARDUINO = Path("/usr/share/arduino/hardware/arduino/avr")
FLASH_BYTES = 32_256  # uno.upload.maximum_size
COMMON = ["-Os", "-g", "-flto", "-ffunction-sections", "-fdata-sections", "-mmcu=atmega328p", "-DF_CPU=16000000L",
          "-DARDUINO=10807", "-DARDUINO_AVR_UNO", "-DARDUINO_ARCH_AVR", "-DDECIMAL_DIG=__DECIMAL_DIG__"]  # fmt: skip
C_FLAGS = ["-std=gnu11"]
CPP_FLAGS = ["-std=gnu++11", "-fpermissive", "-fno-exceptions", "-fno-threadsafe-statics", "-Wno-error=narrowing"]
OWN_WARNINGS = ["-Wall", "-Wextra", "-Werror"]


class BuildError(HostILCError, RuntimeError):
    """The firmware did not build or does not fit the UNO."""


@dataclass(frozen=True)
class BuildResult:
    elf: Path
    hex: Path
    flash_bytes: int
    sram_bytes: int


def build(config: RobotConfig, out_dir: Path, arduino: Path = ARDUINO) -> BuildResult:
    """Generate into ``out_dir``, compile, link, and check the size; raises :class:`BuildError`."""
    gcc, gxx = shutil.which("avr-gcc"), shutil.which("avr-g++")
    if not gcc or not gxx or not (arduino / "cores" / "arduino").is_dir():
        raise BuildError(
            "building needs Debian's gcc-avr, avr-libc and arduino-core-avr (apt-get install gcc-avr avr-libc "
            "arduino-core-avr), or PlatformIO with its atmelavr platform (pio run)"
        )
    out_dir = Path(out_dir)
    generate_firmware(config, out_dir)
    objs = out_dir / "obj"
    objs.mkdir(exist_ok=True)
    core = arduino / "cores" / "arduino"
    incs = ["-I", str(out_dir), "-I", str(core), "-I", str(arduino / "variants" / "standard")]

    def compile_one(src: Path, warn: list[str]) -> Path:
        obj = objs / (src.name + ".o")
        compiler, lang = (gcc, C_FLAGS) if src.suffix == ".c" else (gxx, CPP_FLAGS)
        proc = subprocess.run(
            [compiler, "-c", *COMMON, *lang, *warn, *incs, str(src), "-o", str(obj)], capture_output=True, text=True
        )
        if proc.returncode != 0:
            raise BuildError(f"compiling {src.name} failed:\n{proc.stderr}")
        return obj

    # the core goes into an archive, as the Arduino builder does, so that unused parts (Tone's Timer2
    # interrupt among them) are not linked
    core_srcs = sorted(core.glob("*.c")) + sorted(core.glob("*.cpp"))
    core_objs = [compile_one(src, ["-w"]) for src in core_srcs]
    archive = objs / "core.a"
    archive.unlink(missing_ok=True)
    ar = shutil.which("avr-gcc-ar") or "avr-ar"
    subprocess.run([ar, "rcs", str(archive), *map(str, core_objs)], check=True, capture_output=True)
    own = [compile_one(out_dir / name, OWN_WARNINGS) for name in (*CORE_UNITS, "hilc_main.cpp")]
    elf = out_dir / "firmware.elf"
    proc = subprocess.run(
        [
            gcc,
            "-Os",
            "-g",
            "-flto",
            "-fuse-linker-plugin",
            "-Wl,--gc-sections",
            "-mmcu=atmega328p",
            "-o",
            str(elf),
            *map(str, own),
            str(archive),
            "-L",
            str(objs),
            "-lm",
        ],  # fmt: skip
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise BuildError(f"linking failed:\n{proc.stderr}")
    hexfile = out_dir / "firmware.hex"
    subprocess.run(
        ["avr-objcopy", "-O", "ihex", "-R", ".eeprom", str(elf), str(hexfile)], check=True, capture_output=True
    )
    flash, sram = size(elf)
    if flash > FLASH_BYTES:
        raise BuildError(f"the firmware needs {flash} B of flash; the UNO has {FLASH_BYTES}")
    if sram + STACK_RESERVE_BYTES > SRAM_BYTES:
        raise BuildError(
            f"the firmware's static RAM is {sram} B; with {STACK_RESERVE_BYTES} B for the stack that exceeds the UNO's "
            f"{SRAM_BYTES} B. Lower playback.lut_capacity (each knot takes {config.resolution_bits} bits) in "
            f"{config.source}."
        )
    return BuildResult(elf, hexfile, flash, sram)


def size(elf: Path) -> tuple[int, int]:
    """(flash = .text + .data, SRAM = .data + .bss) in bytes, from ``avr-size -A``."""
    out = subprocess.run(["avr-size", "-A", str(elf)], check=True, capture_output=True, text=True).stdout
    sections = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)", out, flags=re.M)}
    data, text, bss = sections.get(".data", 0), sections.get(".text", 0), sections.get(".bss", 0)
    return text + data, data + bss
