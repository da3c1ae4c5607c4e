"""``host-ilc plan``: the best LUT for a trajectory on a plant, before any trial: the floor, and what limits it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_ilc.cli.common import positive_float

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
    p.add_argument("--trajectory", required=True, metavar="{S,M,PATH.csv}", help="reference: S, M or a 't,y' CSV")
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
        type=Path,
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
        from host_ilc.atomic import write_text

        rows = ["t_s,code,kV,x_cm,y_d_cm"] + [
            f"{ti:.6g},{int(c)},{v:.6f},{x:.9g},{y:.9g}"
            for ti, c, v, x, y in zip(t, result.codes, result.volts, result.x, y_d, strict=True)
        ]
        write_text(args.out, "\n".join(rows) + "\n")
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
