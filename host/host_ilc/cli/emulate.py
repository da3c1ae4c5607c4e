"""``host-ilc emulate``: run the generated firmware cycle-accurately in simavr on a pseudo-terminal."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from host_ilc.cli.argtypes import output_file
from host_ilc.cli.common import EPILOG, positive_float
from host_ilc.errors import HostILCError


def register(sub) -> None:
    emu = sub.add_parser(
        "emulate",
        description="Build the firmware for a robot configuration (as 'firmware build' does) and a small simavr "
        "harness, run the exact ELF a user would flash as an ATmega328P at 16 MHz, and print the pseudo-terminal "
        "it speaks on; every host-ilc command then works against that port as against a real UNO (opening it "
        "resets the AVR, as DTR does). The harness records the amplifier output register, the feet and sync "
        "pins, resets and the output interrupt's timing in cycles (--log). Type 'reset', 'hang' (CPU stuck with "
        "interrupts off: the watchdog must reset it), 'spin' (main loop stuck) or 'quit' on the terminal; Ctrl-C "
        "stops it. Needs gcc-avr, avr-libc, arduino-core-avr, simavr, libsimavr-dev, libelf-dev and pkg-config.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    emu.add_argument(
        "--config",
        type=Path,
        required=True,
        metavar="PATH",
        help="robot configuration TOML (host-ilc config init writes one)",
    )
    emu.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        metavar="X",
        help="AVR time per wall time (default 1: real time; 0: as fast as this machine can). The firmware's "
        "timeouts run in AVR time: at speed X its host-silence abort comes X times sooner, and host-ilc's "
        "heartbeats (every 0.5 s) keep a trial alive up to X = 3 with the example's 2 s",
    )
    emu.add_argument(
        "--clock-ppm",
        type=_clock_ppm,
        default=0.0,
        metavar="PPM",
        help="clock error of the emulated UNO in ppm (its clock runs 1 + ppm*1e-6 times the host's; default 0)",
    )
    emu.add_argument(
        "--log",
        type=output_file("--log"),
        default=None,
        metavar="PATH",
        help="write the harness's record (outputs, pins, resets, interrupts) here (default: none written)",
    )
    emu.add_argument(
        "--elf",
        type=Path,
        default=None,
        metavar="PATH",
        help="run this prebuilt firmware.elf (e.g. PlatformIO's .pio/build/uno/firmware.elf) instead of building "
        "one from --config; refused if it reports another configuration's hashes (default: build from --config)",
    )
    emu.add_argument(
        "--bootloader",
        action="store_true",
        help="boot like a real UNO: Optiboot in the boot section, started at every reset, the flash empty (or "
        "--elf's), so 'host-ilc firmware flash --port PTY' (avrdude -c arduino) uploads through it",
    )
    emu.add_argument(
        "--no-reset-on-open", action="store_true", help="do not reset when the port is opened (auto-reset cut)"
    )
    emu.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop after this many seconds, s (default: run until Ctrl-C)",
    )
    emu.set_defaults(func=cmd_emulate)


def _speed(text: str) -> float:
    from host_ilc.device.rates import speed_problem

    problem = speed_problem(text, unthrottled=True)  # the check sim:// and emu:// make
    if problem:
        raise argparse.ArgumentTypeError(problem.replace("speed=", "", 1))
    return float(text)


def _clock_ppm(text: str) -> float:
    from host_ilc.device.rates import clock_ppm_problem

    problem = clock_ppm_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(problem.replace("clock_ppm=", "", 1))
    return float(text)


def cmd_emulate(args) -> int:
    import time

    from host_ilc.device.emulator import Emulator, check_identity
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.portable import read_line

    config = RobotConfig.from_toml(args.config)
    if args.elf is not None and not args.elf.is_file():
        raise HostILCError(f"--elf {args.elf} is not a file; give the path of a built firmware.elf")
    with Emulator(
        config,
        speed=args.speed,
        clock_ppm=args.clock_ppm,
        reset_on_open=not args.no_reset_on_open,
        log=args.log,
        elf=args.elf,
        bootloader=args.bootloader,
    ) as emu:
        if args.elf is not None and not args.bootloader:
            check_identity(emu)  # an ELF built from another configuration is refused before anyone uses it
        print(emu.port, flush=True)
        print(
            f"emulated UNO running {emu.elf or 'an empty flash'}{' with Optiboot' if args.bootloader else ''} on {emu.port} (speed {args.speed:g}, clock {args.clock_ppm:+g} ppm)"
            + (f"; recording to {args.log}" if args.log else ""),
            file=sys.stderr,
            flush=True,
        )
        deadline = None if args.duration is None else time.monotonic() + args.duration
        interactive = sys.stdin is not None and sys.stdin.isatty()
        try:
            while emu.running and (deadline is None or time.monotonic() < deadline):
                if not interactive:
                    time.sleep(0.2)
                    continue
                line = read_line(sys.stdin, 0.2)  # None: nothing typed in 0.2 s
                if line == "":
                    interactive = False
                    continue
                cmd = (line or "").strip()
                if cmd in ("reset", "hang", "spin", "quit"):
                    emu.command(cmd)
                elif cmd:
                    print("commands: reset, hang, spin, quit", file=sys.stderr, flush=True)
        except KeyboardInterrupt:
            pass
        summary = emu.stop()
    if summary:
        print(summary, file=sys.stderr)
    return 0
