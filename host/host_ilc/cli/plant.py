"""``host-ilc plant show|check``: print a preset or plant file as TOML, or validate one."""

from __future__ import annotations

import json
import math
import sys

from host_ilc.errors import HostILCError


def register(sub) -> None:
    from host_ilc.robot.params import PRESETS

    plant = sub.add_parser(
        "plant",
        description="Plant parameter files (the DEA model's m, zeta, k, alpha, beta and creep elements; "
        "docs/model.md). show: print a preset or file as TOML, a starting point for your robot; check: validate "
        "one and report its time constants, static gain and whether it can be driven with voltage.",
    )
    plant_sub = plant.add_subparsers(dest="plant_command", metavar="ACTION")
    plant_sub.required = True
    show = plant_sub.add_parser("show", help="print a preset or file as TOML (a starting point for your robot)")
    show.add_argument("plant", metavar="{" + ",".join(PRESETS) + ",PATH.toml}", help="a preset or a plant TOML file")
    show.set_defaults(func=cmd_plant_show)
    check = plant_sub.add_parser("check", help="validate a plant file and report its time constants and voltage range")
    check.add_argument("plant", metavar="{" + ",".join(PRESETS) + ",PATH.toml}", help="a preset or a plant TOML file")
    check.add_argument("--json", action="store_true", help="print the report as one JSON object")
    check.set_defaults(func=cmd_plant_check)


def cmd_plant_show(args) -> int:
    from host_ilc.robot.params import PRESETS, DEAParams, preset_text

    if args.plant in PRESETS:
        sys.stdout.write(preset_text(args.plant))
    else:
        sys.stdout.write(DEAParams.from_toml(args.plant).to_toml())
    return 0


def cmd_plant_check(args) -> int:
    from host_ilc.robot.model import StateSpace
    from host_ilc.robot.params import DEAParams

    params = DEAParams.load(args.plant)
    taus = params.time_constants()
    try:
        params.check_voltage_drive()
        drive = None
    except HostILCError as exc:
        drive = str(exc)
    ss = StateSpace.from_params(params)
    info = {
        "plant": params.label,
        "time_constants_s": list(taus),
        "static_gain_s2": ss.static_gain(),
        "pull_in_kV": params.pull_in_voltage(),
        "voltage_drive": "ok" if drive is None else drive,
    }
    if args.json:
        print(json.dumps({k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf") for k, v in info.items()}))
        return 0
    print(f"{params.label}: valid")
    print("  creep time constants c_h/k_h: " + ", ".join(f"{tau:.4g} s" for tau in taus))
    print(f"  static gain from u to x (m/k): {info['static_gain_s2']:.4g} s^2")
    print(f"  voltage drive in [{params.v_min:g}, {params.v_max:g}] kV: " + ("ok" if drive is None else "NOT POSSIBLE"))
    if drive is not None:
        print("  " + drive)
    return 0
