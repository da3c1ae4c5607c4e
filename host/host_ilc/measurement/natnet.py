"""OptiTrack NatNet: a decoder of Motive's UDP stream, and the live sources built on it (``--mocap natnet:...``).

:class:`NatNetPoseSource` (``crawl``: the robot's planar pose) and :class:`NatNetSource` (``learn``: the 1D
displacement) share a :class:`NatNetReceiver`: a background thread that binds the data port, asks the server
for its NatNet version on the command port, decodes every frame, stamps it with the host's receive time and
keeps the latest frames in a bounded ring buffer.  ``docs/natnet.md`` gives the layout decoded here (from
NaturalPoint's NatNet SDK samples), the options, the axes and how the frames are put on the host's clock.

The decoder (:func:`decode_packet`, :func:`decode_frame`, :func:`decode_server_info`) knows the frame-of-data
layouts of NatNet 3.0, 3.1, 4.0 and 4.1 (4.1: a byte count after every section's count, the asset section,
the precision timestamp).  It is strict: a packet that ends early, a count that cannot fit in what is left
or a 4.1 byte count that disagrees with its section raises :class:`NatNetDecodeError`; the receiver counts
such packets and skips them.
"""

from __future__ import annotations

import collections
import difflib
import itertools
import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from host_ilc.measurement.base import (
    ZERO_WINDOW_S,
    Measurement,
    MeasurementError,
    MeasurementSettingError,
    TrialTiming,
    rest_zero,
)
from host_ilc.measurement.natnet_expr import DEA_MARKERS, DEFAULT_X, ExprError, NatNetX, Point
from host_ilc.measurement.pose import POSE_WAIT_S, Pose
from host_ilc.robot.units import CM_PER_M

# ---------------------------------------------------------------- the protocol's numbers
NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

#: Motive's default ports and multicast group.
COMMAND_PORT = 1510
DATA_PORT = 1511
MULTICAST_GROUP = "239.255.42.99"

#: The NatNet versions whose frame layout this decoder knows (major, minor).
VERSIONS = ((3, 0), (3, 1), (4, 0), (4, 1))
#: Which Motive streams which NatNet version (for the messages).
MOTIVE_VERSIONS = "Motive 2.x: 3.0 or 3.1; Motive 3.0: 4.0; Motive 3.1 and later: 4.1"

_I32 = struct.Struct("<i")
_U32X2 = struct.Struct("<II")
_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")
_U64X3 = struct.Struct("<QQQ")
_I16 = struct.Struct("<h")
_HDR = struct.Struct("<HH")
_RB = struct.Struct("<i3f4ffh")  # id, x y z, qx qy qz qw, mean error, params: 38 bytes
_LM = struct.Struct("<i3ffhf")  # id, x y z, size, params, residual: 26 bytes
_XYZ = struct.Struct("<3f")


class NatNetDecodeError(ValueError):
    """A NatNet packet that does not fit the layout of its message (truncated, or another version's)."""


# ---------------------------------------------------------------- decoded messages
@dataclass(frozen=True)
class RigidBody:
    """One rigid body of a frame: position in m, orientation as a unit quaternion (qx, qy, qz, qw)."""

    id: int
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float]
    mean_error: float
    params: int

    @property
    def tracking_valid(self) -> bool:
        """Bit 0 of the params: Motive tracked the body in this frame."""
        return bool(self.params & 0x01)


@dataclass(frozen=True)
class LabeledMarker:
    """One labeled marker: its id packs the model (asset) id in the high 16 bits and the marker's in the low."""

    id: int
    position: tuple[float, float, float]
    size: float
    params: int
    residual: float

    @property
    def model_id(self) -> int:
        return (self.id >> 16) & 0xFFFF

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF

    @property
    def occluded(self) -> bool:
        """Bit 0 of the params: the marker was not seen in this frame (its position is a model's guess)."""
        return bool(self.params & 0x01)


@dataclass(frozen=True)
class Skeleton:
    id: int
    rigid_bodies: tuple[RigidBody, ...]


@dataclass(frozen=True)
class Asset:
    """An asset (NatNet 4.1): its rigid bodies and markers."""

    id: int
    rigid_bodies: tuple[RigidBody, ...]
    markers: tuple[LabeledMarker, ...]


@dataclass(frozen=True)
class AnalogData:
    """A force plate or another device: every channel's samples of this frame."""

    id: int
    channels: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Frame:
    """One NAT_FRAMEOFDATA message.  Positions in m, in Motive's axes (Y up by default)."""

    version: tuple[int, int]
    frame_number: int
    marker_sets: tuple[tuple[str, tuple[tuple[float, float, float], ...]], ...] = ()
    other_markers: tuple[tuple[float, float, float], ...] = ()
    rigid_bodies: tuple[RigidBody, ...] = ()
    skeletons: tuple[Skeleton, ...] = ()
    assets: tuple[Asset, ...] = ()
    labeled_markers: tuple[LabeledMarker, ...] = ()
    force_plates: tuple[AnalogData, ...] = ()
    devices: tuple[AnalogData, ...] = ()
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: float = 0.0
    stamp_mid_exposure: int = 0
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_timestamp_secs: int = 0
    precision_timestamp_frac_secs: int = 0
    params: int = 0
    end_tag: int | None = None

    def rigid_body(self, body_id: int) -> RigidBody | None:
        for rb in self.rigid_bodies:
            if rb.id == body_id:
                return rb
        return None

    def markers(self, marker_id: int, model_id: int | None) -> list[LabeledMarker]:
        """The labeled markers with this marker id (of this model, or of any model when ``model_id`` is None)."""
        return [
            m for m in self.labeled_markers if m.marker_id == marker_id and (model_id is None or m.model_id == model_id)
        ]


@dataclass(frozen=True)
class ServerInfo:
    """NAT_SERVERINFO: who streams, and which NatNet version."""

    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_hz: int | None = None
    data_port: int | None = None
    multicast: bool | None = None
    multicast_group: str | None = None

    @property
    def version(self) -> tuple[int, int]:
        return self.natnet_version[0], self.natnet_version[1]


@dataclass(frozen=True)
class Packet:
    """A decoded message: its id and what it holds (a :class:`Frame`, a :class:`ServerInfo`, or the raw bytes)."""

    message_id: int
    body: object


