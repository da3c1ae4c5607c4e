"""Benchmark: system identification on the simulated device (identify issue, item 4).

The simulated device drives the default robot (known parameters) and its
motion capture adds N(0, 0.005 cm) noise.  ``identify`` records the paper's
sweep (0.2 → 1 Hz, 0.36 kV on 3 kV, 30 s) three times for estimation and a 0.5 Hz sine
and triangle for validation, through the ordinary trial machinery, and fits
the default free parameters (zeta, alpha, beta, k2, c2; k and m fixed: the
force scale is not identifiable, see ``host-ilc identify --help``) from a
start drawn ±30 % around the truth.  Per seed: each parameter's error, its
1σ from the Jacobian, and the validation fit % against the noisy measurement
(whose ceiling, the true robot's own fit to it, noise alone sets) and against the robot's
true displacement (the simulation knows it).

Run:  python bench/identify.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab import excitation
from host_ilc.lab.idrun import identify_meta, record_signals, records_from_run
from host_ilc.lab.rundir import RunDir
from host_ilc.learning.identify import DEFAULT_FREE, fit, fit_percent, model_output
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
NOISE = 0.005


def true_displacement(truth, config, rec):
    """What the simulated device's robot did (its own interpolation and plant), at the knots."""
    t_out = np.arange(int(round(rec.knots[-1] * config.output_rate_hz)) + 1) / config.output_rate_hz
    codes = np.round(np.interp(t_out, rec.knots, rec.volts / config.kv_per_code))
    x = VoltagePlant(truth, 1.0 / config.output_rate_hz, require_drivable=False).run(codes * config.kv_per_code).x
    return np.interp(rec.t, t_out, x)


def one(seed: int, tmp: Path, noise: float, repeats: int):
    config = RobotConfig.from_toml(ROBOT)
    truth = DEAParams.preset("default")
    rng = np.random.default_rng(100 + seed)
    start = truth.replace(**{k: getattr(truth, k) * rng.uniform(0.7, 1.3) for k in DEAParams.__dataclass_fields__
                             if k in DEFAULT_FREE})  # fmt: skip
    dt = 1.0 / config.knot_rate_hz
    signals = [("estimation", excitation.make("sweep", dt))] * repeats
    signals += [("validation", excitation.make("sine", dt)), ("validation", excitation.make("triangle", dt))]
    url = f"sim://?config={ROBOT}&speed=20&mocap_noise_cm={noise}&seed={seed}"
    with Link.open(url) as link:
        run = RunDir.create(tmp / f"run{seed}", identify_meta(url, signals, DEFAULT_FREE, "bench"), ROBOT.read_text(),
                            start.to_toml(), None, None)  # fmt: skip
        record_signals(link, config, signals, SimMocapSource(), run, say=lambda _l: None)
    est, val, _ = records_from_run(run)
    t0 = time.monotonic()
    res = fit(est, start, DEFAULT_FREE, validation=val, starts=4, seed=seed)
    fit_s = time.monotonic() - t0
    vs_truth = [fit_percent(true_displacement(truth, config, r), model_output(res.params, r)) for r in val]
    ceiling = [fit_percent(r.y, true_displacement(truth, config, r)) for r in val]  # the true robot's own fit
    errors = {k: 100 * (getattr(res.params, k) / getattr(truth, k) - 1) for k in DEFAULT_FREE}
    return errors, res.rel_std, list(res.fit_validation.values()), vs_truth, ceiling, fit_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--noise", type=float, default=NOISE, help="motion-capture noise σ, cm (default 0.005)")
    parser.add_argument("--repeats", type=int, default=3, help="sweep trials for estimation (default 3, as identify)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            rows.append(one(seed, Path(tmp), args.noise, args.repeats))
    print(
        f"{'parameter':<8} "
        + " ".join(f"{'seed ' + str(s):>9}" for s in range(args.seeds))
        + f" {'max |err|':>10} {'mean 1σ':>8}"
    )
    for k in DEFAULT_FREE:
        errs = [r[0][k] for r in rows]
        sig = statistics.mean(100 * r[1][k] for r in rows)
        print(f"{k:<8} " + " ".join(f"{e:>+8.1f}%" for e in errs) + f" {max(map(abs, errs)):>9.1f}% {sig:>7.1f}%")
    val = [v for r in rows for v in r[2]]
    tru = [v for r in rows for v in r[3]]
    ceil = [v for r in rows for v in r[4]]
    print(f"validation fit vs measured: min {min(val):.1f} %, median {statistics.median(val):.1f} % "
          f"(noise ceiling median {statistics.median(ceil):.1f} %)")  # fmt: skip
    print(
        f"validation fit vs true displacement: min {min(tru):.2f} %, median {statistics.median(tru):.2f} % (goal ≥ 95 %)"
    )
    print(f"fit time per seed: median {statistics.median(r[5] for r in rows):.1f} s (4 starts)")


if __name__ == "__main__":
    main()
