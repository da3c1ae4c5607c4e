"""Write the fuzz target's seed inputs into tests/fuzz/corpus (see the script format in fuzz_core.c).

Run once after changing the script format: python tests/fuzz/make_seeds.py. The seeds are kept in the repo.
"""

from pathlib import Path

OUT = Path(__file__).resolve().parent / "corpus"
UPLOAD, COMMIT, ARM, BEAT, RESET = 0x32, 0x30, 0x31, 0x33, 0xFF
ABORT, FEET_BEGIN, FEET_CHUNK, LUT_CHUNK = 0x08, 0x05, 0x06, 0x03


def upload(n: int, top: int = 600) -> bytes:
    codes = [100 + (top - 100) * min(k, n - 1 - k) * 2 // max(n - 1, 1) for k in range(n)]
    return bytes([UPLOAD, n - 2]) + b"".join(c.to_bytes(2, "little") for c in codes)


def wait(ms: int) -> bytes:
    """Time passing in steps of 320 ms with a heartbeat before each (the host stays alive)."""
    out = b""
    for _ in range(max(1, ms // 320)):
        out += bytes([BEAT, 0x9F, 0x63])  # heartbeat, then (0x1f + 1) * 100 * 100 µs = 320 ms
    return out


def frame(op: int, seq: int, payload: bytes) -> bytes:
    return bytes([op, seq, len(payload)]) + payload


DEFINE, BEGIN_SLOT, CHUNK_SLOT, COMMIT_SLOT, ARM_SLOT = 0x34, 0x35, 0x36, 0x37, 0x38
PER_CHUNK = 28


def define(slot: int, knots: int, seed: int) -> bytes:
    return bytes([DEFINE, slot, knots - 2, seed])


def chunked(slot: int, knots: int, order=None) -> bytes:
    """A slot's upload frame by frame: BEGIN, the chunks (in ``order``, default ascending), COMMIT."""
    order = range(-(-knots // PER_CHUNK)) if order is None else order
    return (
        bytes([BEGIN_SLOT, slot]) + b"".join(bytes([CHUNK_SLOT, slot, k]) for k in order) + bytes([COMMIT_SLOT, slot])
    )


def arm(slot: int) -> bytes:
    return bytes([ARM_SLOT, slot, 0])


SEEDS = {
    "play": upload(50) + bytes([ARM, 0, 0]) + wait(2500),
    "abort": upload(50) + bytes([ARM, 0, 0]) + wait(700) + frame(ABORT, 200, b"") + wait(400),
    "reset": upload(50) + bytes([ARM, 0, 0]) + wait(700) + bytes([RESET]) + wait(400),
    "silence": upload(80) + bytes([ARM, 0, 0]) + bytes([0xFE, 0xFF]),
    "wrong-name": upload(30) + bytes([COMMIT, 0x01, ARM, 0, 0x40]) + wait(400),
    "feet": upload(40) + frame(FEET_BEGIN, 100, (2).to_bytes(2, "little"))
    + frame(FEET_CHUNK, 101, (0).to_bytes(2, "little") + (0).to_bytes(2, "little") + b"\x03" + (10).to_bytes(2, "little") + b"\x0c")
    + bytes([ARM, 0, 0]) + wait(2000),
    "chunk-while-running": upload(60) + bytes([ARM, 0, 0]) + wait(700) + frame(LUT_CHUNK, 150, b"\x00\x00\x10\x00") + wait(2000),
    "garbage": bytes([0x50]) + bytes(range(7, 23)) + upload(10) + bytes([ARM, 0, 0]) + wait(700),
    # whole uploads frame by frame, of two tables of one length (what learn does trial after trial)
    "two-tables": define(0, 70, 1) + define(1, 70, 2) + chunked(0, 70) + arm(0) + wait(3200)
    + chunked(1, 70) + arm(1) + wait(3200),
    "resent-frames": define(0, 70, 3) + define(1, 70, 4) + chunked(0, 70) + bytes([BEGIN_SLOT, 1, BEGIN_SLOT, 1])
    + bytes([CHUNK_SLOT, 1, 0, CHUNK_SLOT, 1, 1, CHUNK_SLOT, 1, 1, CHUNK_SLOT, 1, 2, COMMIT_SLOT, 1, COMMIT_SLOT, 1])
    + arm(1) + wait(3200),
    "out-of-order": define(2, 90, 5) + chunked(2, 90, order=[3, 1, 0, 2]) + arm(2) + wait(4000),
}  # fmt: skip

if __name__ == "__main__":
    OUT.mkdir(exist_ok=True)
    for name, data in SEEDS.items():
        (OUT / name).write_bytes(data)
        print(f"wrote {OUT / name} ({len(data)} bytes)")
