"""What the commands share: argument types, the trajectory-and-law options, the epilog, signal handling.

Standard library only at import time, like every module of :mod:`host_ilc.cli`: ``host-ilc --version`` and
``host-ilc --help`` load it and must not pay for numpy, scipy or matplotlib. What a command needs from the
library is imported where it is used.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

EPILOG = """\
units: time s, displacement cm, voltage kV, force N, mass kg (see host_ilc.robot.units).
docs: README.md, docs/model.md (the model and the default robot), docs/reproduction.md.
"""


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return value


def nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} must be zero or a positive number")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def iteration_list(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be comma-separated iteration numbers, e.g. 1,5,10,50"
        ) from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must list iteration numbers ≥ 0")
    return values


#: Why simulate and analyze default to another law and domain than learn (in both commands' --law/--domain help).
WHY_NOT_LEARNS_DEFAULTS = (
    "adaptive in u is the default here because the linear virtual-input model (eq. 13; simulate's default --model "
    "linear, the model analyze works on) is driven by u; learn defaults to norm-optimal in v2 because the real "
    "robot is voltage-driven with noise; see bench/learn_voltage.py"
)


def add_trajectory_and_law(p: argparse.ArgumentParser) -> None:
    """The options `simulate` and `analyze` share: trajectory, law and its settings, plant, grid, --json."""
    from host_ilc.learning.names import LAW_NAMES
    from host_ilc.robot.params import PRESETS

    p.add_argument(
        "--trajectory",
        required=True,
        metavar="{S,M,PATH.csv}",
        help="reference: the paper's S (eq. 28, 20 s) or M (eq. 29, 40 s), or a CSV file with header 't,y' (s, cm)",
    )
    p.add_argument(
        "--law",
        default="adaptive",
        choices=LAW_NAMES,
        help="learning law: adaptive (the default: norm-optimal with the nominal gain corrected every trial; the "
        "most robust in bench/learning.py), d2 (the paper's eq. 17), p, pd, inverse, gradient, norm-optimal. "
        + WHY_NOT_LEARNS_DEFAULTS,
    )
    p.add_argument(
        "--gain",
        type=positive_float,
        default=None,
        metavar="G",
        help="learning gain (default per law: d2 0.05 as in the paper, adaptive 0.5, model-based 1)",
    )
    p.add_argument(
        "--q-cutoff",
        type=positive_float,
        default=None,
        metavar="HZ",
        help="zero-phase Q-filter cutoff for p, pd and model-based laws, Hz (default: 1 for adaptive, no filter "
        "for the others)",
    )
    p.add_argument(
        "--s-rel",
        type=float,
        default=1e-3,
        metavar="W",
        help="norm-optimal/adaptive input-change weight relative to (m/k)² (default 1e-3)",
    )
    p.add_argument(
        "--r-rel",
        type=float,
        default=0.0,
        metavar="W",
        help="norm-optimal input weight relative to (m/k)² (default 0)",
    )
    p.add_argument(
        "--domain",
        choices=("u", "v2", "v"),
        default="u",
        help="what the law learns: u, the virtual acceleration (voltage by eq. 16; the default); v2, the squared "
        "voltage; v, the voltage (v2 and v need simulate --model voltage). " + WHY_NOT_LEARNS_DEFAULTS,
    )
    p.add_argument(
        "--plant",
        default="default",
        metavar="{" + ",".join(PRESETS) + ",PATH.toml}",
        help="plant parameters: a preset or a TOML file (default: default; 'host-ilc plant show' prints one)",
    )
    p.add_argument(
        "--dt",
        type=positive_float,
        default=0.01,
        metavar="S",
        help="sample time of the trial grid in s (default: 0.01)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="trial length in s (default: 20 for S, 40 for M, the file's end for CSV)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def add_rest_options(p: argparse.ArgumentParser) -> None:
    """``--rest`` between trials, and ``--settle-tol`` and ``--settle-timeout``: the robot at rest near zero
    before each trial (:mod:`host_ilc.lab.settle`)."""
    p.add_argument(
        "--rest",
        type=nonnegative_float,
        default=None,
        metavar="S",
        help="rest between trials, s (creep recovery; default 0)",
    )
    p.add_argument(
        "--settle-tol",
        type=nonnegative_float,
        default=None,
        metavar="CM",
        help="before each trial the robot must be at rest within this many cm of zero: with a live source (sim) "
        "learn waits for it (up to --settle-timeout); a trial whose frames before knot 0 sit further off is refused "
        "and played again, nothing learned from it (default 0.003 cm; 0: no check)",
    )
    p.add_argument(
        "--settle-timeout",
        type=nonnegative_float,
        default=None,
        metavar="S",
        help="the longest wait for the robot to settle before a trial, s (default 60)",
    )


def trial_grid(args):
    """The trajectory named by ``--trajectory``/``--duration`` and its samples on the ``--dt`` grid (s, cm)."""
    from host_ilc.robot.trajectory import load as load_trajectory

    traj = load_trajectory(args.trajectory, duration=args.duration)
    t, y_d = traj.sample(args.dt)
    return traj, t, y_d


def law_from_args(args, params):
    """The learning law the common options describe, for the nominal plant ``params``."""
    from host_ilc.learning.laws import make_law

    return make_law(
        args.law,
        args.gain,
        args.dt,
        params,
        q_cutoff_hz=args.q_cutoff,
        s_rel=args.s_rel,
        r_rel=args.r_rel,
        domain=args.domain,
    )


def with_dt(args, dt):
    copy = argparse.Namespace(**vars(args))
    copy.dt = dt
    return copy


class signals_interrupt:
    """While a device is driven, SIGTERM and SIGHUP (kill, a closed terminal) act like Ctrl-C: the trial is
    aborted at once (output 0, feet off) instead of waiting for the firmware's host-silence timeout."""

    SIGNALS = ("SIGTERM", "SIGHUP")

    def __enter__(self):
        import signal

        def interrupt(signum, _frame):
            raise KeyboardInterrupt(f"signal {signum}")

        self._old = {}
        for name in self.SIGNALS:
            sig = getattr(signal, name, None)
            if sig is not None:
                self._old[sig] = signal.signal(sig, interrupt)
        return self

    def __exit__(self, *exc):
        import signal

        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def short_port(port: str | None, width: int = 34) -> str:
    """A port for one line: ``sim://?config=…/robot.toml&…``, or ``sim://?…`` if that is still too long."""
    if port is None:
        return "?"
    scheme, sep, rest = port.partition("?")
    candidates = [port]
    if sep:
        key, eq, value = rest.split("&")[0].partition("=")
        if eq and "/" in value:
            value = "…/" + Path(value).name
        candidates += [f"{scheme}?{key}{eq}{value}" + ("&…" if "&" in rest else ""), f"{scheme}?…"]
    return next((c for c in candidates if len(c) <= width), shorten(port, width))


