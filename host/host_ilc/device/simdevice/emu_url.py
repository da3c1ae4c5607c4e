"""The options of an ``emu://`` URL, parsed and checked (:mod:`~host_ilc.device.simdevice.protocol_emu` is the
handler): apart from the handler, so that :func:`host_ilc.device.link.check_port` can check a URL before
anything starts, without importing the emulator (which imports the link)."""

from __future__ import annotations

import urllib.parse

from serial.serialutil import SerialException

#: The options an ``emu://`` URL takes.
OPTIONS = ("clock_ppm", "config", "elf", "speed")


def parse_url(url: str) -> tuple[str, float, float, str | None]:
    parts = urllib.parse.urlsplit(url)
    opts = {k: v[-1] for k, v in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items()}
    unknown = sorted(set(opts) - set(OPTIONS))
    if unknown:
        from host_ilc.device.simdevice.protocol_sim import unknown_option

        raise SerialException(unknown_option(url, "emu", unknown[0], OPTIONS))
    if not opts.get("config"):
        raise SerialException(f"{url}: say which firmware to emulate: emu://?config=robot.toml")
    from host_ilc.device.rates import clock_ppm_problem, speed_problem

    speed, ppm = opts.get("speed", "1"), opts.get("clock_ppm", "0")
    problem = speed_problem(speed, unthrottled=True) or clock_ppm_problem(ppm)  # as sim:// and host-ilc emulate
    if problem:
        raise SerialException(f"{url}: option {problem}")
    return opts["config"], float(speed), float(ppm), opts.get("elf") or None


__all__ = ["OPTIONS", "parse_url"]
