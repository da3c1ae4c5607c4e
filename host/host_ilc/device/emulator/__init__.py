"""The generated UNO firmware, run cycle-accurately in simavr behind a pseudo-terminal.

:class:`Emulator` builds the firmware for a robot configuration (the exact
ELF ``host-ilc firmware build`` makes and a user flashes), builds the small
C harness ``harness.c`` on libsimavr, and starts it.  The harness runs the
ELF as an ATmega328P at 16 MHz, paced to the wall clock (or ``speed`` times
it, with an optional clock error in ppm), bridges UART0 to a pseudo-terminal
(:attr:`Emulator.port`; opening it resets the AVR as DTR does on an UNO) and
records the amplifier output register, the port pins, resets and the
output interrupt's timing with cycle timestamps (:class:`EmulatorLog`).
Every host command works against :attr:`Emulator.port` unchanged.

With ``bootloader=True`` it boots like a real UNO: Optiboot (:func:`build_optiboot`) in the boot section,
started at every reset (BOOTRST), with the flash empty or holding an ELF; the bootloader writes the flash
itself (SPM), so ``avrdude -c arduino`` (and ``pio run -t upload``) uploads through the pseudo-terminal,
and after the reset the new firmware runs.

Times in the log are AVR cycles since power-on (16 per µs).
"""

from __future__ import annotations

import hashlib
import os
import select
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from host_ilc.device.cache import cache_dir as build_cache
from host_ilc.errors import HostILCError
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.portable import require_pty

F_CPU = 16_000_000
CYCLES_PER_US = F_CPU // 1_000_000


class EmulatorError(HostILCError, RuntimeError):
    """The emulator cannot be built or started."""


def harness_source() -> str:
    return resources.files(__package__).joinpath("harness.c").read_text(encoding="utf-8")


def missing_tools() -> list[str]:
    """What building and running the emulator needs but this machine lacks (Debian package names)."""
    missing = []
    if not (shutil.which("cc") or shutil.which("gcc")):
        missing.append("gcc")
    if not shutil.which("pkg-config"):
        missing.append("pkg-config")
    elif subprocess.run(["pkg-config", "--exists", "simavr", "simavrparts"], capture_output=True).returncode != 0:
        missing.append("libsimavr-dev (and libelf-dev)")
    if not shutil.which("avr-gcc"):
        missing += ["gcc-avr", "avr-libc"]
    from host_ilc.firmware.build import ARDUINO

    if not (ARDUINO / "cores" / "arduino").is_dir():
        missing.append("arduino-core-avr")
    return missing


def build_harness(cache_dir: Path | None = None) -> Path:
    """Compile ``harness.c`` against libsimavr (cached by content); returns the executable's path."""
    src = harness_source()
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or not shutil.which("pkg-config"):
        raise EmulatorError(
            "the emulator needs gcc and pkg-config: apt-get install gcc pkg-config libsimavr-dev libelf-dev"
        )
    flags = subprocess.run(
        ["pkg-config", "--cflags", "--libs", "simavrparts", "simavr"], capture_output=True, text=True
    )
    if flags.returncode != 0:
        raise EmulatorError(
            "the emulator needs simavr's library and headers: apt-get install simavr libsimavr-dev libelf-dev "
            f"(pkg-config said: {flags.stderr.strip()})"
        )
    key = hashlib.sha256((src + flags.stdout).encode()).hexdigest()[:16]
    out = build_cache("harness", cache_dir) / key
    exe = out / "hilc-emu"
    if exe.exists():
        return exe
    out.mkdir(parents=True, exist_ok=True)
    (out / "harness.c").write_text(src)
    tmp = out / f"hilc-emu.{os.getpid()}.tmp"
    cmd = [cc, "-O2", "-Wall", "-Wextra", "-Werror", "harness.c", "-o", tmp.name, *flags.stdout.split(),
           "-lelf", "-lpthread", "-lutil", "-lm"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True)
    if proc.returncode != 0:
        raise EmulatorError(f"compiling the emulator harness failed:\n{proc.stderr}")
    os.replace(tmp, exe)
    return exe


