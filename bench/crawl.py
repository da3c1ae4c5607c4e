"""Crawling bench: the C path's cross-track error by run, and the time between cycles.

    python bench/crawl.py [--speed 20] [--runs 5] [--start both] [--size CM] [--hogs 2] [--loaded-cycles 80]
                          [--realtime-cycles 8]

1. Learns the step (``host-ilc learn`` on the built-in step reference, 4 trials, on ``sim://``).
2. ``host-ilc crawl --path C --runs R`` on ``sim://`` with the simulated robot's default imperfections (foot 3
   slips 30 %, the others 5 %; a 6° heading bias; 1.5°/cm of yaw; the floor drags 8 % along y) and prints,
   per run, the mean |cross-track error| measured and true (the simulated robot without camera noise), as a
   fraction of one step, and the ratio run 1 / run R (goal: >= 5, ending below 20 % of a step), and the heading
   each run began at: with ``--start hand`` (the simulated hand puts the robot back before each run) and with
   ``--start walk`` (walked back; the yaw carries over), both by default.
3. The time between cycles: from one cycle's last knot to the next one's knot 0, host seconds (goal: <= 0.1 s
   at the 95th percentile beyond the cycle itself, under load), at the bench's speed, beside ``--hogs`` CPU hogs
   (default 2, a line of ``--loaded-cycles`` cycles), and at speed 1 (real time, a short line), with its parts
   (:data:`PARTS`): TRIAL_DONE's arrival, the pose, saving and display, choosing the step, uploading the feet
   (and the LUT when the level changes) with the clock ping and ARM, and the ARM lead.
   Its limit is the wire: one FEET_BEGIN/FEET_CHUNK/ARM round trip each at 250 kBd is well under a millisecond on
   ``sim://`` (no USB latency configured), so the figure is the host's own work plus the ARM lead (30 ms).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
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


def learn_step(port: str, run_dir: Path, run=None) -> Path:
    """Learn the crawl's step into ``run_dir``: ``host-ilc learn`` on the built-in step reference, 4 trials, gait
    periodic (``run``: how host-ilc is run, default :func:`host_ilc`)."""
    from host_ilc.lab.crawl_step import write_step_reference

    ref = write_step_reference(run_dir.parent / "step.csv")
    (run or host_ilc)("learn", "--port", port, "--config", str(CONFIG), "--trajectory", str(ref), "--trials", "4",
                      "--gait", "periodic", "--run-dir", str(run_dir))  # fmt: skip
    return run_dir


#: The parts of a gap, from one cycle's last knot to the next one's knot 0, in order (host s).
PARTS = (
    ("TRIAL_DONE", "the last knot to TRIAL_DONE read"),
    ("pose", "TRIAL_DONE to the pose after the cycle"),
    ("save+show", "the pose to the next cycle's start: saving the cycle, the display, the live view"),
    ("choose", "choosing the next step"),
    ("feet+ping+ARM", "uploading the feet (and a LUT), the clock ping, the ARM round trip"),
    ("lead", "ARM acknowledged to knot 0 (the ARM lead, 30 ms)"),
)


def gap_parts(run_dir: Path) -> dict[str, np.ndarray]:
    """Each gap cut into :data:`PARTS` from consecutive cycle records (same run); the parts add up to the gap."""
    out: dict[str, list[float]] = {name: [] for name, _ in PARTS}
    out["gap"] = []
    for run in sorted((run_dir / "runs").glob("*")):
        cyc = [json.loads(f.read_text()) for f in sorted((run / "cycles").glob("*.json"))]
        for prev, c in zip(cyc[:-1], cyc[1:], strict=True):
            if c.get("gap_s") is None or "done_host_s" not in prev:
                continue
            out["TRIAL_DONE"].append(prev["done_host_s"] - prev["end_host_s"])
            out["pose"].append(prev["pose_host_s"] - prev["done_host_s"])
            out["save+show"].append(c["t0_host_s"] - prev["pose_host_s"])
            out["choose"].append(c["choose_s"])
            out["feet+ping+ARM"].append(c["armed_host_s"] - c["t0_host_s"] - c["choose_s"])
            out["lead"].append(c["knot0_host_s"] - c["armed_host_s"])
            out["gap"].append(c["gap_s"])
    return {k: np.array(v) for k, v in out.items()}


def print_parts(parts: dict[str, np.ndarray], label: str) -> None:
    g = parts["gap"]
    print(f"gaps between cycles {label} ({g.size} gaps): median {np.median(g):.3f} s, 95th percentile "
          f"{np.percentile(g, 95):.3f} s, max {g.max():.3f} s; {100 * np.mean(g > 0.1):.0f} % above 0.1 s")  # fmt: skip
    print("| part | median ms | p95 ms | max ms |")
    print("|---|---:|---:|---:|")
    for name, what in PARTS:
        v = parts[name] * 1000
        print(f"| {name}: {what} | {np.median(v):.1f} | {np.percentile(v, 95):.1f} | {v.max():.1f} |")


@contextlib.contextmanager
def hogs(n: int):
    """``n`` processes that spin a CPU each while the body runs (the loaded machine the goal is stated for)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--realtime-cycles", type=int, default=8, help="cycles of the speed-1 gap measurement (0: skip)")
    ap.add_argument("--hogs", type=int, default=2, help="CPU hogs beside the loaded gap measurement (0: skip it)")
    ap.add_argument("--loaded-cycles", type=int, default=150, help="cycles of the loaded gap measurement")
    ap.add_argument("--warm", type=float, default=60.0,
                    help="seconds the hogs run before the loaded measurement, so that the load average shows them")  # fmt: skip
    ap.add_argument(
        "--start",
        choices=("hand", "walk", "both"),
        default="both",
        help="how each run starts: crawl's --start, or both in turn (default)",
    )
    ap.add_argument("--size", type=float, default=None, help="crawl's --size, cm (default: its default)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        port = f"sim://?config={CONFIG}&speed={args.speed:g}"
        learn_step(port, tmp / "step", host_ilc)
        starts = ("hand", "walk") if args.start == "both" else (args.start,)
        for how in starts:
            size = ["--size", f"{args.size:g}"] if args.size else []
            out = host_ilc("crawl", "--port", port, "--config", str(CONFIG), "--path", "C", *size, "--from-run",
                           str(tmp / "step"), "--runs", str(args.runs), "--start", how, "--run-dir",
                           str(tmp / ("c" if how == starts[0] else f"c-{how}")), "--json")  # fmt: skip
            s = json.loads(out.stdout)
            step = s["step_cm"]
            print(f"C path on sim:// (speed {args.speed:g}, default imperfections), --start {how}"
                  f"{f', --size {args.size:g} cm' if args.size else ''}, one step = {step:.4f} cm")  # fmt: skip
            print("| run | cycles | began at, deg from the start heading | placements | mean cross-track cm (% step) "
                  "| true cm (% step) | max cm |")  # fmt: skip
            print("|---:|---:|---:|---:|---:|---:|---:|")
            for r in s["runs"]:
                print(f"| {r['run']} | {r['cycles']} | {r['start_heading_offset_deg']:+.2f} | {r['placements']} | "
                      f"{r['mean_cross_track_cm']:.5f} ({100 * r['mean_over_step']:.1f} %) | "
                      f"{r['true_mean_cross_track_cm']:.5f} ({100 * r['true_mean_over_step']:.1f} %) | "
                      f"{r['max_cross_track_cm']:.5f} |")  # fmt: skip
            first, last = s["runs"][0], s["runs"][-1]
            print(f"--start {how}: run 1 / run {last['run']}: "
                  f"{first['mean_cross_track_cm'] / last['mean_cross_track_cm']:.1f}x measured, "
                  f"{first['true_mean_cross_track_cm'] / last['true_mean_cross_track_cm']:.1f}x true (goal >= 5); "
                  f"last run {100 * last['true_mean_over_step']:.1f} % of a step true (goal < 20 %); start headings "
                  f"within {max(abs(r['start_heading_offset_deg']) for r in s['runs']):.2f} deg of the start's")  # fmt: skip
        g = gaps(tmp / "c")
        print(f"time between cycles at speed {args.speed:g} ({g['cycles']} gaps): median {g['gap_median']:.3f} s, "
              f"95th percentile {g['gap_p95']:.3f} s, max {g['gap_max']:.3f} s; of which choosing the step "
              f"{g['choose_median'] * 1000:.0f} ms and feet + ping + ARM {g['prepare_median'] * 1000:.0f} ms "
              f"(medians); the ARM lead is 30 ms (goal: <= 0.1 s)")  # fmt: skip
        print_parts(gap_parts(tmp / "c"), f"at speed {args.speed:g}, the C's {args.runs} runs, beside nothing")
        if args.hogs:
            with hogs(args.hogs):
                time.sleep(args.warm)
                load0 = os.getloadavg()[0]
                host_ilc("crawl", "--port", port, "--config", str(CONFIG), "--path", "line", "--size", "5",
                         "--from-run", str(tmp / "step"), "--runs", "1", "--steps", str(args.loaded_cycles),
                         "--run-dir", str(tmp / "loaded"), "--json")  # fmt: skip
                load = os.getloadavg()[0]
            print_parts(gap_parts(tmp / "loaded"), f"at speed {args.speed:g} on a line, beside {args.hogs} CPU hogs "
                        f"(1-min load {load0:.1f} at its start, {load:.1f} at its end, on {os.cpu_count()} cores)")  # fmt: skip
        if args.realtime_cycles:
            out = host_ilc("crawl", "--port", f"sim://?config={CONFIG}&speed=1", "--config", str(CONFIG), "--path",
                           "line", "--size", "0.15", "--from-run", str(tmp / "step"), "--runs", "1", "--steps",
                           str(args.realtime_cycles), "--run-dir", str(tmp / "rt"), "--json")  # fmt: skip
            g = gaps(tmp / "rt")
            print(f"time between cycles in real time (speed 1, {g['cycles']} gaps, 6 s cycles): median "
                  f"{g['gap_median']:.3f} s, max {g['gap_max']:.3f} s")  # fmt: skip


if __name__ == "__main__":
    main()
