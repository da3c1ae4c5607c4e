"""Framing: CRC-16, COBS and a resynchronising frame decoder."""

from __future__ import annotations

from dataclasses import dataclass

from host_ilc.protocol.spec import MAX_FRAME, MAX_PAYLOAD, ErrorCode


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR).

    Equals avr-libc's ``_crc_xmodem_update`` applied from 0xFFFF.
    ``crc16(b"123456789") == 0x29B1``.
    """
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result contains no zero byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ``ValueError`` on invalid input."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ValueError("zero byte inside a COBS block")
        end = i + code
        if end > n:
            raise ValueError("COBS block runs past the frame end")
        block = data[i + 1 : end]
        if 0 in block:
            raise ValueError("zero byte inside a COBS block")
        out += block
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


def pack_frame(body: bytes) -> bytes:
    """Append the CRC, COBS-encode and delimit ``body`` (header and fields)."""
    payload = body + crc16(body).to_bytes(2, "little")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return cobs_encode(payload) + b"\x00"


@dataclass(frozen=True)
class BadFrame:
    """A delimited chunk that is not a valid frame."""

    code: ErrorCode
    reason: str
    raw: bytes


class FrameDecoder:
    """Splits a byte stream into frames and checks them.

    ``feed(data)`` returns, in order, a ``bytes`` body (CRC checked and
    stripped) for every good frame and a :class:`BadFrame` for every bad one.
    Bytes beyond :data:`~host_ilc.protocol.spec.MAX_FRAME` without a
    delimiter are dropped until the next delimiter (resynchronisation).
    """

    def __init__(self, max_frame: int = MAX_FRAME):
        self.max_frame = max_frame
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[bytes | BadFrame]:
        out: list[bytes | BadFrame] = []
        for byte in data:
            if byte != 0:
                if len(self._buf) >= self.max_frame - 1:
                    self._overflow = True
                    self._buf.clear()
                if not self._overflow:
                    self._buf.append(byte)
                continue
            raw = bytes(self._buf)
            self._buf.clear()
            if self._overflow:
                self._overflow = False
                out.append(BadFrame(ErrorCode.BAD_FRAME, "frame longer than the 64-byte limit", raw))
                continue
            if not raw:
                continue  # idle delimiters are allowed
            out.append(self._check(raw))
        return out

    @staticmethod
    def _check(raw: bytes) -> bytes | BadFrame:
        try:
            payload = cobs_decode(raw)
        except ValueError as exc:
            return BadFrame(ErrorCode.BAD_FRAME, f"invalid COBS: {exc}", raw)
        if len(payload) < 4:
            return BadFrame(ErrorCode.BAD_FRAME, f"frame of {len(payload)} bytes is too short", raw)
        body, crc = payload[:-2], int.from_bytes(payload[-2:], "little")
        if crc16(body) != crc:
            return BadFrame(ErrorCode.BAD_CRC, "CRC mismatch", raw)
        return body