#: Optiboot's source in Debian's arduino-core-avr (the UNO's bootloader).
OPTIBOOT_SRC = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/optiboot/optiboot.c")
#: The UNO's boot section (BOOTSZ = 256 words): Optiboot starts here at every reset (BOOTRST).
BOOT_START = 0x7E00


def build_optiboot(cache_dir: Path | None = None) -> Path:
    """Optiboot for the UNO (115200 baud, 16 MHz) built from Debian's source, cached; returns its HEX.

    Debian's prebuilt ``optiboot_atmega328.hex`` is 532 bytes (its avr-gcc makes larger code than the one the
    Arduino hex was built with), so it does not fit the UNO's 512-byte boot section: it runs past the end of
    the flash (data at 0x8000-0x8013). Built without the LED flashes at start (``LED_START_FLASHES=0``, the only
    change; the protocol is the same) it is 496 bytes and fits.
    """
    if not OPTIBOOT_SRC.exists():
        raise EmulatorError(f"{OPTIBOOT_SRC} is missing: apt-get install arduino-core-avr")
    src = OPTIBOOT_SRC.read_bytes() + b"".join(p.read_bytes() for p in sorted(OPTIBOOT_SRC.parent.glob("*.h")))
    key = hashlib.sha256(src).hexdigest()[:16]
    out = build_cache("optiboot", cache_dir) / key
    hexfile = out / "optiboot_atmega328.hex"
    if hexfile.exists():
        return hexfile
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f"ob.{os.getpid()}"
    flags = ["-Os", "-fno-inline-small-functions", "-fno-split-wide-types", "-mrelax", "-mmcu=atmega328p",
             "-DF_CPU=16000000L", "-DBAUD_RATE=115200", "-DLED_START_FLASHES=0"]  # fmt: skip
    steps = [
        ["avr-gcc", *flags, "-c", "-o", f"{tmp}.o", str(OPTIBOOT_SRC)],
        [
            "avr-gcc",
            "-mmcu=atmega328p",
            f"-Wl,--section-start=.text=0x{BOOT_START:x}",
            "-Wl,--section-start=.version=0x7ffe",
            "-Wl,--relax",
            "-Wl,--gc-sections",
            "-nostartfiles",
            "-nostdlib",
            "-o",
            f"{tmp}.elf",
            f"{tmp}.o",
        ],  # fmt: skip
        [
            "avr-objcopy",
            "-j",
            ".text",
            "-j",
            ".data",
            "-j",
            ".version",
            "--set-section-flags",
            ".version=alloc,load",
            "-O",
            "ihex",
            f"{tmp}.elf",
            f"{tmp}.hex",
        ],  # fmt: skip
    ]
    for cmd in steps:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise EmulatorError(f"building Optiboot failed ({cmd[0]}):\n{proc.stderr}")
    text = subprocess.run(["avr-size", "-A", f"{tmp}.elf"], capture_output=True, text=True).stdout
    size = next((int(line.split()[1]) for line in text.splitlines() if line.startswith(".text")), None)
    if size is None or size > 0x8000 - BOOT_START - 2:
        raise EmulatorError(f"Optiboot built to {size} bytes of code, more than the UNO's 512-byte boot section")
    os.replace(f"{tmp}.hex", hexfile)
    return hexfile


