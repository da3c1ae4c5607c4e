"""Benchmark: simulation speed on one core (issue: foundation, item 10).

Measures, with the library only (no file output):

* 50 D² iterations of the ``M`` trajectory at dt = 1 ms (40 001 samples) on
  the linear virtual-input model -- goal under 1 s;
* one trial of the nonlinear voltage-driven plant on ``M`` at dt = 1 ms --
  goal under 0.5 s.

Run:  python bench/simulate.py [--repeat 5]
Prints the best and median wall time of each and the ratio to its goal.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the goal is stated

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from host_ilc.learning.laws import D2Law  # noqa: E402
from host_ilc.learning.simulate import simulate  # noqa: E402
from host_ilc.robot.params import DEAParams  # noqa: E402
from host_ilc.robot.plant import VoltagePlant  # noqa: E402
from host_ilc.robot.trajectory import builtin  # noqa: E402


def timed(func, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        pinned = "pinned to one core"
    except (AttributeError, OSError):
        pinned = "not pinned"
    dt = 1e-3
    t, y_d = builtin("M").sample(dt)
    params = DEAParams.preset("default")
    law = D2Law(0.05, dt)

    def linear_50():
        simulate(params, law, t, y_d, iterations=50, model="linear", keep=lambda k: False)

    plant = VoltagePlant(params, dt)
    volts = np.clip(1.8 + 1.6 * y_d / y_d.max(), 0, params.v_max)

    def voltage_trial():
        plant.run(volts)

    def voltage_iteration():
        simulate(params, law, t, y_d, iterations=1, model="voltage", keep=lambda k: False)

    print(f"host-ilc simulation benchmark ({pinned}; {t.size} samples per trial, dt = {dt} s)")
    for label, func, goal in (
        ("linear model, M, 50 iterations (51 trials incl. the zeroth)", linear_50, 1.0),
        ("voltage-driven plant, M, one trial", voltage_trial, 0.5),
        ("voltage model, M, iterations 0 and 1 (eq. 16 + plant + update, 2 trials)", voltage_iteration, 1.0),
    ):
        times = timed(func, args.repeat)
        best, median = min(times), statistics.median(times)
        print(f"{label}: best {best:.3f} s, median {median:.3f} s, goal {goal} s, median/goal = {median / goal:.2f}")


if __name__ == "__main__":
    main()
