"""Benchmark: host-ilc learn's wall-clock overhead per trial beyond the trial's own duration (learn issue, item 8).

Each trial's cycle is timed from one trial's report line to the next: the
LUT conversion, upload and verification, clock sync, arming lead, the wait
for TRIAL_DONE, taking the measurement, the law's update and the atomic
save.  The trial's own duration, (knots − 1) / knot rate divided by the
device's speed factor, is subtracted.  Goal: ≤ 0.5 s at 1 000 knots.

Targets: the simulated device behind a USB-like link (4 ms latency, 1 ms
jitter each way) and the generated firmware emulated in simavr (emu://,
skipped without the AVR tools).  Trajectory M: 40 s = 1 001 knots at 25 Hz.
The predicted floor is computed before the first trial, as ``learn`` does.

With ``--live`` each target runs three times: without the live view, with it
served (``learn --live``: the hub fed, the server listening, no page open),
and with headless Chromium showing the page (Debian's ``chromium`` and
``chromedriver`` through selenium, on the same machine: the worst case, as the
browser's rendering shares the host's CPUs).  Goal: the live view adds at most
0.05 s per trial.

With ``--hogs N``, N processes spin a CPU each beside the whole bench (the loaded machine of the goal).

With ``--rounds R`` the modes are played in turn R times (off, served, browser, off, …), each row's median
pools all its trials, and each round's difference is printed too: beside CPU hogs one round of 5 trials
varied by ±0.05 s from run to run, the size of the goal.

Run:  python bench/learn_overhead.py [--trials 5] [--no-emulator] [--live] [--hogs 2] [--rounds 3]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from crawl import hogs  # bench/crawl.py, beside this script
from host_ilc.device.emulator import missing_tools
from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta
from host_ilc.lab.rundir import RunDir
from host_ilc.measurement.sources import open_source
from host_ilc.robot.params import DEAParams

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"


def measure(url: str, speed: float, trials: int, live: str = "off") -> tuple[list[float], int]:
    """Per-trial overhead (s) of ``trials`` trials; ``live``: ``off``, ``served`` or ``browser``."""
    config = RobotConfig.from_toml(ROBOT)
    params = DEAParams.preset("default")
    plan = Plan.build(LearnSettings(trajectory="M", trials=trials), config, params)
    plan.floor  # noqa: B018 (learn predicts it before the first trial)
    duration = (plan.t.size - 1) / config.knot_rate_hz / speed
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp, live_view(live) as hub, Link.open(url) as link:
        link.check_config(config)
        run = RunDir.create(Path(tmp) / "run", run_meta(plan, url, "bench", None), ROBOT.read_text(),
                            params.to_toml(), plan.t, plan.y_d)  # fmt: skip
        stamps.append(time.monotonic())
        learn(link, open_source("auto", url), plan, run, say=lambda _line: stamps.append(time.monotonic()), live=hub)
    return [b - a - duration for a, b in zip(stamps[:-1], stamps[1:], strict=True)], plan.t.size


@contextlib.contextmanager
def live_view(mode: str):
    """The live view as ``learn --live`` serves it; with ``browser``, headless Chromium showing it."""
    if mode == "off":
        yield None
        return
    from host_ilc.lab.live import LiveHub, LiveServer

    hub = LiveHub()
    with LiveServer(hub, "127.0.0.1", 0) as server:
        if mode == "served":
            yield hub
            return
        driver = chromium()
        try:
            driver.get(server.url)
            deadline = time.monotonic() + 30
            while not driver.execute_script("return window.hilcLive && window.hilcLive.connected"):
                if time.monotonic() > deadline:
                    raise SystemExit("the page did not connect to the live view")
                time.sleep(0.05)
            yield hub
            page = driver.execute_script(
                "var v = window.hilcLive, ms = v.renderMs.slice().sort(function (a, b) { return a - b; });"
                "return [v.renders, v.messages, ms[Math.floor(ms.length / 2)], ms[ms.length - 1], v.errors];"
            )
            print(f"    the page: {page[0]} renders of {page[1]} messages, median {page[2]:.1f} ms (at most "
                  f"{page[3]:.1f} ms) per render of its charts" + (f"; errors {page[4]}" if page[4] else ""))  # fmt: skip
        finally:
            driver.quit()


def chromium():
    os.environ["SE_OFFLINE"] = "true"
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium")
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1400,1500",
    ):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(executable_path=shutil.which("chromedriver")), options=options)


def browser_missing() -> str | None:
    import importlib.util

    if importlib.util.find_spec("selenium") is None:
        return "selenium is not installed"
    if not shutil.which("chromium") or not shutil.which("chromedriver"):
        return "chromium or chromedriver is not installed"
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--no-emulator", action="store_true")
    parser.add_argument("--live", action="store_true", help="also with the live view served, and a browser on it")
    parser.add_argument("--hogs", type=int, default=0, help="CPU hogs running beside it all (a loaded machine)")
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="play the modes in turn this many times; the medians pool every round's trials",
    )
    args = parser.parse_args()
    with hogs(args.hogs):
        if args.hogs:
            time.sleep(20)  # so that the load shows them
            print(f"beside {args.hogs} CPU hogs: 1-min load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        run(args)


def run(args) -> None:
    targets = [(f"sim://?config={ROBOT}&speed=20&latency_ms=4&jitter_ms=1", 20.0, "simulated device, USB-like link")]
    if not args.no_emulator and not missing_tools():
        targets.append((f"emu://?config={ROBOT}&speed=2", 2.0, "emulated firmware (simavr, speed 2)"))
    modes = [("off", "")]
    if args.live:
        modes += [("served", "  + --live (no page open)"), ("browser", "  + --live, Chromium on the page")]
        why = browser_missing()
        if why:
            print(f"no browser row: {why}")
            modes = modes[:2]
    print(f"{'target':<52} {'knots':>6} {'median s':>9} {'max s':>7}  (goal ≤ 0.5 s; --live: ≤ +0.05 s)")
    for url, speed, label in targets:
        pooled: dict[str, list[float]] = {mode: [] for mode, _ in modes}
        diffs: dict[str, list[float]] = {mode: [] for mode, _ in modes}
        for r in range(args.rounds):  # the modes in turn, round after round: a load that drifts hits them alike
            medians = {}
            for mode, _tag in modes:
                over, knots = measure(url, speed, args.trials, mode)
                pooled[mode] += over
                medians[mode] = statistics.median(over)
            for mode, _tag in modes:
                diffs[mode].append(medians[mode] - medians["off"])
            if args.rounds > 1:
                print(f"  round {r + 1}: " + ", ".join(f"{m} {v:.3f} s" for m, v in medians.items()), flush=True)
        base = statistics.median(pooled["off"])
        for mode, tag in modes:
            median = statistics.median(pooled[mode])
            more = ""
            if mode != "off":
                more = f"  ({median - base:+.3f} s"
                if args.rounds > 1:
                    more += f"; by round {', '.join(f'{d:+.3f}' for d in diffs[mode])}"
                more += ")"
            print(f"{(label + tag) if mode == 'off' else tag:<52} {knots:>6} {median:>9.3f} "
                  f"{max(pooled[mode]):>7.3f}{more}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