def shorten(text: str, width: int) -> str:
    return text if len(text) <= width else "…" + text[-(width - 1) :]


def add_accept_measurement_option(parser) -> None:
    """``learn --accept-measurement``: learn from what the plausibility check refuses (:mod:`host_ilc.lab.plausible`)."""
    parser.add_argument(
        "--accept-measurement",
        action="store_true",
        help="learn from a measurement the plausibility check refuses as not the DEA's displacement (a sign, a "
        "scale or a point that looks wrong; see the refusal): only when you know it is the DEA's after all, e.g. "
        "with --resume after a refusal (default: refuse it and stop)",
    )


def add_first_trial_option(parser) -> None:
    """``learn --first-trial``: how ITN 0's table is chosen (:func:`host_ilc.lab.learn.first_trial_for`)."""
    parser.add_argument(
        "--first-trial",
        choices=("auto", "probe", "optimum", "zero"),
        default=None,
        help="how ITN 0's table is chosen. probe: a 20 s probe trial (a sweep around 3 kV, then 6 s at 0 V; feet "
        "off) identifies the robot first (saved in RUN_DIR/probe) and ITN 0 plays the best table on it; optimum: "
        "the best table on --plant (the predicted floor's); zero: 0 V at every knot, as the paper starts (not for "
        "model-update and adaptive, which start from their plant's best table). "
        "auto (default): probe for the model-update law on a preset plant (not your robot's), optimum for it on a "
        "plant file (identify's identified.toml) and for adaptive, zero for the other laws",
    )
