"""Benchmark: the plausibility check (host_ilc.lab.plausible) on robots that are not host-ilc's model.

``learn`` refuses a trial whose measurement is off the nominal model's prediction for the table played by
more than the band (0.2× to 5×).  The prediction is the nominal plant's, so the band must hold every robot a
lab could have: this plays learn's default law (model-update) for ITN 0 to 8 on host-ilc's own model and on
every robot of ``examples/robots/`` (hysteresis, softening, drift, variation, carried creep, a fourth creep
element, the amplifier chain; ``docs/robots.md``), on S and M, trials back to back, 0.002 cm of camera noise,
and prints the least-squares scale of each trial's measurement against the prediction (its least and
largest over the trials) and how many trials the check refused (the goal: none).

Then it shows each refusal's message on the measurements a wrong set-up gives of one such trial: a position
not zeroed (+20 cm), millimetres read as centimetres (10×), a marker that sees a sixth of the stroke, an axis
of the wrong sign, a NaN.

Run:  python bench/plausible_scale.py [--itns 8]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from host_ilc.lab.plausible import SCALE_BAND, implausible
from host_ilc.learning.laws import make_law
from host_ilc.robot.dynamics import ModelDynamics, load_dynamics
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback
from host_ilc.robot.trajectory import builtin

ROOT = Path(__file__).resolve().parents[1]
DT = 0.04
NOISE_CM = 0.002


def robots(nominal: DEAParams, seed: int) -> dict:
    out = {"host-ilc's model": ModelDynamics(nominal)}
    for path in sorted((ROOT / "examples" / "robots").glob("*.toml")):
        out[path.stem] = load_dynamics(str(path), nominal, seed)
    return out


def scales(robot, y_d: np.ndarray, itns: int, seed: int) -> tuple[list[float], int, dict]:
    """The scale of every trial's measurement against the nominal prediction, the refusals, the last trial."""
    nominal = DEAParams.preset("default")
    pb = Playback.default(nominal.v_max)
    law = make_law("model-update", None, DT, nominal, playback=pb)
    rng = np.random.default_rng(1000 + seed)
    init = getattr(law, "initial_input", None)
    u = init(y_d) if init is not None else np.zeros_like(y_d)
    state, rest = robot.initial_state(), math.inf
    found, refused, last = [], 0, {}
    for _k in range(itns + 1):
        codes = pb.codes_of(np.sqrt(np.clip(u, 0.0, pb.v_top**2)))
        pre = robot.rest_displacement(state, 0.0) if rest == 0.0 else 0.0
        x_slots, state = robot.trial(pb.slots(codes) * pb.kv_per_code, pb.dt_out, rest, state)
        rest = 0.0
        y = pb.at_knots(x_slots) + NOISE_CM * rng.standard_normal(y_d.size)
        predicted = pb.at_knots(pb.play(pb.plant(nominal), codes).x)
        found.append(float(np.dot(y, predicted) / np.dot(predicted, predicted)))
        refused += implausible(y, DT, predicted, pre) is not None
        last = {"y": y, "predicted": predicted}
        u = law.update(u, y_d - y)
    return found, refused, last


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--itns", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    nominal = DEAParams.preset("default")
    lo, hi = SCALE_BAND
    print(f"measured / predicted scale over ITN 0-{args.itns} (model-update, back to back), band {lo:g}-{hi:g}x")
    print(f"{'robot':<18} {'traj':<4} {'least':>7} {'largest':>8} {'refused':>8}")
    sample = None
    total = 0
    for traj in ("S", "M"):
        y_d = builtin(traj).sample(DT)[1]
        for name, robot in robots(nominal, args.seed).items():
            found, refused, last = scales(robot, y_d, args.itns, args.seed)
            total += refused
            print(f"{name:<18} {traj:<4} {min(found):7.3f} {max(found):8.3f} {refused:>4}/{len(found)}")
            if name == "hysteresis" and traj == "S":
                sample = last
    print(f"refused in all: {total} (goal: 0)")
    y, p = sample["y"], sample["predicted"]
    bad = y.copy()
    bad[100] = math.nan
    cases = {
        "a position, not zeroed (+20 cm)": (y + 20.0, 20.0),
        "mm read as cm (10x)": (10.0 * y, 0.0),
        "a sixth of the stroke (a holding foot's marker)": (y / 6.0, 0.0),
        "an axis of the wrong sign": (-y, 0.0),
        "a NaN at knot 100": (bad, 0.0),
    }
    print("\nthe refusals on the hysteresis robot's last S trial, measured wrong:")
    for what, (meas, pre) in cases.items():
        print(f"- {what}:\n  {implausible(meas, DT, p, pre)}")


if __name__ == "__main__":
    main()
