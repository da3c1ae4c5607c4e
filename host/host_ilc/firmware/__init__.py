"""The firmware's Python side: robot configuration -> generated C -> ELF.

- :mod:`~host_ilc.firmware.robotconfig`: the robot configuration (pins, levels, rates, limits), checked
  against the UNO's limits, and its hash;
- :mod:`~host_ilc.firmware.codegen`: Jinja2 rendering of ``templates/`` (shipped as
  ``host_ilc.firmware.templates``) into ``firmware/``, deterministic, with do-not-edit banners;
- :mod:`~host_ilc.firmware.build`: the avr-gcc build over Debian's toolchain and Arduino core;
- :mod:`~host_ilc.firmware.pio`: PlatformIO's ``pio run`` of the project's platformio.ini (build and upload)
  without PlatformIO's registry;
- :mod:`~host_ilc.firmware.robot_templates`: the commented starting robot configurations ``host-ilc config
  init`` writes (package data: ``robot-pwm.toml``, ``robot-mcp4725.toml``).

Imports :mod:`host_ilc.protocol` (rendered into ``protocol.h``) and the base.
"""
