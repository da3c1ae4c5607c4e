"""A simulated UNO that speaks the trial protocol and moves the simulated robot.

In-process it is a pyserial URL, ``sim://?clock_ppm=1300&latency_ms=4``
(see :mod:`.protocol_sim` for every option); ``host-ilc sim-device`` serves
it on a pseudo-terminal (:mod:`.pty`).
"""

from host_ilc.device.simdevice.device import MocapStream, SimConfig, SimDevice

__all__ = ["MocapStream", "SimConfig", "SimDevice"]
