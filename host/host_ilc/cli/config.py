"""``host-ilc config init``: write a commented starting robot configuration."""

from __future__ import annotations

import argparse
import sys

from host_ilc.cli.argtypes import output_file
from host_ilc.cli.common import EPILOG
from host_ilc.errors import HostILCError

#: amplifier output -> its template in host_ilc.firmware.robot_templates (package data, see pyproject.toml)
TEMPLATES = {"pwm": "robot-pwm.toml", "mcp4725": "robot-mcp4725.toml"}


def register(sub) -> None:
    cfg = sub.add_parser(
        "config",
        description="Robot configurations (the TOML the firmware is generated from). init: write a commented "
        "starting configuration to edit for your robot, then check it with host-ilc firmware generate.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cfg_sub = cfg.add_subparsers(dest="config_command", metavar="ACTION")
    cfg_sub.required = True
    init = cfg_sub.add_parser(
        "init",
        help="write a commented starting robot configuration (stdout or --out FILE)",
        description="Print a commented starting robot configuration for an Arduino UNO driving the amplifier with "
        "Timer1 PWM (--output pwm) or an MCP4725 I2C DAC (--output mcp4725), or write it to --out FILE. Edit the "
        "values marked CHECK for your hardware. The gait is not part of it: it is chosen per run (learn --gait).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    init.add_argument(
        "--output",
        choices=sorted(TEMPLATES),
        default="pwm",
        help="how the UNO drives the amplifier input: pwm (Timer1 PWM, RC-filtered) or mcp4725 (12-bit I2C DAC) "
        "(default: pwm)",
    )
    init.add_argument(
        "--out",
        type=output_file("--out"),
        default=None,
        metavar="PATH",
        help="write the configuration here (default: print it)",
    )
    init.add_argument("--force", action="store_true", help="overwrite --out if it exists (default: refuse)")
    init.set_defaults(func=cmd_config_init)


def template_text(output: str) -> str:
    """The starting configuration for amplifier ``output`` (pwm or mcp4725), as shipped in the package."""
    from importlib.resources import files

    return files("host_ilc.firmware.robot_templates").joinpath(TEMPLATES[output]).read_text(encoding="utf-8")


def cmd_config_init(args) -> int:
    text = template_text(args.output)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    from host_ilc.atomic import write_text

    if args.out.is_dir():
        raise HostILCError(f"{args.out} is a directory; give --out a file name, e.g. {args.out / 'robot.toml'}")
    if args.force:
        write_text(args.out, text)
    else:
        try:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            with open(args.out, "x", encoding="utf-8") as handle:  # "x": never over a file that appears meanwhile
                handle.write(text)
        except FileExistsError:
            raise HostILCError(f"{args.out} exists; choose another --out, or add --force to overwrite it") from None
        except OSError as exc:
            raise HostILCError(f"cannot write {args.out}: {exc.strerror}") from None
    print(f"wrote {args.out}: edit the values marked CHECK, then host-ilc firmware generate --config {args.out}")
    return 0
