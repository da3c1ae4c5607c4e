"""``host-ilc simulate``: learn a trajectory trial by trial on the simulated robot."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from host_ilc.cli.argtypes import output_dir
from host_ilc.cli.common import (
    EPILOG,
    add_trajectory_and_law,
    iteration_list,
    law_from_args,
    nonnegative_float,
    positive_float,
    positive_int,
    trial_grid,
)
from host_ilc.errors import HostILCError

TABLE2_ITERATIONS = (5, 10, 15, 20, 30, 50)


def register(sub) -> None:
    from host_ilc.learning.simulate import MODELS

    sim = sub.add_parser(
        "simulate",
        description=(
            "Run iterations 0..N of a learning law on the simulated robot and print a Table-2-style MAER row. "
            "Iteration 0 plays u0 = 0 (the paper's zeroth iteration)."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_trajectory_and_law(sim)
    sim.add_argument(
        "--iterations", type=positive_int, required=True, metavar="N", help="learning iterations N after the zeroth"
    )
    sim.add_argument(
        "--model",
        choices=MODELS,
        default="linear",
        help="linear: the paper's virtual-input model (eq. 13); voltage: the nonlinear voltage-driven plant "
        "with eq. 16 (needs a plant that can be driven with voltage, e.g. the default preset). Default: linear",
    )
    sim.add_argument(
        "--mismatch",
        type=float,
        default=0.0,
        metavar="F",
        help="true robot: every parameter scaled by U[1-F, 1+F] (default 0)",
    )
    sim.add_argument(
        "--robot",
        default=None,
        metavar="SPEC",
        help="play every trial on this simulated robot (--model voltage; docs/robots.md): module:Class (called as "
        "Class(params=..., seed=...)) or a robot file with a [dynamics] table, e.g. examples/robots/drift.toml; its "
        "state goes on from trial to trial; its plant is its file's, else --plant's (or the --mismatch draw), and "
        "--plant stays the learner's model (default: none, the plant itself, from rest every trial)",
    )
    sim.add_argument(
        "--rest",
        type=nonnegative_float,
        default=None,
        metavar="S",
        help="seconds the --robot rests at 0 V between one trial's end and the next one's start, s (needs "
        "--robot; default 0: back to back)",
    )
    sim.add_argument(
        "--noise",
        type=float,
        default=0.0,
        metavar="CM",
        help="displacement measurement noise, standard deviation, cm (default 0)",
    )
    sim.add_argument(
        "--seed", type=int, default=0, metavar="N", help="seed of the mismatch draw and the noise (default 0)"
    )
    sim.add_argument(
        "--target-maer",
        type=positive_float,
        default=None,
        metavar="P",
        help="stop once the MAER is below P percent (default: run every iteration)",
    )
    sim.add_argument(
        "--slew",
        type=positive_float,
        default=None,
        metavar="KV_PER_S",
        help="voltage slew-rate limit, kV/s (voltage model; default: none)",
    )
    sim.add_argument(
        "--dead-band",
        action="store_true",
        help="project voltages between 0 and v_min onto the nearer of the two (voltage model)",
    )
    sim.add_argument(
        "--out",
        type=output_dir("--out"),
        default=None,
        metavar="DIR",
        help="write per-iteration CSV, summary.json and figures here (default: write nothing)",
    )
    sim.add_argument(
        "--show",
        type=iteration_list,
        default=None,
        metavar="ITNS",
        help="iterations drawn in the tracking figure, e.g. 1,5,10 (default: 1,5,10,20,50 up to N)",
    )
    sim.add_argument("--no-plot", action="store_true", help="write no figures (they need matplotlib)")
    sim.add_argument(
        "--force",
        action="store_true",
        help="simulate a trajectory whose predicted floor (--model voltage) is above 50 %% MAER (refused by default)",
    )
    sim.set_defaults(func=cmd_simulate)


def default_shown(n: int) -> list[int]:
    return [k for k in (1, 5, 10, 20, 50) if k <= n] or [n]


def table_row(maer: list[float]) -> dict[str, float]:
    """MAER (percent) at Table 2's iterations that were run."""
    return {str(k): maer[k - 1] for k in TABLE2_ITERATIONS if k <= len(maer)}