# ---------------------------------------------------------------- the decoder
#: The most items (marker sets, markers, bodies, skeletons, samples: every counted thing, nested ones too) one
#: packet may hold: a Motive frame holds a few hundred, and the decoder's time is linear in them (a 64 KiB
#: datagram of 13 000 empty marker sets took 0.2 s; ``bench/natnet_decode.py`` prints the bound's cost).
MAX_ITEMS = 2000


class _Reader:
    """Reads little-endian fields from a payload; every read names what it reads when the bytes run out, and
    every count is charged to the packet's budget of :data:`MAX_ITEMS` items."""

    __slots__ = ("buf", "pos", "end", "items")

    def __init__(self, buf: bytes | memoryview, pos: int = 0, end: int | None = None) -> None:
        self.buf = bytes(buf)  # one copy of the payload (≤ 64 KiB): every read is then in place
        self.pos = pos
        self.end = len(buf) if end is None else end
        self.items = 0

    def charge(self, n: int, what: str) -> None:
        """Count ``n`` more items against :data:`MAX_ITEMS` (before any is read)."""
        self.items += n
        if self.items > MAX_ITEMS:
            raise NatNetDecodeError(
                f"{what}: {n} items bring the packet to {self.items}, more than the {MAX_ITEMS} a packet may hold "
                "(a Motive frame holds a few hundred): a malformed or hostile packet"
            )

    @property
    def left(self) -> int:
        return self.end - self.pos

    def take(self, fmt: struct.Struct, what: str) -> tuple:
        if fmt.size > self.end - self.pos:
            raise NatNetDecodeError(
                f"{what}: needs {fmt.size} bytes at offset {self.pos}, only {self.end - self.pos} left (truncated?)"
            )
        out = fmt.unpack_from(self.buf, self.pos)
        self.pos += fmt.size
        return out

    def i32(self, what: str) -> int:
        return self.take(_I32, what)[0]

    def count(self, what: str, item_bytes: int) -> int:
        n = self.i32(what)
        if n < 0 or n * item_bytes > self.left:
            raise NatNetDecodeError(
                f"{what} = {n} at offset {self.pos - 4} cannot fit in the {self.left} bytes left "
                "(another NatNet version's layout?)"
            )
        self.charge(n, what)
        return n

    def xyz(self, what: str) -> tuple[float, float, float]:
        return self.take(_XYZ, what)

    def floats(self, n: int, what: str) -> tuple[float, ...]:
        return self.take(struct.Struct(f"<{n}f"), what) if n else ()

    def cstring(self, what: str) -> str:
        i = self.buf.find(b"\0", self.pos, self.end)  # in place: a copy of the rest per name was quadratic
        if i < 0:
            raise NatNetDecodeError(f"{what}: no terminating NUL after offset {self.pos}")
        s = self.buf[self.pos : i].decode("utf-8", "replace")
        self.pos = i + 1
        return s


def _section(r: _Reader, name: str, version: tuple[int, int], item_bytes: int, read_item) -> tuple:
    """A section: its count, the byte count that follows it from NatNet 4.1 on, and its items."""
    n = r.i32(f"{name} count")
    size = None
    if version >= (4, 1):
        size = r.i32(f"{name} byte count")
        if size < 0 or size > r.left:
            raise NatNetDecodeError(f"{name}: byte count {size} at offset {r.pos - 4}, {r.left} bytes left")
    if n < 0 or n * item_bytes > (r.left if size is None else size):
        raise NatNetDecodeError(f"{name} count = {n} cannot fit in the bytes left (another NatNet version's layout?)")
    r.charge(n, f"{name} count")
    start = r.pos
    items = tuple(read_item(r, f"{name} {i}") for i in range(n))
    if size is not None and r.pos - start != size:
        raise NatNetDecodeError(f"{name}: the byte count says {size} bytes, its {n} items took {r.pos - start}")
    return items


def _rigid_body(r: _Reader, what: str) -> RigidBody:
    i, x, y, z, qx, qy, qz, qw, err, params = r.take(_RB, what)
    return RigidBody(i, (x, y, z), (qx, qy, qz, qw), err, params)


def _labeled_marker(r: _Reader, what: str) -> LabeledMarker:
    i, x, y, z, size, params, residual = r.take(_LM, what)
    return LabeledMarker(i, (x, y, z), size, params, residual)


def _marker_set(r: _Reader, what: str):
    name = r.cstring(f"{what} name")
    n = r.count(f"{what} marker count", 12)
    return name, tuple(r.xyz(f"{what} marker {j}") for j in range(n))


def _skeleton(r: _Reader, what: str) -> Skeleton:
    sid = r.i32(f"{what} id")
    n = r.count(f"{what} rigid body count", _RB.size)
    return Skeleton(sid, tuple(_rigid_body(r, f"{what} rigid body {j}") for j in range(n)))


def _asset(r: _Reader, what: str) -> Asset:
    aid = r.i32(f"{what} id")
    n = r.count(f"{what} rigid body count", _RB.size)
    bodies = tuple(_rigid_body(r, f"{what} rigid body {j}") for j in range(n))
    m = r.count(f"{what} marker count", _LM.size)
    return Asset(aid, bodies, tuple(_labeled_marker(r, f"{what} marker {j}") for j in range(m)))


def _analog(r: _Reader, what: str) -> AnalogData:
    did = r.i32(f"{what} id")
    n = r.count(f"{what} channel count", 4)
    channels = []
    for j in range(n):
        k = r.count(f"{what} channel {j} sample count", 4)
        channels.append(r.floats(k, f"{what} channel {j}"))
    return AnalogData(did, tuple(channels))


def check_version(version: tuple[int, int], where: str) -> tuple[int, int]:
    """``version`` if the decoder knows its layout, else a :class:`NatNetDecodeError` naming the known ones."""
    version = (int(version[0]), int(version[1]))
    if version not in VERSIONS:
        known = ", ".join(f"{a}.{b}" for a, b in VERSIONS)
        raise NatNetDecodeError(
            f"{where}: NatNet {version[0]}.{version[1]} is not a version this decoder knows ({known}; "
            f"{MOTIVE_VERSIONS})"
        )
    return version


