"""The generated firmware in simavr: size, output timing, upload rate and emulator speed.

Run: python bench/emulator.py [--config examples/robot.toml] [--seconds 5]

Prints
- flash and static RAM of the ELF (avr-size);
- output interrupt timing over a trial with the serial line busy (status requests and pings back to
  back): jitter of the output writes against their slots in cycles (goal <= 64), the interrupt's entry
  latency (absorbed by the compare-B lead) and duration, and the achieved output rate;
- uploading the 1 001-knot table of the M trajectory at 25 Hz: time and fraction of the wire rate;
- the stack's deepest use (the firmware paints its free RAM at boot);
- the emulator's speed: AVR seconds per wall second, idle and unpaced (--speed 0).
All times in the timing block come from the harness's cycle counts, not from the wall clock.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from host_ilc.device.emulator import F_CPU, Emulator, build_firmware, build_harness
from host_ilc.device.link import Link
from host_ilc.firmware.build import FLASH_BYTES, size
from host_ilc.firmware.robotconfig import SRAM_BYTES, RobotConfig

ROOT = Path(__file__).resolve().parents[1]
WRAP = 1 << 32


def upload_bytes(codes) -> int:
    """Bytes on the line for uploading ``codes``: LUT_BEGIN, the chunks and LUT_COMMIT, framed."""
    from host_ilc.protocol.codec import encode
    from host_ilc.protocol.spec import SPEC

    per = SPEC.by_name("LUT_CHUNK").max_tail
    name = {"length": len(codes), "crc32": 0}
    chunks = [
        encode("LUT_CHUNK", 1, offset=o, tail=[int(c) for c in codes[o : o + per]]) for o in range(0, len(codes), per)
    ]
    return len(encode("LUT_BEGIN", 1, **name)) + sum(map(len, chunks)) + len(encode("LUT_COMMIT", 1, **name))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=ROOT / "examples" / "robot.toml")
    ap.add_argument("--seconds", type=float, default=5.0, help="trial length for the timing block (default 5)")
    args = ap.parse_args()
    config = RobotConfig.from_toml(args.config)
    elf = build_firmware(config)
    flash, sram = size(elf)
    print(f"firmware: flash {flash} of {FLASH_BYTES} B, static RAM {sram} of {SRAM_BYTES} B ({elf})")

    with Emulator(config) as emu:
        with Link.open(emu.port) as link:
            n = int(args.seconds * config.knot_rate_hz) + 1
            codes = np.round(link.info.vmax_code * (0.5 + 0.5 * np.sin(np.linspace(0, 6 * np.pi, n)))).astype(int)
            link.upload_lut(codes)
            link.upload_feet([(0, 0x5), (n // 2, 0xA)])
            emu.log.update()
            n_out = len(emu.log.outputs)
            link.arm((link.device_now_us() + 200_000) % WRAP)
            requests = 0
            done = None
            while done is None:
                link.status()
                link.ping()
                requests += 2
                done = next((e for e in link.events if e.name == "TRIAL_DONE"), None)
            time.sleep(0.05)
            emu.log.update()
            writes = emu.log.outputs[n_out:-1]  # the trial's slots, without the zero that ends it
            stack_free, stack_used = emu.stack_use()
            ints_all = list(emu.log.interrupts)
            # the 1 001 knots of M at 25 Hz
            m = np.round(np.linspace(0, link.info.vmax_code, 1001)).astype(int)
            times = []
            for _ in range(5):
                link.upload_lut(m[::-1] if len(times) % 2 else m)  # a different table each time
                t0 = time.perf_counter()
                link.upload_lut(m if len(times) % 2 else m[::-1])
                times.append(time.perf_counter() - t0)
        cycles = np.array([c for c, _code in writes])
        period = F_CPU // config.output_rate_hz
        residual = cycles[1:] - cycles[1] - period * np.arange(cycles.size - 1)
        ints = [i for i in ints_all if cycles[0] <= i.enter <= cycles[-1]]
        latency = np.array([i.enter - i.pending for i in ints])
        duration = np.array([i.exit - i.enter for i in ints])
        rate = (cycles.size - 2) * F_CPU / (cycles[-1] - cycles[1])
        print(
            f"output timing over {cycles.size} slots ({args.seconds:g} s trial, {requests} requests on the line):\n"
            f"  write jitter {int(residual.max() - residual.min())} cycles "
            f"({(residual.max() - residual.min()) / 16:.2f} us; goal 64 cycles = 4 us)\n"
            f"  interrupt entry latency median {np.median(latency):.0f}, max {latency.max()} cycles "
            f"(lead {config.timer2_lead * config.timer2[0]} cycles)\n"
            f"  interrupt duration median {np.median(duration):.0f}, max {duration.max()} cycles "
            f"({duration.max() / 16:.1f} us with interrupts off)\n"
            f"  achieved output rate {rate:.6f} Hz (configured {config.output_rate_hz})"
        )
        print(f"stack after the loaded trial: deepest use {stack_used} B, {stack_free} B of free RAM never reached")
        wire = 2 * m.size * 10 / config.baud
        t = float(np.median(times))
        framed = upload_bytes(m) * 10 / config.baud  # every frame of the upload, as it goes on the line
        print(
            f"upload of 1001 knots: median {t * 1e3:.1f} ms over 5; the codes alone take {wire * 1e3:.1f} ms at "
            f"{config.baud} baud: {wire / t:.3f} of the wire rate (limit {wire / framed:.3f}: the upload's frames, "
            f"with COBS, headers and CRCs, take {framed * 1e3:.1f} ms)"
        )

    exe = build_harness()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [str(exe), str(elf), "--speed", "0", "--max-seconds", "20", "--log", str(Path(tmp) / "log")],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
    print(f"emulator unpaced, idle firmware: 20 s of AVR time in {wall:.2f} s wall: {20 / wall:.1f}x real time")
    print("  harness:", proc.stderr.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
