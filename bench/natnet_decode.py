"""Benchmark: the NatNet decoder's time per packet, at its item budget, beside the frame period.

A datagram holds at most 64 KiB, and the decoder's time is linear in the items it counts (marker sets,
markers, bodies, skeletons, analog samples): :data:`host_ilc.measurement.natnet.MAX_ITEMS` bounds them per packet, so
the worst packet the decoder reads is the budget of the dearest item. This prints the time per packet for a
typical frame (one rigid body, six labeled markers) and for packets that spend the whole budget on one kind
of item (what a hostile or broken sender could send), and the time to refuse a packet over the budget
(13 000 empty marker sets in 64 KiB: 0.2 s per packet before the budget), beside the frame period at 120 Hz
and 360 Hz. Encoded with the simulated server's encoder (NatNet 4.1).

Run:  python bench/natnet_decode.py [--seconds 1]
"""

from __future__ import annotations

import argparse
import time

from host_ilc.device.simdevice import natnet_tx as tx
from host_ilc.measurement import natnet as nn

V = (4, 1)


def packets(budget: int) -> dict[str, bytes]:
    body = tx.TxRigidBody(1, (0.1, 0.02, -0.3))
    marker = tx.TxMarker(tx.marker_id(1, 1), (0.1, 0.0, 0.0))
    frames = {
        "typical: 1 body, 6 markers": tx.TxFrame(1, 1.0, rigid_bodies=[body], labeled_markers=[marker] * 6),
        f"{budget - 1} empty marker sets": tx.TxFrame(1, 1.0, marker_sets=[("", [])] * (budget - 1)),
        f"{budget - 1} empty skeletons": tx.TxFrame(1, 1.0, skeletons=[(1, [])] * (budget - 1)),
        f"{min(budget, 1700) - 1} rigid bodies": tx.TxFrame(1, 1.0, rigid_bodies=[body] * (min(budget, 1700) - 1)),
        f"{min(budget, 2500) - 1} labeled markers": tx.TxFrame(
            1, 1.0, labeled_markers=[marker] * (min(budget, 2500) - 1)
        ),
        "13000 empty marker sets (refused)": tx.TxFrame(1, 1.0, marker_sets=[("", [])] * 13000),
    }
    return {k: tx.encode_frame(f, V) for k, f in frames.items()}


def per_packet(data: bytes, seconds: float) -> tuple[float, str]:
    n, start = 0, time.perf_counter()
    outcome = "decoded"
    while True:
        try:
            nn.decode_packet(data, V)
        except nn.NatNetDecodeError:
            outcome = "refused"
        n += 1
        if time.perf_counter() - start >= seconds:
            return (time.perf_counter() - start) / n, outcome


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="time spent on each packet kind")
    args = ap.parse_args()
    print(f"item budget per packet: {nn.MAX_ITEMS}; frame period 8.33 ms at 120 Hz, 2.78 ms at 360 Hz")
    for what, data in packets(nn.MAX_ITEMS).items():
        t, outcome = per_packet(data, args.seconds)
        print(f"{what:<36} {len(data):>6} bytes  {t * 1e3:7.3f} ms/packet  {outcome}  ({t / (1 / 120):.2f} of 120 Hz)")


if __name__ == "__main__":
    main()
