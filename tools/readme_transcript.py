"""Rerun the README's main command and rewrite what the README says it prints and how long it takes.

The README's first command (``learn`` on the simulated robot) is run as written, with ``--run-dir runs/readme``
added (as the README says). Its standard output replaces the block under "What the main command shows", and
the time ``learn`` took replaces the text between the ``<!-- readme-duration -->`` markers of the first
paragraph, with this machine's core count and load, so that neither is ever typed by hand.
``tests/test_readme_transcript.py`` checks that the block is what ``learn`` prints today, to the digit (a seeded
simulation is the same run every time).

Run from the checkout, with the package installed:  python tools/readme_transcript.py [--check]
(``--check``: run and compare, write nothing.)
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RUN_DIR = "runs/readme"
HEADING = "## What the main command shows"
DURATION = re.compile(r"<!-- readme-duration -->(.*?)<!-- /readme-duration -->", re.S)


def main_command(text: str) -> list[str]:
    """The README's first command's ``host-ilc learn …`` part, as argv (after ``host-ilc``)."""
    block = re.findall(r"```\n(.*?)\n```", text, flags=re.S)[0].strip()
    tail = block.split("host-ilc ", 1)[1]
    return shlex.split(tail)


def transcript_span(text: str) -> tuple[int, int]:
    """Where the transcript block's lines are in ``text`` (start and end offsets, inside the fences)."""
    head = text.index(HEADING)
    start = text.index("```\n", head) + 4
    return start, text.index("\n```", start) + 1


def run(argv: list[str]) -> tuple[str, float, tuple[float, float, float]]:
    """``host-ilc ARGV --run-dir runs/readme`` from the checkout: its stdout, its wall time (s) and the load."""
    shutil.rmtree(ROOT / RUN_DIR, ignore_errors=True)
    exe = Path(sys.executable).with_name("host-ilc")
    t0 = time.monotonic()
    done = subprocess.run([str(exe), *argv, "--run-dir", RUN_DIR], cwd=ROOT, capture_output=True, text=True)
    seconds = time.monotonic() - t0
    if done.returncode != 0:
        raise SystemExit(f"the main command failed (exit {done.returncode}):\n{done.stderr}")
    return done.stdout, seconds, os.getloadavg()


def duration_text(seconds: float, load: tuple[float, float, float]) -> str:
    minutes, secs = divmod(round(seconds), 60)
    took = f"{minutes} min {secs} s" if minutes else f"{secs} s"
    return (
        f"in {took} on a {os.cpu_count()}-core machine (load {load[0]:.1f} when it ended; measured by "
        "`python tools/readme_transcript.py`)"
    )


def rewrite(text: str, out: str, seconds: float, load) -> str:
    start, end = transcript_span(text)
    text = text[:start] + out.rstrip("\n") + "\n" + text[end:]
    if not DURATION.search(text):
        raise SystemExit(f"{README}: no <!-- readme-duration --> … <!-- /readme-duration --> in the first paragraph")
    return DURATION.sub(lambda _m: f"<!-- readme-duration -->{duration_text(seconds, load)}<!-- /readme-duration -->",
                        text, count=1)  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="run and print the figures; do not rewrite the README")
    args = ap.parse_args()
    text = README.read_text(encoding="utf-8")
    out, seconds, load = run(main_command(text))
    print(f"learn took {seconds:.1f} s on {os.cpu_count()} cores (load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    if not args.check:
        tmp = README.with_suffix(".md.tmp")
        tmp.write_text(rewrite(text, out, seconds, load), encoding="utf-8")
        os.replace(tmp, README)
        print(f"rewrote {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
