"""``host-ilc firmware generate|build|flash``: the UNO firmware from a robot configuration."""

from __future__ import annotations

import os
from pathlib import Path

from host_ilc.cli.argtypes import output_dir
from host_ilc.errors import HostILCError


def register(sub) -> None:
    fw = sub.add_parser(
        "firmware",
        description="The UNO firmware from a robot configuration (host-ilc config init writes one). generate: "
        "render it into a directory; build: generate and compile it with avr-gcc; flash: build and upload it with "
        "PlatformIO. Without PlatformIO: build, then avrdude (see flash --help).",
    )
    fw_sub = fw.add_subparsers(dest="firmware_command", metavar="ACTION")
    fw_sub.required = True
    gen = fw_sub.add_parser(
        "generate",
        help="render templates/ into firmware/ for a robot configuration (deterministic, with hashes)",
        description="Validate the robot configuration (host-ilc config init writes one to start from) and render the firmware into DIR: "
        "config.h, protocol.h, the portable core (hilc_frame, hilc_device = protocol, hilc_playback, hilc_feet, "
        "hilc_table) and the Arduino glue (hilc_main.cpp).",
    )
    gen.add_argument(
        "--config",
        required=True,
        type=Path,
        metavar="PATH",
        help="robot configuration TOML (host-ilc config init writes one)",
    )
    gen.add_argument(
        "--out",
        type=output_dir("--out"),
        default="firmware",
        metavar="DIR",
        help="output directory (default: firmware)",
    )
    gen.set_defaults(func=cmd_firmware_generate)
    bld = fw_sub.add_parser(
        "build",
        help="generate and compile the firmware with Debian's AVR toolchain and Arduino core (no PlatformIO)",
        description="Generate into DIR and compile with avr-gcc using the Arduino core's flags for the uno; checks "
        "flash and SRAM with avr-size and writes DIR/firmware.elf and DIR/firmware.hex.",
    )
    bld.add_argument("--config", required=True, type=Path, metavar="PATH", help="robot configuration TOML")
    bld.add_argument(
        "--out",
        type=output_dir("--out"),
        default="firmware",
        metavar="DIR",
        help="output directory (default: firmware)",
    )
    bld.add_argument(
        "--with",
        dest="builder",
        choices=("gcc", "pio"),
        default="gcc",
        help="gcc: Debian's avr-gcc directly (default); pio: PlatformIO's 'pio run' of this project's platformio.ini, "
        "offline (no registry: its atmelavr platform from --platform, the toolchain and Arduino core from Debian's "
        "packages; needs pip install 'host-ilc[flash]'); the ELF is then in --out/ENV/firmware.elf",
    )
    bld.add_argument(
        "--env", default="uno", metavar="ENV", help="with --with pio: the platformio.ini environment (default uno)"
    )
    bld.add_argument(
        "--platform",
        type=Path,
        default=None,
        metavar="DIR",
        help="with --with pio: PlatformIO's atmelavr platform folder (default: $HOST_ILC_PIO_PLATFORM, else "
        "../shared/platformio/platform-atmelavr beside this checkout)",
    )
    bld.add_argument(
        "--core-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="with --with pio: the private PLATFORMIO_CORE_DIR it prepares and reuses (default .pio/offline-core)",
    )
    bld.add_argument(
        "--project",
        type=Path,
        default=Path("."),
        metavar="DIR",
        help="with --with pio: the directory with platformio.ini, a host-ilc checkout (default: .)",
    )
    bld.set_defaults(func=cmd_firmware_build)
    fl = fw_sub.add_parser(
        "flash",
        help="build and upload with PlatformIO (pio run -t upload) for users whose PlatformIO has its packages",
        description="Run 'pio run -e ENV -t upload --upload-port PORT' in the project directory; platformio.ini "
        "regenerates the firmware from the env's custom_robot_config first.",
    )
    fl.add_argument(
        "--port", required=True, metavar="PORT", help="the UNO's serial port, e.g. /dev/ttyACM0 (host-ilc ports)"
    )
    fl.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="PATH",
        help="robot configuration TOML to generate the firmware from (default: the env's custom_robot_config)",
    )
    fl.add_argument(
        "--env",
        default="uno",
        metavar="ENV",
        help="PlatformIO environment in platformio.ini (default uno: examples/robot.toml; uno-mcp4725: the DAC example)",
    )
    fl.add_argument(
        "--project", type=Path, default=Path("."), metavar="DIR", help="directory with platformio.ini (default: .)"
    )
    fl.add_argument(
        "--offline",
        action="store_true",
        help="without PlatformIO's registry: the same pio run -t upload through host_ilc.firmware.pio (the atmelavr "
        "platform from --platform, Debian's toolchain, Arduino core and avrdude); default: plain pio run",
    )
    fl.add_argument(
        "--platform",
        type=Path,
        default=None,
        metavar="DIR",
        help="with --offline: PlatformIO's atmelavr platform folder (default: $HOST_ILC_PIO_PLATFORM, else "
        "../shared/platformio/platform-atmelavr beside the project)",
    )
    fl.set_defaults(func=cmd_firmware_flash)