def static_data_end(elf: Path) -> int | None:
    """SRAM address of ``_end`` (the end of the static data, where the firmware's stack paint begins)."""
    nm = shutil.which("avr-nm")
    if nm is None:
        return None
    out = subprocess.run([nm, str(elf)], capture_output=True, text=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == "_end":
            return int(parts[0], 16) - 0x800000  # the AVR toolchain's data-space offset
    return None


def build_firmware(config: RobotConfig, cache_dir: Path | None = None) -> Path:
    """Build the firmware for ``config`` with Debian's AVR toolchain (cached by config and sources); the ELF."""
    from host_ilc.firmware.build import build
    from host_ilc.firmware.codegen import render_config_header, render_main, render_protocol_header, render_sources

    generated = [render_config_header(config), render_protocol_header(), render_main(config)]
    generated += render_sources().values()
    key = hashlib.sha256((config.canonical_json() + "".join(generated)).encode()).hexdigest()[:16]
    out = build_cache("firmware", cache_dir) / key
    elf = out / "firmware.elf"
    if elf.exists():
        return elf
    tmp = out.with_name(f"{key}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    build(config, tmp)
    shutil.rmtree(out, ignore_errors=True)
    os.replace(tmp, out)
    return elf


def check_identity(emulator: Emulator) -> None:
    """Handshake with the running ELF and refuse it if it was built from another configuration or protocol.

    A prebuilt ELF (``host-ilc emulate --elf``, ``emu://?elf=``) is checked by what it reports in its HELLO
    (spec hash, config hash, Vmax code), as ``learn`` checks a flashed UNO; raises
    :class:`~host_ilc.device.link.LinkError` naming both.
    """
    from host_ilc.device.link import Link

    with Link.open(emulator.port, baud=emulator.config.baud) as link:
        link.check_config(emulator.config)


# ---------------------------------------------------------------- log
@dataclass
class Interrupt:
    vector: int
    pending: int
    enter: int
    exit: int


@dataclass
class EmulatorLog:
    """Records of a harness log (see ``harness.c``), read incrementally with :meth:`update`."""

    path: Path
    boots: list[tuple[int, str]] = field(default_factory=list)  # (cycle, reason)
    timer0: list[int] = field(default_factory=list)  # cycles at which micros() started counting
    outputs: list[tuple[int, int]] = field(default_factory=list)  # (cycle, code) at every write
    dac: list[tuple[int, int, int]] = field(default_factory=list)  # (cycle, code, power-down bits), MCP4725
    dac_eeprom: list[tuple[int, int]] = field(default_factory=list)  # (cycle, code) EEPROM writes
    ports: list[tuple[int, str, int]] = field(default_factory=list)  # (cycle, port, value) at every change
    ddrs: list[tuple[int, str, int]] = field(default_factory=list)  # (cycle, port, data direction) at every change
    timer1: list[tuple[int, str, int]] = field(default_factory=list)  # (cycle, TCCR1A|TCCR1B|ICR1, value)
    interrupts: list[Interrupt] = field(default_factory=list)
    hangs: list[tuple[int, str]] = field(default_factory=list)
    status: list[tuple[int, float, float]] = field(default_factory=list)  # (cycle, wall s, speed)
    lags: list[tuple[int, float]] = field(default_factory=list)  # (cycle, ms behind the pace)
    stack: list[tuple[int, int, int]] = field(default_factory=list)  # (cycle, bytes never reached, deepest use)
    pokes: list[tuple[int, int, int]] = field(default_factory=list)  # (cycle, data address, byte) poked
    marks: list[int] = field(default_factory=list)  # cycles of "mark" barriers
    _offset: int = 0
    _partial: str = ""

    def update(self) -> EmulatorLog:
        try:
            with open(self.path, encoding="ascii") as f:
                f.seek(self._offset)
                chunk = f.read()
                self._offset = f.tell()
        except FileNotFoundError:
            return self
        text = self._partial + chunk
        lines = text.split("\n")
        self._partial = lines.pop()  # an unfinished last line waits for the next update
        for line in lines:
            self._parse(line)
        return self

    def _parse(self, line: str) -> None:
        if not line or line.startswith("#"):
            return
        kind, *f = line.split()
        if kind == "O":
            self.outputs.append((int(f[0]), int(f[1])))
        elif kind == "D":
            self.dac.append((int(f[0]), int(f[1]), int(f[2])))
        elif kind == "E":
            self.dac_eeprom.append((int(f[0]), int(f[1])))
        elif kind == "P":
            self.ports.append((int(f[0]), f[1], int(f[2])))
        elif kind == "R":
            self.ddrs.append((int(f[0]), f[1], int(f[2])))
        elif kind == "C":
            self.timer1.append((int(f[0]), f[1], int(f[2])))
        elif kind == "I":
            self.interrupts.append(Interrupt(int(f[0]), int(f[1]), int(f[2]), int(f[3])))
        elif kind == "T":
            self.timer0.append(int(f[0]))
        elif kind == "B":
            self.boots.append((int(f[0]), f[1]))
        elif kind == "H":
            self.hangs.append((int(f[0]), f[1]))
        elif kind == "K":
            self.stack.append((int(f[0]), int(f[1]), int(f[2])))
        elif kind == "M":
            self.marks.append(int(f[0]))
        elif kind == "W":
            self.pokes.append((int(f[0]), int(f[1], 16), int(f[2], 16)))
        elif kind == "L":
            self.lags.append((int(f[0]), float(f[1])))
        elif kind == "S":
            self.status.append((int(f[0]), float(f[1]), float(f[2])))
        else:
            raise EmulatorError(f"{self.path}: unknown record {line!r}")

    def micros_origin(self, cycle: int) -> int:
        """The cycle at which the firmware's micros() started counting, for a time ``cycle`` after it."""
        starts = [c for c in self.timer0 if c <= cycle]
        if not starts:
            raise EmulatorError(f"{self.path}: no Timer0 start before cycle {cycle}")
        return starts[-1]

    def device_us(self, cycle: int) -> int:
        """The firmware's micros() at ``cycle`` (Timer0 counts 4 µs steps from its start)."""
        return ((cycle - self.micros_origin(cycle)) // 64 * 4) % (1 << 32)


class Emulator:
    """The firmware for ``config`` running in simavr (see the module docstring); a context manager.

    Parameters
    ----------
    config : RobotConfig
    speed : float
        AVR time per wall time (1: real time; 0: as fast as the host can).
    clock_ppm : float
        The AVR's clock error: it runs ``1 + clock_ppm·1e-6`` times the host's clock.
    reset_on_open : bool
        Opening the port resets the AVR, as DTR does on an UNO.
    log : path, optional
        Where the harness records (default: a temporary file).
    elf : path, optional
        Run this ELF instead of building one for ``config``.
    dac_address : int, optional
        With an MCP4725 output: the 7-bit address the modelled DAC answers at (default the configured one).
    """

    def __init__(self, config: RobotConfig, speed: float = 1.0, clock_ppm: float = 0.0, reset_on_open: bool = True,
                 log: Path | None = None, elf: Path | None = None, dac_address: int | None = None,
                 bootloader: bool = False):  # fmt: skip
        from host_ilc.device.rates import clock_ppm_problem, speed_problem

        problem = speed_problem(speed, unthrottled=True) or clock_ppm_problem(clock_ppm)
        if problem:  # before the harness sees it: one line, not its usage text
            raise EmulatorError(f"the emulator's {problem}")
        require_pty("the emulator (emu://, host-ilc emulate: simavr's UART on a pseudo-terminal)", EmulatorError)
        missing = missing_tools()
        if missing:
            raise EmulatorError(
                f"the emulator needs {', '.join(missing)}: apt-get install gcc-avr avr-libc arduino-core-avr simavr "
                "libsimavr-dev libelf-dev pkg-config"
            )
        self.config = config
        # with the bootloader and no ELF the flash starts empty (as a fresh UNO's, for avrdude to fill)
        self.elf = Path(elf) if elf else None if bootloader else build_firmware(config)
        self.bootloader = build_optiboot() if bootloader else None
        self.exe = build_harness()
        self._tmp = None
        if log is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="host-ilc-emu-")
            log = Path(self._tmp.name) / "emulator.log"
        self.log_path = Path(log)
        self.log = EmulatorLog(self.log_path)
        read_fd, self._control = os.pipe()
        if config.output == "pwm":
            output = ["--pwm-pin", str(config.pwm_pin)]
        else:  # the modelled MCP4725 answers at the configured address (another one: a DAC that is not there)
            output = ["--dac-address", str(config.i2c_address if dac_address is None else dac_address)]
        cmd = [str(self.exe), *([str(self.elf)] if self.elf else []), "--speed", repr(float(speed)), "--clock-ppm",
               repr(float(clock_ppm)), "--log", str(self.log_path), *output, "--control-fd", str(read_fd)]  # fmt: skip
        if self.bootloader is not None:
            cmd += ["--bootloader", str(self.bootloader)]
        if not reset_on_open:
            cmd.append("--no-reset-on-open")
        end = static_data_end(self.elf) if self.elf else None
        if end is not None:
            cmd += ["--stack-paint-start", str(end)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, pass_fds=(read_fd,))
        os.close(read_fd)
        self.port = None
        self._timeline_state = None
        deadline = time.monotonic() + 10.0
        out = b""
        fd = self.proc.stdout.fileno()
        while self.port is None and time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], max(deadline - time.monotonic(), 0.0))
            if not ready:
                break  # the harness printed nothing for 10 s
            data = os.read(fd, 4096)
            if not data:
                break
            out += data
            for line in out.decode(errors="replace").split("\n")[:-1]:  # complete lines only
                if line.startswith("pty "):
                    self.port = line.split(None, 1)[1].strip()
        if self.port is None:
            self.proc.kill()
            err = self.proc.stderr.read().decode(errors="replace")
            raise EmulatorError(f"the emulator did not start: {err.strip() or 'no pty reported'}")
        self._stderr: list[str] = []
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        for line in self.proc.stderr:
            self._stderr.append(line.decode(errors="replace").rstrip())

    # ---- control
    def command(self, cmd: str) -> None:
        """Send the harness a command: ``reset``, ``hang`` (spin with interrupts off), ``spin``, ``quit``."""
        os.write(self._control, (cmd + "\n").encode())

    def reset(self) -> None:
        self.command("reset")

    def stack_use(self, timeout: float = 2.0) -> tuple[int, int]:
        """(bytes of RAM the stack never reached, its deepest use in bytes) since the last reset."""
        before = len(self.log.update().stack)
        self.command("stack")
        deadline = time.monotonic() + timeout
        while len(self.log.update().stack) == before:
            if time.monotonic() > deadline:
                raise EmulatorError("the harness did not report the stack (was the ELF built with _end known?)")
            time.sleep(0.01)
        _c, free, used = self.log.stack[-1]
        return free, used

    def barrier(self, timeout: float = 30.0) -> None:
        """Return once the harness has written every record up to now (its "mark"): what the firmware did before
        the host's last reply is then in :attr:`log`, however far behind a loaded machine runs the harness."""
        before = len(self.log.update().marks)
        self.command("mark")
        deadline = time.monotonic() + timeout
        while len(self.log.update().marks) == before:
            if time.monotonic() > deadline or not self.running:
                raise EmulatorError("the harness did not answer 'mark' (is it running?)")
            time.sleep(0.002)

    def poke(self, address: int, data: bytes, timeout: float = 2.0) -> None:
        """Write ``data`` into the AVR's data space at ``address`` (SRAM starts at 0x100), as flipped RAM cells
        would, and return once the harness has done it: how tests reach the firmware's last lines of defence."""
        before = len(self.log.update().pokes)
        for i, byte in enumerate(bytes(data)):
            self.command(f"poke {address + i:x} {byte:x}")
        deadline = time.monotonic() + timeout
        while len(self.log.update().pokes) < before + len(data):
            if time.monotonic() > deadline:
                raise EmulatorError(f"the harness did not confirm the poke at 0x{address:x}")
            time.sleep(0.005)

    def symbol(self, name: str) -> tuple[int, int]:
        """(data-space address, size in bytes) of the ELF's RAM variable ``name`` (a static one too), from
        ``avr-nm``; LTO's suffixes (``name.lto_priv.0``) are matched."""
        out = subprocess.run(["avr-nm", "-S", str(self.elf)], check=True, capture_output=True, text=True).stdout
        for line in out.splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[2] in "bBdD" and parts[3].split(".")[0] == name:
                return int(parts[0], 16) - 0x800000, int(parts[1], 16)
        raise EmulatorError(f"no RAM symbol {name!r} in {self.elf}")

    def hang(self, interrupts_off: bool = True) -> None:
        self.command("hang" if interrupts_off else "spin")

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> str:
        """Stop the harness; returns its summary line."""
        if self.proc.poll() is None:
            try:
                self.command("quit")
            except OSError:
                pass
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        try:
            os.close(self._control)
        except OSError:
            pass
        time.sleep(0.05)
        self.log.update()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return "\n".join(self._stderr)

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- outputs
    def _level(self, pin: int, ports: dict[str, int], ddrs: dict[str, int]) -> int | None:
        """The level a pin drives (1/0), or None while it is an input (floating: the pull resistor decides)."""
        from host_ilc.firmware.codegen import uno_port

        port, bit = uno_port(pin)
        if not (ddrs.get(port, 0) >> bit) & 1:
            return None
        return (ports.get(port, 0) >> bit) & 1

    def feet_of(self, ports: dict[str, int], ddrs: dict[str, int] | None = None) -> int:
        """Feet bitmask (bit i = foot i+1 on) from the port registers; a pin that is not an output is off
        (the driver enables' pull-down, or pull-up with active-low feet). Without ``ddrs``: every pin an output."""
        mask = 0
        active = 1 if self.config.feet_active_high else 0
        for i, pin in enumerate(self.config.foot_pins):
            if ddrs is None:
                from host_ilc.firmware.codegen import uno_port

                port, bit = uno_port(pin)
                level = (ports.get(port, 0) >> bit) & 1
            else:
                level = self._level(pin, ports, ddrs)
            if level == active:
                mask |= 1 << i
        return mask

    def sync_level(self, ports: dict[str, int], ddrs: dict[str, int] | None = None) -> int:
        level = self._level(self.config.sync_pin, ports, ddrs if ddrs is not None else {"B": 255, "C": 255, "D": 255})
        return level or 0

    @property
    def dac_output(self) -> bool:
        return self.config.output == "mcp4725"

    def output_writes(self) -> list[tuple[int, int]]:
        """(cycle, code) at every write of the amplifier output: the DAC's register (0 when powered down), or
        OCR1x decoded as the firmware's PWM writes it (code c > 0 is OCR1x = c - 1 with the pin connected)."""
        self.log.update()
        if self.dac_output:
            return [(c, 0 if pd else code) for c, code, pd in self.log.dac]
        com_bit = 7 if self.config.pwm_pin == 9 else 5  # COM1A1 / COM1B1 in TCCR1A
        events = sorted(
            [(c, 0, v) for c, name, v in self.log.timer1 if name == "TCCR1A"] + [(c, 1, v) for c, v in self.log.outputs]
        )
        tccr1a = 0
        out = []
        for cycle, kind, value in events:
            if kind == 0:
                tccr1a = value
            else:
                out.append((cycle, value + 1 if (tccr1a >> com_bit) & 1 else 0))
        return out

    def timeline(self) -> list[tuple[int, int, int, int]]:
        """(cycle, output, feet, sync) at every change of any of them, from the log so far.

        The output is what the amplifier gets: the PWM code while Timer1 drives the pin (0 when the pin
        is disconnected or not an output), or the MCP4725's code (held through resets); either only while
        the enable pin, if one is configured, drives high (it floats to its pull-down during a reset).

        Built incrementally: each call processes only the records logged since the last (the harness
        writes them in cycle order), so a long session costs no more per call than its newest part.
        """
        self.log.update()
        st = self._timeline_state
        if st is None:
            st = self._timeline_state = {
                "n": dict.fromkeys(("outputs", "dac", "ports", "ddrs", "timer1", "boots"), 0),
                "ports": {}, "ddrs": {}, "tccr1a": 0, "code": 0, "out": [(0, 0, 0, 0)],
            }  # fmt: skip
        log, n = self.log, st["n"]
        com_bit = 7 if self.config.pwm_pin == 9 else 5
        events = []
        if self.dac_output:
            events += [(c, 0, 0 if pd else code) for c, code, pd in log.dac[n["dac"] :]]
        else:
            events += [(c, 0, v) for c, v in log.outputs[n["outputs"] :]]
        events += [(c, 1, (p, v)) for c, p, v in log.ports[n["ports"] :]]
        events += [(c, 2, None) for c, _r in log.boots[n["boots"] :]]
        events += [(c, 3, (p, v)) for c, p, v in log.ddrs[n["ddrs"] :]]
        events += [(c, 4, (name, v)) for c, name, v in log.timer1[n["timer1"] :]]
        for key in n:
            n[key] = len(getattr(log, key))
        events.sort(key=lambda e: (e[0], e[1]))
        ports, ddrs, tccr1a, code, out = st["ports"], st["ddrs"], st["tccr1a"], st["code"], st["out"]
        pins = st.get("pins")  # (driving, enabled, feet, sync): they change only on pin, reset and Timer1 records
        dac = self.dac_output
        last = out[-1][1:]
        for cycle, kind, value in events:
            if kind == 0:  # an OCR1x write is code - 1 with the pin connected (output_writes); the hot path
                code = value if dac else (value + 1 if (tccr1a >> com_bit) & 1 else 0)
                if pins is not None:
                    output = code if pins[0] and pins[1] else 0
                    if output != last[0]:
                        last = (output, pins[2], pins[3])
                        out.append((cycle, *last))
                    continue
            else:
                if kind == 1:
                    ports[value[0]] = value[1]
                elif kind == 3:
                    ddrs[value[0]] = value[1]
                elif kind == 4:
                    if value[0] == "TCCR1A":
                        tccr1a = value[1]
                else:  # a reset: every pin an input, Timer1 stopped; the DAC keeps its code
                    ports.clear()
                    ddrs.clear()
                    tccr1a = 0
                    if not dac:
                        code = 0
            driving = dac or bool(
                (tccr1a >> com_bit) & 1 and self._level(self.config.pwm_pin, {"B": 0}, ddrs) is not None
            )
            enabled = self.config.enable_pin is None or self._level(self.config.enable_pin, ports, ddrs) == 1
            pins = (driving, enabled, self.feet_of(ports, ddrs), self.sync_level(ports, ddrs))
            state = (code if driving and enabled else 0, pins[2], pins[3])
            if state != last:
                last = state
                out.append((cycle, *state))
        st["tccr1a"], st["code"], st["pins"] = tccr1a, code, pins
        return list(out)


