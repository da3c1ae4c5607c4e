"""Benchmark: host-ilc learn's wall-clock overhead per trial beyond the trial's own duration (learn issue, item 8).

Each trial's cycle is timed from one trial's report line to the next: the
LUT conversion, upload and verification, clock sync, arming lead, the wait
for TRIAL_DONE, taking the measurement, the law's update and the atomic
save.  The trial's own duration, (knots − 1) / knot rate divided by the
device's speed factor, is subtracted.  Goal: ≤ 0.5 s at 1 000 knots.

Targets: the simulated device behind a USB-like link (4 ms latency, 1 ms
jitter each way) and the generated firmware emulated in simavr (emu://,
skipped without the AVR tools).  Trajectory M: 40 s = 1 001 knots at 25 Hz.

Run:  python bench/learn_overhead.py [--trials 5] [--no-emulator]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from host_ilc.device.emulator import missing_tools
from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta
from host_ilc.lab.measure import open_source
from host_ilc.lab.rundir import RunDir
from host_ilc.robot.params import DEAParams

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"


def measure(url: str, speed: float, trials: int) -> list[float]:
    config = RobotConfig.from_toml(ROBOT)
    params = DEAParams.preset("default")
    plan = Plan.build(LearnSettings(trajectory="M", trials=trials), config, params)
    duration = (plan.t.size - 1) / config.knot_rate_hz / speed
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp, Link.open(url) as link:
        link.check_config(config)
        run = RunDir.create(Path(tmp) / "run", run_meta(plan, url, "bench", None), ROBOT.read_text(),
                            params.to_toml(), plan.t, plan.y_d)  # fmt: skip
        stamps.append(time.monotonic())
        learn(link, open_source("auto", url), plan, run, say=lambda _line: stamps.append(time.monotonic()))
    return [b - a - duration for a, b in zip(stamps[:-1], stamps[1:], strict=True)], plan.t.size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--no-emulator", action="store_true")
    args = parser.parse_args()
    targets = [(f"sim://?config={ROBOT}&speed=20&latency_ms=4&jitter_ms=1", 20.0, "simulated device, USB-like link")]
    if not args.no_emulator and not missing_tools():
        targets.append((f"emu://?config={ROBOT}&speed=2", 2.0, "emulated firmware (simavr, speed 2)"))
    print(f"{'target':<36} {'knots':>6} {'median s':>9} {'max s':>7}  (goal ≤ 0.5 s)")
    for url, speed, label in targets:
        over, knots = measure(url, speed, args.trials)
        print(f"{label:<36} {knots:>6} {statistics.median(over):>9.3f} {max(over):>7.3f}")


if __name__ == "__main__":
    main()
