"""``host-ilc learn``: learn the voltage trial by trial on a device (hardware in the loop)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from host_ilc.cli import argtypes, common
from host_ilc.cli.console import LEARN_DEFAULT_LAW, LEARN_EPILOG, check_floor, stopped_badly
from host_ilc.cli.live import abortable_ask, add_live_options, live_view
from host_ilc.errors import HostILCError
from host_ilc.outpath import check_output_dir


def register(sub) -> None:
    from host_ilc.learning.names import LAW_NAMES

    lrn = sub.add_parser(
        "learn",
        description=(
            "Learn the voltage LUT that makes the robot follow the trajectory, trial after trial, on a device: a "
            "real UNO (/dev/ttyACM0), the simulated device (sim://?config=robot.toml&speed=10), the emulated "
            "firmware (emu://?config=robot.toml) or a sim-device/emulate pseudo-terminal. Each trial uploads and "
            "verifies the LUT, syncs the clocks, arms, plays, records the device's events, takes the measurement, "
            "aligns it to the knot grid, updates the law and saves the trial atomically in the run directory. "
            "Stop with Ctrl-C (the device aborts; continue with --resume)."
        ),
        epilog=LEARN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    lrn.add_argument(
        "--port",
        default=None,
        metavar="PORT",
        help="serial port or URL: /dev/ttyACM0 (host-ilc ports), "
        "sim://?..., emu://?... (required; with --resume, default: the run's port from run.json)",
    )
    lrn.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="PATH",
        help="robot configuration TOML the firmware was made from (required; host-ilc config init)",
    )
    lrn.add_argument(
        "--trajectory",
        default=None,
        metavar="{S,M,PATH.csv}",
        help="reference: S (20 s), M (40 s) or a 't,y' CSV (required)",
    )
    lrn.add_argument(
        "--duration",
        type=common.positive_float,
        default=None,
        metavar="S",
        help="trial length, s (default: the trajectory's)",
    )
    lrn.add_argument(
        "--law",
        default=None,
        choices=LAW_NAMES,
        help="learning law (default model-update: estimate the robot and the camera from every trial and play the best "
        "LUT on that estimate, bench/learn_trust.py; norm-optimal, the previous default, gets "
        "gain 0.7 and a 1 Hz Q-filter); "
        "simulate defaults to adaptive in u, as its default linear model is driven by the virtual acceleration u",
    )
    lrn.add_argument(
        "--gain",
        type=common.positive_float,
        default=None,
        metavar="G",
        help="learning gain (default 0.7, for norm-optimal and for the default law, model-update, the share of the "
        "way to its plan each trial moves)",
    )
    lrn.add_argument(
        "--q-cutoff", type=common.positive_float, default=None, metavar="HZ", help="Q-filter cutoff, Hz (default 1)"
    )
    lrn.add_argument(
        "--s-rel", type=float, default=None, metavar="W", help="norm-optimal input-change weight (default 1e-3)"
    )
    lrn.add_argument("--r-rel", type=float, default=None, metavar="W", help="norm-optimal input weight (default 0)")
    lrn.add_argument(
        "--domain",
        choices=("u", "v2", "v"),
        default=None,
        help="what the law learns: v2, the squared voltage (default); v, the voltage; u, the virtual acceleration "
        "with eq. 16 (needs clean velocity: fragile with motion-capture noise); simulate defaults to adaptive in u "
        "instead, as its default linear model is driven by u",
    )
    lrn.add_argument(
        "--plant",
        default=None,
        metavar="{default,paper-table1,PATH.toml}",
        help="nominal plant for the law: a preset or a TOML (default: default)",
    )
    common.add_first_trial_option(lrn)
    lrn.add_argument(
        "--gait",
        default=None,
        metavar="{default,none,all,PATH.toml}",
        help="which feet hold while the body expands and contracts (default: default; see below)",
    )
    lrn.add_argument(
        "--trials",
        type=common.positive_int,
        default=None,
        metavar="N",
        help="successful trials to play, ITN 0 to N-1 (default 10)",
    )
    lrn.add_argument(
        "--target-maer",
        type=common.positive_float,
        default=None,
        metavar="P",
        help="stop below P %% MAER (default: play every trial)",
    )
    common.add_rest_options(lrn)
    lrn.add_argument("--prompt", action="store_true", help="ask the operator before each trial ('reset the robot')")
    common.add_accept_measurement_option(lrn)
    lrn.add_argument(
        "--max-failures",
        type=common.positive_int,
        default=None,
        metavar="N",
        help="stop after this many failed trials in a row (default 3)",
    )
    lrn.add_argument(
        "--mocap",
        default=None,
        metavar="SOURCE",
        help="where the displacement comes from: auto (default: sim for sim://, emu for emu:// ports), sim, emu, "
        "csv:DIR?sync=COLUMN&x=COLUMN for per-trial CSV exports (see below), or natnet:HOST (docs/natnet.md)",
    )
    lrn.add_argument(
        "--mocap-noise",
        type=common.nonnegative_float,
        default=None,
        metavar="CM",
        help="the measurement's noise, standard deviation in cm, for the noise floor in the summary and figures "
        "(default: the sim:// port's mocap_noise_cm, else unknown)",
    )
    lrn.add_argument(
        "--baud", type=argtypes.baud_rate, default=None, metavar="BAUD", help="baud rate (default: the configuration's)"
    )
    lrn.add_argument(
        "--run-dir",
        type=argtypes.output_dir("--run-dir"),
        default=None,
        metavar="DIR",
        help="where the run is stored (default runs/learn-YYYYMMDD-HHMMSS)",
    )
    lrn.add_argument("--resume", action="store_true", help="continue the run in --run-dir after a crash, kill or stop")
    lrn.add_argument("--report", action="store_true", help="at the end, write the figures into RUN_DIR/report")
    lrn.add_argument(
        "--force",
        action="store_true",
        help="play a trajectory whose predicted floor is above 50 %% MAER (out of reach: refused by default)",
    )
    lrn.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_live_options(lrn)
    lrn.set_defaults(func=cmd_learn)


def cmd_learn(args) -> int:
    # the first line before the slow imports (numpy, scipy: about a second), so the terminal is never silent
    say_early = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    if args.resume and args.run_dir is None:
        raise HostILCError("--resume needs --run-dir DIR, the run to continue")
    what = f"resuming {args.run_dir}" if args.resume else f"trajectory {Path(str(args.trajectory)).name}"
    room = 79 - len(f"host-ilc learn: {what} on ; starting …")
    say_early(
        f"host-ilc learn: {what}" + (f" on {common.short_port(args.port, room)}" if args.port else "") + "; starting …"
    )

    import time as _time

    from host_ilc.cli.console import absolute_port, header, port_noise_cm, print_outcome, resume_line
    from host_ilc.cli.progress import StatusLine
    from host_ilc.device.link import Link, check_port
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.learn import LearnSettings, Plan, first_trial_for, learn, reopen, replay, run_meta
    from host_ilc.lab.rundir import RunDir
    from host_ilc.measurement.sources import open_source, serves_its_camera
    from host_ilc.robot import gait as gaits
    from host_ilc.robot.params import DEAParams

    frozen_keys = ("config", "trajectory", "law", "gain", "q_cutoff", "s_rel", "r_rel", "domain", "duration", "plant",
                   "gait", "mocap_noise", "first_trial")  # fmt: skip
    if args.resume:  # (--run-dir was checked above)
        given = [k for k in frozen_keys if getattr(args, k) is not None]
        if given:
            raise HostILCError(
                f"--resume continues with the run's frozen settings; drop --{given[0].replace('_', '-')} "
                f"(they are in {args.run_dir}/run.json)"
            )
        resumed = reopen(args.run_dir)
        run, settings, config, params, gait, frozen = (resumed.run, resumed.settings, resumed.config,
                                                       resumed.params, resumed.gait, resumed.frozen)  # fmt: skip
        removed, noise = resumed.removed, resumed.noise_cm
        args.port = args.port or resumed.port
    else:
        missing = [o for o, v in (("--port PORT", args.port), ("--config robot.toml", args.config),
                                  ("--trajectory {S,M,PATH.csv}", args.trajectory)) if v is None]  # fmt: skip
        if missing:
            raise HostILCError(f"learn needs {' and '.join(missing)} (or --resume --run-dir DIR to continue a run)")
        config = RobotConfig.from_toml(args.config)
        params = DEAParams.load(args.plant or "default")
        trajectory = args.trajectory if args.trajectory in ("S", "M") else str(Path(args.trajectory).resolve())
        settings = LearnSettings(trajectory=trajectory, duration_s=args.duration)
        if args.gait is not None:
            known = args.gait in gaits.BUILTIN or not Path(args.gait).exists()  # a name, or load() says what is wrong
            settings.gait = args.gait if known else str(Path(args.gait).resolve())
        gait = gaits.load(settings.gait)
        frozen = None
        noise = args.mocap_noise if args.mocap_noise is not None else port_noise_cm(args.port)
        for key, attr in (("law", "law"), ("gain", "gain"), ("q_cutoff", "q_cutoff_hz"), ("s_rel", "s_rel"),
                          ("r_rel", "r_rel"), ("domain", "domain")):  # fmt: skip
            if getattr(args, key) is not None:
                setattr(settings, attr, getattr(args, key))
        if args.law is None:  # the command's default law (bench/learn_model_update.py decided it)
            settings.law = LEARN_DEFAULT_LAW
        if settings.law != "norm-optimal":
            # another law: its own defaults, not the norm-optimal ones
            settings.gain = args.gain
            settings.q_cutoff_hz = args.q_cutoff
        settings.first_trial = first_trial_for(args.first_trial, settings.law, args.plant)
        removed = []
    for key, attr in (("trials", "trials"), ("target_maer", "target_maer"), ("rest", "rest_s"),
                      ("max_failures", "max_failures"), ("mocap", "mocap"), ("settle_tol", "settle_tol_cm"),
                      ("settle_timeout", "settle_timeout_s")):  # fmt: skip
        if getattr(args, key) is not None:
            setattr(settings, attr, getattr(args, key))
    settings.prompt = settings.prompt or args.prompt
    settings.accept_measurement = settings.accept_measurement or args.accept_measurement
    if settings.prompt and not sys.stdin.isatty():
        raise HostILCError("--prompt asks the operator before each trial and needs a terminal on stdin")
    # a missing, mistyped or taken port is named before the floor is predicted (seconds) and the measurement source
    check_port(args.port)
    plan = Plan.build(settings, config, params, frozen, gait)
    plan.noise_cm = noise
    if not args.resume:
        check_floor(plan, args.force, say_early)
    source = None if serves_its_camera(args.port) else open_source(settings.mocap, args.port)  # else: after the port
    say = (
        (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else (lambda line: print(line, flush=True))
    )
    status_line = StatusLine(enabled=None if not args.json else False)

    def report_line(line):
        status_line.clear()
        say(line)

    with live_view(args, say) as hub, Link.open(args.port, baud=args.baud or config.baud) as link:
        link.check_config(config)
        source = source or open_source(settings.mocap, args.port)
        if args.resume:
            prog = replay(plan, run)
            run.note_resume(absolute_port(args.port), source.name, sys.argv[1:])
            say(resume_line(run.path, prog, settings.trials, removed))
        else:
            run_dir = args.run_dir or check_output_dir(
                Path("runs") / _time.strftime("learn-%Y%m%d-%H%M%S"), "--run-dir"
            )
            robot_text = Path(args.config).read_text(encoding="utf-8")
            run = RunDir.create(
                run_dir,
                {**run_meta(plan, absolute_port(args.port), source.name, sys.argv[1:]), "report": args.report},
                robot_text,
                params.to_toml(),
                plan.t,
                plan.y_d,
                {"gait.toml": gait.to_toml()},
            )
            prog = None
            for line in header(plan, args.port, link.info.firmware, run.path):
                say(line)
        try:
            with common.signals_interrupt():
                out = learn(link, source, plan, run, prog, report_line, status_line, abortable_ask(hub), live=hub)
        except KeyboardInterrupt:
            status_line.clear()
            print(
                f"interrupted: the device aborts the trial (output 0, feet off); the saved trials are in {run.path}. "
                f"Continue with: host-ilc learn --resume --run-dir {run.path}",
                file=sys.stderr,
                flush=True,
            )
            run.unlock()
            raise
        clean = not stopped_badly(out["stop"])
        run.unlock(remove=clean)
    status_line.clear()
    out["run_dir"] = str(run.path)
    if args.report or (args.resume and (run.meta.get("report") or (run.path / "report").is_dir())):
        from host_ilc.lab.report import RunReport

        out["figures"] = [str(p) for p in RunReport.load(run.path).figures(run.path / "report")]
    print_outcome(out, args.json)
    return 0 if clean else 1
