"""``host-ilc identify``: fit the DEA model to recorded trials (system identification)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from host_ilc.atomic import write_text
from host_ilc.cli.argtypes import output_dir, output_file
from host_ilc.cli.common import nonnegative_float, positive_float, positive_int, signals_interrupt
from host_ilc.cli.live import add_live_options, live_view
from host_ilc.errors import HostILCError
from host_ilc.outpath import check_output_dir

IDENTIFY_EPILOG = """\
identifiability: the motion depends on the force parameters only through their ratios (scaling m, zeta, k,
alpha, beta and every k_h, c_h together changes nothing), so at least one force parameter must be fixed; by
default k (measure it with a force gauge) and m (weigh the robot) are. Creep element 1 (c1/k1 = 12 ms in the
default robot) acts as a damper below 1 Hz and element 3 (300 s) as a 1 % spring over a 30 s record: their
other parameter cannot be resolved, and both are fixed by default. A free parameter the data cannot pin down
(relative uncertainty over 50 %) is an error that names it.
units: time s, displacement cm, voltage kV.
"""


def register(sub) -> None:
    from host_ilc.robot.params import PRESETS

    ident = sub.add_parser(
        "identify",
        description=(
            "Play an excitation (the paper's 0.2-1 Hz sweep by default, then sine and triangle validation signals) "
            "one trial each on a device, store the trials like learn does, and fit the knowledge-based model's free "
            "parameters by bounded least squares from several starts. Prints the parameters with their "
            "uncertainty and the fit % (MATLAB compare's) on estimation and validation data, writes a plant TOML "
            "that simulate, analyze and learn accept, and a figure of measured against model output. With --from "
            "RUN_DIR it fits an earlier identify or learn run instead."
        ),
        epilog=IDENTIFY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = ident.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--port",
        metavar="PORT",
        help="device to record on: /dev/ttyACM0 (host-ilc ports), sim://?config=robot.toml, emu://?...",
    )
    src.add_argument("--from", dest="from_run", type=Path, metavar="RUN_DIR", help="fit a recorded run instead")
    ident.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="PATH",
        help="robot configuration TOML the firmware was made from (required with --port)",
    )
    ident.add_argument(
        "--signal",
        default="sweep",
        metavar="{sweep,sine,triangle,PATH.csv}",
        help="estimation signal (default sweep: 0.2 to 1 Hz, 0.36 kV on 3 kV, 30 s); CSV header 't,v'",
    )
    ident.add_argument(
        "--repeats", type=positive_int, default=3, metavar="N", help="estimation trials of the signal (default 3)"
    )
    ident.add_argument(
        "--validate",
        default="sine,triangle",
        metavar="SIGNALS",
        help="validation signals, comma-separated, or 'none' (default: sine,triangle)",
    )
    ident.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="estimation signal length, s (default: 30 for the sweep, 20 for sine and triangle, a CSV's own end)",
    )
    ident.add_argument(
        "--frequency", type=positive_float, default=0.5, metavar="HZ", help="sine/triangle frequency, Hz (default 0.5)"
    )
    ident.add_argument(
        "--amplitude", type=nonnegative_float, default=0.36, metavar="KV", help="amplitude, kV (default 0.36)"
    )
    ident.add_argument("--offset", type=nonnegative_float, default=3.0, metavar="KV", help="offset, kV (default 3.0)")
    ident.add_argument(
        "--free",
        default=None,
        metavar="NAMES",
        help="parameters to fit, comma-separated, of m,zeta,k,alpha,beta,k1,c1,k2,c2,k3,c3 (default: "
        "zeta,alpha,beta,k2,c2)",
    )
    ident.add_argument(
        "--plant",
        default=None,
        metavar="{" + ",".join(PRESETS) + ",PATH.toml}",
        help="start values and the fixed parameters: a preset or TOML (default: default; with --from, "
        "the run's plant.toml)",
    )
    ident.add_argument(
        "--validation-duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="validation signal length, s (default 20)",
    )
    ident.add_argument(
        "--rest",
        type=nonnegative_float,
        default=0.0,
        metavar="S",
        help="rest between trials, s (creep recovery; default 0)",
    )
    ident.add_argument("--starts", type=positive_int, default=4, metavar="N", help="least-squares starts (default 4)")
    ident.add_argument(
        "--mocap",
        default="auto",
        metavar="SOURCE",
        help="measurement source, as for learn (default auto: sim for sim://, emu for emu:// ports)",
    )
    ident.add_argument(
        "--run-dir",
        type=output_dir("--run-dir"),
        default=None,
        metavar="DIR",
        help="where the trials go (default runs/identify-YYYYMMDD-HHMMSS)",
    )
    ident.add_argument(
        "--out",
        type=output_file("--out"),
        default=None,
        metavar="PATH",
        help="plant TOML to write (default RUN_DIR/plant-identified.toml)",
    )
    ident.add_argument("--no-plot", action="store_true", help="write no figure")
    ident.add_argument("--json", action="store_true", help="print the fit's summary as one JSON object")
    add_live_options(ident)
    ident.set_defaults(func=cmd_identify)


def cmd_identify(args) -> int:
    import time as _time

    from host_ilc.lab import excitation
    from host_ilc.lab.idrun import identify_meta, record_signals, records_from_run
    from host_ilc.lab.rundir import RunDir
    from host_ilc.learning.identify import fit, parse_free
    from host_ilc.robot.params import DEAParams

    free = parse_free(args.free)
    say = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    if args.from_run is not None:
        from host_ilc.firmware.robotconfig import RobotConfig

        run = RunDir.open(args.from_run)
        own = run.path / "plant.toml"
        base = DEAParams.load(args.plant) if args.plant is not None or not own.exists() else DEAParams.from_toml(own)
        v_top = None
        if (run.path / "robot.toml").exists():
            robot = RobotConfig.from_toml(run.path / "robot.toml")
            v_top = robot.vmax_code * robot.kv_per_code
        est, val, how = records_from_run(run)
        say(f"fitting {run.path}: {how}; start and fixed values from {base.label}")
    else:
        from host_ilc.device.link import Link, check_port
        from host_ilc.firmware.robotconfig import RobotConfig
        from host_ilc.measurement.sources import open_source

        check_port(args.port)  # a missing port or a mistyped sim:// option, named before the measurement source
        if args.config is None:
            raise HostILCError(
                "identify --port needs --config robot.toml (the configuration the firmware was made from)"
            )
        base = DEAParams.load(args.plant or "default")
        config = RobotConfig.from_toml(args.config)
        dt = 1.0 / config.knot_rate_hz
        v_max = v_top = min(base.v_max, config.vmax_code * config.kv_per_code)
        shape = dict(v_max=v_max, frequency_hz=args.frequency, amplitude_kv=args.amplitude, offset_kv=args.offset)
        signals = [("estimation", excitation.make(args.signal, dt, args.duration, **shape))] * args.repeats
        if args.validate != "none":
            for spec in (v.strip() for v in args.validate.split(",") if v.strip()):
                signals.append(("validation", excitation.make(spec, dt, args.validation_duration, **shape)))
        for role, exc in signals:  # before anything is played or stored
            if exc.t.size > config.lut_capacity:
                option = "--duration" if role == "estimation" else "--validation-duration"
                raise HostILCError(
                    f"the {role} signal {exc.name} needs {exc.t.size} knots at {config.knot_rate_hz} Hz; the device "
                    f"holds {config.lut_capacity} ([playback] lut_capacity): shorten it ({option} "
                    f"{(config.lut_capacity - 1) / config.knot_rate_hz:.3g} at most)"
                )
        source = open_source(args.mocap, args.port)
        run_dir = args.run_dir or check_output_dir(Path("runs") / _time.strftime("identify-%Y%m%d-%H%M%S"), "--run-dir")
        with live_view(args, say) as hub, Link.open(args.port, baud=config.baud) as link:
            link.check_config(config)
            run = RunDir.create(run_dir, identify_meta(args.port, signals, free, base.label),
                                Path(args.config).read_text(encoding="utf-8"), base.to_toml(), None, None)  # fmt: skip
            try:
                with signals_interrupt():
                    record_signals(link, config, signals, source, run, say, args.rest, v_max, live=hub)
            finally:
                run.unlock()
        est, val, _how = records_from_run(run)
    # a learn run's trials record the voltage as played: knots held at Vmax are exact, not a clipped command
    played = run.meta.get("kind") != "identify"
    result = fit(est, base, free, validation=val, starts=args.starts, v_max=v_top, allow_vmax=played)
    out = args.out or run.path / "plant-identified.toml"
    write_text(out, result.params.to_toml())
    summary = {**result.to_dict(), "run_dir": str(run.path), "plant_toml": str(out)}
    if not args.no_plot:
        from host_ilc.lab.plotting import plot_identification

        figure = run.path / "identify.png" if args.out is None else Path(out).with_suffix(".png")
        plot_identification(result, est, val, figure)
        summary["figure"] = str(figure)
    if not result.converged:
        say("warning: the least-squares fit stopped at its evaluation limit before converging; try more --starts")
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{'parameter':<10} {'start':>12} {'identified':>12} {'± (1σ)':>8}")
    for k in result.free:
        print(f"{k:<10} {getattr(base, k):>12.6g} {getattr(result.params, k):>12.6g} {100 * result.rel_std[k]:>7.1f}%")
    for name, value in result.fit_estimation.items():
        print(f"fit {value:6.2f} %  estimation  {name}")
    for name, value in result.fit_validation.items():
        print(f"fit {value:6.2f} %  validation  {name}")
    print(f"wrote {out}" + (f" and {summary['figure']}" if "figure" in summary else ""))
    return 0