def cmd_simulate(args) -> int:
    import numpy as np

    from host_ilc.cli.progress import ProgressLine
    from host_ilc.learning.constraints import VoltageLimits
    from host_ilc.learning.robustness import draw_mismatch
    from host_ilc.learning.simulate import simulate
    from host_ilc.robot.dynamics import load_dynamics
    from host_ilc.robot.params import DEAParams

    params = DEAParams.load(args.plant)
    if args.law == "model-update":
        if args.model != "voltage":
            raise HostILCError(
                "--law model-update plans the device's lookup table on the voltage-driven plant: add --model voltage"
            )
        args.dt = 1.0 / 25  # it plays its tables as the device does: on the 25 Hz knots
        args.domain = "v2"
    traj, t, y_d = trial_grid(args)
    law = law_from_args(args, params)
    if args.model == "voltage":
        params.check_voltage_drive()
    elif args.domain != "u":
        raise HostILCError(
            f"--domain {args.domain} needs --model voltage (the linear model's input is the virtual acceleration u)"
        )
    if args.noise < 0:
        raise HostILCError(f"--noise {args.noise} must be ≥ 0 (cm)")
    if args.robot is not None and args.model != "voltage":
        raise HostILCError("--robot plays voltages on a simulated robot: add --model voltage")
    if args.rest is not None and args.robot is None:
        raise HostILCError("--rest is the --robot's rest between trials: add --robot (the plant rests for ever)")
    rng = np.random.default_rng(args.seed)
    truth = draw_mismatch(params, args.mismatch, rng) if args.mismatch else None
    # the simulated robot: on its file's plant, else on the true one (the nominal plant or its --mismatch draw)
    robot = None if args.robot is None else load_dynamics(args.robot, truth or params, seed=args.seed)
    shown = args.show or default_shown(args.iterations)
    keep = None if args.out is not None else (lambda k: k in shown)
    floors = _floors(args, traj, params, truth) if args.model == "voltage" else None
    if floors and not args.json:
        for line in floors["lines"]:
            print(line)
    progress = ProgressLine(args.iterations, enabled=None if not args.json else False)
    result = simulate(
        params,
        law,
        t,
        y_d,
        args.iterations,
        model=args.model,
        keep=keep,
        progress=progress,
        true_params=truth,
        noise_cm=args.noise,
        rng=rng,
        target_maer=args.target_maer,
        limits=(
            VoltageLimits(params.v_max, params.v_min if args.dead_band else 0.0, args.slew)
            if (args.slew or args.dead_band)
            else None
        ),
        robot=robot,
        rest_s=args.rest or 0.0,
    )
    progress.close()
    maer = result.maer
    row = table_row(maer)
    summary = {
        "trajectory": traj.name,
        "law": law.name,
        "gain": law.gain,
        "model": args.model,
        "plant": params.label,
        "dt": args.dt,
        "duration": traj.duration,
        "iterations": args.iterations,
        "iterations_run": len(maer),
        "maer_iteration0": result.iterations[0].maer,
        "maer": maer,
        "maer_measured": [it.maer_measured for it in result.iterations if it.index >= 1],
        "mismatch": args.mismatch,
        "noise_cm": args.noise,
        "robot": args.robot,
        "rest_s": (args.rest or 0.0) if args.robot is not None else None,
        "seed": args.seed,
        "table2": row,
        "out": str(args.out) if args.out is not None else None,
    }
    if floors:
        summary["floor_maer_nominal"] = floors["nominal"]
        summary["floor_maer_true"] = floors["true"]
        summary["final_over_floor"] = maer[-1] / floors["true"] if floors["true"] else None
    if args.target_maer is not None:
        summary["trials_to_target"] = result.trials_to_target
    if len(maer) < args.iterations and result.trials_to_target is None:
        summary["stopped"] = f"the error became non-finite at iteration {len(maer)}; the law diverged"
    if args.out is not None:
        _write_simulation(args, result, summary, shown)
    if args.json:
        print(json.dumps(summary))
    else:
        robot_text = f"plant {params.label}" + (
            f" (true robot: ±{args.mismatch:g} draw, seed {args.seed})" if args.mismatch else ""
        )
        noise = f", noise {args.noise:g} cm" if args.noise else ""
        if args.robot is not None:
            robot_text += f", simulated robot {args.robot} (rest {args.rest or 0.0:g} s)"
        print(
            f"{law.name} law, gain {law.gain:g}, trajectory {traj.name}, {args.model} model, {robot_text}{noise}, dt {args.dt:g} s"
        )
        if len(maer) <= 20:
            print("MAER % by ITN: " + "  ".join(f"{it.maer:.2f}" for it in result.iterations))
        if row:
            print("ITN    " + "".join(f"{k:>10}" for k in row))
            print("MAER % " + "".join(f"{v:>10.2f}" for v in row.values()))
        print(f"final MAER after {len(maer)} iterations: {maer[-1]:.3f} %")
        if floors and summary["final_over_floor"] is not None:
            print(f"final / floor of the simulated robot: {summary['final_over_floor']:.2f}×")
        if "stopped" in summary:
            print(summary["stopped"])
        if args.out is not None:
            print(f"wrote {args.out}")
    return 0


def _write_simulation(args, result, summary, shown) -> None:
    from host_ilc.atomic import write_csv, write_text

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for it in result.iterations:
        cols = {"t": result.t, "y_d": result.y_d, "u": it.u, "y": it.y, "e": it.e}
        if it.volts is not None:
            cols["volts"] = it.volts
        write_csv(out / f"iteration_{it.index:03d}.csv", cols)
    write_text(
        out / "maer.csv",
        "iteration,maer_percent\n" + "".join(f"{it.index},{it.maer:.10g}\n" for it in result.iterations),
    )
    if not args.no_plot:
        from host_ilc.lab.plotting import plot_maer, plot_tracking

        title = f"{summary['trajectory']}: {summary['law']} γ={summary['gain']:g}, {summary['model']} model"
        plot_tracking(result, shown, out / "tracking.png", title)
        plot_maer(result, out / "maer.png", title)
        summary["figures"] = ["tracking.png", "maer.png"]
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")


def _floors(args, traj, params, truth) -> dict:
    """The predicted floor on the nominal plant (what a lab knows before trial 1) and, in a simulation, the
    simulated robot's own, both on the device's 25 Hz knots; with lines that say why."""
    from host_ilc.lab.reach import check_reach, playback_for, predict_floor
    from host_ilc.learning.best_input import describe

    pb = playback_for(None, params)
    _t, y_k = traj.sample(1.0 / pb.knot_rate_hz)
    nominal = predict_floor(params, y_k, pb)
    check_reach(nominal, traj.name, params.label, args.force)
    lines = describe(nominal, params.label)
    true = nominal
    if args.robot is not None:
        lines.append(f"the simulated robot ({args.robot}) is outside the model: its own floor is not predicted")
        return {"nominal": nominal.maer, "true": None, "lines": lines}
    if truth is not None:
        true = predict_floor(truth, y_k, playback_for(None, truth))
        lines.append(f"the simulated robot's own floor: {true.maer:.3f} % (its draw differs from the nominal plant)")
    return {"nominal": nominal.maer, "true": true.maer, "lines": lines}