def decode_frame(payload: bytes | memoryview, version: tuple[int, int]) -> Frame:
    """A NAT_FRAMEOFDATA payload (the bytes after the 4-byte message header) in the layout of ``version``."""
    v = check_version(version, "decode_frame")
    r = _Reader(payload)
    number = r.i32("frame number")
    marker_sets = _section(r, "marker sets", v, 5, _marker_set)
    other = _section(r, "other markers", v, 12, lambda r, w: r.xyz(w))
    bodies = _section(r, "rigid bodies", v, _RB.size, _rigid_body)
    skeletons = _section(r, "skeletons", v, 8, _skeleton)
    assets = _section(r, "assets", v, 12, _asset) if v >= (4, 1) else ()
    labeled = _section(r, "labeled markers", v, _LM.size, _labeled_marker)
    plates = _section(r, "force plates", v, 8, _analog)
    devices = _section(r, "devices", v, 8, _analog)
    timecode, timecode_sub = r.take(_U32X2, "timecode")
    (timestamp,) = r.take(_F64, "timestamp")
    stamps = r.take(_U64X3, "mid-exposure, data-received and transmit timestamps")
    precision = (0, 0)
    # the precision timestamp: NatNet 4.1 on (PacketClient.cpp); the SDK's Python sample reads it from 4.0 on,
    # so a 4.0 frame has it when the bytes left hold it besides the params (2) and the end tag (4)
    if v >= (4, 1) or (v == (4, 0) and r.left in (10, 14)):
        precision = r.take(_U32X2, "precision timestamp")
    (params,) = r.take(_I16, "frame params")
    end_tag = r.i32("end-of-data tag") if r.left >= 4 else None
    if r.left:
        raise NatNetDecodeError(
            f"{r.left} bytes after the frame's end at offset {r.pos} (another NatNet version's layout?)"
        )
    return Frame(
        v,
        number,
        marker_sets,
        other,
        bodies,
        skeletons,
        assets,
        labeled,
        plates,
        devices,
        timecode,
        timecode_sub,
        timestamp,
        *stamps,
        *precision,
        params,
        end_tag,
    )


def decode_server_info(payload: bytes | memoryview) -> ServerInfo:
    """A NAT_SERVERINFO payload: application name (256 bytes), its version and the NatNet version (4 bytes
    each); then, where the server sends them, its high-resolution clock's frequency, data port and multicast."""
    r = _Reader(payload)
    if r.left < 264:
        raise NatNetDecodeError(f"server info: {r.left} bytes, the name and versions take 264")
    raw = bytes(payload[:256])
    name = raw.split(b"\0", 1)[0].decode("utf-8", "replace")
    r.pos = 256
    app = r.take(struct.Struct("<4B"), "application version")
    natnet = r.take(struct.Struct("<4B"), "NatNet version")
    clock_hz = data_port = multicast = group = None
    if r.left >= 15:
        (clock_hz,) = r.take(struct.Struct("<Q"), "clock frequency")
        (data_port,) = r.take(struct.Struct("<H"), "data port")
        (flag,) = r.take(struct.Struct("<B"), "multicast flag")
        multicast = bool(flag)
        group = ".".join(str(b) for b in r.take(struct.Struct("<4B"), "multicast group"))
    return ServerInfo(name, app, natnet, clock_hz or None, data_port, multicast, group)


def decode_packet(data: bytes | memoryview, version: tuple[int, int] | None) -> Packet:
    """A whole datagram: the message header (uint16 id, uint16 byte count) and its payload.

    Frames need ``version``; without it a frame comes back undecoded (its raw payload)."""
    if len(data) < 4:
        raise NatNetDecodeError(f"a {len(data)}-byte datagram has no NatNet message header (4 bytes)")
    mid, n = _HDR.unpack_from(data, 0)
    if n > len(data) - 4:
        raise NatNetDecodeError(f"message {mid}: the header says {n} bytes, the datagram holds {len(data) - 4}")
    payload = memoryview(data)[4 : 4 + n]
    if mid == NAT_FRAMEOFDATA and version is not None:
        return Packet(mid, decode_frame(payload, version))
    if mid == NAT_SERVERINFO:
        return Packet(mid, decode_server_info(payload))
    return Packet(mid, bytes(payload))


def encode_request(message_id: int, payload: bytes = b"") -> bytes:
    """A client's request: the header and the payload."""
    return _HDR.pack(message_id, len(payload)) + payload


def connect_request(version: tuple[int, int] = (4, 1)) -> bytes:
    """NAT_CONNECT as the SDK's samples send it: the name ("Ping") in a 256-byte field, zeros, the NatNet version
    the client would like at bytes 265-268, and a NUL (271 bytes)."""
    body = bytearray(270)
    body[0:4] = b"Ping"
    body[265:269] = bytes((version[0], version[1], 0, 0))
    return encode_request(NAT_CONNECT, bytes(body) + b"\0")


# ---------------------------------------------------------------- axes and units
def to_floor(p, up: str) -> tuple[float, float, float]:
    """A NatNet position (m, Motive's axes) as the floor's (x cm, y cm, height cm).

    ``up="y"`` (Motive's default): floor x = X, floor y = -Z, height = Y; ``up="z"``: x = X, y = Y, height = Z.
    """
    if up == "y":
        return p[0] * CM_PER_M, -p[2] * CM_PER_M, p[1] * CM_PER_M
    return p[0] * CM_PER_M, p[1] * CM_PER_M, p[2] * CM_PER_M


def heading_of(q, up: str) -> float:
    """The heading (rad, counter-clockwise seen from above, from the floor's x axis) of the body's x axis turned
    by the quaternion ``q = (qx, qy, qz, qw)``: its projection onto the floor (a tilted body keeps its heading)."""
    qx, qy, qz, qw = q
    # the first column of the rotation matrix: where the body's x axis points in Motive's axes
    vx = 1.0 - 2.0 * (qy * qy + qz * qz)
    vy = 2.0 * (qx * qy + qw * qz)
    vz = 2.0 * (qx * qz - qw * qy)
    fx, fy, _ = to_floor((vx, vy, vz), up)
    return math.atan2(fy, fx)


