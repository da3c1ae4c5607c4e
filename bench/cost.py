"""Benchmark: cost growth of the norm-optimal update, lifted versus O(n) (learning issue, item 6).

Update time (median of repeats, setup excluded and reported separately) and
peak memory (tracemalloc) at n = 10³, 10⁴, 10⁵ samples for the O(n)
two-point-boundary solver, and for the dense lifted solver as far as this
machine can go (its memory is 3 n² doubles: 10⁴ needs 2.4 GB and about a minute,
10⁵ would need 240 GB).  Model: the default robot at dt = 1 ms.  Goal: O(n) at 10⁵
under 0.2 s.

Run:  python bench/cost.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import statistics  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from host_ilc.learning.laws.norm_optimal import RiccatiSolver, solve_lifted  # noqa: E402
from host_ilc.robot.model import StateSpace  # noqa: E402
from host_ilc.robot.params import DEAParams  # noqa: E402


def measure(func, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    tracemalloc.start()
    func()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return statistics.median(times), peak


def main() -> None:
    params = DEAParams.preset("default")
    model = StateSpace.from_params(params).discretize(1e-3)
    s = 1e-3 * (params.mass_model / params.k) ** 2
    rng = np.random.default_rng(0)
    print("norm-optimal update, default robot, dt = 1 ms, one core")
    print(f"{'n':>8} {'solver':<10} {'setup s':>9} {'update s':>10} {'peak MB':>9}")
    results = {}
    for n in (1_000, 10_000, 100_000):
        e = np.concatenate(([0.0], 0.05 * rng.standard_normal(n)))
        u = np.zeros(n + 1)
        start = time.perf_counter()
        solver = RiccatiSolver(model, 1.0, s)
        setup = time.perf_counter() - start
        t_fast, m_fast = measure(lambda solver=solver, e=e, u=u: solver(e, u), 5)
        results[("O(n)", n)] = t_fast
        print(f"{n:>8} {'O(n)':<10} {setup:>9.3f} {t_fast:>10.4f} {m_fast / 1e6:>9.1f}")
        if n <= 4_000:
            t_lift, m_lift = measure(lambda e=e, u=u: solve_lifted(model, e, u, 1.0, s), 1)
            results[("lifted", n)] = t_lift
            print(f"{n:>8} {'lifted':<10} {'':>9} {t_lift:>10.4f} {m_lift / 1e6:>9.1f}")
    for n in (2_000, 4_000, 10_000):
        e = np.concatenate(([0.0], 0.05 * rng.standard_normal(n)))
        u = np.zeros(n + 1)
        t_lift, m_lift = measure(lambda e=e, u=u: solve_lifted(model, e, u, 1.0, s), 1)
        results[("lifted", n)] = t_lift
        print(f"{n:>8} {'lifted':<10} {'':>9} {t_lift:>10.4f} {m_lift / 1e6:>9.1f}")
    growth = np.log(results[("lifted", 10_000)] / results[("lifted", 1_000)]) / np.log(10)
    print(
        f"lifted time grows as n^{growth:.2f} (1e3 -> 1e4); at 1e5 it would take about "
        f"{results[('lifted', 10_000)] * 10**growth:.0f} s and 240 GB"
    )
    print(
        f"O(n) at 1e5: {results[('O(n)', 100_000)]:.4f} s (goal 0.2 s, ratio {results[('O(n)', 100_000)] / 0.2:.2f}); "
        f"lifted/O(n) at 1e3: {results[('lifted', 1_000)] / results[('O(n)', 1_000)]:.0f}x"
    )


if __name__ == "__main__":
    main()
