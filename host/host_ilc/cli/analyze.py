"""``host-ilc analyze``: predict whether a law converges on a plant before any trial is run."""

from __future__ import annotations

import argparse
import json

from host_ilc.cli.common import EPILOG, add_trajectory_and_law, law_from_args, trial_grid, with_dt
from host_ilc.errors import HostILCError


def register(sub) -> None:
    ana = sub.add_parser(
        "analyze",
        description=(
            "Analyse the lifted iteration matrix T = I - G L of a law on the sampled linear plant for the "
            "trajectory's trial length, and say in plain words whether the error will decrease monotonically, "
            "only eventually, or grow."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_trajectory_and_law(ana)
    ana.set_defaults(func=cmd_analyze)


def cmd_analyze(args) -> int:
    from host_ilc.learning.analysis import analyze, robustness
    from host_ilc.robot.model import StateSpace
    from host_ilc.robot.params import DEAParams

    params = DEAParams.load(args.plant)
    traj, t, _ = trial_grid(args)
    if args.domain != "u":
        raise HostILCError(
            f"analyze works on the linear model, whose input is the virtual acceleration u; --domain {args.domain} "
            "laws are linearised differently for the voltage plant and cannot be analysed here yet"
        )
    law = law_from_args(args, params)
    model = StateSpace.from_params(params).discretize(args.dt)
    toeplitz = hasattr(law, "learning_column") and getattr(law, "q_cutoff_hz", None) is None
    report = analyze(law, model, samples=t.size - 1) if toeplitz else None
    robust = robustness(lambda dt: law_from_args(with_dt(args, dt), params), params, traj.duration, args.dt)
    if args.json:
        data = report.to_dict() if report is not None else {"law": law.name, "gain": law.gain, "dt": args.dt}
        data.update(trajectory=traj.name, plant=params.label, robustness=robust)
        print(json.dumps(data))
        return 0
    print(f"{law.name} law, gain {law.gain:g} on plant {params.label}, dt {args.dt:g} s, trajectory {traj.name}")
    if report is not None:
        print(f"  samples per trial:             {report.samples}")
        print(f"  diagonal of T (1 - l0*h1):     {report.diagonal:.6g}")
        print(f"  spectral radius rho(T):        {report.spectral_radius:.6g}")
        print(f"  induced 2-norm ||T||_2:        {report.norm_2:.6g}")
        print(f"  frequency test max|T(e^jw)|:   {report.freq_max:.6g} at {report.freq_max_hz:.4g} Hz")
        print(f"  |T| at fundamental {report.fundamental_hz:.4g} Hz:    {report.factor_at_fundamental:.9g}")
        print(f"verdict: {report.verdict}")
        print(report.explanation)
    band = f" in the Q-filter's pass band (< {robust['band_hz']:g} Hz)" if robust["band_hz"] else ""
    print(
        f"robustness (lifted, {robust['samples']} samples at dt {robust['dt']:.4g} s){band}: ||I - G L||_2 = "
        f"{robust['norm_2']:.4g}, monotonic margin {robust['monotonic_margin']:+.4g}"
    )
    if robust["monotonic_margin"] <= 0:
        print("  not monotonic even on the nominal model: no mismatch is tolerated in the monotonic sense")
    else:
        print("  the error still decreases monotonically when every parameter of a group changes together by:")
        for group, lim in robust["tolerated_mismatch"].items():
            print(
                f"    {group:<14} -{100 * lim['decrease']:.0f} % .. +{100 * lim['increase']:.0f} %  (search limit 90 %)"
            )
    return 0