# ---------------------------------------------------------------- options
@dataclass
class NatNetOptions:
    """A ``natnet:HOST[:PORT][?options]`` spec, parsed (``docs/natnet.md`` describes every option)."""

    spec: str
    server: str
    data_port: int = DATA_PORT
    command_port: int = COMMAND_PORT
    local: str = "0.0.0.0"
    multicast: str | None = MULTICAST_GROUP
    multicast_given: bool = False
    version: tuple[int, int] | None = None
    connect_s: float = 1.0
    body: int = 1
    up: str = "y"
    model: int | None = 1
    x: NatNetX = field(default_factory=lambda: NatNetX.parse(DEFAULT_X))
    axis: str | None = None
    zero: bool = True
    latency_s: float = 0.0
    wait_s: float = 2.0
    post_roll_s: float = 0.1
    buffer: int = 65536
    heading_offset: float = 0.0

    OPTIONS = (
        "body",
        "up",
        "version",
        "multicast",
        "local",
        "command",
        "connect",
        "model",
        "x",
        "markers",
        "axis",
        "zero",
        "latency_ms",
        "wait",
        "post_roll",
        "buffer",
        "heading_offset",
    )

    @classmethod
    def parse(cls, spec: str) -> NatNetOptions:
        import urllib.parse

        if not spec.startswith("natnet:"):
            raise MeasurementSettingError(f"--mocap {spec!r} is not a natnet:HOST[:PORT][?options] spec")
        where, _, query = spec[len("natnet:") :].partition("?")
        where = where.strip("/")
        host, sep, port = where.rpartition(":")
        if not sep:
            host, port = where, ""
        if not host:
            raise MeasurementSettingError(
                f"--mocap {spec!r}: give the address of the PC that runs Motive, e.g. natnet:192.168.1.10 or "
                "natnet:127.0.0.1 (the data port is 1511 unless given: natnet:HOST:PORT)"
            )
        out = cls(spec, host)
        if port:
            out.data_port = _port(port, spec, "the data port")
        out.command_port = max(out.data_port - 1, 0) if port else COMMAND_PORT
        opts = {k: v[-1] for k, v in urllib.parse.parse_qs(query, keep_blank_values=True).items()}
        unknown = sorted(set(opts) - set(cls.OPTIONS))
        if unknown:
            near = difflib.get_close_matches(unknown[0], cls.OPTIONS, n=1, cutoff=0.6)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise MeasurementSettingError(
                f"--mocap {spec!r}: unknown natnet option {unknown[0]!r}{hint} (options: {', '.join(cls.OPTIONS)})"
            )
        if "body" in opts:
            out.body = _int(opts["body"], spec, "body")
        out.model = out.body
        if "up" in opts:
            if opts["up"] not in ("y", "z"):
                raise MeasurementSettingError(
                    f"--mocap {spec!r}: up={opts['up']!r}: Motive's up axis is y (its default) or z"
                )
            out.up = opts["up"]
        if "version" in opts:
            out.version = _version(opts["version"], spec)
        if "multicast" in opts:
            value = opts["multicast"]
            out.multicast_given = value not in ("", "0", "off", "no")
            out.multicast = value if out.multicast_given else None
            if out.multicast is not None:
                try:
                    socket.inet_aton(out.multicast)
                except OSError:
                    raise MeasurementSettingError(
                        f"--mocap {spec!r}: multicast={value!r} is not an IPv4 group address (Motive's default: "
                        f"{MULTICAST_GROUP}; 0 for unicast only)"
                    ) from None
        if "local" in opts:
            out.local = opts["local"] or "0.0.0.0"
        if "command" in opts:
            out.command_port = _port(opts["command"], spec, "command", zero=True)
        if "connect" in opts:
            out.connect_s = _float(opts["connect"], spec, "connect", 0.0)
        if "model" in opts:
            out.model = None if opts["model"] == "any" else _int(opts["model"], spec, "model")
        given = [k for k in ("x", "markers", "axis") if k in opts]
        if len(given) > 1:
            raise MeasurementSettingError(
                f"--mocap {spec!r}: {' and '.join(k + '=' for k in given)} both say what is measured: give one "
                f"(x= takes the others' place: markers=A,B is x=distance(marker:A,marker:B))"
            )
        if "x" in opts:
            try:
                out.x = NatNetX.parse(opts["x"])
            except ExprError as exc:
                raise MeasurementSettingError(f"--mocap {spec!r}: {exc}") from None
        if "markers" in opts:
            parts = opts["markers"].split(",")
            if len(parts) != 2:
                raise MeasurementSettingError(
                    f"--mocap {spec!r}: markers={opts['markers']!r}: give two labeled markers' ids, e.g. "
                    f"markers={DEA_MARKERS[0]},{DEA_MARKERS[1]}"
                )
            a, b = (_int(part, spec, "markers") for part in parts)
            out.x = NatNetX.parse(f"distance(marker:{a},marker:{b})")
        if "axis" in opts:
            if opts["axis"] not in ("x", "y", "-x", "-y"):
                raise MeasurementSettingError(
                    f"--mocap {spec!r}: axis={opts['axis']!r}: the floor axis of the rigid body's coordinate: x, "
                    "y, -x or -y"
                )
            out.axis = opts["axis"]
        if "zero" in opts:
            if opts["zero"] not in ("0", "1"):
                raise MeasurementSettingError(f"--mocap {spec!r}: zero is 1 (subtract the value at knot 0) or 0")
            out.zero = opts["zero"] == "1"
        if "latency_ms" in opts:
            out.latency_s = _float(opts["latency_ms"], spec, "latency_ms", 0.0) / 1000.0
        if "wait" in opts:
            out.wait_s = _float(opts["wait"], spec, "wait", 0.0)
        if "post_roll" in opts:
            out.post_roll_s = _float(opts["post_roll"], spec, "post_roll", 0.0)
        if "buffer" in opts:
            out.buffer = _int(opts["buffer"], spec, "buffer")
            if out.buffer < 16:
                raise MeasurementSettingError(f"--mocap {spec!r}: buffer={out.buffer} frames is too few (≥ 16)")
        if "heading_offset" in opts:
            out.heading_offset = math.radians(_float(opts["heading_offset"], spec, "heading_offset", None))
        return out


