"""Benchmark: LUT upload throughput and round-trip time over the simulated link.

For a 1 000-knot table (2 000 bytes of codes) the upload time is measured
from LUT_BEGIN to the COMMIT acknowledgement, and the useful throughput
(2 bytes a knot) is divided by the wire rate at the configured baud
(10 bits a byte).  The ceiling set by framing is 56 code bytes per 64-byte
frame = 0.875.  Round trip: PING to PONG, host-measured.

Run:  python bench/link.py [--baud 250000] [--repeat 10]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from host_ilc.device.link import Link


def measure(url: str, baud: int, repeat: int, knots: int) -> tuple[list[float], list[float]]:
    uploads, rtts = [], []
    with Link.open(url, baud=baud) as dev:
        codes = np.round(np.linspace(0, dev.info.vmax_code, knots)).astype(int)
        for _ in range(repeat):
            start = time.perf_counter()
            dev.upload_lut(codes, window=16)
            uploads.append(time.perf_counter() - start)
            assert np.array_equal(dev.port.sim.device.lut, codes), "device table differs from the uploaded one"
        for _ in range(50):
            rtts.append(dev.ping().rtt)
    return uploads, rtts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baud", type=int, default=250_000)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--knots", type=int, default=1000)
    args = parser.parse_args()
    wire = args.baud / 10  # bytes per second
    ideal = 2 * args.knots / wire
    print(
        f"LUT upload of {args.knots} knots at {args.baud} baud: {2 * args.knots} code bytes, {ideal * 1e3:.1f} ms at wire rate"
    )
    for label, url in (
        ("no added latency (line-limited)", "sim://"),
        ("USB-serial latency 4 ms + jitter 1 ms each way", "sim://?latency_ms=4&jitter_ms=1"),
    ):
        uploads, rtts = measure(url, args.baud, args.repeat, args.knots)
        med = statistics.median(uploads)
        print(
            f"{label}: upload median {med * 1e3:.1f} ms, best {min(uploads) * 1e3:.1f} ms, "
            f"fraction of wire rate {ideal / med:.3f} (goal 0.80); PING round trip median "
            f"{statistics.median(rtts) * 1e3:.2f} ms, min {min(rtts) * 1e3:.2f} ms"
        )


if __name__ == "__main__":
    main()
