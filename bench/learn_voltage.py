"""Benchmark: learning laws on the voltage-driven robot at the knot grid, with measurement noise.

What ``host-ilc learn`` faces: the nonlinear voltage plant (:mod:`host_ilc.robot.plant`),
the LUT's knot grid (dt = 0.04 s at 25 Hz), motion-capture noise N(0, σ), and
a true robot that differs from the nominal model (every parameter scaled by
U[0.8, 1.2], one draw per seed; seed 0 is the nominal robot).  Trajectory S.
Per law: the true MAER (%) of ITN 0..N for each seed, and the worst over the
seeds at the last ITN.  This chose learn's default (norm-optimal, gain 0.7,
1 Hz Q-filter, v2 domain).

Run:  python bench/learn_voltage.py [--seeds 5] [--noise 0.005] [--trials 12]
"""

from __future__ import annotations

import argparse

import numpy as np

from host_ilc.learning.laws import make_law
from host_ilc.learning.robustness import draw_mismatch
from host_ilc.learning.simulate import simulate
from host_ilc.robot.params import DEAParams
from host_ilc.robot.trajectory import builtin

CANDIDATES = [
    ("norm-optimal", 0.5, None, "v2"),
    ("norm-optimal", 0.7, None, "v2"),
    ("norm-optimal", 0.7, 1.0, "v2"),
    ("norm-optimal", 1.0, None, "v2"),
    ("norm-optimal", 1.0, 1.0, "v2"),
    ("adaptive", None, None, "v2"),
    ("adaptive", None, None, "u"),
    ("p", 1000.0, None, "u"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--noise", type=float, default=0.005, help="measurement noise σ, cm")
    parser.add_argument("--mismatch", type=float, default=0.2)
    parser.add_argument("--trials", type=int, default=12, help="trials played (ITN 0..trials-1)")
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    dt = 0.04
    t, y_d = builtin("S").sample(dt)
    for name, gain, q, domain in CANDIDATES:
        print(f"{name} gain {gain} Q {q} Hz, {domain} domain")
        last = []
        for seed in range(args.seeds):
            rng = np.random.default_rng(seed)
            truth = draw_mismatch(nominal, args.mismatch, rng) if seed else None
            law = make_law(name, gain, dt, nominal, q_cutoff_hz=q, domain=domain)
            res = simulate(nominal, law, t, y_d, args.trials - 1, model="voltage", true_params=truth,
                           noise_cm=args.noise, rng=rng)  # fmt: skip
            maer = [it.maer for it in res.iterations]
            last.append(maer[-1])
            print("   " + " ".join(f"{m:6.1f}" for m in maer))
        print(f"   worst MAER at ITN {args.trials - 1}: {max(last):.1f} %")


if __name__ == "__main__":
    main()