def _int(value: str, spec: str, key: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise MeasurementSettingError(f"--mocap {spec!r}: option {key}={value!r} is not a whole number") from None


def _float(value: str, spec: str, key: str, lowest: float | None) -> float:
    try:
        x = float(value)
    except ValueError:
        raise MeasurementSettingError(f"--mocap {spec!r}: option {key}={value!r} is not a number") from None
    if not math.isfinite(x) or (lowest is not None and x < lowest):
        raise MeasurementSettingError(f"--mocap {spec!r}: option {key}={value!r} must be a finite number ≥ {lowest}")
    return x


def _port(value: str, spec: str, what: str, zero: bool = False) -> int:
    try:
        p = int(value)
    except ValueError:
        p = -1
    if not (0 if zero else 1) <= p <= 65535:
        raise MeasurementSettingError(f"--mocap {spec!r}: {what} {value!r} is not a UDP port (1-65535)")
    return p


def _version(value: str, spec: str) -> tuple[int, int]:
    parts = value.split(".")
    try:
        v = (int(parts[0]), int(parts[1]) if len(parts) > 1 else 0)
    except ValueError:
        v = (-1, -1)
    if v not in VERSIONS:
        known = ", ".join(f"{a}.{b}" for a, b in VERSIONS)
        raise MeasurementSettingError(
            f"--mocap {spec!r}: version={value!r} is not a NatNet version this decoder knows ({known}; "
            f"{MOTIVE_VERSIONS})"
        )
    return v


# ---------------------------------------------------------------- frames stamped in the future
#: A frame whose lead (NatNet time less arrival) exceeds its neighbours' by more than this, s, is stamped ahead
#: of its time (network jitter only ever lowers a lead; a frame period is 3-8 ms).
FUTURE_S = 0.05
#: The longest run of frames taken for such outliers; a longer one is the server's clock moving on.
FUTURE_RUN = 3


def future_run(frames, lead: float, timestamp: float) -> int:
    """How many of the newest ``frames`` (``.lead``, ``.frame.timestamp``) a frame that arrives with ``lead``
    and an earlier or equal ``timestamp`` shows to be stamped in the future: the trailing run, at most
    :data:`FUTURE_RUN` long, of frames stamped after it that lead it by more than :data:`FUTURE_S`, with the
    frame before the run (if any) no such outlier; 0 when there is none (a repeat, a reordered frame)."""
    m = 0
    while m < len(frames) and m <= FUTURE_RUN:
        f = frames[len(frames) - 1 - m]
        if not (f.lead > lead + FUTURE_S and f.frame.timestamp > timestamp):
            break
        m += 1
    return m if m <= FUTURE_RUN else 0


def robust_lead(leads: list[float]) -> float:
    """The largest of ``leads`` (oldest first), but for a run of up to :data:`FUTURE_RUN` newest ones that all
    lie more than :data:`FUTURE_S` above every older one (frames stamped ahead, not yet given away)."""
    for k in range(min(FUTURE_RUN, len(leads) - 1), 0, -1):
        if min(leads[-k:]) > max(leads[:-k]) + FUTURE_S:
            return max(leads[:-k])
    return max(leads)


# ---------------------------------------------------------------- the receiver
@dataclass
class Received:
    """A frame and when it arrived: ``recv_host`` (``time.monotonic()``), ``lead`` (its NatNet time plus the
    server's own latency, exposure to transmit, minus ``recv_host``: the clock offset less the network's latency)."""

    recv_host: float
    frame: Frame
    lead: float


@dataclass
class ReceiverStats:
    packets: int = 0
    frames: int = 0
    malformed: int = 0
    stale: int = 0
    future: int = 0  # frames stamped ahead of their time, dropped (future_run)
    early: int = 0
    restarts: int = 0
    other: int = 0
    last_error: str = ""
    command_error: str = ""
    last_packet_host: float | None = None
    senders: set = field(default_factory=set)


#: Frames within this many seconds (host receive time) before the newest enter the clock offset's estimate.
OFFSET_WINDOW_S = 10.0


class NatNetReceiver:
    """The background thread that receives, decodes and buffers a NatNet stream (see the module docstring)."""

    def __init__(self, options: NatNetOptions) -> None:
        self.options = o = options
        self.stats = ReceiverStats()
        self.version: tuple[int, int] | None = o.version
        self.server_info: ServerInfo | None = None
        self.notes: list[str] = []
        self._frames: collections.deque[Received] = collections.deque(maxlen=o.buffer)
        self._cond = threading.Condition()
        self._stop = False
        self.started_host = time.monotonic()
        self._data = self._cmd = None
        try:
            self._data = self._data_socket()
            self._cmd = self._command_socket()
        except BaseException:
            self.close()
            raise
        self._thread = threading.Thread(target=self._run, name="natnet-receiver", daemon=True)
        self._thread.start()
        if o.version is None:
            self._await_server_info()

    # ---------------------------------------------------------------- sockets
    def _data_socket(self) -> socket.socket:
        o = self.options
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        except OSError:
            pass
        try:
            s.bind((o.local, o.data_port))
        except OSError as exc:
            s.close()
            raise MeasurementError(
                f"--mocap {o.spec!r}: cannot listen on {o.local}:{o.data_port} for the NatNet data ({exc}): "
                "another program holds the port, or local= is not an address of this host"
            ) from None
        if o.multicast is not None:
            iface = o.local  # 0.0.0.0: the interface the system picks
            try:
                mreq = socket.inet_aton(o.multicast) + socket.inet_aton(iface)
                s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            except OSError as exc:
                if o.multicast_given:
                    s.close()
                    raise MeasurementError(
                        f"--mocap {o.spec!r}: cannot join the multicast group {o.multicast} on {iface} ({exc}): give "
                        "local= the address of the network Motive streams on, or stream unicast (multicast=0)"
                    ) from None
                self.notes.append(f"multicast group {o.multicast} not joined ({exc}): unicast only")
        return s

    def _command_socket(self) -> socket.socket | None:
        o = self.options
        if not o.command_port:
            return None
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((o.local, 0))
        except OSError as exc:
            s.close()
            raise MeasurementError(f"--mocap {o.spec!r}: cannot open a command socket on {o.local} ({exc})") from None
        return s

    def _send_command(self, data: bytes) -> None:
        if self._cmd is None:
            return
        try:
            self._cmd.sendto(data, (self.options.server, self.options.command_port))
        except OSError as exc:
            self.stats.command_error = f"sending to {self.options.server}:{self.options.command_port}: {exc}"

    def _await_server_info(self) -> None:
        o = self.options
        with self._cond:
            self._cond.wait_for(lambda: self.server_info is not None or self._stop, timeout=o.connect_s)
            info = self.server_info
        if info is None:
            self.close()
            failed = f"; sending failed: {self.stats.command_error}" if self.stats.command_error else ""
            raise MeasurementError(
                f"--mocap {o.spec!r}: no NatNet server answered at {o.server}:{o.command_port} within "
                f"{o.connect_s:g} s (NAT_CONNECT got no NAT_SERVERINFO{failed}): is Motive running there with streaming on, "
                "its command port that one (command=PORT), and no firewall between? Or give the NatNet version "
                f"it streams with version= ({MOTIVE_VERSIONS}), and it is not asked"
            )
        try:
            check_version(info.version, f"the server {info.app_name!r} at {o.server}:{o.command_port}")
        except NatNetDecodeError as exc:
            self.close()
            raise MeasurementError(
                f"--mocap {o.spec!r}: {exc}. Set Motive's bitstream version to one of these (Streaming pane), or "
                "give version= to decode its frames as that version"
            ) from None

    # ---------------------------------------------------------------- the thread
    def _run(self) -> None:
        socks = [s for s in (self._data, self._cmd) if s is not None]
        next_hello = 0.0
        while True:
            with self._cond:
                if self._stop:
                    return
            now = time.monotonic()
            if self._cmd is not None and now >= next_hello:
                # ask until answered (the server may start later); then keep a unicast stream alive
                self._send_command(
                    connect_request(self.version or (4, 1))
                    if self.server_info is None
                    else encode_request(NAT_KEEPALIVE)
                )
                next_hello = now + (0.25 if self.server_info is None else 1.0)
            try:
                ready, _, _ = select.select(socks, [], [], 0.05)
            except (OSError, ValueError):
                return  # closed under us
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                self._handle(data, addr, time.monotonic())

    def _handle(self, data: bytes, addr, recv_host: float) -> None:
        st = self.stats
        with self._cond:
            st.packets += 1
            st.last_packet_host = recv_host
            if len(st.senders) < 16:
                st.senders.add(addr[0])
            version = self.version
        try:
            packet = decode_packet(data, version)
        except Exception as exc:  # noqa: BLE001 - whatever a bad packet does, the thread goes on
            with self._cond:
                st.malformed += 1
                st.last_error = f"{type(exc).__name__}: {exc}"
            return
        with self._cond:
            if packet.message_id == NAT_SERVERINFO:
                self.server_info = packet.body
                if self.version is None:
                    self.version = packet.body.version if packet.body.version in VERSIONS else None
                elif packet.body.version != self.version:
                    v = packet.body.version
                    note = f"the server says NatNet {v[0]}.{v[1]}; frames are decoded as version= says"
                    if note not in self.notes:
                        self.notes.append(note)
                self._cond.notify_all()
            elif packet.message_id == NAT_FRAMEOFDATA:
                if not isinstance(packet.body, Frame):
                    st.early += 1  # before the version is known
                    return
                self._add(packet.body, recv_host)
            else:
                st.other += 1

    def _add(self, frame: Frame, recv_host: float) -> None:
        """Buffer a frame (under the lock): drop repeats and ones out of order, and frames stamped in the
        future (:func:`future_run`), start again after a restart."""
        st = self.stats
        lead = frame.timestamp + self._server_latency(frame) - recv_host
        if self._frames and frame.timestamp <= self._frames[-1].frame.timestamp:
            m = future_run(self._frames, lead, frame.timestamp)
            for _ in range(m):  # the frames before this one were stamped ahead of their time: drop them
                self._frames.pop()
            st.future += m
        if self._frames:
            last = self._frames[-1].frame.timestamp
            if frame.timestamp < last - 1.0:
                self._frames.clear()  # the server's clock started again (Motive restarted)
                st.restarts += 1
            elif frame.timestamp <= last:
                st.stale += 1
                return
        self._frames.append(Received(recv_host, frame, lead))
        st.frames += 1
        self._cond.notify_all()

    def _server_latency(self, frame: Frame) -> float:
        """Exposure to transmit, s, from the frame's high-resolution stamps (0 where they are not filled in)."""
        info = self.server_info
        hz = info.clock_hz if info is not None else None
        if not hz or not frame.stamp_mid_exposure or frame.stamp_transmit < frame.stamp_mid_exposure:
            return 0.0
        return (frame.stamp_transmit - frame.stamp_mid_exposure) / hz

    # ---------------------------------------------------------------- reading
    def snapshot(self) -> list[Received]:
        with self._cond:
            return list(self._frames)

    def newest(self) -> Received | None:
        """The newest frame received, or None before any."""
        with self._cond:
            return self._frames[-1] if self._frames else None

    def offset_s(self, frames=None) -> float | None:
        """The NatNet clock minus the host's ``time.monotonic()``, s: the largest lead over the frames received
        within :data:`OFFSET_WINDOW_S` of the newest, plus ``latency_ms`` (the network's, which no frame carries).

        A frame's lead is the clock offset less its network latency, never more: the largest lead is the offset
        less the least latency, whatever the jitter of the others.  A frame stamped in the future leads by more;
        the next frame's stamp gives it away and the receiver drops it (:func:`future_run`), and until then the
        newest frames' lead, up to :data:`FUTURE_RUN` of them, is not taken where it is more than
        :data:`FUTURE_S` above all the others' (:func:`robust_lead`)."""
        with self._cond:
            src = self._frames if frames is None else frames
            if not src:
                return None
            newest = src[-1].recv_host
            leads = []
            for f in reversed(src):
                if f.recv_host < newest - OFFSET_WINDOW_S:
                    break
                leads.append(f.lead)
        return robust_lead(leads[::-1]) + self.options.latency_s

    def wait(self, predicate, timeout: float) -> bool:
        """Wait up to ``timeout`` s for ``predicate(frames)`` to hold (checked on every new frame)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                if predicate(self._frames):
                    return True
                left = deadline - time.monotonic()
                if left <= 0 or self._stop:
                    return False
                self._cond.wait(min(left, 0.05))

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        for s in (self._data, self._cmd):
            if s is not None:
                s.close()

    # ---------------------------------------------------------------- what went wrong
    def diagnose(self, since_host: float, need: str = "") -> str:
        """Why no usable frame came since host time ``since_host``: the likeliest cause first, and its fix."""
        o, st = self.options, self.stats
        with self._cond:
            frames = [f for f in self._frames if f.recv_host >= since_host]
            packets, malformed, early, last = st.packets, st.malformed, st.early, st.last_packet_host
            error, senders, version = st.last_error, sorted(st.senders), self.version
        waited = time.monotonic() - since_host
        head = f"--mocap {o.spec!r}:"
        if packets == 0:
            mc = f" (multicast group {o.multicast} joined)" if o.multicast and not self.notes else ""
            return (
                f"{head} no NatNet packet arrived on {o.local}:{o.data_port}{mc} in {waited:.1f} s. Is Motive "
                "streaming (Streaming pane: Broadcast Frame Data on)? Its Local Interface must be a network this "
                f"host is on, its data port {o.data_port} (else natnet:HOST:PORT); Transmission Type Multicast needs "
                f"the group (multicast=, default {MULTICAST_GROUP}), Unicast the command port reachable "
                f"(command=, now {o.command_port}); a firewall on this host may drop UDP port {o.data_port}"
            )
        if malformed and not frames:
            v = f"{version[0]}.{version[1]}" if version else "unknown"
            return (
                f"{head} {packets} packets arrived (from {', '.join(senders)}), {malformed} could not be decoded "
                f"as NatNet {v} (last: {error}): the server streams another version; give it with version= "
                f"({MOTIVE_VERSIONS})"
            )
        if early and not frames:
            return f"{head} {early} frames arrived before the server said its NatNet version: give version="
        if not frames:
            age = time.monotonic() - last if last is not None else float("inf")
            return (
                f"{head} no frame arrived for {min(age, waited):.1f} s (the stream stopped: Motive paused, or "
                "streaming turned off)"
            )
        return f"{head} frames arrive ({len(frames)} in {waited:.1f} s), but {need}"


# ---------------------------------------------------------------- what the sources read from a frame
def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def _body_state(frame: Frame, o: NatNetOptions, body: int | None = None) -> RigidBody | None:
    """The rigid body (``body=`` by default) where it is tracked with a finite pose, else None: a NaN or an
    infinity in its position or rotation counts as not tracked (a pose, a heading or a displacement of NaN
    never leaves the source)."""
    rb = frame.rigid_body(o.body if body is None else body)
    if rb is None or not rb.tracking_valid or not (_finite(rb.position) and _finite(rb.rotation)):
        return None
    return rb


def _marker_xyz(frame: Frame, marker_id: int, o: NatNetOptions) -> tuple[float, float, float] | None:
    found = [m for m in frame.markers(marker_id, o.model) if not m.occluded and _finite(m.position)]
    if len(found) != 1:
        if len(found) > 1:
            models = sorted({m.model_id for m in found})
            raise MeasurementSettingError(
                f"--mocap {o.spec!r}: labeled marker {marker_id} is in the frames of models {models}: say which "
                "with model=ID"
            )
        return None
    return found[0].position


def _seen(frames: list[Received]) -> tuple[list[int], list[tuple[int, int]]]:
    bodies = sorted({rb.id for f in frames[-50:] for rb in f.frame.rigid_bodies})
    markers = sorted({(m.model_id, m.marker_id) for f in frames[-50:] for m in f.frame.labeled_markers})
    return bodies, markers


def _missing_body(frames: list[Received], o: NatNetOptions, body: int | None = None) -> str:
    body = o.body if body is None else body
    bodies, _ = _seen(frames)
    if body in bodies:
        return (
            f"rigid body {body} is never tracked in them with a finite pose (Motive sees the body but not its "
            "pose: markers hidden or the body out of the cameras' volume; or its position is not a number)"
        )
    listed = ", ".join(map(str, bodies)) or "none"
    where = "body=" if body == o.body else "x= (body:N)"
    return (
        f"none holds rigid body {body} (bodies in the frames: {listed}): give {where} its Streaming ID (Motive's "
        "Assets pane, rigid body properties), and stream rigid bodies (Streaming pane)"
    )


def _missing_marker(frames: list[Received], marker_id: int, o: NatNetOptions) -> str:
    _, markers = _seen(frames)
    listed = ", ".join(f"{a}:{b}" for a, b in markers[:20]) or "none"
    model = "any model" if o.model is None else f"model {o.model}"
    return (
        f"labeled marker {marker_id} of {model} is not seen in them (labeled markers as model:marker: {listed}): "
        f"give x= (default {DEFAULT_X}: the markers on the DEA's rim beside feet 1 and 3) and model= (model=any "
        "for any model), and stream labeled markers (Streaming pane)"
    )


# ---------------------------------------------------------------- the pose source (crawl)
class NatNetPoseSource:
    """The robot's planar pose from a NatNet stream: rigid body ``body`` for its centre and heading, labeled
    markers 1-4 (of model ``model``, default the body's id) for its feet."""

    name = "natnet"

    def __init__(self, spec: str, receiver: NatNetReceiver | None = None) -> None:
        self.options = NatNetOptions.parse(spec)
        self.receiver = receiver if receiver is not None else NatNetReceiver(self.options)

    def close(self) -> None:
        self.receiver.close()

    def pose_of(self, rec: Received, offset: float) -> Pose | None:
        """The pose in one frame, or None where the body is not tracked in it."""
        o = self.options
        rb = _body_state(rec.frame, o)
        if rb is None:
            return None
        x, y, _ = to_floor(rb.position, o.up)
        heading = math.remainder(heading_of(rb.rotation, o.up) - o.heading_offset, math.tau)
        feet = []
        for i in (1, 2, 3, 4):
            p = _marker_xyz(rec.frame, i, o)
            if p is None:
                feet = None
                break
            feet.append(to_floor(p, o.up)[:2])
        return Pose(rec.frame.timestamp - offset, x, y, heading, None if feet is None else np.array(feet))

    def pose(self, link=None, after_host: float | None = None) -> Pose:
        """The latest pose, from a frame taken at or after host time ``after_host`` (waiting up to
        :data:`~host_ilc.measurement.pose.POSE_WAIT_S` for it)."""
        r = self.receiver
        asked = time.monotonic()
        found: list[Pose] = []

        def ready(frames) -> bool:
            if not frames:
                return False
            offset = r.offset_s()
            now = time.monotonic()
            for rec in reversed(frames):
                t = rec.frame.timestamp - offset
                if t > now + FUTURE_S:
                    continue  # stamped in the future: not a pose yet (the receiver drops it at the next frame)
                if after_host is not None and t < after_host:
                    return False
                pose = self.pose_of(rec, offset)
                if pose is not None:
                    found.append(pose)
                    return True
            return False

        if r.wait(ready, POSE_WAIT_S):
            return found[-1]
        frames = [f for f in r.snapshot() if f.recv_host >= asked - POSE_WAIT_S]
        if frames and after_host is not None and any(_body_state(f.frame, self.options) for f in frames):
            need = (
                f"none taken after host time {after_host:.3f} s carries a tracked rigid body {self.options.body} "
                f"(the latest is {time.monotonic() - frames[-1].recv_host:.2f} s old)"
            )
        else:
            need = _missing_body(frames, self.options)
        raise MeasurementError(r.diagnose(asked - POSE_WAIT_S if not frames else frames[0].recv_host, need))


# ---------------------------------------------------------------- the displacement source (learn)
class NatNetSource:
    """A trial's displacement from a NatNet stream: the ``x=`` expression (:mod:`host_ilc.measurement.natnet_expr`;
    default the distance of the markers on the DEA's rim beside feet 1 and 3, the DEA's displacement), or with
    ``axis=`` the rigid body's floor coordinate; less its value at knot 0 (``zero=1``, the default)."""

    name = "natnet"

    #: Frames before knot 0 kept with a trial, host s (the alignment and zero=1 need some before it).
    PRE_ROLL_S = 0.25

    def __init__(self, spec: str, receiver: NatNetReceiver | None = None) -> None:
        self.options = NatNetOptions.parse(spec)
        self.receiver = receiver if receiver is not None else NatNetReceiver(self.options)
        self._armed_host = time.monotonic()
        #: The raw value the robot rested at when this source first looked (``zero=1``; 0 with ``zero=0``): what
        #: :meth:`latest` measures the robot's rest between trials from.
        self._rest_ref: float | None = None if self.options.zero else 0.0

    def close(self) -> None:
        self.receiver.close()

    def latest(self, link=None) -> tuple[float, float] | None:
        """``(NatNet time s, displacement cm)`` of the newest frame, for the settle wait before a trial
        (:func:`host_ilc.lab.settle.wait_for_rest`): with ``zero=1``, from the robot's rest when this source first
        looked (the mean of the frames over :data:`~host_ilc.measurement.base.ZERO_WINDOW_S` then, before its
        first trial: the robot rests there before it has played anything); None without a frame or where the
        frame does not show the expression's points."""
        if self._rest_ref is None:
            frames = self.receiver.snapshot()
            if not frames:
                return None
            newest = frames[-1].frame.timestamp
            seen = [v for f in frames if f.frame.timestamp >= newest - ZERO_WINDOW_S
                    and math.isfinite(v := self.value(f.frame))]  # fmt: skip
            if not seen:
                return None
            self._rest_ref = float(np.mean(seen))
        rec = self.receiver.newest()
        if rec is None:
            return None
        x = self.value(rec.frame)
        return (float(rec.frame.timestamp), x - self._rest_ref) if math.isfinite(x) else None

    def value(self, frame: Frame) -> float:
        """The displacement's raw value in one frame, cm (NaN where the markers or the body are not seen)."""
        o = self.options
        if o.axis is not None:
            rb = _body_state(frame, o)
            if rb is None:
                return math.nan
            x, y, _ = to_floor(rb.position, o.up)
            return {"x": x, "-x": -x, "y": y, "-y": -y}[o.axis]
        return o.x.value(frame, self._locate)

    def _locate(self, frame: Frame, point: Point) -> tuple[float, float, float] | None:
        if point.kind == "marker":
            return _marker_xyz(frame, point.id, self.options)
        rb = _body_state(frame, self.options, point.id)
        return None if rb is None else rb.position

    def before_trial(self, trial: int) -> None:
        self._armed_host = time.monotonic()

    def collect(self, timing: TrialTiming, link=None) -> Measurement:
        o, r = self.options, self.receiver
        end_host = float(timing.knot_host[-1]) + o.post_roll_s
        since = min(self._armed_host, float(timing.knot_host[0])) - self.PRE_ROLL_S

        def past_end(frames) -> bool:
            if not frames:
                return False
            offset, now = r.offset_s(), time.monotonic()
            for rec in itertools.islice(reversed(frames), FUTURE_RUN + 1):  # the newest not stamped ahead
                t = rec.frame.timestamp - offset
                if t <= now + FUTURE_S:
                    return t >= end_host
            return False

        left = end_host + o.wait_s - time.monotonic()
        if not r.wait(past_end, max(left, 0.0)):
            raise MeasurementError(
                r.diagnose(
                    since,
                    f"none reached the end of trial {timing.trial} (host {end_host:.3f} s) within wait={o.wait_s:g} "
                    "s after it (the stream lags or stopped)",
                )
            )
        frames = r.snapshot()
        offset = r.offset_s(frames)
        frames = [f for f in frames if since <= f.frame.timestamp - offset <= end_host + 0.05]
        if len(frames) < 2:
            raise MeasurementError(r.diagnose(since, f"only {len(frames)} fall inside trial {timing.trial}"))
        if frames[0].frame.timestamp - offset > timing.knot_host[0]:
            if len(r.snapshot()) >= o.buffer:
                raise MeasurementError(
                    f"--mocap {o.spec!r}: the ring buffer ({o.buffer} frames) no longer holds the start of trial "
                    f"{timing.trial}: raise buffer="
                )
        t = np.array([f.frame.timestamp for f in frames])
        x = np.array([self.value(f.frame) for f in frames])
        ok = np.isfinite(x)
        if not ok.any():
            raise MeasurementError(r.diagnose(since, self._missing(frames)))
        if o.zero:
            zero = rest_zero(t, x, float(timing.knot_host[0]) + offset)
            if zero is None:
                raise MeasurementError(
                    f"--mocap {o.spec!r}: no usable frames around knot 0 of trial {timing.trial} to take the "
                    "displacement there (zero=1): keep the markers in view before the trial starts"
                )
            if self._rest_ref is None:
                self._rest_ref = zero
            x = x - zero
        first, last = frames[0].frame.frame_number, frames[-1].frame.frame_number
        return Measurement(
            t,
            x,
            None,
            "host",
            host_offset_s=offset,
            origin=f"natnet {o.server}:{o.data_port} frames {first}..{last}",
        )

    def _missing(self, frames: list[Received]) -> str:
        """Which point of the expression no frame shows, and what to do."""
        o = self.options
        if o.axis is not None:
            return _missing_body(frames, o)
        for p in o.x.points:
            if all(self._locate(f.frame, p) is None for f in frames):
                if p.kind == "marker":
                    return _missing_marker(frames, p.id, o)
                return _missing_body(frames, o, p.id)
        return f"x={o.x.text} is seen in no single frame whole (its points never at once)"


__all__ = [
    "COMMAND_PORT",
    "DATA_PORT",
    "MULTICAST_GROUP",
    "VERSIONS",
    "Frame",
    "LabeledMarker",
    "NatNetDecodeError",
    "NatNetOptions",
    "NatNetPoseSource",
    "NatNetReceiver",
    "NatNetSource",
    "RigidBody",
    "ServerInfo",
    "check_version",
    "connect_request",
    "decode_frame",
    "decode_packet",
    "decode_server_info",
    "heading_of",
    "to_floor",
]
