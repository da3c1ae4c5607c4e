"""``host-ilc sim-device``: serve the simulated UNO and robot on a pseudo-terminal."""

from __future__ import annotations

import argparse
from pathlib import Path

from host_ilc.cli.common import EPILOG, positive_float
from host_ilc.errors import HostILCError


def register(sub) -> None:
    simdev = sub.add_parser(
        "sim-device",
        description="Run the simulated device (same protocol and behaviour as the firmware, driving the simulated "
        "robot) on a pseudo-terminal and print its path; any host-ilc command or serial terminal can then use it. "
        "Stop with Ctrl-C.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    simdev.add_argument(
        "--options",
        default="",
        metavar="OPTIONS",
        help="sim:// options, e.g. 'config=robot.toml&clock_ppm=1300&speed=10' (default: none, the simulated "
        "device's defaults; host-ilc learn --help lists where they are described)",
    )
    simdev.add_argument(
        "--robot",
        default=None,
        metavar="SPEC",
        help="the simulated robot's dynamics (docs/robots.md): module:Class (an importable class, called as "
        "Class(params=..., seed=...)) or a robot file, a TOML with a [dynamics] table, e.g. "
        "examples/robots/hysteresis.toml; the same as the sim:// option robot= (default: the plant's [dynamics] "
        "table if its file has one, else host-ilc's own model, played from rest every trial)",
    )
    simdev.add_argument(
        "--mocap-udp",
        default=None,
        metavar="HOST:PORT",
        help="send motion-capture frames as UDP lines 'frame,t,x' (default: none sent)",
    )
    simdev.add_argument(
        "--pose-udp",
        default=None,
        metavar="HOST:PORT",
        help="send the planar robot's pose as UDP lines 'frame,t,x,y,heading,foot1_x,foot1_y,...,foot4_y' (cm, rad; "
        "default: none sent)",
    )
    simdev.add_argument(
        "--mocap-dir",
        default=None,
        type=Path,
        metavar="DIR",
        help="after each trial write its motion capture as DIR/take-NNNN.csv (columns time,x,sync, then the pose: "
        "body_x,body_y,heading,foot1_x..foot4_y), as a "
        "motion-capture system exports a take; learn reads them with --mocap csv:DIR?sync=sync (default: none "
        "written)",
    )
    simdev.add_argument(
        "--natnet",
        default=None,
        metavar="HOST:PORT",
        help="stream the motion capture as OptiTrack Motive does: NatNet 4.1 frames (UDP, unicast to HOST:PORT, "
        "e.g. 127.0.0.1:1511) at the frame rate, rigid body 1 the robot's body (heading as a yaw), labeled "
        "markers 1-4 its feet and 5-6 the DEA's rim beside feet 1 and 3 (what learn measures); metres, "
        "Motive's Y-up axes (floor x -> X, floor y -> -Z, height -> Y); NatNet time = the mocap clock. Answers NAT_CONNECT on PORT-1. learn/crawl read it with --mocap "
        "natnet:HOST:PORT (default: none sent)",
    )
    simdev.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop after this many seconds, s (default: run until Ctrl-C)",
    )
    simdev.set_defaults(func=cmd_sim_device)


def cmd_sim_device(args) -> int:
    import dataclasses

    from host_ilc.portable import require_pty

    require_pty("host-ilc sim-device (the simulated device on a serial port of its own)")  # before any option
    from host_ilc.device.simdevice.protocol_sim import parse_url
    from host_ilc.device.simdevice.pty import PtyServer
    from host_ilc.device.simdevice.transport import SimTransport

    options = args.options.lstrip("?")
    if args.robot is not None:
        import urllib.parse

        if "robot" in urllib.parse.parse_qs(options, keep_blank_values=True):
            raise HostILCError("give the robot once: --robot or robot= in --options, not both")
        options += ("&" if options else "") + "robot=" + urllib.parse.quote(args.robot, safe=":/")
    config, link = parse_url("sim://?" + options)
    # a port of its own: the host in another process tells none of its waits, so the robot rests on the clock
    config = dataclasses.replace(config, lab_time=False)
    udp = None
    if args.mocap_udp:
        host, _, port = args.mocap_udp.rpartition(":")
        if not host or not port.isdigit():
            raise HostILCError(f"--mocap-udp {args.mocap_udp!r} must be HOST:PORT, e.g. 127.0.0.1:5005")
        udp = (host, int(port))
    natnet = None
    if args.natnet:
        from host_ilc.device.simdevice.natnet_tx import parse_dest

        try:
            natnet = parse_dest(args.natnet, "--natnet")
        except ValueError as exc:
            raise HostILCError(str(exc)) from None
    pose_udp = None
    if args.pose_udp:
        host, _, port = args.pose_udp.rpartition(":")
        if not host or not port.isdigit():
            raise HostILCError(f"--pose-udp {args.pose_udp!r} must be HOST:PORT, e.g. 127.0.0.1:5006")
        pose_udp = (host, int(port))
    server = PtyServer(
        SimTransport(config, **link), mocap_udp=udp, mocap_dir=args.mocap_dir, natnet=natnet, pose_udp=pose_udp
    )
    print(server.path, flush=True)
    try:
        server.serve(args.duration)
    except KeyboardInterrupt:
        pass
    return 0
