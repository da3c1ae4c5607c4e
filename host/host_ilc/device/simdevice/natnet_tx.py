"""The simulated motion capture as an OptiTrack NatNet stream: an encoder of Motive's messages and a sender.

``host-ilc sim-device --natnet HOST:PORT`` and ``sim://?natnet=HOST:PORT`` send every frame of the simulated
device's :class:`~host_ilc.device.simdevice.device.MocapStream` as a NAT_FRAMEOFDATA datagram once its time has
passed, as Motive streams (unicast to HOST:PORT; loopback by default), and answer NAT_CONNECT on the command
port (PORT - 1, Motive's pair 1510/1511) with NAT_SERVERINFO.  Between trials the camera keeps filming the
robot where it stands, so frames keep coming at the frame rate.

What a frame holds (``docs/natnet.md``): rigid body 1, the robot's body (centre, and its heading as a yaw
about the up axis); labeled markers 1-4, the feet, and 5 and 6, the DEA's rim beside feet 1 and 3 (their
distance is the DEA's rest diameter plus its displacement, whatever the feet hold: what ``learn`` measures by
default), all of model id 1 (the body's); positions in m, Motive's axes
with Y up by default (floor x -> X, floor y -> -Z, height -> Y; ``up="z"``: x -> X, y -> Y, height -> Z);
the NatNet timestamp is the mocap time (host ``time.monotonic()`` + ``mocap_offset_s``), and the
high-resolution stamps (10 MHz ticks) say when the frame was exposed and when it was sent.  A 1D robot (no
planar pose in the stream) is sent as the body at the origin and feet 1 and 3 on the floor's x axis, ``x``
cm further apart than at rest.

The encoder is written from the layout (NaturalPoint's NatNet SDK samples, see ``docs/natnet.md``), apart
from the decoder in :mod:`host_ilc.measurement.natnet`, which this room may not import: the tests check each against
the other and against bytes packed by hand.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.robot.planar import DEA_RIM_MARKERS, dea_rim

CONNECT, SERVERINFO, REQUEST, RESPONSE, REQUEST_MODELDEF, MODELDEF = 0, 1, 2, 3, 4, 5
FRAMEOFDATA, KEEPALIVE, UNRECOGNIZED_REQUEST = 7, 10, 100

#: The frame layouts this encoder writes.
TX_VERSIONS = ((3, 0), (3, 1), (4, 0), (4, 1))
#: The high-resolution clock of the simulated server (the mid-exposure and transmit stamps), Hz.
CLOCK_HZ = 10_000_000
#: Seconds added to the mocap time before it becomes ticks (mocap times may be negative; ticks are unsigned).
TICK_EPOCH_S = 100_000.0
#: Frames whose time passed longer ago than this (s) are not sent (a stream published in the past).
STALE_S = 0.5
#: The 1D robot's feet 1 and 3 sit this far from the centre at rest, cm (the planar model's default radius).
REST_RADIUS_CM = 5.0
#: Height of the body's rigid body above the floor, cm (the feet are on the floor).
BODY_HEIGHT_CM = 1.5
APP_NAME = "host-ilc sim"


class NatNetSendError(HostILCError, OSError):
    """The simulated NatNet server cannot open its sockets."""


# ---------------------------------------------------------------- what a frame holds
@dataclass
class TxRigidBody:
    id: int
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    mean_error: float = 0.0
    params: int = 1  # tracking valid


@dataclass
class TxMarker:
    id: int  # model id << 16 | marker id
    position: tuple[float, float, float]
    size: float = 0.012
    params: int = 0
    residual: float = 0.0


@dataclass
class TxFrame:
    number: int
    timestamp: float
    marker_sets: list = field(default_factory=list)  # (name, [xyz, ...])
    other_markers: list = field(default_factory=list)  # xyz
    rigid_bodies: list = field(default_factory=list)  # TxRigidBody
    skeletons: list = field(default_factory=list)  # (id, [TxRigidBody])
    assets: list = field(default_factory=list)  # (id, [TxRigidBody], [TxMarker]): NatNet 4.1
    labeled_markers: list = field(default_factory=list)  # TxMarker
    force_plates: list = field(default_factory=list)  # (id, [[float, ...] per channel])
    devices: list = field(default_factory=list)  # (id, [[float, ...] per channel])
    timecode: int = 0
    timecode_sub: int = 0
    stamps: tuple[int, int, int] = (0, 0, 0)  # mid-exposure, data received, transmit (ticks)
    precision: tuple[int, int] = (0, 0)  # precision timestamp s, fraction: NatNet 4.1
    params: int = 0
    end_tag: int = 0


def marker_id(model: int, marker: int) -> int:
    """A labeled marker's id: the model (asset) id in the high 16 bits, the marker's in the low 16."""
    value = ((model & 0xFFFF) << 16) | (marker & 0xFFFF)
    return value - (1 << 32) if value >= 1 << 31 else value


# ---------------------------------------------------------------- the encoder
def _body(b: TxRigidBody) -> bytes:
    head = struct.pack("<i", b.id) + struct.pack("<3f", *b.position) + struct.pack("<4f", *b.rotation)
    return head + struct.pack("<fh", b.mean_error, b.params)


def _marker(m: TxMarker) -> bytes:
    return struct.pack("<i3ff", m.id, *m.position, m.size) + struct.pack("<hf", m.params, m.residual)


def _point(p) -> bytes:
    return struct.pack("<3f", *p)


def _marker_set(item) -> bytes:
    name, points = item
    return name.encode() + b"\0" + struct.pack("<i", len(points)) + b"".join(map(_point, points))


def _skeleton(item) -> bytes:
    ident, bodies = item
    return struct.pack("<ii", ident, len(bodies)) + b"".join(map(_body, bodies))


def _asset(item) -> bytes:
    ident, bodies, markers = item
    out = struct.pack("<ii", ident, len(bodies)) + b"".join(map(_body, bodies))
    return out + struct.pack("<i", len(markers)) + b"".join(map(_marker, markers))


def _analog(item) -> bytes:
    ident, channels = item
    out = struct.pack("<ii", ident, len(channels))
    for samples in channels:
        out += struct.pack(f"<i{len(samples)}f", len(samples), *samples)
    return out


def _counted(items: list, encode, v41: bool) -> bytes:
    """A section: the item count, the byte count of the items (NatNet 4.1 on), the items."""
    data = b"".join(encode(item) for item in items)
    return struct.pack("<i", len(items)) + (struct.pack("<i", len(data)) if v41 else b"") + data


def encode_frame_payload(frame: TxFrame, version: tuple[int, int]) -> bytes:
    """A NAT_FRAMEOFDATA payload in the layout of NatNet ``version`` (3.0, 3.1, 4.0 or 4.1)."""
    if tuple(version) not in TX_VERSIONS:
        raise ValueError(f"NatNet {version} is not a layout this encoder writes ({TX_VERSIONS})")
    v41 = tuple(version) >= (4, 1)
    parts = [struct.pack("<i", frame.number)]
    parts.append(_counted(frame.marker_sets, _marker_set, v41))
    parts.append(_counted(frame.other_markers, _point, v41))
    parts.append(_counted(frame.rigid_bodies, _body, v41))
    parts.append(_counted(frame.skeletons, _skeleton, v41))
    if v41:
        parts.append(_counted(frame.assets, _asset, v41))
    parts.append(_counted(frame.labeled_markers, _marker, v41))
    parts.append(_counted(frame.force_plates, _analog, v41))
    parts.append(_counted(frame.devices, _analog, v41))
    parts.append(struct.pack("<IId", frame.timecode, frame.timecode_sub, frame.timestamp))
    parts.append(struct.pack("<QQQ", *frame.stamps))
    if v41:
        parts.append(struct.pack("<II", *frame.precision))
    parts.append(struct.pack("<hi", frame.params, frame.end_tag))
    return b"".join(parts)


def message(message_id: int, payload: bytes) -> bytes:
    """A datagram: the header (uint16 message id, uint16 byte count) and the payload."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"a NatNet message holds at most 65535 bytes, this one {len(payload)}")
    return struct.pack("<HH", message_id, len(payload)) + payload


