"""pyserial URL handler for ``emu://``: the generated firmware, emulated in simavr, as a serial port.

``serial.serial_for_url("emu://?config=examples/robot.toml")`` (after
``import host_ilc.device.link``) builds the firmware for the configuration and the
harness (both cached), starts :class:`host_ilc.device.emulator.Emulator` and opens
its pseudo-terminal, which resets the AVR as an UNO's DTR does.  The port's
``.emulator`` is the running emulator (its log drives the simulated robot of
``learn --mocap emu``); closing the port stops it.  Options:

=============  ========================================================
``config``     robot configuration TOML (required)
``speed``      AVR time per wall time (default 1)
``clock_ppm``  clock error of the emulated UNO, ppm (default 0)
``elf``        a prebuilt firmware.elf to run (e.g. PlatformIO's) instead of building one
               from ``config``; refused if its HELLO reports another configuration
=============  ========================================================
"""

from __future__ import annotations

from pathlib import Path

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from host_ilc.device.simdevice.emu_url import parse_url  # the URL's options, apart (link reads them)


class Serial(SerialBase):
    """The port pyserial hands out for ``emu://`` URLs; ``.emulator`` is the running emulator."""

    def open(self):
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        from host_ilc.device.emulator import Emulator, check_identity
        from host_ilc.errors import HostILCError
        from host_ilc.firmware.robotconfig import RobotConfig

        path, speed, ppm, elf = parse_url(self._port)
        if elf is not None and not Path(elf).is_file():
            raise SerialException(f"{self._port}: elf={elf} is not a file; give the path of a built firmware.elf")
        try:
            self.emulator = Emulator(RobotConfig.from_toml(path), speed=speed, clock_ppm=ppm, elf=elf)
        except HostILCError as exc:
            raise SerialException(f"{self._port}: {exc}") from None
        if elf is not None:  # a prebuilt ELF: refused if it was built from another configuration
            try:
                check_identity(self.emulator)
            except HostILCError as exc:
                self.emulator.stop()
                raise SerialException(f"{self._port}: the ELF {elf}: {exc}") from None
        try:
            self._inner = serial.Serial(  # exclusive, as Link.open opens a device path: no second client
                self.emulator.port,
                baudrate=self._baudrate,
                timeout=self._timeout,
                write_timeout=self._write_timeout,
                exclusive=True,
            )
        except BaseException:
            self.emulator.stop()
            raise
        self.is_open = True

    def close(self):
        if self.is_open:
            self.is_open = False
            try:
                self._inner.close()
            finally:
                self.emulator.stop()

    def _reconfigure_port(self, force_update=False):
        if self.is_open:
            self._inner.timeout = self._timeout

    def from_url(self, url):
        return url

    @property
    def in_waiting(self):
        self._ensure_open()
        return self._inner.in_waiting

    def read(self, size=1):
        self._ensure_open()
        self._inner.timeout = self._timeout
        return self._inner.read(size)

    def write(self, data):
        self._ensure_open()
        return self._inner.write(data)

    def reset_input_buffer(self):
        self._ensure_open()
        self._inner.reset_input_buffer()

    def reset_output_buffer(self):
        self._ensure_open()
        self._inner.reset_output_buffer()

    def flush(self):
        self._ensure_open()
        self._inner.flush()

    def _ensure_open(self):
        if not self.is_open:
            raise PortNotOpenError()
