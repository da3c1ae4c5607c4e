"""A frame changed on the line with a valid CRC-16 can make the device refuse a good table (OVER_VMAX, TOO_LARGE).

The host checks its own table first (codes within 0..vmax_code, length within the capacity), so such a refusal
means the device read something else than was sent: the upload is retried once from LUT_BEGIN, and a second
refusal is reported as the line's fault, not the table's.
"""

from __future__ import annotations

import numpy as np
import pytest

from host_ilc.device.link import DeviceError
from host_ilc.protocol.codec import decode, encode
from host_ilc.protocol.framing import FrameDecoder
from host_ilc.protocol.spec import ErrorCode

from .conftest import arm_soon, device_table


class ValidCrcCorruption:
    """Rewrites chosen host frames with a valid CRC: ``chunk`` raises one code of the first (or every) LUT_CHUNK
    above Vmax; ``begin`` raises LUT_BEGIN's length above the capacity."""

    def __init__(self, link, what: str, times: int = 1):
        self.link, self.what, self.left = link, what, times
        self.rewritten = 0

    def __enter__(self):
        inner = self.link.port.write
        self._inner = inner
        info = self.link.info

        def write(data):
            frame = decode(next(iter(FrameDecoder().feed(data))), direction="host")
            if self.left and self.what == "chunk" and frame.name == "LUT_CHUNK":
                tail = [r[0] for r in frame.tail]
                tail[len(tail) // 2] = info.vmax_code + 1
                data = encode("LUT_CHUNK", frame.seq, tail=tail, **frame.fields)
            elif self.left and self.what == "begin" and frame.name == "LUT_BEGIN":
                data = encode("LUT_BEGIN", frame.seq, **{**frame.fields, "length": info.lut_capacity + 1})
            else:
                return inner(data)
            self.left -= 1
            self.rewritten += 1
            return inner(data)

        self.link.port.write = write
        return self

    def __exit__(self, *exc):
        self.link.port.write = self._inner


def _table(link, n=70):
    return np.random.default_rng(41).integers(0, link.info.vmax_code + 1, n)


@pytest.mark.parametrize("what", ["chunk", "begin"])
def test_one_refusal_in_transit_is_retried_from_begin(link, what):
    a = _table(link)
    with ValidCrcCorruption(link, what) as bad:
        link.upload_lut(a)
    assert bad.rewritten == 1
    held = device_table(link)
    if held is not None:
        assert held == [int(c) for c in a]
    link.upload_feet([])
    arm_soon(link, 100_000)
    link.abort()


@pytest.mark.parametrize(("what", "code"), [("chunk", ErrorCode.OVER_VMAX), ("begin", ErrorCode.TOO_LARGE)])
def test_a_second_refusal_blames_the_line_not_the_table(link, what, code):
    a = _table(link)
    with ValidCrcCorruption(link, what, times=10_000), pytest.raises(DeviceError) as err:
        link.upload_lut(a)
    assert err.value.code == code
    message = str(err.value)
    assert "within its limits" in message and "valid CRC-16" in message and "not at fault" in message
    assert link.table is None
    link.upload_lut(a)  # a clean line: the same table goes through
