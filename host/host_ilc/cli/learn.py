"""``host-ilc learn``: learn the voltage trial by trial on a device (hardware in the loop)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from host_ilc.cli.common import nonnegative_float, positive_float, positive_int, signals_interrupt
from host_ilc.errors import HostILCError

LEARN_EPILOG = """\
measurement (--mocap csv:WHERE?options): WHERE is a directory (the newest *.csv appearing there after each
trial) or a file template such as takes/trial{trial:03d}.csv. Options map the columns: time= (s, default
'time'), x= (default 'x'), scale= (factor to cm: 0.1 for mm), sync= (the column recording the device's sync
output; its first rising edge is knot 0), threshold=, clock=unix (no sync column: Unix timestamps), offset=,
wait= (s to wait for the export, default 120). See docs/learn.md.

run directory: run.json, robot.toml, plant.toml, trajectory.csv, trials/NNNN/ (trial.json, input.csv,
measured.csv, aligned.csv, aligned_frames.csv), summary.json, summary.csv. host-ilc report RUN_DIR draws it.

exit status: 0 done (target or trial count), 1 stopped by failures or a lost port, 2 bad input, 130 Ctrl-C.
units: time s, displacement cm, voltage kV.
"""


def register(sub) -> None:
    from host_ilc.learning.laws import LAW_NAMES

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
    lrn.add_argument("--port", required=True, help="serial port or URL: /dev/ttyACM0, sim://?..., emu://?...")
    lrn.add_argument("--config", type=Path, default=None, help="robot configuration TOML the firmware was made from")
    lrn.add_argument(
        "--trajectory", default=None, metavar="{S,M,PATH.csv}", help="reference: S (20 s), M (40 s) or a 't,y' CSV"
    )
    lrn.add_argument(
        "--duration", type=positive_float, default=None, help="trial length, s (default: the trajectory's)"
    )
    lrn.add_argument(
        "--law",
        default=None,
        choices=LAW_NAMES,
        help="learning law (default norm-optimal with gain 0.7 and a 1 Hz Q-filter, learning the squared voltage: "
        "the most robust on the voltage-driven robot with noise in bench/learn_voltage.py)",
    )
    lrn.add_argument(
        "--gain", type=positive_float, default=None, help="learning gain (default 0.7 for the default law)"
    )
    lrn.add_argument(
        "--q-cutoff", type=positive_float, default=None, metavar="HZ", help="Q-filter cutoff, Hz (default 1)"
    )
    lrn.add_argument("--s-rel", type=float, default=None, help="norm-optimal input-change weight (default 1e-3)")
    lrn.add_argument("--r-rel", type=float, default=None, help="norm-optimal input weight (default 0)")
    lrn.add_argument(
        "--domain",
        choices=("u", "v2", "v"),
        default=None,
        help="what the law learns: v2, the squared voltage (default); v, the voltage; u, the virtual acceleration "
        "with eq. 16 (needs clean velocity: fragile with motion-capture noise)",
    )
    lrn.add_argument("--plant", default=None, help="nominal plant for the law: a preset or a TOML (default: default)")
    lrn.add_argument("--trials", type=positive_int, default=None, help="successful trials to run (default 10)")
    lrn.add_argument("--target-maer", type=positive_float, default=None, metavar="P", help="stop below P %% MAER")
    lrn.add_argument(
        "--rest",
        type=nonnegative_float,
        default=None,
        metavar="S",
        help="rest between trials, s (creep recovery; default 0)",
    )
    lrn.add_argument("--prompt", action="store_true", help="ask the operator before each trial ('reset the robot')")
    lrn.add_argument(
        "--max-failures",
        type=positive_int,
        default=None,
        help="stop after this many failed trials in a row (default 3)",
    )
    lrn.add_argument(
        "--mocap",
        default=None,
        metavar="SOURCE",
        help="where the displacement comes from: auto (default: sim for sim://, emu for emu:// ports), sim, emu, or "
        "csv:DIR?sync=COLUMN&x=COLUMN&scale=0.1 for the motion-capture system's per-trial CSV exports (see below)",
    )
    lrn.add_argument("--baud", type=int, default=None, help="baud rate (default: the configuration's)")
    lrn.add_argument(
        "--run-dir", type=Path, default=None, help="where the run is stored (default runs/learn-YYYYMMDD-HHMMSS)"
    )
    lrn.add_argument("--resume", action="store_true", help="continue the run in --run-dir after a crash, kill or stop")
    lrn.add_argument(
        "--report",
        action="store_true",
        help="at the end, write the report's figures into RUN_DIR/report (host-ilc report)",
    )
    lrn.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    lrn.set_defaults(func=cmd_learn)


def cmd_learn(args) -> int:
    import time as _time

    from host_ilc.cli.progress import ProgressLine
    from host_ilc.device.link import Link
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.learn import LearnSettings, Plan, learn, replay, run_meta
    from host_ilc.lab.measure import open_source
    from host_ilc.lab.rundir import RunDir
    from host_ilc.robot.params import DEAParams

    frozen_keys = ("config", "trajectory", "law", "gain", "q_cutoff", "s_rel", "r_rel", "domain", "duration", "plant")
    if args.resume:
        if args.run_dir is None:
            raise HostILCError("--resume needs --run-dir DIR, the run to continue")
        given = [k for k in frozen_keys if getattr(args, k) is not None]
        if given:
            raise HostILCError(
                f"--resume continues with the run's frozen settings; drop --{given[0].replace('_', '-')} "
                f"(they are in {args.run_dir}/run.json)"
            )
        run = RunDir.open(args.run_dir)
        run.lock()
        removed = run.clean_partial()
        meta = run.meta
        try:
            settings = LearnSettings(**meta["settings"])
        except (KeyError, TypeError) as exc:
            raise HostILCError(
                f"{run.path}/run.json: its settings cannot be read by this host-ilc ({exc}); start a new run"
            ) from None
        config = RobotConfig.from_toml(run.path / "robot.toml")
        params = DEAParams.from_toml(run.path / "plant.toml")
        frozen = run.trajectory()
    else:
        if args.config is None or args.trajectory is None:
            raise HostILCError("learn needs --config robot.toml and --trajectory {S,M,PATH.csv} (or --resume)")
        config = RobotConfig.from_toml(args.config)
        params = DEAParams.load(args.plant or "default")
        trajectory = args.trajectory if args.trajectory in ("S", "M") else str(Path(args.trajectory).resolve())
        settings = LearnSettings(trajectory=trajectory, duration_s=args.duration)
        frozen = None
        for key, attr in (("law", "law"), ("gain", "gain"), ("q_cutoff", "q_cutoff_hz"), ("s_rel", "s_rel"),
                          ("r_rel", "r_rel"), ("domain", "domain")):  # fmt: skip
            if getattr(args, key) is not None:
                setattr(settings, attr, getattr(args, key))
        if args.law is not None and args.law != "norm-optimal":
            # another law: its own defaults, not the norm-optimal ones
            settings.gain = args.gain
            settings.q_cutoff_hz = args.q_cutoff
        removed = []
    for key, attr in (("trials", "trials"), ("target_maer", "target_maer"), ("rest", "rest_s"),
                      ("max_failures", "max_failures"), ("mocap", "mocap")):  # fmt: skip
        if getattr(args, key) is not None:
            setattr(settings, attr, getattr(args, key))
    if args.prompt:
        settings.prompt = True
    if settings.prompt and not sys.stdin.isatty():
        raise HostILCError("--prompt asks the operator before each trial and needs a terminal on stdin")
    plan = Plan.build(settings, config, params, frozen)
    source = open_source(settings.mocap, args.port)
    say = (
        (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else (lambda line: print(line, flush=True))
    )
    live = ProgressLine(0, enabled=None if not args.json else False)

    def playing(elapsed, duration):
        if live.enabled:
            live.stream.write(f"\r  playing {min(elapsed, duration):6.1f} / {duration:.1f} s ")
            live.stream.flush()

    def report_line(line):
        if live.enabled:
            live.stream.write("\r" + " " * 40 + "\r")
        say(line)

    with Link.open(args.port, baud=args.baud or config.baud) as link:
        link.check_config(config)
        if args.resume:
            prog = replay(plan, run)
            say(
                f"resuming {run.path}: {len(prog.rows)} trials saved, next ITN {prog.iteration}"
                + (f" (removed the partial {', '.join(removed)})" if removed else "")
            )
        else:
            run_dir = args.run_dir or Path("runs") / _time.strftime("learn-%Y%m%d-%H%M%S")
            robot_text = Path(args.config).read_text(encoding="utf-8")
            run = RunDir.create(run_dir, run_meta(plan, args.port, source.name, sys.argv[1:]), robot_text,
                                params.to_toml(), plan.t, plan.y_d)  # fmt: skip
            prog = None
            say(
                f"learning {settings.trajectory} ({plan.t.size} knots at {config.knot_rate_hz} Hz) with {settings.law} "
                f"in the {settings.domain} domain on {args.port} (firmware {link.info.firmware}); run in {run.path}"
            )
        try:
            with signals_interrupt():
                out = learn(link, source, plan, run, prog, say=report_line, playing=playing)
        except KeyboardInterrupt:
            if live.enabled:
                live.stream.write("\n")
            print(
                f"interrupted: the device aborts the trial (output 0, feet off); the saved trials are in {run.path}. "
                f"Continue with: host-ilc learn --resume --run-dir {run.path} --port ...",
                file=sys.stderr,
                flush=True,
            )
            raise
        finally:
            run.unlock()
    out["run_dir"] = str(run.path)
    if args.report:
        from host_ilc.lab.report import RunReport

        out["figures"] = [str(p) for p in RunReport.load(run.path).figures(run.path / "report")]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"stopped: {out['stop']}")
        if out["final_maer"] is not None:
            print(
                f"final MAER {out['final_maer']:.3f} %, best {out['best_maer']:.3f} %; report: host-ilc report {run.path}"
            )
        for p in out.get("figures", []):
            print(f"wrote {p}")
    stopped_badly = out["stop"].startswith(("the port is gone",)) or "failed in a row" in out["stop"]
    return 1 if stopped_badly else 0
