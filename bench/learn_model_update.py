"""Benchmark: the model-update law against learn's default, on the simulated device, beside each robot's floor.

Every run is ``learn`` itself (the library's loop, the protocol and the simulated device over ``sim://``,
played 200× faster than real time), on a true robot the law never saw: the default plant with every
parameter scaled by U[0.8, 1.2] (``draw_mismatch``, seeds 11–13), motion-capture noise 0.002 and 0.005 cm.
Trajectories: the paper's S and M, and two of this bench's own (``bump``: two 15 s bumps of 0.15 cm, each
back to 0; ``stairs``: 0.08 → 0.2 → 0.12 cm in smooth steps over 24 s).  Reported per run: the **true** MAER
of each ITN (the simulated robot's displacement without the camera's noise), the true robot's floor (the
best table on it, :func:`host_ilc.learning.best_input.best_input`), final/floor, the first ITN within 1.2×
of the floor, the trials worse than the best so far by more than the noise (2σ/max|y_d|), and the
longest law update (one core).  Then two special cases:

* **out of the model**: the simulated robot's amplifier chain as README wires it (the 16 Hz RC corner plus
  a 20 ms amplifier lag, ``sim://…&amp_rc_hz=16&amp_lag_ms=20``), which no law models; its floor is the
  solver's on a pipeline that includes the chain;
* **the moonshot**: ``host-ilc identify`` on the simulated robot, then ``learn --plant identified.toml``:
  ITN 0's true MAER against the floor.

Run:  OMP_NUM_THREADS=1 python bench/learn_model_update.py [--quick] [--trials 6]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, as the goal says
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from host_ilc.cli.main import main as cli  # noqa: E402
from host_ilc.device.link import Link  # noqa: E402
from host_ilc.firmware.robotconfig import RobotConfig  # noqa: E402
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta  # noqa: E402
from host_ilc.lab.rundir import RunDir  # noqa: E402
from host_ilc.learning.best_input import best_input  # noqa: E402
from host_ilc.learning.robustness import draw_mismatch  # noqa: E402
from host_ilc.measurement.sources import SimMocapSource  # noqa: E402
from host_ilc.robot.params import DEAParams  # noqa: E402
from host_ilc.robot.playback import Amplifier, Playback  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
SEEDS = (11, 12, 13)
NOISES = (0.002, 0.005)
LAWS = ("model-update", "norm-optimal")


def references() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """This bench's two references (also bench/best_input.py's): name -> (t in s, y in cm) on the 25 Hz knots."""
    t = np.arange(0.0, 30.0 + 1e-9, 0.04)
    s = np.arange(0.0, 24.0 + 1e-9, 0.04)

    def step(a, t0, t1):
        x = np.clip((s - t0) / (t1 - t0), 0.0, 1.0)
        return a * x * x * (3 - 2 * x)

    return {
        "bump": (t, 0.15 * np.sin(np.pi * t / 15.0) ** 2),
        "stairs": (s, step(0.08, 0, 4) + step(0.12, 8, 12) + step(-0.08, 16, 20)),
    }


def own_trajectories(folder: Path) -> dict[str, str]:
    """:func:`references` written as CSV files (t in s, y in cm) for ``learn``."""
    out = {}
    for name, (tt, yy) in references().items():
        path = folder / f"{name}.csv"
        path.write_text("t,y\n" + "".join(f"{a:.2f},{b:.9f}\n" for a, b in zip(tt, yy, strict=True)))
        out[name] = str(path)
    return out


def one_run(folder, trajectory, law, truth_file, noise, seed, trials, nominal, extra_url="", plant_for_law=None):
    """One learn run on sim://; the summary and the longest update (s)."""
    config = RobotConfig.from_toml(ROBOT)
    settings = LearnSettings(trajectory=trajectory, trials=trials, law=law)
    if law != "norm-optimal":
        settings.gain = settings.q_cutoff_hz = None
    plan = Plan.build(settings, config, plant_for_law or nominal)
    plan.noise_cm = noise
    url = f"sim://?config={ROBOT}&speed=200&mocap_noise_cm={noise}&seed={seed}&plant={truth_file}{extra_url}"
    run_dir = Path(tempfile.mkdtemp(dir=folder))
    run = RunDir.create(run_dir / "run", run_meta(plan, url, "sim", None), ROBOT.read_text(),
                        plan.params.to_toml(), plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip
    with Link.open(url) as link:
        link.check_config(config)
        out = learn(link, SimMocapSource(), plan, run, say=lambda _line: None)
    updates = [json.loads((d / "trial.json").read_text())["durations"].get("update_s", 0.0)
               for d in sorted((run.path / "trials").iterdir())]  # fmt: skip
    return out, plan, max(updates)


def floor_of(truth: DEAParams, plan: Plan, amplifier: Amplifier | None = None) -> float:
    config = plan.config
    pb = Playback.of(config, truth.v_max)
    if amplifier is not None:
        pb = Playback(pb.knot_rate_hz, pb.output_rate_hz, pb.kv_per_code, pb.top_code, amplifier)
    return best_input(truth, plan.y_d, pb).maer


def figures(out: dict, floor: float, noise: float, plan: Plan) -> dict:
    true = [r["true_maer"] for r in out["trials"] if r["status"] == "ok"]
    margin = 100.0 * 2.0 * noise / float(np.max(np.abs(plan.y_d)))
    worse = sum(1 for k in range(1, len(true)) if true[k] > min(true[:k]) + margin)
    within = next((k for k, v in enumerate(true) if v <= 1.2 * floor), None)
    return {"true": true, "floor": floor, "final_over_floor": true[-1] / floor, "itn_within_1_2": within,
            "worse_than_best": worse, "best_over_floor": min(true) / floor}  # fmt: skip


def row_text(name, law, noise, fig, update_s):
    within = "-" if fig["itn_within_1_2"] is None else str(fig["itn_within_1_2"])
    per = " ".join(f"{v:6.2f}" for v in fig["true"])
    return (f"{name:<14} {law:<13} {noise:5.3f}  floor {fig['floor']:6.3f}  true by ITN {per}  final/floor "
            f"{fig['final_over_floor']:5.2f}  best/floor {fig['best_over_floor']:5.2f}  ≤1.2× at ITN {within:>2}  "
            f"worse {fig['worse_than_best']}  update {update_s:4.1f} s")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=6, help="ITNs per run (default 6)")
    parser.add_argument("--quick", action="store_true", help="one seed, one noise level, S and M only")
    parser.add_argument("--json", type=Path, default=None, help="also write every figure to this JSON file")
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    results = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        trajectories = {"S": "S", "M": "M", **({} if args.quick else own_trajectories(folder))}
        seeds = SEEDS[:1] if args.quick else SEEDS
        noises = NOISES[:1] if args.quick else NOISES
        print(f"true MAER % by ITN on the simulated device; {args.trials} ITNs; true robots: default ±20 % draws "
              f"(seeds {', '.join(map(str, seeds))})")  # fmt: skip
        for seed in seeds:
            truth = draw_mismatch(nominal, 0.2, np.random.default_rng(seed))
            truth_file = folder / f"truth-{seed}.toml"
            truth_file.write_text(truth.to_toml())
            for tname, traj in trajectories.items():
                floor = None
                for noise in noises:
                    for law in LAWS:
                        out, plan, upd = one_run(folder, traj, law, truth_file, noise, seed, args.trials, nominal)
                        floor = floor if floor is not None else floor_of(truth, plan)
                        fig = figures(out, floor, noise, plan)
                        name = f"{tname} seed {seed}"
                        print(row_text(name, law, noise, fig, upd), flush=True)
                        results.append({"case": name, "law": law, "noise": noise, "update_s": upd, **fig})
        # out of the model: the amplifier chain
        seed = seeds[0]
        truth_file = folder / f"truth-{seed}.toml"
        truth = DEAParams.from_toml(truth_file)
        amp = Amplifier(16.0, 0.020)
        for law in LAWS:
            out, plan, upd = one_run(folder, "M", law, truth_file, 0.002, seed, args.trials, nominal,
                                     extra_url="&amp_rc_hz=16&amp_lag_ms=20")  # fmt: skip
            fig = figures(out, floor_of(truth, plan, amp), 0.002, plan)
            print(row_text(f"M+amp s{seed}", law, 0.002, fig, upd) + "  (16 Hz RC + 20 ms lag)", flush=True)
            results.append({"case": f"M amplifier chain seed {seed}", "law": law, "noise": 0.002, "update_s": upd,
                            **fig})  # fmt: skip
        # the moonshot: identify the simulated robot, then learn on the identified plant
        url = f"sim://?config={ROBOT}&speed=200&mocap_noise_cm=0.002&seed={seed}&plant={truth_file}"
        ident = folder / "identified.toml"
        rc = cli(["identify", "--port", url, "--config", str(ROBOT), "--run-dir", str(folder / "ident"), "--out",
                  str(ident), "--no-plot", "--rest", "0", "--json"])  # fmt: skip
        if rc == 0:
            identified = DEAParams.from_toml(ident)
            for tname in ("S", "M"):
                out, plan, upd = one_run(folder, tname, "model-update", truth_file, 0.002, seed, 2, nominal,
                                         plant_for_law=identified)  # fmt: skip
                fig = figures(out, floor_of(truth, plan), 0.002, plan)
                print(f"moonshot {tname} seed {seed}: after identify, ITN 0 true {fig['true'][0]:.3f} % = "
                      f"{fig['true'][0] / fig['floor']:.2f}× the floor {fig['floor']:.3f} %; ITN 1 "
                      f"{fig['true'][1] / fig['floor']:.2f}×", flush=True)  # fmt: skip
                results.append({"case": f"moonshot {tname} seed {seed}", "law": "model-update (identified plant)",
                                "noise": 0.002, "update_s": upd, **fig})  # fmt: skip
        else:
            print("moonshot: identify failed on the simulated robot (see above)")
    mu = [r for r in results if r["law"] == "model-update" and not r["case"].startswith(("M amp", "moonshot"))]
    print(f"\nmodel-update over {len(mu)} runs: median final/floor {np.median([r['final_over_floor'] for r in mu]):.2f}, "
          f"worst {max(r['final_over_floor'] for r in mu):.2f}; longest update {max(r['update_s'] for r in mu):.1f} s; "
          f"runs with a trial worse than the best by more than the noise: {sum(r['worse_than_best'] > 0 for r in mu)}")  # fmt: skip
    no = [r for r in results if r["law"] == "norm-optimal" and not r["case"].startswith("M amp")]
    if no:
        print(f"norm-optimal (learn's default) over {len(no)} runs: median final/floor "
              f"{np.median([r['final_over_floor'] for r in no]):.2f}, worst {max(r['final_over_floor'] for r in no):.2f}")  # fmt: skip
    print(f"bench time {time.perf_counter() - t_start:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, default=lambda v: None if isinstance(v, float) and
                                        not math.isfinite(v) else v))  # fmt: skip


if __name__ == "__main__":
    main()
