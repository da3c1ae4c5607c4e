"""``host-ilc plan``: the best LUT for a trajectory on a plant, before any trial: the floor, and what limits it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_ilc.cli.argtypes import output_file
from host_ilc.cli.common import positive_float
from host_ilc.errors import HostILCError

EPILOG = """\
The floor is the smallest MAER any lookup table reaches on the plant, played as the device plays it (knot
interpolation to the output rate, 10-bit codes, Vmax, the stick-slip robot). It is the model's: a real robot
whose friction on the way back or creep differs from the plant file has another floor. Fit the plant to your
robot first (host-ilc identify) to make it yours.

Causes printed for the stretches where the error is large:
  Vmax        the robot cannot follow even at full voltage (lower the amplitude, slow the rise)
  friction    at 0 V the robot sticks or creeps back slower than the reference returns
  dead-zone   the robot sticks below the voltage that breaks it free
  resolution  one output code step and the knot spacing
  trade-off   error given up on purpose, to lower a limited stretch's
"""


def register(sub) -> None:
    p = sub.add_parser(
        "plan",
        description="Solve for the lookup table that tracks the trajectory best on a plant (the nominal one, or "
        "your robot's from host-ilc identify) and print its MAER, the floor no learning law can beat there, and "
        "which stretches of the trial limit it and why.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--trajectory",
        default=None,
        metavar="{S,M,PATH.csv}",
        help="reference: S, M or a 't,y' CSV (required unless --from)",
    )
    p.add_argument(
        "--from",
        dest="from_run",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="the floor on the plant a learn run has identified (law model-update: its refitted parameters and "
        "learned correction after its last ITN, rebuilt by replaying its trials), for the run's own trajectory, "
        "robot configuration and nominal plant, whose floor is printed beside it (default: none; plan on --plant)",
    )
    p.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="trial length, s (default: the trajectory's)"
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="PATH",
        help="robot configuration TOML: knot and output rates, resolution, Vmax (default: 25 Hz knots, 1 kHz "
        "output, 10 bits over 5 kV, the plant's Vmax)",
    )
    p.add_argument(
        "--plant",
        default="default",
        metavar="{default,paper-table1,PATH.toml}",
        help="the plant to plan on: a preset or a TOML, e.g. identify's identified.toml (default: default)",
    )
    p.add_argument(
        "--out",
        type=output_file("--out"),
        default=None,
        metavar="PATH",
        help="write the table as CSV (t_s, code, kV, x_cm, y_d_cm; default: not written)",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=cmd_plan)


def cmd_plan(args) -> int:
    from host_ilc.lab.reach import playback_for, predict_floor
    from host_ilc.learning.best_input import describe
    from host_ilc.robot.params import DEAParams
    from host_ilc.robot.trajectory import load as load_trajectory

    if args.from_run is not None:
        return _plan_from_run(args)
    if args.trajectory is None:
        raise PlanError("give --trajectory (S, M or a 't,y' CSV), or --from RUN_DIR for a learn run's own")
    params = DEAParams.load(args.plant)
    config = None
    if args.config is not None:
        from host_ilc.firmware.robotconfig import RobotConfig

        config = RobotConfig.from_toml(args.config)
    pb = playback_for(config, params)
    traj = load_trajectory(args.trajectory, duration=args.duration)
    t, y_d = traj.sample(1.0 / pb.knot_rate_hz)
    result = predict_floor(params, y_d, pb)
    if args.out is not None:
        _write_table(args.out, t, result, y_d)
    if args.json:
        out = result.to_dict()
        out.pop("codes")
        out.update(trajectory=traj.name, plant=params.label, knots=int(t.size), top_code=pb.top_code)
        print(json.dumps(out))
        return 0
    print(
        f"trajectory {traj.name}: {t.size} knots at {pb.knot_rate_hz} Hz, Vmax {pb.v_top:.3f} kV (code {pb.top_code})"
    )
    for line in describe(result, params.label):
        print(line)
    print(
        f"solved in {result.seconds:.1f} s ({result.iterations} steps; real-valued codes {result.continuous_maer:.3f} %)"
    )
    if args.out is not None:
        print(f"table written to {args.out}")
    return 0


class PlanError(HostILCError, ValueError):
    """A plan that cannot be made as asked (a missing trajectory, a run whose law identifies no plant)."""


def _write_table(path: Path, t, result, y_d) -> None:
    from host_ilc.atomic import write_text

    rows = ["t_s,code,kV,x_cm,y_d_cm"] + [
        f"{ti:.6g},{int(c)},{v:.6f},{x:.9g},{y:.9g}"
        for ti, c, v, x, y in zip(t, result.codes, result.volts, result.x, y_d, strict=True)
    ]
    write_text(path, "\n".join(rows) + "\n")


def _plan_from_run(args) -> int:
    """``plan --from RUN_DIR``: the floor on the plant the run's law identified, beside the nominal plant's."""
    import sys

    from host_ilc.lab.learn import Plan, replay
    from host_ilc.lab.rundir import RunDirError
    from host_ilc.learning.best_input import describe

    for flag, given in (("--trajectory", args.trajectory), ("--config", args.config), ("--duration", args.duration)):
        if given is not None:
            raise PlanError(
                f"{flag} with --from: the run's identified plant (and its correction) belongs to the run's own "
                f"trajectory and robot; drop {flag}, or fit a plant with host-ilc identify --from {args.from_run} "
                "--out p.toml and plan on it with --plant p.toml"
            )
    if args.plant != "default":
        raise PlanError("--plant with --from: the plant is the one the run identified; drop --plant")
    run, settings, config, params, gait, frozen = _open_run(args.from_run)
    plan = Plan.build(settings, config, params, frozen=frozen, gait=gait)
    if getattr(plan.law, "identified_floor", None) is None:
        raise PlanError(
            f"{run.path} was learned with law {settings.law}, which identifies no plant: fit one to its trials with "
            f"host-ilc identify --from {run.path} --out p.toml, then host-ilc plan --plant p.toml --trajectory ..."
        )
    ok = [tr for tr in run.trials() if tr.ok]
    if not ok:
        raise PlanError(f"{run.path} has no successful trial to identify the robot from; its plant is the nominal one")
    print(f"replaying the {len(ok)} ITNs of {run.path} to rebuild the identified plant …", file=sys.stderr)
    try:
        replay(plan, run)
    except RunDirError as exc:
        raise PlanError(f"{exc} (the run cannot be replayed, so its identified plant cannot be rebuilt)") from None
    itn = ok[-1].iteration
    result = plan.law.identified_floor()
    nominal = plan.floor
    label = f"identified by {settings.law} after ITN {itn}"
    if args.out is not None:
        _write_table(args.out, plan.t, result, plan.y_d)
    if args.json:
        out = result.to_dict()
        out.pop("codes")
        out.update(
            trajectory=settings.trajectory,
            run_dir=str(run.path),
            plant=label,
            identified_after_itn=itn,
            nominal_plant=params.label,
            nominal_floor_maer_percent=nominal.maer,
            knots=int(plan.t.size),
            top_code=plan.law.playback.top_code,
        )
        print(json.dumps(out))
        return 0
    print(f"run {run.path}: trajectory {settings.trajectory}, {plan.t.size} knots at {config.knot_rate_hz} Hz")
    for line in describe(result, label):
        print(line)
    print(f"the nominal plant {params.label}'s floor: {nominal.maer:.3f} % (what learn predicted before ITN 0)")
    print(
        f"solved in {result.seconds:.1f} s ({result.iterations} steps; real-valued codes {result.continuous_maer:.3f} %)"
    )
    if args.out is not None:
        print(f"table written to {args.out}")
    return 0


def _open_run(path: Path):
    """A learn run's settings, robot, nominal plant, gait and frozen trajectory, read without locking it."""
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.learn import LearnSettings
    from host_ilc.lab.rundir import RunDir
    from host_ilc.robot import gait as gaits
    from host_ilc.robot.params import DEAParams

    run = RunDir.open(path)
    try:
        settings = LearnSettings(**run.meta["settings"])
    except (KeyError, TypeError) as exc:
        raise PlanError(f"{run.path}/run.json: not a learn run this host-ilc reads ({exc})") from None
    config = RobotConfig.from_toml(run.path / "robot.toml")
    params = DEAParams.from_toml(run.path / "plant.toml")
    gait = gaits.load(run.path / "gait.toml")
    return run, settings, config, params, gait, run.trajectory()
