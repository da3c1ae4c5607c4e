"""Benchmark: learning on simulated robots that are NOT host-ilc's model, beside each case's own reference level.

Every robot of ``examples/robots/`` (``docs/robots.md``: Prandtl–Ishlinskii hysteresis, Mullins-like softening,
a slow linear drift, trial-to-trial random variation, creep carried between trials, a fourth creep element,
the amplifier chain) × the paper's S and M and this project's two references (``bump``, ``stairs``:
bench/learn_model_update.py) × seeds 1–3 (the robot's random variation and the camera's noise), 0.002 cm of
motion-capture noise, trials back to back (``--rest 0``, as the issue measured), ITN 0 to 8.  Each trial is
played as the device plays it: the law's table quantised to the output codes, interpolated to the 1 kHz
output (:class:`~host_ilc.robot.playback.Playback`) and played through the robot
(:class:`~host_ilc.robot.dynamics.Dynamics`), whose state goes on from trial to trial.  The laws see the
noisy displacement at the knots; the figures are the **true** MAER (the robot without the camera's noise).

Laws: ``model-update`` (learn's default), ``norm-optimal`` (learn's previous default: gain 0.7, 1 Hz Q
filter, v2 domain) and ``adaptive`` (norm-optimal with its gain corrected every trial, v2): the best
alternative this bench found to the two.

Reference level of each case:

* **a fixed robot** (hysteresis, carried creep, fourth creep, amplifier): the best true MAER any of the three
  laws reaches in ITN 1 to ``--reference-itns`` (30) of the same case (same robot, seed and noise).  ITN 0 is
  left out: it is played on a robot that never played, every later trial on what the trial before left it
  (the plays' memory, the creep, the amplifier's charge carried over), which no input undoes;
* **a drifting robot** (softening, drift, variation): for ITN k ≥ 1 the *lag bound*, the MAER of trial
  k−1's best table (the floor of trial k−1's own plant, :func:`~host_ilc.learning.best_input.best_input`)
  played on trial k's robot: what a law that knew each trial's plant exactly, one trial late, would score.

Goals (the issue's): no case diverges (no ITN after ITN 1 worse than the best of ITN 1 on by more than the
noise, 2σ/max|y_d|, plus that trial's lag bound on a drifting robot); model-update within 1.5× of the reference by
ITN 6 on every fixed robot and within 2× of the lag bound at ITN 6–8 on drift; never worse than norm-optimal
at ITN 5 by more than 10 %; the update within 2 s on one core (and, ``--growth``: M, 20 trials, not growing).

Run:  OMP_NUM_THREADS=1 python bench/learn_outside.py [--quick] [--jobs 2] [--json out.json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core per job, as the goal says
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host_ilc.learning.best_input import best_input  # noqa: E402
from host_ilc.learning.laws import make_law  # noqa: E402
from host_ilc.learning.metrics import maer  # noqa: E402
from host_ilc.learning.robustness import draw_mismatch  # noqa: E402
from host_ilc.robot.dynamics import load_dynamics  # noqa: E402
from host_ilc.robot.params import DEAParams  # noqa: E402
from host_ilc.robot.playback import Playback  # noqa: E402
from host_ilc.robot.trajectory import builtin  # noqa: E402
from learn_model_update import references  # noqa: E402  (the bench's own two references)

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = {
    "hysteresis": False,
    "carried-creep": False,
    "fourth-creep": False,
    "amplifier": False,
    "softening": True,
    "drift": True,
    "variation": True,
}  # name -> whether it drifts (its reference is the lag bound)
TRAJECTORIES = ("S", "M", "bump", "stairs")
SEEDS = (1, 2, 3)
LAWS = ("model-update", "norm-optimal", "adaptive")
NOISE_CM = 0.002
DT = 0.04


def trajectory(name: str) -> np.ndarray:
    if name in ("S", "M"):
        return builtin(name).sample(DT)[1]
    return references()[name][1]


def law_of(name: str, nominal: DEAParams, pb: Playback):
    if name == "model-update":
        return make_law("model-update", None, DT, nominal, playback=pb)
    return make_law(name, 0.7 if name == "norm-optimal" else None, DT, nominal, q_cutoff_hz=1.0, domain="v2")


def run(
    robot_name: str, y_d: np.ndarray, law_name: str, seed: int, itns: int, rest_s: float = 0.0, noise: float = NOISE_CM
) -> dict:
    """One learning run: true and measured MAER by ITN, the longest update, and the robot's state before each
    trial (for the lag bound)."""
    nominal = DEAParams.preset("default")
    pb = Playback.default(nominal.v_max)
    robot = load_dynamics(str(ROOT / "examples" / "robots" / f"{robot_name}.toml"), nominal, seed)
    law = law_of(law_name, nominal, pb)
    rng = np.random.default_rng(1000 + seed)
    init = getattr(law, "initial_input", None)
    u = init(y_d) if init is not None else np.zeros_like(y_d)
    state, rest = robot.initial_state(), math.inf
    true, states, updates = [], [], []
    for _k in range(itns + 1):
        states.append(state)
        codes = pb.codes_of(np.sqrt(np.clip(u, 0.0, pb.v_top**2)))
        x_slots, state = robot.trial(pb.slots(codes) * pb.kv_per_code, pb.dt_out, rest, state)
        rest = rest_s
        x = pb.at_knots(x_slots)
        true.append(maer(y_d, x))
        y = x + noise * rng.standard_normal(x.size)
        t0 = time.process_time()
        u = law.update(u, y_d - y)
        updates.append(time.process_time() - t0)
    return {"true": true, "update_s": max(updates), "states": states}


def lag_bound(robot_name: str, y_d: np.ndarray, seed: int, states, rest_s: float) -> list[float | None]:
    """For ITN k ≥ 1: trial k−1's best table (on its own plant) played on trial k's robot."""
    nominal = DEAParams.preset("default")
    pb = Playback.default(nominal.v_max)
    robot = load_dynamics(str(ROOT / "examples" / "robots" / f"{robot_name}.toml"), nominal, seed)
    out: list[float | None] = [None]
    for k in range(1, len(states)):
        params = robot.params_at(k - 1)
        codes = best_input(params, y_d, pb).codes
        x_slots, _ = robot.trial(pb.slots(codes) * pb.kv_per_code, pb.dt_out, rest_s, states[k])
        out.append(maer(y_d, pb.at_knots(x_slots)))
    return out


def case(args) -> dict:
    robot_name, traj, seed, itns, ref_itns, rest_s = args
    y_d = trajectory(traj)
    t0 = time.perf_counter()
    drifting = ROBOTS[robot_name]
    # a fixed robot's runs go on to the reference's ITNs (their first ITNs are the table's: the same runs)
    runs = {law: run(robot_name, y_d, law, seed, itns if drifting else max(itns, ref_itns), rest_s) for law in LAWS}
    if drifting:
        lag = lag_bound(robot_name, y_d, seed, runs["model-update"]["states"], rest_s)
        reference = None
    else:
        lag = None
        # ITN 0 is played on a robot that never played; every later one on what the trial before left it (the
        # plays' memory, the creep or the amplifier carried over): the reference is the best of ITN 1 on
        reference = min(min(r["true"][1:]) for r in runs.values())
        for r in runs.values():
            r["reference_itns"] = len(r["true"]) - 1
            r["best_itn"] = 1 + int(np.argmin(r["true"][1:]))
            r["all_true"] = r["true"]
            r["true"] = r["true"][: itns + 1]
    for r in runs.values():
        del r["states"]
    margin = 100.0 * 2.0 * NOISE_CM / float(np.max(np.abs(y_d)))
    mu = runs["model-update"]["true"]
    # the best so far among the trials after the first (which all start from a robot that has played)
    diverged = [k for k in range(2, len(mu)) if mu[k] > min(mu[1:k]) + margin + (lag[k] if lag is not None else 0.0)]
    if drifting:
        worst = max(mu[k] / lag[k] for k in range(6, len(mu)) if k < len(lag))
        goal = worst <= 2.0
    else:
        worst = mu[6] / reference
        goal = worst <= 1.5
    beats = mu[5] <= 1.1 * runs["norm-optimal"]["true"][5]
    return {
        "robot": robot_name,
        "trajectory": traj,
        "seed": seed,
        "rest_s": rest_s,
        "drifting": drifting,
        "reference": reference,
        "lag_bound": lag,
        "runs": runs,
        "diverged_itns": diverged,
        "ratio_at_goal": worst,
        "goal_met": goal,
        "within_10pct_of_norm_optimal_at_itn5": beats,
        "seconds": time.perf_counter() - t0,
    }


def growth(trials: int = 20) -> list[float]:
    """model-update's update time (one core, CPU seconds) on M over ``trials`` trials, a ±20 % robot."""
    nominal = DEAParams.preset("default")
    pb = Playback.default(nominal.v_max)
    truth = draw_mismatch(nominal, 0.2, np.random.default_rng(11))
    plant = pb.plant(truth)
    y_d = trajectory("M")
    law = law_of("model-update", nominal, pb)
    u = law.initial_input(y_d)
    rng = np.random.default_rng(0)
    times = []
    for _ in range(trials):
        x = pb.at_knots(pb.play(plant, pb.codes_of(np.sqrt(np.clip(u, 0.0, None)))).x)
        t0 = time.process_time()
        u = law.update(u, y_d - x - NOISE_CM * rng.standard_normal(x.size))
        times.append(time.process_time() - t0)
    return times


