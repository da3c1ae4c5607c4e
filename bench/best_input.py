"""Benchmark: the best-input solver (``host-ilc plan``) beside a reference search of another method, on one core.

Cases: the paper's S and M and this project's ``bump`` and ``stairs`` (bench/learn_model_update.py), on the
default plant and on two ±20 % draws (seeds 1 and 2: "draw A" is the issue's): 12 cases.  Every table is
scored on the exact pipeline (integer codes, the device's interpolation, Vmax, the stick–slip plant).

* ``plan``: :func:`host_ilc.learning.best_input.best_input` with its defaults (linearised minimax steps, the
  p-norm refinement, the polish, the Jacobian-predicted rounding and, where the code step limits the floor,
  the exact integer p-norm descent), and its CPU time;
* ``steps only``: the same without the refinement and the integer descent (``refine_evaluations=0,
  integer_evaluations=0``: the solver before issue 25);
* the **reference**: the method an independent check used on the issue, run long and from three starts
  (the model's inverse, 0.7 × it, and ``plan``'s own table): L-BFGS-B on the p-norm of the knot error, p
  continued 4 → 16 → … → 4096, its gradient by the adjoint (checked here against central differences of the
  exact plant), then beam rounding on the exact plant (8 partial tables kept, knot by knot) and integer
  steepest descent on the exact plant (moves of ±1 and ±2 codes at a knot, or +1/−1 at neighbours, within
  1 s before the five worst errors; the move that lowers the largest error, then the mean of the ten
  largest, most).  The same descent also runs from ``plan``'s own table (is it a local minimum of the
  integer problem?).  Unlike ``plan`` the reference has no linear programmes, no Jacobian-predicted rounding,
  another descent objective and no budget.

Printed: the three MAERs, plan ÷ reference (the goal: ≤ 1.002 on M-like trajectories, ≤ 1.05 on S-like ones),
and the CPU times (goal ≤ 5 s on M for plan).  ``plan`` and the reference share the plant, its sensitivity
equations and the p-norm idea; the linearised steps, the starts, the rounding, the descent and the budgets
differ.

Run:  OMP_NUM_THREADS=1 python bench/best_input.py [--quick] [--only M] [--repeat 3]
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


def steepest_descent(params, pb, y_d, codes, top_n=10):
    """Integer steepest descent on the exact plant: every move of one knot's code by ±1 or ±2, or one up and its
    neighbour one down, within 1 s before each of the five worst errors, is played; the one that lowers
    (largest error, mean of the ``top_n`` largest) most, compared in that order, is kept, until none does."""
    plant = pb.plant(params)
    codes = np.asarray(codes, dtype=np.int64).copy()

    def score(c):
        a = np.sort(np.abs(y_d - pb.at_knots(pb.play(plant, c).x)))[::-1]
        return (float(a[0]), float(np.mean(a[:top_n])))

    current = score(codes)
    while True:
        e = np.abs(y_d - pb.at_knots(pb.play(plant, codes).x))
        peaks: list[int] = []
        for k in np.argsort(-e):
            if all(abs(int(k) - q) > pb.knot_rate_hz for q in peaks):
                peaks.append(int(k))
                if len(peaks) >= 5:
                    break
        best = None
        for j in sorted({j for k in peaks for j in range(max(0, k - pb.knot_rate_hz), k + 1)}):
            for d, pair in ((1, False), (-1, False), (2, False), (-2, False), (1, True), (-1, True)):
                cand = codes.copy()
                cand[j] += d
                if pair:
                    if j + 1 >= cand.size:
                        continue
                    cand[j + 1] -= d
                if cand.min() < 0 or cand.max() > pb.top_code:
                    continue
                sc = score(cand)
                if sc < current and (best is None or sc < best[0]):
                    best = (sc, cand)
        if best is None:
            return codes, maer(y_d, pb.at_knots(pb.play(plant, codes).x))
        current, codes = best


def beam_round(params, pb, y_d, real, width=8):
    """Real codes rounded knot by knot in time order, down or up, keeping the ``width`` partial tables with the
    smallest largest error so far on the exact plant (later knots rounded to nearest meanwhile)."""
    plant = pb.plant(params)
    top = pb.top_code
    beams = [np.clip(np.round(real), 0, top).astype(np.int64)]
    for i in range(real.size):
        scored, seen = [], set()
        for c in beams:
            for v in {int(np.floor(real[i])), int(np.ceil(real[i]))}:
                if not 0 <= v <= top:
                    continue
                cand = c.copy()
                cand[i] = v
                key = cand[: i + 1].tobytes()
                if key in seen:
                    continue
                seen.add(key)
                e = np.abs(y_d - pb.at_knots(pb.play(plant, cand).x))[: i + 2]
                scored.append((float(np.max(e)), cand))
        scored.sort(key=lambda z: z[0])
        beams = [c for _s, c in scored[:width]]
    return beams[0]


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
    """The reference's MAER (%): the best of its starts."""
    inverse = bi.inverse_codes(params, pb, y_d)
    # plan's own integer table, searched on the exact plant: is it a local minimum of the integer problem?
    best = steepest_descent(params, pb, y_d, np.asarray(solver_codes, dtype=np.int64))[1]
    for start in (inverse, 0.7 * inverse, solver_codes.astype(float)):
        real = pnorm_search(params, pb, y_d, start)
        _codes, score = steepest_descent(params, pb, y_d, beam_round(params, pb, y_d, real))
        best = min(best, score)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="M on the default plant only")
    parser.add_argument("--only", default=None, metavar="TRAJECTORY", help="one trajectory, on every plant")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="time plan and steps-only N times and print the median (a shared machine's CPU "
                        "time varies by 20 %%; default 1)")  # fmt: skip
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    plants = {"default": nominal, "draw A": draw_mismatch(nominal, 0.2, np.random.default_rng(1)),
              "draw B": draw_mismatch(nominal, 0.2, np.random.default_rng(2))}  # fmt: skip
    refs = {"S": builtin("S").sample(0.04)[1], "M": builtin("M").sample(0.04)[1],
            **{name: y for name, (_t, y) in references().items()}}  # fmt: skip
    cases = [("M", "default")] if args.quick else [(r, p) for p in plants for r in refs]
    if args.only is not None:
        cases = [(r, p) for r, p in cases if r == args.only]
    print(f"adjoint gradient against central differences (M, default): largest relative difference "
          f"{gradient_check(nominal, Playback.default(nominal.v_max), refs['M']):.1e}")  # fmt: skip
    print(f"{'trajectory':<10} {'plant':<8} {'knots':>5}  {'plan %':>9}  {'CPU s':>6}  {'steps only %':>12}  "
          f"{'CPU s':>6}  {'reference %':>11}  {'CPU s':>6}  plan/ref")  # fmt: skip
    for rname, pname in cases:
        params, y_d = plants[pname], refs[rname]
        pb = Playback.default(params.v_max)
        times, times_steps = [], []
        for _ in range(max(1, args.repeat)):
            bi._SOLVED.clear()
            t0 = time.process_time()
            sol = bi.best_input(params, y_d, pb)
            times.append(time.process_time() - t0)
            t0 = time.process_time()
            steps = bi.best_input(params, y_d, pb, refine_evaluations=0, integer_evaluations=0)
            times_steps.append(time.process_time() - t0)
        took, took_steps = float(np.median(times)), float(np.median(times_steps))
        t0 = time.process_time()
        ref = reference(params, pb, y_d, sol.codes)
        took_ref = time.process_time() - t0
        ratio = sol.maer / ref if ref > 0 else float("nan")
        print(f"{rname:<10} {pname:<8} {y_d.size:>5}  {sol.maer:9.4f}  {took:6.2f}  {steps.maer:12.4f}  "
              f"{took_steps:6.2f}  {ref:11.4f}  {took_ref:6.1f}  {ratio:6.3f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