def encode_frame(frame: TxFrame, version: tuple[int, int]) -> bytes:
    return message(FRAMEOFDATA, encode_frame_payload(frame, version))


def encode_server_info(
    app_name: str = APP_NAME,
    app_version: tuple[int, int, int, int] = (0, 3, 0, 0),
    natnet_version: tuple[int, int, int, int] = (4, 1, 0, 0),
    clock_hz: int = CLOCK_HZ,
    data_port: int = 1511,
    multicast: bool = False,
    group: str = "239.255.42.99",
) -> bytes:
    """NAT_SERVERINFO: the name in a 256-byte field, the versions, the clock frequency, data port, multicast."""
    name = app_name.encode()[:255].ljust(256, b"\0")
    body = name + bytes(app_version) + bytes(natnet_version)
    body += struct.pack("<QHB", clock_hz, data_port, int(multicast)) + socket.inet_aton(group)
    return message(SERVERINFO, body)


# ---------------------------------------------------------------- axes
def floor_to_natnet(x_cm: float, y_cm: float, h_cm: float, up: str) -> tuple[float, float, float]:
    """The floor's (x, y, height) in cm as a Motive position in m (Y up: x -> X, y -> -Z, height -> Y)."""
    if up == "y":
        return x_cm / 100.0, h_cm / 100.0, -y_cm / 100.0
    return x_cm / 100.0, y_cm / 100.0, h_cm / 100.0


