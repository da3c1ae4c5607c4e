"""Benchmark: the best-input solver (``host-ilc plan``) beside a reference search of another method, on one core.

Cases: the paper's S and M and this project's ``bump`` and ``stairs`` (bench/learn_model_update.py), on the
default plant and on a ±20 % draw (seed 1: the issue's "draw A"): 8 cases.  Every table is scored on the
exact pipeline (integer codes, the device's interpolation, Vmax, the stick–slip plant).

* ``plan``: :func:`host_ilc.learning.best_input.best_input` with its defaults (linearised minimax steps, then
  the p-norm refinement, the polish and the rounding), and its CPU time;
* ``steps only``: the same without the p-norm refinement (``refine_evaluations=0``: the solver before it);
* the **reference**: the method an independent check used on the issue, run long and from three starts
  (the model's inverse, 0.7 × it, and ``plan``'s own table): L-BFGS-B on the p-norm of the knot error, p
  continued 4 → 16 → … → 4096, its gradient by the adjoint (checked here against central differences of the
  exact plant), then rounding to the nearest code and an integer coordinate search on the exact plant (each
  of the knots within 1 s before the five worst errors moved ±1 and ±3 codes while the largest error falls).
  The same integer search also runs from ``plan``'s own table (is it a local minimum of the integer
  problem?).  Unlike ``plan`` the reference has no linear programmes, no Jacobian-predicted rounding and no
  budget.

Printed: the three MAERs, plan ÷ reference (the goal: ≤ 1.002 on M-like trajectories, ≤ 1.05 on S-like ones),
and plan's time (goal ≤ 5 s on M).  ``plan`` and the reference share the plant, its sensitivity equations
and the p-norm idea; the linearised steps, the starts, the budgets and the integer stage differ.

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


def gradient_check(params, pb, y_d, columns=4, h=0.5) -> float:
    """The adjoint gradient against central differences of the exact plant (``columns`` knots, a random
    weight): the largest relative difference."""
    plant = pb.plant(params)
    codes = np.clip(bi.inverse_codes(params, pb, y_d), 2.0, pb.top_code - 2.0)
    rng = np.random.default_rng(0)
    w = rng.standard_normal(y_d.size)
    g = bi.gradient(plant, pb, bi.run_codes(plant, pb, codes, False), w)
    worst = 0.0
    for k in rng.choice(y_d.size - 1, columns, replace=False):
        up, down = codes.copy(), codes.copy()
        up[k] += h
        down[k] -= h
        fd = w @ (
            pb.at_knots(bi.run_codes(plant, pb, up, False).x) - pb.at_knots(bi.run_codes(plant, pb, down, False).x)
        )
        worst = max(worst, abs(fd / (2 * h) - g[k]) / max(abs(g[k]), 1e-12))
    return worst


def pnorm_search(params, pb, y_d, start, exponents=(4, 16, 64, 256, 1024, 4096), per_stage=80):
    """L-BFGS-B on the p-norm of the knot error from ``start`` (real codes), p continued; the best real codes."""
    import scipy.optimize

    plant = pb.plant(params)
    top = float(pb.top_code)
    c = np.clip(np.asarray(start, float), 0.0, top)
    scale = float(np.max(np.abs(y_d)))
    for p in exponents:

        def f(cc, p=p):
            run = bi.run_codes(plant, pb, cc, False)
            norm, w = bi.pnorm(y_d - pb.at_knots(run.x), p)
            return norm / scale, -bi.gradient(plant, pb, run, w) / scale

        res = scipy.optimize.minimize(f, c, jac=True, method="L-BFGS-B", bounds=[(0.0, top)] * c.size,
                                      options={"maxiter": per_stage, "maxfun": 2 * per_stage, "ftol": 1e-14,
                                               "gtol": 1e-14})  # fmt: skip
        c = np.clip(res.x, 0.0, top)
    return c


def reference(params, pb, y_d, solver_codes):
    """The reference's MAER (%): the best of its three starts."""
    inverse = bi.inverse_codes(params, pb, y_d)
    # plan's own integer table, searched on the exact plant: is it a local minimum of the integer problem?
    best = coordinate_search(params, pb, y_d, np.asarray(solver_codes, dtype=np.int64))[1]
    for start in (inverse, 0.7 * inverse, solver_codes.astype(float)):
        real = pnorm_search(params, pb, y_d, start)
        ints = np.clip(np.round(real), 0, pb.top_code).astype(np.int64)
        _codes, score = coordinate_search(params, pb, y_d, ints)
        best = min(best, score)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="M on the default plant only")
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    plants = {"default": nominal, "draw A": draw_mismatch(nominal, 0.2, np.random.default_rng(1))}
    refs = {"S": builtin("S").sample(0.04)[1], "M": builtin("M").sample(0.04)[1],
            **{name: y for name, (_t, y) in references().items()}}  # fmt: skip
    cases = [("M", "default")] if args.quick else [(r, p) for p in plants for r in refs]
    print(f"adjoint gradient against central differences (M, default): largest relative difference "
          f"{gradient_check(nominal, Playback.default(nominal.v_max), refs['M']):.1e}")  # fmt: skip
    print(f"{'trajectory':<10} {'plant':<8} {'knots':>5}  {'plan %':>9}  {'CPU s':>6}  {'steps only %':>12}  "
          f"{'CPU s':>6}  {'reference %':>11}  {'CPU s':>6}  plan/ref")  # fmt: skip
    for rname, pname in cases:
        params, y_d = plants[pname], refs[rname]
        pb = Playback.default(params.v_max)
        bi._SOLVED.clear()
        t0 = time.process_time()
        sol = bi.best_input(params, y_d, pb)
        took = time.process_time() - t0
        t0 = time.process_time()
        steps = bi.best_input(params, y_d, pb, refine_evaluations=0)
        took_steps = time.process_time() - t0
        t0 = time.process_time()
        ref = reference(params, pb, y_d, sol.codes)
        took_ref = time.process_time() - t0
        ratio = sol.maer / ref if ref > 0 else float("nan")
        print(f"{rname:<10} {pname:<8} {y_d.size:>5}  {sol.maer:9.4f}  {took:6.2f}  {steps.maer:12.4f}  "
              f"{took_steps:6.2f}  {ref:11.4f}  {took_ref:6.1f}  {ratio:6.3f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
