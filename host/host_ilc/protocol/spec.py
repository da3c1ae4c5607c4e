"""The trial protocol, defined once.

Everything the host and the firmware must agree on lives here as data:
message types with their numeric ids and field layouts, error and state
codes, and limits.  :data:`SPEC_HASH` is a hash of the canonical JSON form of
this data; the firmware's generated header carries it, the device reports it
in HELLO, and the host refuses to talk to a device whose hash differs.

Wire format
-----------
A frame is ``COBS(payload) 0x00``: COBS removes every zero byte so that 0x00
delimits frames and a receiver resynchronises at the next 0x00 after garbage.
A whole frame, delimiter included, is at most :data:`MAX_FRAME` = 64 bytes,
the UNO's serial receive buffer.  The payload is::

    host → device:  type u8 | seq u8 | fields… | crc16 u16
    device → host:  type u8 | seq u8 | device_time_us u32 | fields… | crc16 u16

little-endian, with CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; avr-libc's
``_crc_xmodem_update`` from 0xFFFF) over everything before it.  ``seq`` of a
reply echoes the request's; events carry the device's own event counter.
A request repeated with the same seq (a retry) gets the same reply again
without being executed twice.  ``device_time_us`` is the device's
microsecond clock (wraps every 2³² µs ≈ 71.6 min).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from enum import IntEnum

from host_ilc.errors import HostILCError

PROTOCOL_VERSION = 2
#: Largest frame on the wire, delimiter included (the UNO's 64-byte RX buffer).
MAX_FRAME = 64
#: Largest payload (COBS adds one byte for payloads up to 254 bytes, plus the delimiter).
MAX_PAYLOAD = MAX_FRAME - 2
HOST_HEADER = 2  # type, seq
DEVICE_HEADER = 6  # type, seq, device_time_us
CRC_SIZE = 2

TYPE_SIZES = {"u8": 1, "u16": 2, "u32": 4, "i16": 2, "i32": 4}
STRUCT_CODES = {"u8": "B", "u16": "H", "u32": "I", "i16": "h", "i32": "i"}


class ProtocolError(HostILCError, ValueError):
    """A frame or message violates the protocol.

    Attributes
    ----------
    code : ErrorCode
        The error reply a device sends for this violation.
    """

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = ErrorCode(code)


class ErrorCode(IntEnum):
    """Codes of the ERROR reply (``detail`` adds a number, e.g. the offending index)."""

    BAD_CRC = 1  #: frame CRC wrong
    BAD_FRAME = 2  #: COBS invalid, too short or too long
    UNKNOWN_TYPE = 3  #: type id not in the spec (or not a request)
    BAD_LENGTH = 4  #: payload length wrong for the type
    OUT_OF_ORDER = 5  #: e.g. LUT_CHUNK before LUT_BEGIN
    TOO_LARGE = 6  #: table longer than the device's capacity
    PAST_END = 7  #: chunk beyond the announced length
    OVER_VMAX = 8  #: LUT value above the device's Vmax code
    CRC_MISMATCH = 9  #: committed table's CRC-32 differs from LUT_BEGIN's
    INCOMPLETE = 10  #: commit before every sample was received
    NOT_READY = 11  #: arm without a committed, verified LUT
    BUSY = 12  #: request not allowed while armed or running
    START_IN_PAST = 13  #: arm time already passed (or too far ahead)
    BAD_FEET = 14  #: foot event index beyond the table, unsorted, or unknown foot bits
    FAULT = 15  #: device in fault state
    WRONG_TABLE = 16  #: COMMIT or ARM names another table (length, CRC-32) than the device received or holds


class DeviceState(IntEnum):
    IDLE = 0
    LOADING = 1
    READY = 2
    ARMED = 3
    RUNNING = 4
    FAULT = 5


class LutState(IntEnum):
    EMPTY = 0
    LOADING = 1
    VERIFIED = 2


class DoneReason(IntEnum):
    COMPLETE = 0
    ABORTED = 1
    HOST_SILENT = 2
    FAULT = 3


class BootReason(IntEnum):
    POWER_ON = 0
    EXTERNAL = 1  #: reset pin, e.g. DTR when the port opens
    WATCHDOG = 2
    BROWN_OUT = 3
    SOFTWARE = 4


@dataclass(frozen=True)
class Field:
    name: str
    type: str
    doc: str = ""
    unit: str = ""

    @property
    def size(self) -> int:
        return TYPE_SIZES[self.type]


@dataclass(frozen=True)
class Message:
    """One message type.

    ``fields`` are fixed; ``tail`` (optional) is a repeated record filling
    the rest of the payload, at most ``max_tail`` records.
    """

    name: str
    id: int
    direction: str  # "host" (host → device) or "device" (device → host)
    doc: str
    fields: tuple[Field, ...] = ()
    tail: tuple[Field, ...] = ()
    reply: str = ""  # name of the normal reply, for requests

    @property
    def header_size(self) -> int:
        return HOST_HEADER if self.direction == "host" else DEVICE_HEADER

    @property
    def fixed_size(self) -> int:
        return self.header_size + sum(f.size for f in self.fields) + CRC_SIZE

    @property
    def tail_record_size(self) -> int:
        return sum(f.size for f in self.tail)

    @property
    def max_tail(self) -> int:
        if not self.tail:
            return 0
        return (MAX_PAYLOAD - self.fixed_size) // self.tail_record_size


def _f(name: str, type_: str, doc: str = "", unit: str = "") -> Field:
    return Field(name, type_, doc, unit)


MESSAGES: tuple[Message, ...] = (
    # ---- host → device requests
    Message("INFO_REQ", 0x01, "host", "Ask the device to send HELLO.", reply="HELLO"),
    Message(
        "PING", 0x02, "host", "Round-trip probe for clock sync.", (_f("token", "u32", "echoed in PONG"),), reply="PONG"
    ),
    Message(
        "LUT_BEGIN",
        0x10,
        "host",
        "Start a LUT upload; discards any previous table (not one with the same length and CRC-32: a resent "
        "BEGIN keeps it, and its chunks are then checked against it). ACK value: the length.",
        (
            _f("length", "u16", "number of knots", "knots"),
            _f("crc32", "u32", "CRC-32 (IEEE) of the table as little-endian u16"),
        ),
        reply="ACK",
    ),
    Message(
        "LUT_CHUNK",
        0x11,
        "host",
        "Knot values at offset..offset+n-1 (output codes, each ≤ Vmax code); refused unless a LUT_BEGIN of this "
        "upload was received. ACK value: offset + n.",
        (_f("offset", "u16", "index of the first knot"),),
        (_f("code", "u16", "output code"),),
        reply="ACK",
    ),
    Message(
        "LUT_COMMIT",
        0x12,
        "host",
        "Verify the table named by length and CRC-32: it must be the one announced by the last LUT_BEGIN, "
        "every knot received, and the CRC-32 of the table as stored must match. Only a verified table can be "
        "armed. ACK value: the length.",
        (
            _f("length", "u16", "number of knots of the table meant", "knots"),
            _f("crc32", "u32", "CRC-32 (IEEE) of the table meant, as little-endian u16"),
        ),
        reply="ACK",
    ),
    Message(
        "FEET_BEGIN",
        0x18,
        "host",
        "Start a foot-sequence upload.",
        (_f("count", "u16", "number of events"),),
        reply="ACK",
    ),
    Message(
        "FEET_CHUNK",
        0x19,
        "host",
        "Foot events: at knot index `sample` set the four EA feet to `state` (bit i = foot i+1 on).",
        (_f("offset", "u16", "index of the first event"),),
        (_f("sample", "u16", "knot index"), _f("state", "u8", "feet bitmask")),
        reply="ACK",
    ),
    Message(
        "ARM",
        0x20,
        "host",
        "Start playback of the verified table named by length and CRC-32 when the device clock reaches "
        "start_us; any other table is refused (WRONG_TABLE). ACK value: the length.",
        (
            _f("start_us", "u32", "device time of knot 0", "us"),
            _f("length", "u16", "number of knots of the table to play", "knots"),
            _f("crc32", "u32", "CRC-32 (IEEE) of the table to play, as little-endian u16"),
        ),
        reply="ACK",
    ),
    Message("ABORT", 0x21, "host", "Stop now: output zero, feet off. Always allowed.", reply="ACK"),
    Message("STATUS_REQ", 0x22, "host", "Ask for STATUS.", reply="STATUS"),
    Message("HEARTBEAT", 0x23, "host", "Host is alive (resets the host-silence timer).", reply="ACK"),
    # ---- device → host
    Message(
        "HELLO",
        0x80,
        "device",
        "Device identity and capabilities; sent after every reset and on INFO_REQ.",
        (
            _f("protocol", "u8", "protocol version"),
            _f("fw_major", "u8"),
            _f("fw_minor", "u8"),
            _f("fw_patch", "u8"),
            _f("spec_hash", "u32", "hash of this spec the firmware was generated from"),
            _f("config_hash", "u32", "hash of the robot config the firmware was generated from"),
            _f("lut_capacity", "u16", "largest table", "knots"),
            _f("feet_capacity", "u8", "largest foot sequence", "events"),
            _f("knot_rate_hz", "u16", "LUT knots per second", "Hz"),
            _f("output_rate_hz", "u16", "output updates per second", "Hz"),
            _f("vmax_code", "u16", "largest output code the device will ever write"),
            _f("resolution_bits", "u8", "output resolution"),
            _f("uv_per_code", "u32", "high voltage per output code", "uV"),
            _f("boot_reason", "u8", "BootReason"),
        ),
    ),
    Message("PONG", 0x81, "device", "Reply to PING.", (_f("token", "u32"),)),
    Message(
        "ACK",
        0x82,
        "device",
        "Request done. value: the table's length (LUT_BEGIN, LUT_COMMIT, ARM), the next expected index "
        "(LUT_CHUNK, FEET_CHUNK), or 0.",
        (_f("ref_type", "u8", "type of the request"), _f("value", "u16")),
    ),
    Message(
        "ERROR",
        0x83,
        "device",
        "Request refused; outputs unchanged.",
        (
            _f("ref_type", "u8", "type of the request (0 if unreadable)"),
            _f("code", "u8", "ErrorCode"),
            _f("detail", "u16"),
        ),
    ),
    Message(
        "STATUS",
        0x84,
        "device",
        "Device state.",
        (
            _f("state", "u8", "DeviceState"),
            _f("lut_state", "u8", "LutState"),
            _f("lut_length", "u16", "", "knots"),
            _f("feet_count", "u16", "", "events"),
            _f("output_code", "u16", "code being written now"),
            _f("feet", "u8", "feet bitmask now"),
            _f("rx_errors", "u16", "frames dropped for CRC/COBS/overflow since boot"),
        ),
    ),
    Message(
        "TRIAL_STARTED", 0x90, "device", "Knot 0 was written.", (_f("start_us", "u32", "device time of knot 0", "us"),)
    ),
    Message(
        "FOOT", 0x91, "device", "Feet switched.", (_f("sample", "u16", "knot index"), _f("state", "u8", "feet bitmask"))
    ),
    Message(
        "TRIAL_DONE",
        0x92,
        "device",
        "Playback ended; output is zero and the feet are off.",
        (
            _f("reason", "u8", "DoneReason"),
            _f("samples", "u16", "knots played", "knots"),
            _f("overruns", "u16", "output updates that missed their slot"),
            _f("worst_latency_us", "u16", "worst interrupt latency", "us"),
        ),
    ),
)


@dataclass(frozen=True)
class Spec:
    version: int
    max_frame: int
    messages: tuple[Message, ...]
    enums: dict = field(default_factory=dict)

    def by_name(self, name: str) -> Message:
        return _BY_NAME[name]

    def by_id(self, ident: int) -> Message | None:
        return _BY_ID.get(ident)

    def canonical_json(self) -> str:
        """The canonical form hashed into :data:`SPEC_HASH` (sorted keys, no whitespace)."""
        data = {
            "version": self.version,
            "max_frame": self.max_frame,
            "crc16": "CCITT-FALSE",
            "messages": [asdict(m) for m in self.messages],
            "enums": {name: {k: int(v) for k, v in members.items()} for name, members in self.enums.items()},
        }
        return json.dumps(data, sort_keys=True, separators=(",", ":"))


ENUMS = {
    cls.__name__: {member.name: member.value for member in cls}
    for cls in (ErrorCode, DeviceState, LutState, DoneReason, BootReason)
}

SPEC = Spec(PROTOCOL_VERSION, MAX_FRAME, MESSAGES, ENUMS)
_BY_NAME = {m.name: m for m in MESSAGES}
_BY_ID = {m.id: m for m in MESSAGES}
#: 32-bit hash of the canonical spec (first four bytes of its SHA-256, big-endian).
SPEC_HASH = int.from_bytes(hashlib.sha256(SPEC.canonical_json().encode()).digest()[:4], "big")


def hello_uv_per_code(kv_per_code: float) -> int | None:
    """HELLO's ``uv_per_code`` for an output of ``kv_per_code`` kV per code, or None where the field cannot
    carry it (it must be a whole number of µV from 1 up to what the field's type holds)."""
    field = next(f for f in _BY_NAME["HELLO"].fields if f.name == "uv_per_code")
    uv = round(kv_per_code * 1e9) if math.isfinite(kv_per_code) else 0
    return uv if 1 <= uv < 1 << (8 * field.size) else None


def _check_spec() -> None:
    ids = [m.id for m in MESSAGES]
    assert len(set(ids)) == len(ids), "duplicate message id"
    for m in MESSAGES:
        assert m.fixed_size <= MAX_PAYLOAD, f"{m.name} does not fit a frame"
        assert (m.direction == "host") == (m.id < 0x80), f"{m.name}: ids below 0x80 are requests"


_check_spec()