def cmd_firmware_generate(args) -> int:
    from host_ilc.firmware.codegen import generate_firmware
    from host_ilc.firmware.robotconfig import RobotConfig

    config = RobotConfig.from_toml(args.config)
    paths = generate_firmware(config, args.out)
    budget = config.ram_budget()
    print(f"config hash {config.config_hash:08x}; SRAM estimate {budget['total']} of 2048 B (table {budget['lut']} B)")
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_firmware_build(args) -> int:
    from host_ilc.firmware.build import FLASH_BYTES, build
    from host_ilc.firmware.robotconfig import SRAM_BYTES, RobotConfig

    config = RobotConfig.from_toml(args.config)
    if args.builder == "pio":
        from host_ilc.firmware.build import size
        from host_ilc.firmware.pio import build as pio_build

        done = pio_build(args.env, args.project, args.core_dir, args.platform, args.config, args.out)
        flash, sram = size(done.elf)
        print(f"pio run -e {args.env} (offline) took {done.seconds:.1f} s; config hash {config.config_hash:08x}")
        print(f"flash {flash} of {FLASH_BYTES} B, static RAM {sram} of {SRAM_BYTES} B")
        print(f"wrote {done.elf} and {done.hex}")
        return 0
    result = build(config, args.out)
    print(f"flash {result.flash_bytes} of {FLASH_BYTES} B, static RAM {result.sram_bytes} of {SRAM_BYTES} B")
    print(f"wrote {result.elf} and {result.hex}")
    return 0


def cmd_firmware_flash(args) -> int:
    import shutil
    import subprocess

    from host_ilc.device.link import check_not_in_use

    check_not_in_use(args.port)  # avrdude takes no lock: a port another program holds is refused here
    if args.offline:
        from host_ilc.firmware.pio import upload
        from host_ilc.firmware.robotconfig import RobotConfig

        if args.config is not None:
            config = RobotConfig.from_toml(args.config)
            print(f"flashing firmware for {args.config} (config hash {config.config_hash:08x}, Vmax {config.v_max} kV)")
        log = upload(args.port, args.env, args.project, platform_dir=args.platform, robot_config=args.config)
        for line in log.splitlines():
            if line.startswith("avrdude missed the bootloader"):  # retried: say so (pio.upload)
                print(line)
        verified = [line for line in log.splitlines() if "bytes of flash verified" in line]
        print(verified[-1].strip() if verified else log.strip().splitlines()[-1])
        return 0

    pio = shutil.which("pio") or shutil.which("platformio")
    if pio is None:
        raise HostILCError(
            "flashing needs PlatformIO (pip install platformio; its atmelavr platform is downloaded on first use). "
            "Without it: host-ilc firmware build, then avrdude -p m328p -c arduino -P PORT -b 115200 -U flash:w:firmware/firmware.hex"
        )
    if not (args.project / "platformio.ini").exists():
        raise HostILCError(f"{args.project}/platformio.ini not found; run from the host-ilc checkout or pass --project")
    env = dict(os.environ)
    if args.config is not None:
        from host_ilc.firmware.robotconfig import RobotConfig

        config = RobotConfig.from_toml(args.config)  # checked here first: a clear error before PlatformIO runs
        env["HOST_ILC_ROBOT_CONFIG"] = str(Path(args.config).resolve())
        print(f"flashing firmware for {args.config} (config hash {config.config_hash:08x}, Vmax {config.v_max} kV)")
    return subprocess.call(
        [pio, "run", "-d", str(args.project), "-e", args.env, "-t", "upload", "--upload-port", args.port], env=env
    )
