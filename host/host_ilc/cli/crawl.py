"""``host-ilc crawl``: walk a path on the floor with the learned step, and learn the path from run to run."""

from __future__ import annotations

import argparse
import json
import sys
import time as _time
from pathlib import Path

from host_ilc.cli.argtypes import output_dir
from host_ilc.cli.common import positive_float, positive_int, signals_interrupt
from host_ilc.cli.live import add_live_options, hand, live_view
from host_ilc.errors import HostILCError
from host_ilc.outpath import check_output_dir

EPILOG = """\
how it walks (docs/crawling.md):
  one cycle = one expand/contract of the learned step's LUT (or a shorter level of it, by the model's
  inverse) with feet that blend two gaits of adjacent headings from the gait library; between cycles the
  pose source measures the robot, the pursuit picks the step whose predicted landing point lies nearest the
  path one stroke ahead, and the device is re-armed with the new feet (the LUT is re-uploaded only when the
  level changes). After each run the step model and the lateral offsets along the path are learned from the
  run's measured path (ILC at the step level). Every run starts from the same pose: before each run after the
  first, a hand puts the robot back at the start (--start hand: on a real robot the terminal asks and waits for
  Enter; sim:// and emu:// simulate the hand), since the robot cannot turn itself back (docs/crawling.md).

run directory: crawl.json, path.csv, levels/, runs/RR/cycles/CCCC.json (pose before/after, step, feet,
events, timing), runs/RR/run.json, learning.json, summary.json; with --report, report/crawl.png.

examples:
  host-ilc crawl --port 'sim://?config=examples/robot.toml&speed=20' --config examples/robot.toml --path C \\
      --runs 5 --report
  host-ilc crawl --port /dev/ttyACM0 --config robot.toml --mocap natnet:192.168.1.10 --from-run runs/step \\
      --path my-path.csv
  host-ilc crawl --resume --run-dir runs/crawl-20261215-101500
"""


