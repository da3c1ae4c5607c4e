"""``host-ilc info``: handshake with a device, print its HELLO and, on request, its clock offset and drift."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_ilc.cli.argtypes import baud_rate
from host_ilc.cli.common import EPILOG, positive_float


def register(sub) -> None:
    info = sub.add_parser(
        "info",
        description="Open PORT (a device path such as /dev/ttyACM0, or a pyserial URL such as sim://), wait for the "
        "device's HELLO and print it. With --sync-seconds, ping for that long and print the estimated clock offset "
        "and drift.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    info.add_argument(
        "--port",
        required=True,
        metavar="PORT",
        help="serial port or pyserial URL, e.g. /dev/ttyACM0 or 'sim://?clock_ppm=1300' (host-ilc ports lists them)",
    )
    info.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="PATH",
        help="robot configuration TOML the firmware must have been generated from (checks its hash and Vmax; "
        "default: no check)",
    )
    info.add_argument(
        "--baud",
        type=baud_rate,
        default=250_000,
        metavar="BAUD",
        help="baud rate (default 250000, 0 %% divisor error at 16 MHz)",
    )
    info.add_argument(
        "--sync-seconds",
        type=positive_float,
        default=None,
        metavar="S",
        help="ping for this long, s, and fit offset and drift (default: no pings)",
    )
    info.add_argument("--json", action="store_true", help="print what the device reports as one JSON object")
    info.set_defaults(func=cmd_info)


def cmd_info(args) -> int:
    from host_ilc.device.link import Link

    with Link.open(args.port, baud=args.baud) as dev:
        if args.config is not None:
            from host_ilc.firmware.robotconfig import RobotConfig

            dev.check_config(RobotConfig.from_toml(args.config))
        info = dev.info.to_dict()
        fit = dev.sync(args.sync_seconds) if args.sync_seconds else None
    if fit is not None:
        info.update(
            offset_s=fit.offset_s, drift_ppm=fit.drift_ppm, sync_samples=fit.samples_used, rtt_min_s=fit.rtt_min_s
        )
    if args.json:
        print(json.dumps(info))
        return 0
    width = max(len(k) for k in info)
    for key, value in info.items():
        print(f"{key:<{width}}  {value}")
    return 0
