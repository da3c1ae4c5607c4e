"""Benchmark: trials to accuracy under plant mismatch and measurement noise (learning issue, item 5).

Setting: the default simulated robot is the nominal model the laws know;
each of 20 seeds draws a true robot with every parameter scaled by
U[0.7, 1.3] (``--mismatch 0.3``) and adds N(0, 0.005 cm) noise to every
displacement sample (``--noise 0.005``).  Linear virtual-input model (the
paper's simulation model), dt = 0.01 s, trajectories S and M.

Per law: trials to MAER < 2 % (median and worst over the seeds, counting
every trial played including the first; "never" if not reached in 11
trials), MAER of the 10th trial (median, worst), and the share of seeds
whose true MAER fell on every one of the first 5 trials, and on every trial
until it first fell below 2 % (after that, noise makes the maximum wander at
the floor).  MAER is
computed from the robot's true displacement (the simulation knows it); with
0.005 cm noise the measured MAER of any law is dominated by the noise.
The noise floor is measured by the best law with no mismatch.

Run:  python bench/learning.py [--seeds 20] [--model linear|voltage]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from host_ilc.learning.laws import make_law
from host_ilc.learning.robustness import draw_mismatch
from host_ilc.learning.simulate import simulate
from host_ilc.robot.params import DEAParams
from host_ilc.robot.trajectory import builtin

LAWS = [
    ("d2 γ=0.05 (paper)", dict(name="d2", gain=0.05)),
    ("p γ=1000, Q 1 Hz", dict(name="p", gain=1000.0, q_cutoff_hz=1.0)),
    ("pd γ=1000, Td 0.1 s, Q 1 Hz", dict(name="pd", gain=1000.0, q_cutoff_hz=1.0)),
    ("gradient γ=1", dict(name="gradient", gain=1.0)),
    ("inverse γ=0.5, Q 1 Hz", dict(name="inverse", gain=0.5, q_cutoff_hz=1.0)),
    ("norm-optimal s=1e-3, Q 1 Hz", dict(name="norm-optimal", gain=1.0, q_cutoff_hz=1.0)),
    ("adaptive (default)", dict(name="adaptive", gain=None)),
]
TRIALS = 11  # iterations 0..10


def run(law_kw, traj, seed, mismatch, noise, model, nominal, dt=0.01):
    t, y_d = builtin(traj).sample(dt)
    rng = np.random.default_rng(seed)
    truth = draw_mismatch(nominal, mismatch, rng) if mismatch else None
    kw = dict(law_kw)
    law = make_law(kw.pop("name"), kw.pop("gain"), dt, nominal, **kw)
    res = simulate(nominal, law, t, y_d, TRIALS - 1, model=model, true_params=truth, noise_cm=noise, rng=rng)
    return [it.maer for it in res.iterations]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--model", choices=("linear", "voltage"), default="linear")
    parser.add_argument("--mismatch", type=float, default=0.3)
    parser.add_argument("--noise", type=float, default=0.005)
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    print(
        f"{args.model} model, mismatch ±{args.mismatch:g}, noise {args.noise} cm, {args.seeds} seeds, {TRIALS} trials"
    )
    header = (
        f"{'law':<30} {'traj':<4} {'trials to <2% med/worst':>24} {'MAER@10 med/worst %':>22} "
        f"{'monotonic 5':>12} {'monotonic to 2%':>16}"
    )
    print(header)
    print("-" * len(header))
    for label, kw in LAWS:
        for traj in ("S", "M"):
            to_target, at10, mono, mono_target = [], [], 0, 0
            for seed in range(args.seeds):
                maer = run(kw, traj, seed, args.mismatch, args.noise, args.model, nominal)
                hit = next((k + 1 for k, v in enumerate(maer) if v < 2.0), None)
                to_target.append(hit)
                at10.append(maer[9])
                mono += all(b < a for a, b in zip(maer[:4], maer[1:5], strict=True))
                stop = hit if hit is not None else len(maer)
                mono_target += all(b < a for a, b in zip(maer[: stop - 1], maer[1:stop], strict=True))
            reached = [v for v in to_target if v is not None]
            med = statistics.median_low([v if v is not None else 10**6 for v in to_target])
            med_s = "never" if med >= 10**6 else f"{med:g}"
            worst_s = "never" if len(reached) < len(to_target) else f"{max(reached)}"
            print(
                f"{label:<30} {traj:<4} {med_s + ' / ' + worst_s:>24} "
                f"{statistics.median(at10):>10.2f} / {max(at10):<9.2f} {mono:>9}/{args.seeds} {mono_target:>13}/{args.seeds}"
            )
    floor = []
    for traj in ("S", "M"):
        for seed in range(args.seeds):
            floor.append(
                (traj, run(dict(name="adaptive", gain=None), traj, seed, 0.0, args.noise, args.model, nominal)[9])
            )
    for traj in ("S", "M"):
        vals = [v for tr, v in floor if tr == traj]
        print(
            f"noise floor (adaptive, no mismatch, noise {args.noise} cm), {traj}: MAER@10 median {statistics.median(vals):.2f} %, worst {max(vals):.2f} %"
        )


if __name__ == "__main__":
    main()