def yaw_quaternion(heading: float, up: str) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of a turn by ``heading`` rad counter-clockwise seen from above (about +Y or +Z)."""
    s, c = math.sin(heading / 2.0), math.cos(heading / 2.0)
    return (0.0, s, 0.0, c) if up == "y" else (0.0, 0.0, s, c)


def parse_dest(value: str, what: str = "natnet") -> tuple[str, int]:
    """``HOST:PORT`` (``:PORT`` alone: loopback) as an address, or a :class:`ValueError` naming ``what``."""
    host, sep, port = value.rpartition(":")
    if not sep or not port.isdigit() or not 2 <= int(port) <= 65535:
        raise ValueError(f"{what}={value!r} must be HOST:PORT with a UDP port of 2-65535, e.g. 127.0.0.1:1511")
    return host or "127.0.0.1", int(port)


# ---------------------------------------------------------------- the sender
class NatNetSender:
    """Sends a :class:`~host_ilc.device.simdevice.device.MocapStream` as NatNet frames (see the module docstring).

    Call :meth:`pump` often (a loop of its own with :meth:`start`, or the caller's); each call answers the
    command port and sends the frames whose time has passed.
    """

    def __init__(
        self,
        mocap,
        dest: tuple[str, int] = ("127.0.0.1", 1511),
        command_port: int | None = None,
        version: tuple[int, int] = (4, 1),
        rate_hz: float = 120.0,
        body_id: int = 1,
        up: str = "y",
        hold: bool = True,
        clock=time.monotonic,
        radius_cm: float = REST_RADIUS_CM,
        rest_clock=None,
    ) -> None:
        if tuple(version) not in TX_VERSIONS:
            raise ValueError(f"NatNet {version} is not a layout this sender writes ({TX_VERSIONS})")
        if up not in ("y", "z"):
            raise ValueError(f"up={up!r}: y or z")
        self.mocap = mocap
        self.dest = dest
        self.version = tuple(version)
        self.period = 1.0 / rate_hz
        self.body_id = body_id
        self.up = up
        self.hold = hold
        self.clock = clock
        #: The host time at which the camera films the robot resting between trials (the simulated device's lab
        #: time: ``SimTransport.lab_time``); None: :attr:`clock`'s.
        self.rest_clock = rest_clock
        self.radius_cm = float(radius_cm)
        self.sent = 0
        self.send_errors = 0
        self.clients: list[tuple[str, int]] = []
        self._number = 0
        self._last_t = -math.inf
        self._state = None  # the latest pose sent: (x, y, heading, feet or None, stroke) or a 1D displacement
        self._rest = None  # the latest frame of the robot at rest between trials (as _state)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd = None
        port = dest[1] - 1 if command_port is None else command_port
        if port >= 0:
            self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            bind = "127.0.0.1" if dest[0].startswith("127.") or dest[0] == "localhost" else "0.0.0.0"
            try:
                self._cmd.bind((bind, port))
            except OSError as exc:
                self.close()
                raise NatNetSendError(
                    f"the simulated NatNet server cannot take its command port {bind}:{port} ({exc}): another "
                    "server (Motive, a second sim-device) holds it; give another data port (the command port is "
                    "the one below it)"
                ) from None
            self._cmd.setblocking(False)
        self.command_port = self._cmd.getsockname()[1] if self._cmd is not None else None

    # ---------------------------------------------------------------- the loop
    def start(self, every_s: float = 0.001) -> NatNetSender:
        """Pump from a daemon thread of its own, every ``every_s`` s."""

        def run() -> None:
            while not self._stop.wait(every_s):
                try:
                    self.pump()
                except OSError:
                    pass  # closed under us

        self._thread = threading.Thread(target=run, name="natnet-sender", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        for s in (self._data, self._cmd):
            if s is not None:
                s.close()

    def pump(self, now: float | None = None) -> int:
        """Answer the command port, send the frames due by host time ``now``; the number of frames sent."""
        with self._lock:
            now = self.clock() if now is None else now
            self._serve_commands()
            offset = self.mocap.offset_s
            now_m = now + offset
            sent = 0
            due, ready = self._due(now)
            for t, state in due:
                self._state = state
                if t >= now_m - STALE_S:
                    self._send(t, state, now_m)
                    sent += 1
                self._last_t = t
            # between trials (before the stream's first frame, after its last) the camera films the robot at rest
            between = ready == 0 or now > self.mocap.end_host
            if self.hold and between:
                if self._last_t < now_m - STALE_S:
                    self._last_t = now_m - self.period  # start the camera's grid again (nothing for a while)
                rest = None
                while self._last_t + self.period <= now_m:
                    self._last_t += self.period
                    rest = self._resting(now) if rest is None else rest
                    self._send(self._last_t, rest, now_m)
                    sent += 1
            return sent

    def _resting(self, now: float):
        """The robot as the camera films it between trials: where the latest trial left its body and feet, and the
        DEA's displacement as it relaxes (the stream's rest frames, ``MocapStream.latest_x``, at the simulated
        lab's time)."""
        got = self.mocap.latest_x(self.rest_clock() if self.rest_clock is not None else now)
        state = self._state if self._state is not None else 0.0
        if got is None:  # a trial just armed, its first frame not due yet: the robot as last filmed at rest
            return self._rest if self._rest is not None else state
        stroke = float(got[1])
        self._rest = (*state[:4], stroke) if isinstance(state, tuple) else stroke
        return self._rest

    def _due(self, now: float) -> tuple[list, int]:
        """(mocap time, state) of the stream's frames up to host time ``now`` not sent yet; and how many of the
        stream's frames are ready by ``now``."""
        got = self.mocap.pose_frames(now)
        if got is None:
            _n, t, x = self.mocap.frames(now)
            new = t > self._last_t
            return [(float(tt), float(xx)) for tt, xx in zip(t[new], x[new], strict=True)], int(t.size)
        _n, t, pose = got
        _n, t_x, stroke = self.mocap.frames(now)  # the DEA's stroke at the same frames (the rim markers)
        if t_x.size < t.size or not np.array_equal(t_x[: t.size], t):
            stroke = np.zeros(t.size)  # a trial published between the two reads: sent on the next pump
        feet = pose.get("feet")
        out = []
        for i in map(int, (t > self._last_t).nonzero()[0]):
            state = (float(pose["x"][i]), float(pose["y"][i]), float(pose["heading"][i]))
            out.append((float(t[i]), (*state, None if feet is None else feet[i].tolist(), float(stroke[i]))))
        return out, int(t.size)

    def frame(self, t_mocap: float, state, now_m: float) -> TxFrame:
        """The frame at mocap time ``t_mocap`` of the robot in ``state``, its data received at mocap time ``now_m``
        and sent now."""
        up = self.up
        if isinstance(state, tuple):
            x, y, heading, feet, stroke = state
        else:  # a 1D robot: feet 1 and 3 on the x axis, the displacement between them
            x, y, heading, stroke = 0.0, 0.0, 0.0, state
            r = self.radius_cm + state / 2.0
            feet = [(r, 0.0), None, (-r, 0.0), None]
        body = TxRigidBody(
            self.body_id, floor_to_natnet(x, y, BODY_HEIGHT_CM, up), yaw_quaternion(heading, up), 0.0002, 1
        )
        markers = [
            TxMarker(marker_id(self.body_id, i + 1), floor_to_natnet(f[0], f[1], 0.0, up), residual=0.0001)
            for i, f in enumerate(feet or [])
            if f is not None
        ]
        for m, (px, py) in zip(DEA_RIM_MARKERS, dea_rim(x, y, heading, self.radius_cm, stroke), strict=True):
            markers.append(TxMarker(marker_id(self.body_id, m), floor_to_natnet(px, py, 0.0, up), residual=0.0001))
        self._number += 1
        stamps = (_ticks(t_mocap), _ticks(now_m), _ticks(self.clock() + self.mocap.offset_s))
        return TxFrame(self._number, t_mocap, rigid_bodies=[body], labeled_markers=markers, stamps=stamps)

    def _send(self, t_mocap: float, state, now_m: float) -> None:
        data = encode_frame(self.frame(t_mocap, state, now_m), self.version)
        try:
            self._data.sendto(data, self.dest)
            self.sent += 1
        except OSError:
            self.send_errors += 1  # nobody listening (an ICMP error), a full buffer: a camera does not care

    def _serve_commands(self) -> None:
        if self._cmd is None:
            return
        while True:
            try:
                data, addr = self._cmd.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(data) < 4:
                continue
            mid = struct.unpack_from("<H", data)[0]
            if mid == CONNECT:
                if addr not in self.clients:
                    self.clients.append(addr)
                reply = encode_server_info(
                    natnet_version=(*self.version, 0, 0), data_port=self.dest[1], multicast=False
                )
            elif mid == KEEPALIVE:
                continue
            elif mid == REQUEST_MODELDEF:
                reply = message(MODELDEF, struct.pack("<i", 0))  # no descriptions
            else:
                reply = message(UNRECOGNIZED_REQUEST, b"")
            try:
                self._cmd.sendto(reply, addr)
            except OSError:
                pass


def _ticks(t_mocap: float) -> int:
    return max(int(round((t_mocap + TICK_EPOCH_S) * CLOCK_HZ)), 0)


__all__ = [
    "CLOCK_HZ",
    "NatNetSendError",
    "NatNetSender",
    "TX_VERSIONS",
    "TxFrame",
    "TxMarker",
    "TxRigidBody",
    "encode_frame",
    "encode_frame_payload",
    "encode_server_info",
    "floor_to_natnet",
    "marker_id",
    "message",
    "parse_dest",
    "yaw_quaternion",
]