def register(sub) -> None:
    p = sub.add_parser(
        "crawl",
        description=(
            "Walk a path on the floor: cycle after cycle, measure the robot's pose, choose the step towards the "
            "path, play it; repeat the path --runs times from the same start and learn it from run to run. "
            "Stop with Ctrl-C (the device aborts: output 0, feet off; continue with --resume)."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--port",
        metavar="PORT",
        help="serial port or URL: /dev/ttyACM0, sim://?..., emu://?... (required; with --resume, default: the crawl's port)",
    )
    p.add_argument(
        "--config", type=Path, metavar="PATH", help="robot configuration TOML the firmware was made from (required)"
    )
    p.add_argument(
        "--path",
        metavar="{C,line,square,PATH.csv}",
        help="the path: C (the paper's C shape, Figure 6C: 3/4 of a circle of radius --size), line (3 x --size), "
        "square (side 1.5 x --size), or a CSV with columns x,y in cm; it starts where the robot stands (required)",
    )
    p.add_argument(
        "--size",
        type=positive_float,
        default=None,
        metavar="CM",
        help="size of a built-in path, cm (default: 8 strokes of the learned step, so a C is about 38 cycles)",
    )
    p.add_argument(
        "--from-run",
        type=Path,
        metavar="LEARN_RUN",
        help="a finished 'host-ilc learn' run whose best trial is the step (default: learn the step first, on the "
        "built-in step reference, into RUN_DIR/step-learn)",
    )
    p.add_argument("--runs", type=positive_int, default=None, metavar="N", help="times the path is walked (default 5)")
    p.add_argument("--max-length", type=positive_float, default=None, metavar="CM",
                   help="refuse a path longer than this, cm (default 1000: 10 m, about 10 000 steps)")  # fmt: skip
    p.add_argument("--max-points", type=positive_int, default=None, metavar="N",
                   help="refuse a path CSV with more rows than this (default 100000)")  # fmt: skip
    p.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        metavar="N",
        help="most cycles per run (default: 3 x the path's length in strokes + 20); a run that needs more stops there",
    )
    p.add_argument(
        "--gaits",
        type=Path,
        default=None,
        metavar="PATH",
        help="a gait library TOML of your own (default: the shipped one, host_ilc/robot/gaits.toml)",
    )
    p.add_argument(
        "--mocap",
        default="auto",
        metavar="SOURCE",
        help="where the pose comes from: auto (sim for sim://, emu for emu://), natnet:HOST[?options] (OptiTrack; docs/natnet.md) (default: auto)",
    )
    p.add_argument(
        "--gain",
        type=positive_float,
        default=None,
        metavar="G",
        help="run-to-run gain of the lateral offsets (default 0.5)",
    )
    p.add_argument(
        "--run-dir",
        type=output_dir("--run-dir"),
        default=None,
        metavar="DIR",
        help="where the crawl is saved (default: runs/crawl-YYYYmmdd-HHMMSS)",
    )
    p.add_argument("--start", choices=("hand", "walk"), default=None,  # lab.crawl_start.STARTS (numpy: not here)
                   help="how each run after the first starts: hand (put back at the start pose by hand, heading "
                   "within 2 deg: the terminal asks; simulated on sim:// and emu://) or walk (walked back to the "
                   "start position, heading as the last run left it: unattended) (default hand; a crawl saved without "
                   "it resumes as walk; with --resume, changes it for the runs to come)")  # fmt: skip
    p.add_argument("--resume", action="store_true", help="continue the crawl in --run-dir after its last saved cycle")
    p.add_argument("--report", action="store_true", help="draw report/crawl.png: the paths, the feet, the error by run")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (progress goes to stderr)")
    add_live_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from host_ilc.device.link import Link, check_port
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.crawl import CrawlDir, CrawlInterrupted, crawl
    from host_ilc.measurement.sources import open_pose_source
    from host_ilc.robot import gait as gaits

    say = (
        (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else (lambda line: print(line, flush=True))
    )
    if args.resume:
        if args.run_dir is None:
            raise HostILCError("--resume needs --run-dir DIR, the crawl to continue")
        for opt in ("path", "from_run", "runs", "steps", "gaits", "gain", "size", "config", "max_length", "max_points"):
            if getattr(args, opt) not in (None, False):
                raise HostILCError(f"--resume continues with the crawl's settings; drop --{opt.replace('_', '-')} "
                                   f"(they are in {args.run_dir}/crawl.json)")  # fmt: skip
        cdir = CrawlDir(args.run_dir)
        meta = cdir.open()
        args.port = args.port or meta["port"]
        config = RobotConfig.from_toml(meta["config"])
    else:
        missing = [o for o, v in (("--port PORT", args.port), ("--config robot.toml", args.config),
                                  ("--path {C,line,square,PATH.csv}", args.path)) if v is None]  # fmt: skip
        if missing:
            raise HostILCError(f"crawl needs {' and '.join(missing)} (or --resume --run-dir DIR to continue a crawl)")
        config = RobotConfig.from_toml(args.config)
        cdir = None
    library = gaits.load_library(meta["gaits_file"] if args.resume else (args.gaits or gaits.LIBRARY_PATH))
    walking = {n: g for n, g in library.items() if g.heading_deg is not None and not g.timed}
    if len(walking) < 3:
        raise HostILCError(f"the gait library {args.gaits} has {len(walking)} gaits with a heading_deg; crawl needs "
                           "at least 3 around the circle (the shipped library has 8)")  # fmt: skip
    check_port(args.port)
    source = open_pose_source(args.mocap, args.port)
    if cdir is None:  # nobody to put the robot back is refused before anything is learned
        hand(source, None, None, {"start": args.start or "hand", "runs": args.runs or 5})
        cdir = _create(args, config, walking, say, source)
    with live_view(args, say) as hub, Link.open(args.port, baud=config.baud) as link:
        link.check_config(config)
        meta = cdir.meta
        settings = {**meta["settings"], **({"start": args.start} if args.start else {})}
        place = hand(source, link, hub, settings)  # who puts the robot back (refused here if nobody can)
        say(f"crawl {cdir.path}: path {meta['path']['name']} ({meta['path']['length_cm']:.2f} cm), "
            f"{meta['settings']['runs']} runs, step {max(meta['levels']['strokes']):.4f} cm, "
            f"{len(meta['headings'])} gaits, {len(meta['levels']['strokes'])} levels")  # fmt: skip

        def on_run(r, f):
            true = f" (true {f['true_mean_cross_track_cm']:.4f} cm)" if "true_mean_cross_track_cm" in f else ""
            gap = f", gap between cycles median {f['gap_median_s']:.3f} s" if f.get("gap_median_s") is not None else ""
            turned = (
                f", began {f['start_heading_offset_deg']:+.1f} deg from the start heading"
                if "start_heading_offset_deg" in f
                else ""
            )
            say(f"run {r}: {f['cycles']} cycles, mean cross-track {f['mean_cross_track_cm']:.4f} cm = "
                f"{100 * f['mean_over_step']:.1f} % of a step{true}{gap}{turned}"
                + ("" if f["reached_end"] else "; did NOT reach the path's end"))  # fmt: skip

        try:
            with signals_interrupt():
                summary = crawl(link, source, cdir, walking, on_run=on_run, live=hub, place=place, start=args.start)
        except CrawlInterrupted as exc:
            print(f"interrupted: {exc}; the saved cycles are in {cdir.path}. Continue with: host-ilc crawl --resume "
                  f"--run-dir {cdir.path}", file=sys.stderr, flush=True)  # fmt: skip
            return 130
    if summary.get("first_over_last"):
        say(f"mean cross-track error, run 1 / run {len(summary['runs'])}: {summary['first_over_last']:.1f}x")
    if args.report or meta.get("report"):
        from host_ilc.lab.crawl_report import draw

        summary["figure"] = str(draw(cdir.path))
        say(f"wrote {summary['figure']}")
    if args.json:
        print(json.dumps(summary))
    return 0


def _create(args, config, walking, say, source):
    """A new crawl directory: the step (learned or taken from a learn run), its levels, the start."""
    from host_ilc.lab import paths as floor_paths
    from host_ilc.lab.crawl import CrawlDir, make_levels
    from host_ilc.lab.rundir import RunDir
    from host_ilc.robot.params import DEAParams
    from host_ilc.robot.playback import Playback

    run_dir = args.run_dir or check_output_dir(Path("runs") / _time.strftime("crawl-%Y%m%d-%H%M%S"), "--run-dir")
    cdir = CrawlDir(run_dir)
    if cdir.exists():
        raise HostILCError(f"{run_dir} already holds a crawl; continue it with --resume, or choose another --run-dir")
    bounds = {"max_length_cm": args.max_length or floor_paths.MAX_LENGTH_CM,
              "max_points": args.max_points or floor_paths.MAX_POINTS}  # fmt: skip
    floor_paths.load(args.path, args.size or 1.0, **bounds)  # a bad --path is named before anything is learned
    learn_dir = args.from_run
    if learn_dir is None:
        learn_dir = Path(run_dir) / "step-learn"
        _learn_step(args, learn_dir, say)
    learned = RunDir.open(learn_dir)
    ok = [t for t in learned.trials() if t.ok and t.y is not None]
    if not ok:
        raise HostILCError(f"{learn_dir}: no successful trial to take the step from; run learn until one succeeds")
    best = learned.best_trial(ok)
    _t, y_d = learned.trajectory()
    params = DEAParams.load(learned.path / "plant.toml")
    playback = Playback.of(config, min(params.v_max, config.v_max))
    say(f"step: {learn_dir} ITN {best.number} (its best, MAER {best.maer:.2f} % measured); solving the shorter "
        "levels ...")  # fmt: skip
    levels = make_levels(best.codes, best.y, y_d, params, playback)
    size = args.size or SIZE_IN_STROKES * max(lv.stroke for lv in levels)
    fpath = floor_paths.load(args.path, size, **bounds)
    meta = {
        "port": args.port,
        "config": str(Path(args.config).resolve()),
        "command": sys.argv[1:],
        "report": bool(args.report),
        "path": {"spec": args.path, "name": fpath.name, "size_cm": size, "length_cm": 0.0},
        "step_from": {"run": str(Path(learn_dir).resolve()), "trial": best.number, "maer": best.maer},
        "gaits_file": str(Path(args.gaits).resolve()) if args.gaits else str(_library_path()),
        "headings": {n: g.heading_deg for n, g in walking.items()},
        "levels": {"turns": [lv.turn for lv in levels], "strokes": [lv.stroke for lv in levels]},
        "settings": {"runs": args.runs or 5, "gain": args.gain or 0.5, "max_cycles": 0, "start": args.start or "hand"},
    }
    # where the robot stands now is the start of every run
    from host_ilc.device.link import Link

    with Link.open(args.port, baud=config.baud) as link:
        start = source.pose(link)
    fpath = fpath.shifted(start.xy)
    meta["path"]["length_cm"] = fpath.length
    meta["start"] = {"xy_cm": start.xy.tolist(), "heading_rad": start.heading}
    step = max(lv.stroke for lv in levels)
    meta["settings"]["max_cycles"] = args.steps or int(3 * fpath.length / step) + 20
    cdir.create(meta, fpath, levels)
    return cdir


#: A built-in path's default size, in strokes of the learned step.
SIZE_IN_STROKES = 8


def _library_path():
    from host_ilc.robot.gait import LIBRARY_PATH

    return LIBRARY_PATH


def _learn_step(args, learn_dir: Path, say) -> None:
    """Learn the step first: ``host-ilc learn`` on the built-in step reference, into ``learn_dir``."""
    from host_ilc.cli.main import main as cli_main
    from host_ilc.lab.crawl_step import write_step_reference

    learn_dir.parent.mkdir(parents=True, exist_ok=True)
    ref = write_step_reference(learn_dir.parent / "step.csv")
    say(f"no --from-run: learning the step first ({ref}, 4 trials) into {learn_dir}")
    argv = ["learn", "--port", args.port, "--config", str(args.config), "--trajectory", str(ref), "--trials", "4",
            "--run-dir", str(learn_dir), "--gait", "periodic"]  # fmt: skip
    if args.mocap != "auto":
        argv += ["--mocap", args.mocap]
    if args.json:  # stdout is for crawl's JSON alone: learn's lines go to stderr with the progress
        import contextlib

        with contextlib.redirect_stdout(sys.stderr):
            code = cli_main(argv)
    else:
        code = cli_main(argv)
    if code not in (0, None):
        raise HostILCError(f"learning the step failed (exit {code}); see {learn_dir}, or give --from-run")
