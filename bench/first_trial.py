"""Benchmark: the first trial on a robot the plant file does not describe (ITN 0 and ITN 1 of model-update).

On ±20 % draws of the default plant (every parameter scaled by U[0.8, 1.2], ``draw_mismatch``, seeds 1–N),
for the paper's S and M and this project's ``bump`` and ``stairs``: the **true** MAER (the simulated robot
without the camera's noise) of ITN 0 and of ITN 1 after model-update has learned from ITN 0, for each way of
choosing ITN 0's table without an identified plant:

* ``optimum``: the nominal plant's best table at full scale (capped below the nominal pull-in): the law's
  ``first_trial="optimum"`` (before issue 25 the only one);
* ``probe``: ``learn --first-trial probe`` (the default on a preset plant): a 20 s probe trial
  (:func:`host_ilc.lab.learn.probe_signal`, identify's sweep, feet off) played on the robot first, the law
  fitted to it (``ModelUpdateLaw.probe``), ITN 0 the best table on the fit;
* ``scaled 0.8``: a cautious table for comparison, ``optimum``'s squared voltage (the DEA's force) times 0.8.

Each trial is played on the exact pipeline (integer codes, the device's interpolation, Vmax, the stick–slip
robot), the law learns from the measured displacement (the true one plus white camera noise of 0.002 cm at
the knots, seeded), as ``learn`` does on ``sim://``.  Printed: per trajectory the median and the largest true
MAER of ITN 0 and ITN 1 for each choice, and each draw's floor (the best table on the true robot) beside them.

Run:  OMP_NUM_THREADS=1 python bench/first_trial.py [--draws 12] [--trajectories S,M,bump,stairs]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from host_ilc.lab.learn import probe_signal  # noqa: E402
from host_ilc.learning.best_input import best_input  # noqa: E402
from host_ilc.learning.laws.model_update import ModelUpdateLaw  # noqa: E402
from host_ilc.learning.metrics import maer  # noqa: E402
from host_ilc.learning.robustness import draw_mismatch  # noqa: E402
from host_ilc.robot.params import DEAParams  # noqa: E402
from host_ilc.robot.playback import Playback  # noqa: E402
from host_ilc.robot.trajectory import builtin  # noqa: E402
from learn_model_update import references  # noqa: E402  (bench/ is the script's folder)

NOISE_CM = 0.002
CHOICES = ("optimum", "probe", "scaled 0.8")


def play(truth: DEAParams, pb: Playback, u: np.ndarray) -> np.ndarray:
    """The true robot's displacement at the knots (cm) for the law's input ``u`` (kV²), as the device plays it."""
    return pb.at_knots(pb.play(pb.plant(truth), pb.codes_of(np.sqrt(np.clip(u, 0.0, None)))).x)


def two_trials(nominal, truth, y_d, choice, seed) -> tuple[float, float]:
    """True MAER of ITN 0 and ITN 1."""
    pb = Playback.default(nominal.v_max)
    law = ModelUpdateLaw(nominal, 1.0 / pb.knot_rate_hz, pb)
    rng = np.random.default_rng(seed)
    if choice == "probe":
        exc = probe_signal(1.0 / pb.knot_rate_hz, pb.v_top, nominal)
        codes = pb.codes_of(exc.volts)
        x = pb.at_knots(pb.play(pb.plant(truth), codes).x)
        law.probe(exc.t, codes * pb.kv_per_code, x + NOISE_CM * rng.standard_normal(x.size))
    u0 = law.initial_input(y_d)
    if choice == "scaled 0.8":
        u0 = 0.8 * u0
    x0 = play(truth, pb, u0)
    u1 = law.update(u0, y_d - (x0 + NOISE_CM * rng.standard_normal(x0.size)))
    x1 = play(truth, pb, u1)
    return maer(y_d, x0), maer(y_d, x1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--draws", type=int, default=12, help="±20 %% draws (seeds 1..N; default 12)")
    parser.add_argument("--trajectories", default="S,M,bump,stairs", help="comma-separated (default: all four)")
    args = parser.parse_args()
    nominal = DEAParams.preset("default")
    own = {name: y for name, (_t, y) in references().items()}
    names = args.trajectories.split(",")
    draws = [draw_mismatch(nominal, 0.2, np.random.default_rng(seed)) for seed in range(1, args.draws + 1)]
    print(f"{args.draws} draws of ±20 %, camera noise {NOISE_CM} cm; true MAER %, median (largest)")
    print(f"{'trajectory':<10} {'floor':>16}  " + "  ".join(f"{c + ' ITN 0':>20} {c + ' ITN 1':>20}" for c in CHOICES))
    print("(per draw: ITN 0 and ITN 1 for each choice)")
    for name in names:
        y_d = own[name] if name in own else builtin(name).sample(0.04)[1]
        floors = [best_input(d, y_d, Playback.default(d.v_max)).maer for d in draws]
        row = {c: np.array([two_trials(nominal, d, y_d, c, s) for s, d in enumerate(draws)]) for c in CHOICES}
        cells = []
        for c in CHOICES:
            for itn in (0, 1):
                v = row[c][:, itn]
                cells.append(f"{np.median(v):9.3f} ({np.max(v):8.3f})")
        print(f"{name:<10} {np.median(floors):7.3f} ({max(floors):6.3f})  " + "  ".join(cells), flush=True)
        for i, d in enumerate(draws):
            per = "  ".join(f"{c} {row[c][i, 0]:8.3f} {row[c][i, 1]:8.3f}" for c in CHOICES)
            print(f"    draw {i + 1:>2}: floor {floors[i]:8.3f}  {per}  ({d.label})", flush=True)


if __name__ == "__main__":
    main()
