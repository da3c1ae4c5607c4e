"""Table identity under line errors: how often a device arms a table other than the one the host meant.

A seeded campaign of LUT uploads over a lossy line (bytes corrupted or dropped at random, in both directions),
on the simulated device and on the firmware core compiled for this machine. Each upload is a new table for
the host: a fresh one, one differing in a chunk, a prefix, an extension, or the same again. After it, whatever
``upload_lut`` said, the host arms the table it meant (by name) and the device itself is read: every arming
of a table other than the intended one counts, and so does an upload reported as done while the device does
not hold the intended table verified. Goal: 0 of each in 10 000 uploads.

Run:  python bench/upload_identity.py [--uploads 10000] [--target sim,native] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path

import numpy as np

from host_ilc.device.link import Link, LinkError
from host_ilc.protocol.spec import SPEC

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
URLS = {
    "sim": "sim://?config={robot}&latency_ms=0.2&corrupt={p}&drop={p}&seed={seed}&host_silence_s=3600",
    "native": "native://?config={robot}&latency_ms=0.2&corrupt={p}&drop={p}&seed={seed}",
}
PER_CHUNK = SPEC.by_name("LUT_CHUNK").max_tail


def device_view(link: Link) -> tuple[list[int], bool]:
    """(the knots the device holds, whether it is armed or running), read from the device object."""
    transport = link.port.sim
    with transport._cond:
        device = transport.device
        table = device.table() if hasattr(device, "table") else [int(v) for v in device.lut]
        return table, device.trial is not None


def next_table(rng, prev: np.ndarray, vmax: int, capacity: int) -> tuple[str, np.ndarray]:
    kind = rng.choice(["fresh", "one-chunk", "prefix", "extension", "same"])
    if kind == "fresh" or prev.size < PER_CHUNK + 4:
        return "fresh", rng.integers(0, vmax + 1, int(rng.integers(2, min(capacity, 200) + 1)))
    if kind == "one-chunk":
        out = prev.copy()
        i = int(rng.integers(0, prev.size))
        out[i] = (out[i] + int(rng.integers(1, vmax + 1))) % (vmax + 1)
        return kind, out
    if kind == "prefix":
        return kind, prev[: int(rng.integers(2, prev.size))].copy()
    if kind == "extension":
        extra = rng.integers(0, vmax + 1, int(rng.integers(1, 2 * PER_CHUNK)))
        return kind, np.concatenate([prev, extra])[:capacity]
    return kind, prev.copy()


def campaign(target: str, uploads: int, p: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    url = URLS[target].format(robot=ROBOT, p=p, seed=seed)
    counts = dict(uploads=0, reported_ok=0, failed=0, wrong_armed=0, ok_but_other_table=0, armed=0, link_errors=0)
    with Link.open(url, retries=8, reply_timeout=0.03) as link:
        vmax, capacity = link.info.vmax_code, link.info.lut_capacity
        prev = rng.integers(0, vmax + 1, 60)
        for _ in range(uploads):
            _kind, table = next_table(rng, prev, vmax, capacity)
            name = (int(table.size), zlib.crc32(table.astype("<u2").tobytes()))
            counts["uploads"] += 1
            try:
                link.upload_lut(table)
                counts["reported_ok"] += 1
                held, _ = device_view(link)
                if held != [int(c) for c in table]:
                    counts["ok_but_other_table"] += 1
            except LinkError:
                counts["failed"] += 1
            try:  # arm what the host meant, by name, whatever the upload said
                link.arm((link.device_now_us() + 200_000) & 0xFFFFFFFF, table=name)
            except LinkError:
                pass
            held, armed = device_view(link)
            if armed:
                counts["armed"] += 1
                if held != [int(c) for c in table]:
                    counts["wrong_armed"] += 1
            for _attempt in range(20):  # disarm before the next upload (the line may eat the ABORT)
                try:
                    link.abort()
                except LinkError:
                    counts["link_errors"] += 1
                if not device_view(link)[1]:
                    break
            prev = table
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--uploads", type=int, default=10_000, help="uploads per target and error rate")
    ap.add_argument("--target", default="sim,native", help="comma-separated: sim, native")
    ap.add_argument("--rates", default="0.001,0.01", help="byte corruption = drop probabilities")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    total_wrong = total_ok_other = 0
    for target in args.target.split(","):
        for p in (float(r) for r in args.rates.split(",")):
            t0 = time.perf_counter()
            c = campaign(target, args.uploads, p, args.seed)
            secs = time.perf_counter() - t0
            total_wrong += c["wrong_armed"]
            total_ok_other += c["ok_but_other_table"]
            print(
                f"{target:<7} corrupt=drop={p:<6g} uploads {c['uploads']:>6}  reported ok {c['reported_ok']:>6}  "
                f"failed {c['failed']:>5}  armed {c['armed']:>6}  wrong table armed {c['wrong_armed']}  "
                f"ok but another table held {c['ok_but_other_table']}  ({secs:.0f} s, {1e3 * secs / c['uploads']:.1f} "
                "ms per upload)",
                flush=True,
            )
    print(f"wrong tables armed: {total_wrong}; uploads reported ok with another table held: {total_ok_other}")
    return 0 if total_wrong == 0 and total_ok_other == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