def row_text(c: dict) -> list[str]:
    ref = (
        f"reference {c['reference']:7.3f}"
        if c["reference"] is not None
        else "lag bound " + " ".join("   -  " if v is None else f"{v:6.2f}" for v in c["lag_bound"])
    )
    lines = [f"{c['robot']:<13} {c['trajectory']:<6} seed {c['seed']}  {ref}"]
    for law, r in c["runs"].items():
        per = " ".join(f"{v:6.2f}" for v in r["true"])
        lines.append(f"    {law:<13} true MAER % by ITN {per}   update ≤ {r['update_s']:4.2f} s")
    verdict = "met" if c["goal_met"] else "MISSED"
    what = "worst ITN 6–8 / lag bound" if c["drifting"] else "ITN 6 / reference"
    lines.append(
        f"    model-update: {what} {c['ratio_at_goal']:5.2f} ({verdict}); diverged at ITN "
        f"{c['diverged_itns'] or 'none'}; ITN 5 within 10 % of norm-optimal: "
        f"{'yes' if c['within_10pct_of_norm_optimal_at_itn5'] else 'NO'}"
    )
    return lines


def markdown(results: list[dict]) -> list[str]:
    """The README's table: per robot and trajectory, the median over the seeds."""
    lines = [
        "| robot | trajectory | reference, % | model-update true MAER % at ITN 0 · 1 · 2 · 5 · 8 | norm-optimal at 5 · 8 "
        "| adaptive at 5 · 8 | model-update at the goal / reference | goal met (seeds) | diverged (seeds) |",
        "|---|---|---|---|---|---|---:|---|---|",
    ]
    groups: dict[tuple[str, str], list[dict]] = {}
    for c in results:
        groups.setdefault((c["robot"], c["trajectory"]), []).append(c)

    def med(cs, law, k):
        return float(np.median([c["runs"][law]["true"][k] for c in cs if len(c["runs"][law]["true"]) > k]))

    for (robot, traj), cs in groups.items():
        if cs[0]["drifting"]:
            ref = "lag " + " · ".join(f"{np.median([c['lag_bound'][k] for c in cs]):.2f}" for k in (1, 5, 8)
                                     if k < len(cs[0]["lag_bound"]))  # fmt: skip
        else:
            ref = f"{np.median([c['reference'] for c in cs]):.3f}"
        mu = " · ".join(f"{med(cs, 'model-update', k):.2f}" for k in (0, 1, 2, 5, 8))
        no = " · ".join(f"{med(cs, 'norm-optimal', k):.2f}" for k in (5, 8))
        ad = " · ".join(f"{med(cs, 'adaptive', k):.2f}" for k in (5, 8))
        ratio = np.median([c["ratio_at_goal"] for c in cs])
        met = sum(c["goal_met"] for c in cs)
        div = sum(bool(c["diverged_itns"]) for c in cs)
        rest = f" (rest {cs[0]['rest_s']:g} s)" if cs[0].get("rest_s") else ""
        lines.append(f"| {robot}{rest} | {traj} | {ref} | {mu} | {no} | {ad} | {ratio:.2f} | {met}/{len(cs)} "
                     f"| {div}/{len(cs)} |")  # fmt: skip
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--itns", type=int, default=8, help="the last ITN of each run (default 8)")
    parser.add_argument("--reference-itns", type=int, default=30, help="ITNs of a fixed robot's reference runs")
    parser.add_argument("--robots", default=",".join(ROBOTS), help="comma-separated (default: all)")
    parser.add_argument("--trajectories", default=",".join(TRAJECTORIES), help="comma-separated (default: all)")
    parser.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="comma-separated (default 1,2,3)")
    parser.add_argument(
        "--rest", type=float, default=0.0, help="device seconds between one trial and the next (default 0)"
    )
    parser.add_argument("--quick", action="store_true", help="seed 1, S and M, 12 reference ITNs")
    parser.add_argument("--jobs", type=int, default=2, help="cases run in parallel, one core each (default 2)")
    parser.add_argument("--growth", action="store_true", help="also: the update time over 20 trials on M")
    parser.add_argument("--json", type=Path, default=None, help="also write every figure to this JSON file")
    parser.add_argument("--table", type=Path, default=None, help="only print the tables of a --json file")
    args = parser.parse_args()
    if args.table is not None:
        print("\n".join(markdown(json.loads(args.table.read_text()))))
        return
    seeds = [1] if args.quick else [int(s) for s in args.seeds.split(",")]
    trajs = ["S", "M"] if args.quick else args.trajectories.split(",")
    ref_itns = 12 if args.quick else args.reference_itns
    robots = args.robots.split(",")
    unknown = [r for r in robots if r not in ROBOTS]
    if unknown:
        parser.error(f"unknown robot {unknown[0]!r}; choose from {', '.join(ROBOTS)}")
    cases = [(r, t, s, args.itns, ref_itns, args.rest) for r in robots for t in trajs for s in seeds]
    gap = "back to back" if args.rest == 0 else f"{args.rest:g} s apart"
    print(f"true MAER % by ITN 0..{args.itns}, noise {NOISE_CM} cm, trials {gap}; {len(cases)} cases, {args.jobs} jobs",
          flush=True)  # fmt: skip
    t0 = time.perf_counter()
    results = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for c in pool.map(case, cases):
            results.append(c)
            print("\n".join(row_text(c)), flush=True)
    print()
    fixed = [c for c in results if not c["drifting"]]
    drift = [c for c in results if c["drifting"]]
    print(f"fixed robots: model-update at ITN 6 within 1.5× of the reference in {sum(c['goal_met'] for c in fixed)}"
          f"/{len(fixed)} cases (median ratio {np.median([c['ratio_at_goal'] for c in fixed]) if fixed else math.nan:.2f},"
          f" worst {max((c['ratio_at_goal'] for c in fixed), default=math.nan):.2f})")  # fmt: skip
    print(f"drifting robots: model-update at ITN 6–8 within 2× of the lag bound in {sum(c['goal_met'] for c in drift)}"
          f"/{len(drift)} cases (median worst ratio {np.median([c['ratio_at_goal'] for c in drift]) if drift else math.nan:.2f}"
          f", worst {max((c['ratio_at_goal'] for c in drift), default=math.nan):.2f})")  # fmt: skip
    print(f"diverged: {sum(bool(c['diverged_itns']) for c in results)}/{len(results)} cases; ITN 5 within 10 % of "
          f"norm-optimal: {sum(c['within_10pct_of_norm_optimal_at_itn5'] for c in results)}/{len(results)}")  # fmt: skip
    ups = [c["runs"]["model-update"]["update_s"] for c in results]
    print(f"model-update's update: median of the longest per case {np.median(ups):.2f} s, longest {max(ups):.2f} s "
          "(CPU seconds, one core)")  # fmt: skip
    if args.growth:
        g = growth()
        print("update time on M over 20 trials (CPU s): " + " ".join(f"{v:.2f}" for v in g))
        print(f"  first 5 mean {np.mean(g[:5]):.2f} s, last 5 mean {np.mean(g[-5:]):.2f} s, max {max(g):.2f} s")
    print()
    print("\n".join(markdown(results)))
    print(f"bench time {time.perf_counter() - t0:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, default=float))


if __name__ == "__main__":
    main()
