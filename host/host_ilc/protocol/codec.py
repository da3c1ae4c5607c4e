"""Encode and decode messages of :mod:`.spec` (pure bytes in, bytes out)."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

from host_ilc.protocol.framing import pack_frame
from host_ilc.protocol.spec import SPEC, STRUCT_CODES, ErrorCode, Message, ProtocolError


def _layout(fields) -> struct.Struct:
    return struct.Struct("<" + "".join(STRUCT_CODES[f.type] for f in fields))


@dataclass(frozen=True)
class Frame:
    """A decoded message.

    Attributes
    ----------
    message : Message
        Its type from the spec.
    seq : int
        Sequence number (request seq, echoed in replies; event counter for events).
    device_time_us : int or None
        Device timestamp (µs, uint32) of device → host messages.
    fields : dict
        Fixed fields by name.
    tail : list of tuple
        Repeated records (e.g. LUT codes), each a tuple in the spec's order.
    """

    message: Message
    seq: int
    device_time_us: int | None
    fields: dict[str, int]
    tail: list[tuple[int, ...]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.message.name

    def __getitem__(self, key: str) -> int:
        return self.fields[key]


def encode(name: str, seq: int, device_time_us: int | None = None, tail=(), **values: Any) -> bytes:
    """A complete wire frame (COBS, delimiter) for message ``name``.

    Raises
    ------
    ProtocolError
        Unknown name, missing or out-of-range field, or too many tail records.
    """
    try:
        msg = SPEC.by_name(name)
    except KeyError:
        raise ProtocolError(f"unknown message {name!r}", ErrorCode.UNKNOWN_TYPE) from None
    return pack_frame(encode_body(msg, seq, device_time_us, tail, values))


def encode_body(msg: Message, seq: int, device_time_us: int | None, tail, values: dict) -> bytes:
    missing = [f.name for f in msg.fields if f.name not in values]
    extra = sorted(set(values) - {f.name for f in msg.fields})
    if missing or extra:
        raise ProtocolError(f"{msg.name}: missing fields {missing} / unknown fields {extra}", ErrorCode.BAD_LENGTH)
    head = struct.pack("<BB", msg.id, seq & 0xFF)
    if msg.direction == "device":
        if device_time_us is None:
            raise ProtocolError(f"{msg.name}: device messages carry a device timestamp", ErrorCode.BAD_LENGTH)
        head += struct.pack("<I", device_time_us & 0xFFFFFFFF)
    try:
        body = _layout(msg.fields).pack(*(int(values[f.name]) for f in msg.fields))
    except struct.error as exc:
        raise ProtocolError(f"{msg.name}: field out of range ({exc})", ErrorCode.BAD_LENGTH) from None
    tail = list(tail)
    if tail:
        if not msg.tail:
            raise ProtocolError(f"{msg.name} takes no repeated records", ErrorCode.BAD_LENGTH)
        if len(tail) > msg.max_tail:
            raise ProtocolError(
                f"{msg.name}: {len(tail)} records exceed the {msg.max_tail} that fit a frame", ErrorCode.BAD_LENGTH
            )
        rec = _layout(msg.tail)
        try:
            body += b"".join(rec.pack(*(r if isinstance(r, tuple) else (r,))) for r in tail)
        except struct.error as exc:
            raise ProtocolError(f"{msg.name}: record out of range ({exc})", ErrorCode.BAD_LENGTH) from None
    return head + body


def decode(body: bytes, direction: str | None = None) -> Frame:
    """Decode a CRC-checked frame body (as returned by :class:`~.framing.FrameDecoder`).

    ``direction`` ("host" or "device"), when given, is the sender side the
    receiver expects; a message from the wrong side is an unknown type.
    """
    if len(body) < 2:
        raise ProtocolError("frame too short", ErrorCode.BAD_FRAME)
    msg = SPEC.by_id(body[0])
    if msg is None or (direction is not None and msg.direction != direction):
        raise ProtocolError(f"unknown message type 0x{body[0]:02x}", ErrorCode.UNKNOWN_TYPE)
    seq = body[1]
    pos = msg.header_size
    if len(body) < pos:
        raise ProtocolError(f"{msg.name}: frame too short", ErrorCode.BAD_LENGTH)
    device_time = struct.unpack_from("<I", body, 2)[0] if msg.direction == "device" else None
    fixed = _layout(msg.fields)
    rest = len(body) - pos - fixed.size
    rec_size = msg.tail_record_size
    if rest < 0 or (rest and not rec_size) or (rec_size and rest % rec_size):
        raise ProtocolError(f"{msg.name}: payload of {len(body)} bytes has the wrong length", ErrorCode.BAD_LENGTH)
    values = dict(zip((f.name for f in msg.fields), fixed.unpack_from(body, pos), strict=True))
    tail = []
    if rec_size:
        rec = _layout(msg.tail)
        tail = [rec.unpack_from(body, off) for off in range(pos + fixed.size, len(body), rec_size)]
    return Frame(msg, seq, device_time, values, tail)
