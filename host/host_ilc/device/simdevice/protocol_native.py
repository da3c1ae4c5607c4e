"""pyserial URL handler for ``native://``: the generated firmware core running on the host.

``native://?config=examples/robot.toml&latency_ms=1`` — see :mod:`host_ilc.device.native`.
Link options as for ``sim://`` (``latency_ms``, ``jitter_ms``, ``corrupt``, ``drop``,
``reset_on_open``, ``seed``); ``config`` names the robot configuration (default
``examples/robot.toml`` relative to the working directory).
"""

from __future__ import annotations

import urllib.parse

from serial.serialutil import SerialException

from host_ilc.device.simdevice import protocol_sim
from host_ilc.device.simdevice.transport import SimTransport


class Serial(protocol_sim.Serial):
    def open(self):
        from host_ilc.device.native import NativeDevice
        from host_ilc.firmware.robotconfig import RobotConfig

        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        parts = urllib.parse.urlsplit(self._port)
        query = urllib.parse.parse_qs(parts.query)
        config_path = query.pop("config", ["examples/robot.toml"])[-1]
        rest = urllib.parse.urlencode({k: v[-1] for k, v in query.items()})
        try:
            sim_config, link = protocol_sim.parse_url("sim://?" + rest, baud=self._baudrate or 250_000)
            robot = RobotConfig.from_toml(config_path)
            device = NativeDevice(robot)
        except Exception as exc:  # noqa: BLE001 - reported to the opener as a port error
            raise SerialException(f"{self._port}: {exc}") from None
        self.sim = SimTransport(sim_config, device=device, **link)
        self.is_open = True