class EmulatorProbe:
    """The conformance suite's output probe for an emulated device (times in seconds of AVR time)."""

    def __init__(self, emulator: Emulator):
        self.emulator = emulator

    #: Writes this close together are one change: the firmware writes the output, then the feet
    #: (18 cycles later for feet on one port).
    BURST_CYCLES = 64

    def output_log(self) -> list[tuple[float, int, int]]:
        """(AVR seconds, output code, feet) at every change, as the simulated device's probe gives it."""
        log: list[tuple[int, int, int]] = []
        burst_start = None
        timeline = self.emulator.timeline()
        boot = self.emulator.log.boots[-1][0] if self.emulator.log.boots else 0
        # this session's log starts at the last reset, as a freshly opened device's does
        at_boot = [s for s in timeline if s[0] <= boot][-1]
        log.append((boot, at_boot[1], at_boot[2]))
        for cycle, code, feet, _sync in timeline:
            if cycle <= boot or log[-1][1:] == (code, feet):
                continue
            if burst_start is not None and cycle - burst_start <= self.BURST_CYCLES and len(log) > 1:
                log[-1] = (log[-1][0], code, feet)
                if log[-2][1:] == (code, feet):
                    log.pop()
                continue
            log.append((cycle, code, feet))
            burst_start = cycle
        return [(c / F_CPU, code, feet) for c, code, feet in log]

    def outputs(self) -> tuple[int, int]:
        self.emulator.barrier()  # what the firmware did before the last reply is in the log (was a 2 ms sleep)
        return self.output_log()[-1][1:]

    def device_us(self, t: float) -> int:
        return self.emulator.log.device_us(round(t * F_CPU))
