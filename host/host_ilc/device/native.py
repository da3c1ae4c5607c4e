"""The generated firmware core, compiled for the host and run behind the simulated link.

``native://?config=examples/robot.toml`` (a pyserial URL, after ``import
host_ilc.device.link``) builds the firmware's portable C core (``hilc_frame.c``,
``hilc_device.c``, ``hilc_playback.c``, ``hilc_feet.c``, ``hilc_table.c``) from the robot configuration with the host's C compiler,
loads it with :mod:`ctypes`, and drives it exactly as the UNO's main loop and
timer interrupt would: every byte goes through ``hilc_device_rx``, the
output-rate interrupt ``hilc_device_tick`` runs once per output period of
device time, and ``hilc_device_poll`` after it.  The same link options as
``sim://`` apply (latency, jitter, corruption, …).  It tests the firmware's
protocol and playback logic before (and beside) the cycle-accurate simavr
run; it does not model the AVR's timing.
"""

from __future__ import annotations

import ctypes
import hashlib
import shutil
import subprocess
from pathlib import Path

from host_ilc.device.cache import cache_dir as build_cache
from host_ilc.errors import HostILCError
from host_ilc.firmware.codegen import (
    CORE_UNITS,
    generate_firmware,
    render,
    render_config_header,
    render_protocol_header,
    render_sources,
)
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.protocol.spec import BootReason

WRAP = 1 << 32


class NativeBuildError(HostILCError, RuntimeError):
    """The firmware core could not be compiled for the host."""


class NativeLogError(RuntimeError):
    """The native core's output record is incomplete (its log could not grow)."""


def build(config: RobotConfig, cache_dir: Path | None = None) -> Path:
    """Compile the firmware core with a host shim into a shared library; returns its path (cached by content)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise NativeBuildError("native:// needs a C compiler (cc or gcc) on the host")
    sources = render_sources()
    shim = render("hilc_host_shim.c.j2", "templates/hilc_host_shim.c.j2 (host tests only, not firmware)")
    headers = render_config_header(config) + render_protocol_header()
    key = hashlib.sha256((config.canonical_json() + headers + "".join(sources.values()) + shim).encode()).hexdigest()[
        :16
    ]
    out = build_cache("native", cache_dir) / key
    lib = out / "libhilc_native.so"
    if lib.exists():
        return lib
    out.mkdir(parents=True, exist_ok=True)
    generate_firmware(config, out)
    (out / "hilc_host_shim.c").write_text(shim)
    cmd = [cc, "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", *CORE_UNITS, "hilc_host_shim.c",
           "-o", lib.name]  # fmt: skip
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling the firmware core failed:\n{proc.stderr}")
    return lib


class NativeDevice:
    """SimDevice-compatible wrapper of the compiled firmware core (see the module docstring)."""

    def __init__(self, config: RobotConfig, seed: int = 0):
        self.config = config
        self.lib = ctypes.CDLL(str(build(config)))
        lib = self.lib
        lib.shim_set_time.argtypes = [ctypes.c_uint32]
        lib.shim_take.restype = ctypes.c_size_t
        lib.shim_take.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.hilc_device_rx.argtypes = [ctypes.c_uint8]
        lib.hilc_device_boot.argtypes = [ctypes.c_uint8]
        lib.hilc_device_go.argtypes = [ctypes.c_uint32]
        lib.shim_code.restype = ctypes.c_uint16
        lib.shim_feet.restype = ctypes.c_uint8
        lib.hilc_device_state.restype = ctypes.c_uint8
        lib.hilc_table_get.restype = ctypes.c_uint16
        lib.hilc_table_get.argtypes = [ctypes.c_uint16]
        lib.shim_log_len.restype = ctypes.c_size_t
        lib.shim_log_failed.restype = ctypes.c_uint8
        lib.shim_reset()  # one library per process: forget an earlier session's bytes and log
        self.period = 1.0 / config.output_rate_hz
        self._buf = ctypes.create_string_buffer(65536)
        self._hello_due = None
        self.busy_until = 0.0
        self.boot(0.0, BootReason.POWER_ON)
        self.take_output()  # the transport boots it again when the port opens

    # ---- clock: the device counts µs from its boot
    def device_us(self, now: float) -> int:
        return int((now - self.boot_host) * 1e6) % WRAP

    def _set(self, now: float) -> None:
        self.lib.shim_set_time(self.device_us(now))

    def boot(self, now: float, reason) -> None:
        self.boot_host = now
        self._next_tick = now + self.period
        self._set(now)
        self.lib.hilc_device_boot(int(reason))

    # ---- what SimTransport calls
    def receive(self, data: bytes, now: float) -> None:
        self.poll(now)
        self._set(now)
        for byte in data:
            self.lib.hilc_device_rx(byte)

    def poll(self, now: float) -> None:
        start = ctypes.c_uint32()
        if self.lib.hilc_device_armed_start(ctypes.byref(start)):
            # phase the output timer to the armed time, as the firmware's main loop does
            delta = (start.value - self.device_us(now)) % WRAP
            if delta >= WRAP // 2:
                delta -= WRAP
            self._next_tick = now + (delta + 0.5) / 1e6  # half a µs late: never a hair before the start
            self.lib.hilc_device_go(start.value)
        while self._next_tick <= now:
            self._set(self._next_tick)
            self.lib.hilc_device_tick()
            self.lib.hilc_device_poll()
            self._next_tick += self.period
        self._set(now)
        self.lib.hilc_device_poll()

    def take_output(self) -> bytes:
        n = self.lib.shim_take(self._buf, len(self._buf))
        return self._buf.raw[:n]

    @property
    def trial(self):
        return True if self.lib.hilc_device_state() in (3, 4) else None

    # ---- probe interface (as SimDevice)
    def outputs(self) -> tuple[int, int]:
        return int(self.lib.shim_code()), int(self.lib.shim_feet())

    def table(self) -> list[int]:
        """The knots the core holds now, read back through its packing (``hilc_table_get``), for tests."""
        n = ctypes.c_uint16.in_dll(self.lib, "hilc_table_len").value
        return [int(self.lib.hilc_table_get(i)) for i in range(n)]

    @property
    def output_log(self) -> list[tuple[float, int, int]]:
        if self.lib.shim_log_failed():
            raise NativeLogError(
                f"the native core's output log could not grow past {self.lib.shim_log_len()} changes (out of "
                "memory): the record of the outputs is incomplete"
            )
        t, code, feet = ctypes.c_uint32(), ctypes.c_uint16(), ctypes.c_uint8()
        out = [(self.boot_host, 0, 0)]
        for i in range(self.lib.shim_log_len()):
            self.lib.shim_log_get(i, ctypes.byref(t), ctypes.byref(code), ctypes.byref(feet))
            out.append((self.boot_host + t.value / 1e6, code.value, feet.value))
        return out
