"""The device side: the link to a UNO and the devices that stand in for one.

- :mod:`~host_ilc.device.link`: :class:`~host_ilc.device.link.Link`, the protocol over a serial port or URL
  (handshake, verified LUT upload, arm, events, heartbeats);
- :mod:`~host_ilc.device.portuse`: who holds a serial port (its lock, its open files), for the message when
  one is in use;
- :mod:`~host_ilc.device.clocksync`: the device clock's offset and drift from pings;
- :mod:`~host_ilc.device.simdevice`: the simulated device (``sim://``) and its pseudo-terminal server;
- :mod:`~host_ilc.device.native`: the firmware's C core compiled for this machine (``native://``);
- :mod:`~host_ilc.device.emulator`: the flashed ELF in simavr on a pseudo-terminal (``emu://``);
- :mod:`~host_ilc.device.rates`: the speed and clock_ppm options of the stand-ins, checked once for all of them;
- :mod:`~host_ilc.device.cache`: where the native core, the harness and the emulated firmware are built.

Imports :mod:`host_ilc.protocol`, :mod:`host_ilc.firmware` (the stand-ins run generated firmware),
:mod:`host_ilc.robot` (the simulated robot) and the base; never the lab or the laws.
"""
