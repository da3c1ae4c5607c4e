"""Benchmark: the best-input solver (``host-ilc plan``) against a slow reference search, on one core.

For each trajectory (the paper's S and M, and this bench's ``bump`` and ``stairs``, as in
bench/learn_model_update.py) and plant (the default, and a ±20 % draw, seed 1: the issue's "draw A"):

* the solver as ``plan`` runs it (:func:`host_ilc.learning.best_input.best_input`, default settings): its
  MAER on the exact pipeline (integer codes, knot interpolation, Vmax, the stick–slip plant) and its time;
* the reference: the same linearised minimax steps run far longer and on every knot (no thinning, a
  tolerance 200× tighter, 60 steps), from the solver's answer and from the model's inverse, then a
  coordinate search on the integer codes of the exact plant: each of the knots within 1 s before the
  worst errors is moved ±1 and ±3 codes while that lowers the largest error, until a sweep finds nothing.

Printed: both MAERs, their ratio (the goal: solver ≤ 1.05 × reference), the solver's time (goal ≤ 5 s on M).

Run:  OMP_NUM_THREADS=1 python bench/best_input.py [--quick]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from host_ilc.learning import best_input as bi  # noqa: E402
from host_ilc.learning.metrics import maer  # noqa: E402
from host_ilc.learning.robustness import draw_mismatch  # noqa: E402
from host_ilc.robot.params import DEAParams  # noqa: E402
from host_ilc.robot.playback import Playback  # noqa: E402
from host_ilc.robot.trajectory import builtin  # noqa: E402
from learn_model_update import references  # noqa: E402  (bench/ is the script's folder: its own trajectories)


def coordinate_search(params, pb, y_d, codes, max_sweeps=4):
    """Integer codes moved one knot at a time on the exact plant while the largest error falls."""
    plant = pb.plant(params)
    codes = codes.copy()
    best = maer(y_d, pb.at_knots(pb.play(plant, codes).x))
    for _ in range(max_sweeps):
        x = pb.at_knots(pb.play(plant, codes).x)
        worst = np.argsort(-np.abs(y_d - x))[:5]
        knots = sorted({k for w in worst for k in range(max(0, w - pb.knot_rate_hz), w + 1)})
        improved = False
        for k in knots:
            for step in (1, -1, 3, -3):
                cand = codes.copy()
                cand[k] = min(max(cand[k] + step, 0), pb.top_code)
                if cand[k] == codes[k]:
                    continue
                score = maer(y_d, pb.at_knots(pb.play(plant, cand).x))
                if score < best - 1e-12:
                    codes, best, improved = cand, score, True
                    break
        if not improved:
            break
    return codes, best


def reference(params, pb, y_d, solver_codes):
    best = None
    for start in (solver_codes.astype(float), None):
        bi._SOLVED.clear()
        r = bi.best_input(params, y_d, pb, start=start, max_iterations=60, tolerance=5e-6, row_fraction=0.0)
        if best is None or r.maer < best.maer:
            best = r
    codes, score = coordinate_search(params, pb, y_d, best.codes)
    return score


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="M on the default plant only")
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    plants = {"default": nominal, "draw A": draw_mismatch(nominal, 0.2, np.random.default_rng(1))}
    refs = {"S": builtin("S").sample(0.04)[1], "M": builtin("M").sample(0.04)[1],
            **{name: y for name, (_t, y) in references().items()}}  # fmt: skip
    cases = [("M", "default")] if args.quick else [(r, p) for p in plants for r in refs]
    print(f"{'trajectory':<10} {'plant':<8} {'knots':>5}  {'solver %':>9}  {'time s':>6}  {'reference %':>11}  ratio")
    for rname, pname in cases:
        params, y_d = plants[pname], refs[rname]
        pb = Playback.default(params.v_max)
        bi._SOLVED.clear()
        t0 = time.perf_counter()
        sol = bi.best_input(params, y_d, pb)
        took = time.perf_counter() - t0
        ref = reference(params, pb, y_d, sol.codes)
        ratio = sol.maer / ref if ref > 0 else float("nan")
        print(f"{rname:<10} {pname:<8} {y_d.size:>5}  {sol.maer:9.3f}  {took:6.2f}  {ref:11.3f}  {ratio:5.3f}",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
