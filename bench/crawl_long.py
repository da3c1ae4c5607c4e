"""Long paths: the time between cycles and the memory of ``crawl`` on straight paths of 1 m to 1 km.

    python bench/crawl_long.py [--speed 20] [--cycles 30] [--lengths 100,1000,10000]  (add 100000 for 1 km)

Learns the step once (``host-ilc learn`` on the built-in step reference, 4 trials, on ``sim://``), then for each
length L (cm) writes the CSV ``x,y / 0,0 / L,0`` and runs ``host-ilc crawl --runs 1 --steps N`` on it (with
``--max-length`` raised where L is above the default 1000 cm).  It prints, per length, the path's points, the
gaps between cycles (from one cycle's last knot to the next one's knot 0, host s: median, 95th percentile,
max), the median time to choose a step, and the crawl process's peak resident memory.  What the figures should
show: nothing grows with L but the points (and the memory they take, 16 bytes each, 0.02 cm apart); the
issue's figures before the window were 0.48 s gaps at 100 m and 1.4 GB and over 60 s a cycle at 1 km.
The gap's limit is the wire and the ARM lead: ``bench/crawl.py`` gives its parts.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from crawl import learn_step  # bench/crawl.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "robot.toml"
WRAP = (
    "import resource, runpy, sys\n"
    "sys.argv = ['host-ilc', *sys.argv[1:]]\n"
    "try:\n"
    "    runpy.run_module('host_ilc', run_name='__main__')\n"
    "finally:\n"
    "    print('maxrss_kb', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n"
)


def host_ilc(*args: str) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-c", WRAP, *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"host-ilc {' '.join(args[:1])} failed:\n{out.stderr}")
    return out


def peak_mb(out: subprocess.CompletedProcess) -> float:
    line = [x for x in out.stderr.splitlines() if x.startswith("maxrss_kb ")][-1]
    return int(line.split()[1]) / 1024


def cycles(run_dir: Path) -> list[dict]:
    return [json.loads(f.read_text()) for f in sorted((run_dir / "runs").glob("*/cycles/*.json"))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--cycles", type=int, default=30)
    ap.add_argument("--lengths", default="100,1000,10000", help="path lengths, cm, comma-separated")
    args = ap.parse_args()
    lengths = [float(x) for x in args.lengths.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        port = f"sim://?config={CONFIG}&speed={args.speed:g}"
        learn_step(port, tmp / "step", host_ilc)
        print(f"straight paths on sim:// (speed {args.speed:g}), {args.cycles} cycles each")
        print("| length | points | gap median s | gap p95 s | gap max s | choose median ms | peak memory MB |")
        print("|---:|---:|---:|---:|---:|---:|---:|")
        for length in lengths:
            csv = tmp / f"line-{length:g}.csv"
            csv.write_text(f"x,y\n0,0\n{length:g},0\n")
            run_dir = tmp / f"c-{length:g}"
            out = host_ilc("crawl", "--port", port, "--config", str(CONFIG), "--path", str(csv), "--from-run",
                           str(tmp / "step"), "--runs", "1", "--steps", str(args.cycles), "--max-length",
                           f"{max(length, 1000.0):g}", "--run-dir", str(run_dir), "--json")  # fmt: skip
            cyc = cycles(run_dir)
            gaps = np.array([c["gap_s"] for c in cyc if c.get("gap_s") is not None])
            choose = np.array([c["choose_s"] for c in cyc])
            points = sum(1 for _ in (run_dir / "path.csv").open()) - 1
            name = f"{length / 100:g} m"
            print(f"| {name} | {points} | {np.median(gaps):.3f} | {np.percentile(gaps, 95):.3f} | {gaps.max():.3f} | "
                  f"{1000 * np.median(choose):.1f} | {peak_mb(out):.0f} |")  # fmt: skip


if __name__ == "__main__":
    main()
