"""Crawling bench: the C path's cross-track error by run, and the time between cycles.

    python bench/crawl.py [--speed 20] [--runs 5] [--realtime-cycles 8]

1. Learns the step (``host-ilc learn`` on the built-in step reference, 4 trials, on ``sim://``).
2. ``host-ilc crawl --path C --runs R`` on ``sim://`` with the simulated robot's default imperfections (foot 3
   slips 30 %, the others 5 %; a 6° heading bias; 1.5°/cm of yaw; the floor drags 8 % along y) and prints,
   per run, the mean |cross-track error| measured and true (the simulated robot without camera noise), as a
   fraction of one step, and the ratio run 1 / run R (goal: >= 5, ending below 20 % of a step).
3. The time between cycles: from one cycle's last knot to the next one's knot 0, host seconds (goal: <= 0.1 s
   beyond the cycle itself), at the bench's speed and at speed 1 (real time, a short line), with its parts:
   choosing the step, uploading the feet (and the LUT when the level changes), the clock ping and the ARM lead.
   Its limit is the wire: one FEET_BEGIN/FEET_CHUNK/ARM round trip each at 250 kBd is well under a millisecond on
   ``sim://`` (no USB latency configured), so the figure is the host's own work plus the ARM lead (30 ms).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "robot.toml"


def host_ilc(*args: str) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "host_ilc", *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"host-ilc {' '.join(args[:1])} failed:\n{out.stderr}")
    return out


def gaps(run_dir: Path) -> dict:
    rows = []
    for f in sorted((run_dir / "runs").glob("*/cycles/*.json")):
        c = json.loads(f.read_text())
        if c.get("gap_s") is not None:
            rows.append((c["gap_s"], c["choose_s"], c["prepare_s"]))
    a = np.array(rows)
    return {
        "cycles": len(rows),
        "gap_median": float(np.median(a[:, 0])),
        "gap_p95": float(np.percentile(a[:, 0], 95)),
        "gap_max": float(a[:, 0].max()),
        "choose_median": float(np.median(a[:, 1])),
        "prepare_median": float(np.median(a[:, 2])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--realtime-cycles", type=int, default=8, help="cycles of the speed-1 gap measurement (0: skip)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        from host_ilc.lab.crawl_step import write_step_reference

        ref = write_step_reference(tmp / "step.csv")
        port = f"sim://?config={CONFIG}&speed={args.speed:g}"
        host_ilc("learn", "--port", port, "--config", str(CONFIG), "--trajectory", str(ref), "--trials", "4",
                 "--gait", "periodic", "--run-dir", str(tmp / "step"))  # fmt: skip
        out = host_ilc("crawl", "--port", port, "--config", str(CONFIG), "--path", "C", "--from-run",
                       str(tmp / "step"), "--runs", str(args.runs), "--run-dir", str(tmp / "c"), "--json")  # fmt: skip
        s = json.loads(out.stdout)
        step = s["step_cm"]
        print(f"C path on sim:// (speed {args.speed:g}, default imperfections), one step = {step:.4f} cm")
        print("| run | cycles | mean cross-track cm (% step) | true cm (% step) | max cm |")
        print("|---:|---:|---:|---:|---:|")
        for r in s["runs"]:
            print(f"| {r['run']} | {r['cycles']} | {r['mean_cross_track_cm']:.5f} ({100 * r['mean_over_step']:.1f} %) | "
                  f"{r['true_mean_cross_track_cm']:.5f} ({100 * r['true_mean_over_step']:.1f} %) | "
                  f"{r['max_cross_track_cm']:.5f} |")  # fmt: skip
        first, last = s["runs"][0], s["runs"][-1]
        print(f"run 1 / run {last['run']}: {first['mean_cross_track_cm'] / last['mean_cross_track_cm']:.1f}x "
              f"(goal >= 5); last run {100 * last['true_mean_over_step']:.1f} % of a step true (goal < 20 %)")  # fmt: skip
        g = gaps(tmp / "c")
        print(f"time between cycles at speed {args.speed:g} ({g['cycles']} gaps): median {g['gap_median']:.3f} s, "
              f"95th percentile {g['gap_p95']:.3f} s, max {g['gap_max']:.3f} s; of which choosing the step "
              f"{g['choose_median'] * 1000:.0f} ms and feet + ping + ARM {g['prepare_median'] * 1000:.0f} ms "
              f"(medians); the ARM lead is 30 ms (goal: <= 0.1 s)")  # fmt: skip
        if args.realtime_cycles:
            out = host_ilc("crawl", "--port", f"sim://?config={CONFIG}&speed=1", "--config", str(CONFIG), "--path",
                           "line", "--size", "0.15", "--from-run", str(tmp / "step"), "--runs", "1", "--steps",
                           str(args.realtime_cycles), "--run-dir", str(tmp / "rt"), "--json")  # fmt: skip
            g = gaps(tmp / "rt")
            print(f"time between cycles in real time (speed 1, {g['cycles']} gaps, 6 s cycles): median "
                  f"{g['gap_median']:.3f} s, max {g['gap_max']:.3f} s")  # fmt: skip


if __name__ == "__main__":
    main()
