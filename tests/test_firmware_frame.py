"""The firmware's framing code (generated C) against the host's Python framing, compiled for the host."""

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from host_ilc.firmware.codegen import generate_firmware
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.protocol.framing import BadFrame, FrameDecoder, crc16, pack_frame
from host_ilc.protocol.spec import MAX_PAYLOAD

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    out = tmp_path_factory.mktemp("fw")
    generate_firmware(RobotConfig.from_toml(EXAMPLE), out)
    so = out / "libhilc_frame.so"
    subprocess.run(
        ["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-fPIC", "-shared", "hilc_frame.c", "-o", str(so)],
        cwd=out,
        check=True,
        capture_output=True,
    )
    lib = ctypes.CDLL(str(so))
    lib.hilc_crc16.restype = ctypes.c_uint16
    lib.hilc_crc16.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    lib.hilc_frame_pack.restype = ctypes.c_size_t
    lib.hilc_frame_pack.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p]
    lib.hilc_rx_byte.restype = ctypes.c_int
    lib.hilc_rx_byte.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_char_p]
    return lib


def c_decode(lib, stream: bytes):
    rx = ctypes.create_string_buffer(80)  # hilc_rx_t: 64-byte buffer + len + overflow
    lib.hilc_rx_init(rx)
    body = ctypes.create_string_buffer(MAX_PAYLOAD + 2)
    out = []
    for byte in stream:
        n = lib.hilc_rx_byte(rx, byte, body)
        if n > 0:
            out.append(("ok", body.raw[:n]))
        elif n < 0:
            out.append(("bad", -n))
    return out


def py_decode(stream: bytes):
    return [("bad", int(i.code)) if isinstance(i, BadFrame) else ("ok", i) for i in FrameDecoder().feed(stream)]


def test_crc_matches(lib):
    rng = np.random.default_rng(0)
    assert lib.hilc_crc16(b"123456789", 9) == 0x29B1
    for _ in range(200):
        data = rng.integers(0, 256, rng.integers(0, 60)).astype(np.uint8).tobytes()
        assert lib.hilc_crc16(data, len(data)) == crc16(data)


def test_pack_matches_python(lib):
    rng = np.random.default_rng(1)
    out = ctypes.create_string_buffer(80)
    for _ in range(300):
        body = rng.integers(0, 256, rng.integers(2, MAX_PAYLOAD - 1)).astype(np.uint8)
        body[rng.random(body.size) < 0.2] = 0  # plenty of zeros for COBS
        body = body.tobytes()
        n = lib.hilc_frame_pack(body, len(body), out)
        assert out.raw[:n] == pack_frame(body)
    assert lib.hilc_frame_pack(b"\x01" * (MAX_PAYLOAD - 1), MAX_PAYLOAD - 1, out) == 0  # too long: refused


def test_receiver_matches_python_on_noisy_streams(lib):
    rng = np.random.default_rng(2)
    for _ in range(50):
        stream = bytearray()
        for _ in range(10):
            body = rng.integers(0, 256, rng.integers(2, 40)).astype(np.uint8).tobytes()
            frame = bytearray(pack_frame(body))
            if rng.random() < 0.3:  # corrupt a byte
                frame[rng.integers(len(frame) - 1)] ^= 1 << int(rng.integers(8))
            if rng.random() < 0.2:  # garbage, possibly long
                stream += rng.integers(0, 256, rng.integers(1, 150)).astype(np.uint8).tobytes()
            stream += frame
        assert c_decode(lib, bytes(stream)) == py_decode(bytes(stream))
