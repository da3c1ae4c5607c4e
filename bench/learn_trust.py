"""Benchmark: learning you can trust, measured with the pipeline a user runs (``host-ilc learn``, probe included).

Every case is one ``host-ilc learn`` run on ``sim://`` in a subprocess (the CLI as a user types it, its default
law and first trial unless the case says otherwise), read back from its run directory.  The figures are the
**true** MAER (the simulated robot without the camera's noise), beside each case's own limit:

* **readme**: the README's main command (S, 0.002 cm of camera noise, the robot the plant file describes),
  seeds 0–9.  Limit: the floor, the best MAER any table reaches on that robot (``host-ilc plan``).  Goals: the
  final true MAER never above ITN 0's by more than 5 %; the median final within 1.3× the floor; the run's
  "best" never its worst true trial.
* **noise-free**: S without camera noise on ±20 % draws of the default plant (``draw_mismatch``, seeds 0–9: a
  robot of the model's structure whose plant file the law is not given).  Limit: ``plan --plant`` on that
  robot.  Goal: within 1.2× of it by ITN 4.
* **robots**: every shipped robot of ``examples/robots/`` (outside the model's structure, or changing) × S and
  M × seeds (``--robot-seeds``), 0.002 cm of noise, model-update and ``norm-optimal`` beside.  Limit: on a fixed
  robot the best true MAER any law reaches in ITN 1 on in this bench (the reference); on a changing one the lag
  bound, trial k−1's best table (the floor of its own plant) played on trial k's robot.  Goals: fixed robots,
  M-like: within 1.02× of the reference by ITN 2–6; changing robots: never above 2× the best so far plus that
  trial's lag bound.
* **cycling**: ``examples/robots/cycling.toml`` (stiffness ±4 % over 7 trials, smooth) on S, seeds 0–9, both
  laws.  Goals: never above 2× the best so far plus the lag bound; true MAER summed over ITN 1–8 within 1.3×
  the summed lag bound; never worse than norm-optimal at ITN 8 by more than 10 %.
* **update time** (every model-update run: ``trial.json``'s ``update_s``, one core per run): on M at most 2 s,
  and not growing with the trials.

``carried-creep`` runs with ``--settle-tol 0``: friction holds that robot 0.03 cm off zero after the probe (it
never settles), so the settle check refuses every trial; the bench measures the learning on it anyway.

The simulated device runs at ``speed=50`` (the README's command at ``speed=10``): a seeded simulation is the same
run at any speed, the robot resting in lab time (``sim://``'s ``gap_s``).

Run:  python bench/learn_trust.py [--jobs 2] [--seeds 10] [--robot-seeds 3] [--only readme,noise-free,robots,cycling]
                                  [--robots amplifier,drift,...] [--gain G] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "robot.toml"
ROBOTS = ROOT / "examples" / "robots"
NOISE_CM = 0.002
SPEED = 50
#: name -> (whether it changes from trial to trial: its limit is the lag bound, extra learn options)
SHIPPED = {
    "amplifier": (False, ()),
    "carried-creep": (False, ("--settle-tol", "0")),
    "fourth-creep": (False, ()),
    "hysteresis": (False, ()),
    "drift": (True, ()),
    "softening": (True, ()),
    "variation": (True, ()),
}
FAMILIES = ("readme", "noise-free", "robots", "cycling")
GAIN: float | None = None  # --gain: model-update's learning gain (default: learn's)


@dataclasses.dataclass
class Case:
    family: str
    name: str  # robot or draw
    trajectory: str
    law: str
    seed: int
    trials: int
    port: str
    options: tuple[str, ...] = ()
    changing: bool = False
    robot_file: str | None = None  # the dynamics' file (for the lag bound)
    plant_file: str | None = None  # a drawn plant (noise-free)


def host_ilc_learn(case: Case, run_dir: Path) -> dict:
    """One ``host-ilc learn`` run of ``case``; the true and measured MAER by ITN, the updates' durations, the
    summary's best ITN and final figures."""
    cmd = [sys.executable, "-m", "host_ilc.cli", "learn", "--port", case.port, "--config", str(CONFIG),
           "--trajectory", case.trajectory, "--trials", str(case.trials), "--run-dir", str(run_dir), "--json",
           *case.options]  # fmt: skip
    if case.law != "model-update":
        cmd += ["--law", case.law]
    elif GAIN is not None:
        cmd += ["--gain", str(GAIN)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    wall = time.perf_counter() - t0
    if not (run_dir / "summary.json").is_file():
        return {"error": (done.stderr or done.stdout)[-600:], "wall_s": wall}
    summary = json.loads((run_dir / "summary.json").read_text())
    ok = [r for r in summary["trials"] if r["status"] == "ok"]
    updates = []
    for r in ok:
        meta = json.loads((run_dir / "trials" / r["dir"] / "trial.json").read_text())
        updates.append(meta.get("durations", {}).get("update_s"))
    return {
        "true": [r["true_maer"] for r in ok],
        "measured": [r["maer"] for r in ok],
        "update_s": updates,
        "best_itn": summary.get("best_itn"),
        "failed": summary["trials_failed"],
        "stop": summary["stop"],
        "wall_s": wall,
    }


def floor_of(plant: str, trajectory: str) -> float:
    """``host-ilc plan``'s floor: the best table on ``plant`` (a preset or a TOML), MAER %."""
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.reach import predict_floor
    from host_ilc.robot.params import DEAParams
    from host_ilc.robot.playback import Playback
    from host_ilc.robot.trajectory import load

    cfg = RobotConfig.from_toml(CONFIG)
    params = DEAParams.load(plant)
    _t, y_d = load(trajectory).sample(1.0 / cfg.knot_rate_hz)
    return predict_floor(params, y_d, Playback.of(cfg, params.v_max)).maer


def seeded(robot_file: str) -> bool:
    """Whether the robot of ``robot_file`` draws from its seed (a random variation between trials)."""
    from host_ilc.robot.dynamics import load_dynamics
    from host_ilc.robot.params import DEAParams

    return load_dynamics(robot_file, DEAParams.load("default"), 0).variation is not None


def lag_bounds(robot_file: str, trajectory: str, seed: int, itns: int) -> list[float | None]:
    """For ITN k ≥ 1: the best table of ITN k−1's robot (its own plant's floor) played on ITN k's robot.  The
    probe is the robot's trial 0, so ITN k is its trial k + 1; None where a trial's plant is not the model's."""
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.learning.best_input import best_input
    from host_ilc.learning.metrics import maer
    from host_ilc.robot.dynamics import load_dynamics
    from host_ilc.robot.params import DEAParams
    from host_ilc.robot.playback import Playback
    from host_ilc.robot.trajectory import load

    cfg = RobotConfig.from_toml(CONFIG)
    nominal = DEAParams.load("default")
    pb = Playback.of(cfg, nominal.v_max)
    robot = load_dynamics(robot_file, nominal, seed)
    _t, y_d = load(trajectory).sample(1.0 / cfg.knot_rate_hz)
    out: list[float | None] = [None]
    for k in range(1, itns + 1):
        before = robot.params_at(k)
        if before is None:
            out.append(None)
            continue
        codes = best_input(before, y_d, pb).codes
        state = dataclasses.replace(robot.initial_state(), trials=k + 1)
        x_slots, _ = robot.trial(pb.slots(codes) * pb.kv_per_code, pb.dt_out, float("inf"), state)
        out.append(maer(y_d, pb.at_knots(x_slots)))
    return out


def cases(args, tmp: Path) -> list[Case]:
    out = []
    url = f"sim://?config={CONFIG}&speed={SPEED}"
    if "readme" in args.only:
        for seed in range(args.seeds):
            out.append(Case("readme", "default", "S", "model-update", seed, 11,
                            f"{url}&mocap_noise_cm={NOISE_CM}&seed={seed}"))  # fmt: skip
    if "noise-free" in args.only:
        from host_ilc.learning.robustness import draw_mismatch
        from host_ilc.robot.params import DEAParams

        nominal = DEAParams.load("default")
        for seed in range(args.seeds):
            path = tmp / f"draw{seed}.toml"
            path.write_text(draw_mismatch(nominal, 0.2, np.random.default_rng(100 + seed)).to_toml())
            out.append(Case("noise-free", f"draw {seed}", "S", "model-update", seed, 7,
                            f"{url}&mocap_noise_cm=0&seed={seed}&plant={path}", plant_file=str(path)))  # fmt: skip
    if "robots" in args.only:
        for name, (changing, options) in SHIPPED.items():
            if args.robots and name not in args.robots.split(","):
                continue
            robot = str(ROBOTS / f"{name}.toml")
            for traj in ("S", "M"):
                for seed in range(args.robot_seeds):
                    for law in ("model-update", "norm-optimal"):
                        out.append(Case("robots", name, traj, law, seed, 9,
                                        f"{url}&mocap_noise_cm={NOISE_CM}&seed={seed}&robot={robot}", options,
                                        changing, robot))  # fmt: skip
    if "cycling" in args.only:
        robot = str(ROBOTS / "cycling.toml")
        for seed in range(args.seeds):
            for law in ("model-update", "norm-optimal"):
                out.append(Case("cycling", "cycling", "S", law, seed, 9,
                                f"{url}&mocap_noise_cm={NOISE_CM}&seed={seed}&robot={robot}", (), True, robot))  # fmt: skip
    return out


def fmt(v) -> str:
    return "—" if v is None else f"{v:.3f}" if v < 10 else f"{v:.2f}"


def report(results: list[tuple[Case, dict]], extra: dict) -> list[str]:
    lines = []
    by = {}
    for case, res in results:
        by.setdefault(case.family, []).append((case, res))
    bad = [(c, r) for c, r in results if "error" in r]
    for c, r in bad:
        lines.append(f"FAILED RUN {c.family} {c.name} {c.trajectory} {c.law} seed {c.seed}: {r['error']}")
    if "readme" in by:
        lines.append("\n## readme: the README's main command (S, 0.002 cm noise), true MAER % by ITN")
        floor = extra["floor_default_S"]
        lines.append(f"floor (plan, plant default): {floor:.4f} %")
        lines.append(
            "| seed | ITN 0 | ITN 1 | ITN 2 | ITN 5 | ITN 10 | final / ITN 0 | final / floor | best ITN: true | worst true |"
        )
        lines.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        finals = []
        for c, r in by["readme"]:
            if "error" in r:
                continue
            t = r["true"]
            finals.append(t[-1])
            best = r["best_itn"]
            lines.append(f"| {c.seed} | {t[0]:.4f} | {t[1]:.4f} | {t[2]:.4f} | {t[5]:.4f} | {t[-1]:.4f} | "
                         f"{t[-1] / t[0]:.3f} | {t[-1] / floor:.3f} | {best}: {t[best]:.4f} | {max(t):.4f} |")  # fmt: skip
        ok_rise = all(r["true"][-1] <= 1.05 * r["true"][0] for _c, r in by["readme"] if "error" not in r)
        ok_best = all(r["true"][r["best_itn"]] < max(r["true"]) or min(r["true"]) == max(r["true"])
                      for _c, r in by["readme"] if "error" not in r)  # fmt: skip
        lines.append(f"goals: final ≤ 1.05 × ITN 0 on every seed: {ok_rise}; median final / floor "
                     f"{np.median(finals) / floor:.3f} (≤ 1.3: {np.median(finals) / floor <= 1.3}); best never the "
                     f"worst true trial: {ok_best}")  # fmt: skip
    if "noise-free" in by:
        lines.append("\n## noise-free: S on ±20 % draws of the default plant, true MAER / the robot's floor by ITN")
        lines.append("| draw | floor % | ITN 0 | ITN 1 | ITN 2 | ITN 4 | ITN 6 |")
        lines.append("|---:|---:|---:|---:|---:|---:|---:|")
        worst = 0.0
        for c, r in by["noise-free"]:
            if "error" in r:
                continue
            f = extra["floors"][c.plant_file]
            t = [v / f for v in r["true"]]
            worst = max(worst, min(t[:5]))
            lines.append(f"| {c.seed} | {f:.4f} | {t[0]:.3f} | {t[1]:.3f} | {t[2]:.3f} | {t[4]:.3f} | {t[6]:.3f} |")
        lines.append(f"goal: within 1.2× by ITN 4 on every draw: {worst <= 1.2} (worst best-by-ITN-4 {worst:.3f}×)")
    for fam in ("robots", "cycling"):
        if fam not in by:
            continue
        lines.append(f"\n## {fam}: true MAER % by ITN, median over seeds (model-update / norm-optimal), with the limit")
        groups = {}
        for c, r in by[fam]:
            groups.setdefault((c.name, c.trajectory), {}).setdefault(c.law, []).append((c, r))
        for (name, traj), laws in groups.items():
            mu = [r for _c, r in laws.get("model-update", []) if "error" not in r]
            no = [r for _c, r in laws.get("norm-optimal", []) if "error" not in r]
            if not mu:
                continue
            changing = laws["model-update"][0][0].changing
            n = min(len(r["true"]) for r in mu)
            med = np.median([r["true"][:n] for r in mu], axis=0)
            med_no = np.median([r["true"][:n] for r in no], axis=0) if no else None
            lines.append(
                f"\n**{name}, {traj}** ({'changing: limit the lag bound' if changing else 'fixed: limit the best any law reached'})"
            )
            if changing:
                lags = [extra["lags"].get((name, traj, c.seed)) for c, r in laws["model-update"] if "error" not in r]
                limit = np.median([[np.nan if v is None else v for v in lg[:n]] for lg in lags], axis=0)
                lines.append("| ITN | " + " | ".join(str(k) for k in range(n)) + " |")
                lines.append("|---|" + "---:|" * n)
                lines.append("| model-update | " + " | ".join(fmt(v) for v in med) + " |")
                if med_no is not None:
                    lines.append("| norm-optimal | " + " | ".join(fmt(v) for v in med_no) + " |")
                lines.append("| lag bound | " + " | ".join("—" if not np.isfinite(v) else fmt(v) for v in limit) + " |")
                jumps, sums = [], []
                for (c, r), lg in zip([(c, r) for c, r in laws["model-update"] if "error" not in r], lags, strict=True):
                    t = r["true"]
                    for k in range(1, min(len(t), len(lg))):
                        if lg[k] is not None and t[k] > 2 * min(t[:k]) + lg[k]:
                            jumps.append((c.seed, k, round(t[k], 2), round(lg[k], 2)))
                    if all(v is not None for v in lg[1:9]) and len(t) >= 9:
                        sums.append(sum(t[1:9]) / sum(lg[1:9]))
                line = (
                    f"goals: never above 2× best so far + lag bound: {not jumps}{'' if not jumps else ' ' + str(jumps)}"
                )
                if sums:
                    line += f"; Σ ITN 1–8 / Σ lag bound: median {np.median(sums):.3f}, worst {max(sums):.3f}"
                if no and n >= 9:
                    vs = [a["true"][8] / b["true"][8] for a, b in zip(mu, no, strict=False)]
                    line += f"; ITN 8 vs norm-optimal: median {np.median(vs):.3f}×, worst {max(vs):.3f}×"
                lines.append(line)
            else:
                ref = min(min(r["true"][1:]) for r in mu + no)
                lines.append("| ITN | " + " | ".join(str(k) for k in range(n)) + " |")
                lines.append("|---|" + "---:|" * n)
                lines.append("| model-update / ref | " + " | ".join(f"{v / ref:.3f}" for v in med) + " |")
                if med_no is not None:
                    lines.append("| norm-optimal / ref | " + " | ".join(f"{v / ref:.3f}" for v in med_no) + " |")
                best_by = [min(r["true"][2:7]) / ref for r in mu]
                lines.append(f"reference {ref:.3f} %; model-update's best of ITN 2–6 over it: median "
                             f"{np.median(best_by):.3f}×, worst {max(best_by):.3f}×")  # fmt: skip
    ups = {}
    for c, r in results:
        if c.law == "model-update" and "error" not in r:
            ups.setdefault(c.trajectory, []).append([u for u in r["update_s"] if u is not None])
    lines.append("\n## update time (model-update, one core per run), s")
    for traj, runs in ups.items():
        allv = np.concatenate([np.asarray(u) for u in runs])
        first = np.median([np.median(u[1:4]) for u in runs if len(u) > 6])
        last = np.median([np.median(u[-3:]) for u in runs if len(u) > 6])
        lines.append(f"{traj}: median {np.median(allv):.2f}, 95th percentile {np.percentile(allv, 95):.2f}, max "
                     f"{allv.max():.2f}; ITN 1–3 median {first:.2f} vs the last three {last:.2f}")  # fmt: skip
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--robot-seeds", type=int, default=3)
    ap.add_argument("--only", default=",".join(FAMILIES))
    ap.add_argument("--robots", default=None, help="the robots family's shipped robots (default: all of them)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--gain", type=float, default=None, help="model-update's learning gain (default: learn's)")
    args = ap.parse_args()
    global GAIN
    GAIN = args.gain
    args.only = set(args.only.split(","))
    with tempfile.TemporaryDirectory(prefix="learn-trust-") as tmp_name:
        tmp = Path(tmp_name)
        todo = cases(args, tmp)
        print(f"{len(todo)} learn runs, {args.jobs} at a time", flush=True)

        def one(i_case):
            i, case = i_case
            res = host_ilc_learn(case, tmp / f"run{i:04d}")
            print(f"  {case.family} {case.name} {case.trajectory} {case.law} seed {case.seed}: "
                  f"{'ERROR' if 'error' in res else ' '.join(fmt(v) for v in res['true'])} ({res['wall_s']:.0f} s)",
                  flush=True)  # fmt: skip
            return case, res

        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(one, enumerate(todo)))
        extra: dict = {"lags": {}, "floors": {}}
        if "readme" in args.only:
            extra["floor_default_S"] = floor_of("default", "S")
        # the limits, solved in parallel: a drawn plant's floor, and a changing robot's lag bounds (the same for
        # every seed unless the robot varies at random: its only use of the seed)
        floors, lags = {}, {}
        for case, _res in results:
            if case.plant_file:
                floors.setdefault(case.plant_file, (case.plant_file, case.trajectory))
            if case.changing:
                lags[(case.name, case.trajectory, case.seed)] = (
                    case.robot_file,
                    case.trajectory,
                    case.seed if seeded(case.robot_file) else 0,
                    case.trials - 1,
                )
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            f_jobs = {k: pool.submit(floor_of, *v) for k, v in floors.items()}
            l_jobs = {v: pool.submit(lag_bounds, *v) for v in set(lags.values())}
            extra["floors"] = {k: f.result() for k, f in f_jobs.items()}
            extra["lags"] = {k: l_jobs[v].result() for k, v in lags.items()}
        lines = report(results, extra)
        print("\n".join(lines))
        print(f"\n{len(todo)} runs in {time.perf_counter() - t0:.0f} s")
        if args.json:
            args.json.write_text(json.dumps([{"case": dataclasses.asdict(c), **r} for c, r in results], indent=1))


if __name__ == "__main__":
    main()
