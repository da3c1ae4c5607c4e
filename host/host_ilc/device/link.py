"""The host side of the trial protocol: a link to one device over any pyserial URL.

::

    with Link.open("sim://?latency_ms=4") as dev:       # or "/dev/ttyACM0"
        print(dev.info)
        dev.upload_lut(codes)
        dev.arm(dev.device_now_us() + 200_000)
        done = dev.wait_event("TRIAL_DONE", timeout=60)

Opening a real UNO's port resets the board; :meth:`Link.open` waits for the
HELLO the firmware sends after boot (no fixed sleep) and asks for one if the
device does not announce itself.  Every read has a timeout; requests are
retried with backoff on timeouts and corrupted frames; leaving the ``with``
block (normally or by an exception) aborts any trial, so outputs are zero and
the feet off.  Errors are typed and say what to check.
"""

from __future__ import annotations

import collections
import errno
import os
import stat
import time
import urllib.parse
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import serial

from host_ilc.device.simdevice.protocol_sim import register as _register_sim
from host_ilc.errors import HostILCError
from host_ilc.protocol.codec import Frame, decode, encode
from host_ilc.protocol.framing import BadFrame, FrameDecoder
from host_ilc.protocol.spec import PROTOCOL_VERSION, SPEC, SPEC_HASH, BootReason, ErrorCode, ProtocolError

_register_sim()

DEFAULT_BAUD = 250_000
EVENTS = ("TRIAL_STARTED", "FOOT", "TRIAL_DONE")

ERROR_ADVICE = {
    ErrorCode.BAD_CRC: "a frame was corrupted on the line; check the USB cable and the baud rate",
    ErrorCode.BAD_FRAME: "a frame was garbled on the line; check the USB cable and the baud rate",
    ErrorCode.UNKNOWN_TYPE: "the firmware does not know this message: regenerate and flash it (host-ilc firmware generate, then flash)",
    ErrorCode.BAD_LENGTH: "host and firmware disagree on a message layout: regenerate and flash the firmware",
    ErrorCode.OUT_OF_ORDER: "requests arrived out of order (e.g. a chunk before LUT_BEGIN); the upload restarts cleanly",
    ErrorCode.TOO_LARGE: "the table is longer than the device's LUT capacity: lower the knot rate or shorten the trial",
    ErrorCode.PAST_END: "a chunk lies beyond the announced table length",
    ErrorCode.OVER_VMAX: "a LUT value is above the device's Vmax code; the device refused the whole table",
    ErrorCode.CRC_MISMATCH: "the table the device received differs from the one sent (line errors): upload again",
    ErrorCode.INCOMPLETE: "commit before every knot was received",
    ErrorCode.NOT_READY: "the device has no committed, verified LUT (or an incomplete foot sequence) and refuses to arm",
    ErrorCode.BUSY: "the device is armed or running a trial; abort it first",
    ErrorCode.START_IN_PAST: "the scheduled start time has passed or is too far ahead: sync the clock again",
    ErrorCode.BAD_FEET: "the foot sequence is unsorted, names unknown feet, or lies beyond the table",
    ErrorCode.FAULT: "the device is in its fault state: power-cycle it and check the wiring",
    ErrorCode.WRONG_TABLE: "the device holds or received another table than the one named (a frame was lost on "
    "the line); upload the table again",
}


class LinkError(HostILCError, OSError):
    """Base class of every link failure."""


class PortError(LinkError):
    """The serial port cannot be opened or has gone away."""


class PortInUse(PortError):
    """Another process holds the port: its exclusive lock refused ours (or, before flashing, it has it open)."""


class HandshakeError(LinkError):
    """No valid HELLO from the device."""


class SpecMismatch(HandshakeError):
    """The firmware was generated from another protocol spec."""


class DeviceTimeout(LinkError, TimeoutError):
    """No reply after every retry."""


class ConfigMismatch(HandshakeError):
    """The device's firmware was generated from another robot configuration."""


class DeviceReset(LinkError):
    """The device reset during the session (its outputs are safe; state is lost).

    :attr:`boot_reason` is the reason its HELLO gave (a :class:`BootReason` where known).
    """

    def __init__(self, message: str, boot_reason=None):
        super().__init__(message)
        self.boot_reason = boot_reason


class ReplyMismatch(LinkError):
    """The device acknowledged a request with other values than the request meant (e.g. another table length).

    Attributes: :attr:`request`, :attr:`expected`, :attr:`got`.
    """

    def __init__(self, request: str, what: str, expected: int, got: int):
        self.request, self.expected, self.got = request, expected, got
        super().__init__(
            f"the device acknowledged {request} with {what} {got}, not {expected}: it handled another request than "
            "the one meant (a frame was lost or corrupted on the line); repeat the step."
        )


class DeviceError(LinkError):
    """The device refused a request (see :attr:`code`)."""

    def __init__(self, request: str, code: int, detail: int, hint: str | None = None):
        self.request = request
        self.code = ErrorCode(code) if code in ErrorCode._value2member_map_ else code
        self.detail = detail
        name = self.code.name if isinstance(self.code, ErrorCode) else f"code {code}"
        advice = hint or ERROR_ADVICE.get(self.code, "see the protocol spec")
        super().__init__(f"device refused {request}: {name} (detail {detail}): {advice}.")


#: The pyserial URL schemes host-ilc serves itself: no board behind them, so no cable, port-name or dialout advice.
OWN_SCHEMES = ("sim", "emu", "native")

NO_BOARD = (
    "to work without a board, use sim://?config=robot.toml (the simulated device) or emu://?config=robot.toml "
    "(the generated firmware, emulated)"
)
#: Where an UNO's port is found, on this platform.
PORT_NAMES = (
    "an UNO is a COM port, COM3 or above; Device Manager lists it under Ports (COM & LPT)"
    if os.name == "nt"
    else "an UNO is usually /dev/ttyACM0, a clone with a CH340 chip /dev/ttyUSB0"
)
NO_SUCH_PORT = (
    "there is no such port. Is the UNO plugged in (its power LED lit)? 'host-ilc ports' lists this machine's serial "
    f"ports ({PORT_NAMES}); " + NO_BOARD + "."
)
NOT_ALLOWED = (
    "permission denied. On Linux the serial ports belong to the group dialout ('ls -l {port}' shows it): check "
    "'groups'; if dialout is missing, 'sudo usermod -aG dialout $USER', then log out and back in (or run 'newgrp "
    "dialout' in this shell). Some distributions (Arch) use the group uucp instead."
)
BUSY = (
    "the port is busy: another program holds it (the Arduino IDE's serial monitor, pio device monitor, screen or "
    "minicom, another host-ilc, or ModemManager probing a new device); close it and try again."
)
NOT_SERIAL = "{what}. 'host-ilc ports' lists this machine's serial ports; " + NO_BOARD + "."
GENERIC = (
    "Check that the UNO is plugged in, the port name ('host-ilc ports', or Device Manager's Ports (COM & LPT)), and "
    "that no other program (serial monitor, pio) holds it."
    if os.name == "nt"
    else "Check that the UNO is plugged in, the port name ('host-ilc ports', or ls /dev/ttyACM* /dev/ttyUSB*), that "
    "no other program (serial monitor, pio) holds it, and that you may use it (group dialout)."
)


def _scheme(url: str) -> str:
    """The URL scheme of a port (``sim``, ``rfc2217``...), or ``""`` for a device path such as /dev/ttyACM0 or COM3."""
    return urllib.parse.urlsplit(url).scheme if "://" in url else ""


def _path_problem(path: str, code: int | None, detail: str = "") -> str | None:
    """What is wrong with the device path ``path``, from the failure's errno ``code`` and what is at the path."""
    if code in (errno.EACCES, errno.EPERM):
        return NOT_ALLOWED.format(port=path)
    if code == errno.EBUSY:
        return BUSY
    if os.name != "posix":
        return NO_SUCH_PORT if code == errno.ENOENT else None
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return NO_SUCH_PORT
    except OSError:
        return None
    if not stat.S_ISCHR(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "a regular file" if stat.S_ISREG(mode) else "no device"
        return NOT_SERIAL.format(what=f"it is {kind}, not a serial device")
    if code == errno.ENOTTY or "Inappropriate ioctl" in detail:
        return NOT_SERIAL.format(what="it is a device but not a serial port (it takes no terminal settings)")
    return None


def _windows_problem(url: str, detail: str) -> PortError | None:
    """What pyserial's words on Windows mean: its ``SerialException`` carries the Windows error in its text (no
    errno), e.g. ``could not open port 'COM3': PermissionError(13, 'Access is denied.', None, 5)``."""
    if "Access is denied" in detail:  # Windows gives a COM port to one program at a time: another has it open
        from host_ilc.device.portuse import ADVICE

        return PortInUse(
            f"the serial port {url!r} is in use by another program (Windows says 'Access is denied' and not which "
            f"one): {ADVICE}."
        )
    if "cannot find the file specified" in detail:
        return PortError(f"cannot open serial port {url!r}: {NO_SUCH_PORT}")
    return None


def port_error(url: str, exc: BaseException) -> PortError:
    """The :class:`PortError` for ``url`` that ``exc`` kept from opening, naming the actual problem.

    A missing port says so (and points to ``host-ilc ports``), a refused one gives the dialout checklist, a path
    that is no serial device says what it is; a ``sim://``/``emu://`` URL gets its handler's words (an unknown
    option and the near one), without the advice for a board that is not there.
    """
    scheme = _scheme(url)
    detail = str(exc)
    if not scheme and getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK) and "lock" in detail:
        from host_ilc.device.portuse import holders, in_use

        return PortInUse(in_use(url, holders(url)))  # pyserial's exclusive=True: another process holds the port
    if scheme:  # host-ilc's own URLs say what is wrong with them; other pyserial URLs in pyserial's words
        return PortError(f"cannot open {url!r}: {detail.removeprefix(url + ': ')}")
    windows = _windows_problem(url, detail)
    if windows is not None:
        return windows
    problem = _path_problem(url, getattr(exc, "errno", None), detail)
    if problem is not None:
        return PortError(f"cannot open serial port {url!r}: {problem}")
    return PortError(f"cannot open serial port {url!r}: {detail}. {GENERIC}")


def check_port(url: str) -> None:
    """Refuse ``url`` at once, without opening it, when it cannot be a port (:class:`PortError`).

    Catches a device path that does not exist, is no device, may not be opened or another process holds locked
    (:class:`PortInUse`), and a ``sim://`` or ``emu://`` URL with an unknown or malformed option, before anything
    else is set up (a measurement source, a run directory). Opening a real UNO's port resets the board, so this never opens it; :meth:`Link.open` reports
    whatever only opening can find.
    """
    scheme = _scheme(url)
    try:
        if scheme == "sim":
            from host_ilc.device.simdevice.protocol_sim import parse_url

            parse_url(url)
        elif scheme == "emu":
            from host_ilc.device.simdevice.emu_url import parse_url

            parse_url(url)
    except (ValueError, serial.SerialException) as exc:
        raise port_error(url, exc) from None
    if scheme or os.name != "posix":
        return
    problem = _path_problem(url, None)
    if problem is None and os.path.exists(url) and not os.access(url, os.R_OK | os.W_OK):
        problem = NOT_ALLOWED.format(port=url)
    if problem is not None:
        raise PortError(f"cannot open serial port {url!r}: {problem}")
    from host_ilc.device.portuse import holders, in_use, lockers

    if lockers(url):  # what Link.open's lock would refuse, said before the measurement source or a run starts
        raise PortInUse(in_use(url, holders(url)))


def check_not_in_use(url: str) -> None:
    """Refuse a device path another process holds (:class:`PortInUse`, naming it), without opening it.

    For ``host-ilc firmware flash``: avrdude takes no lock, so it would flash a board under a serial monitor or
    another host-ilc (and break both). Best effort (:mod:`~host_ilc.device.portuse`); URLs pass.
    """
    if _scheme(url) or os.name != "posix":
        return
    from host_ilc.device.portuse import holders, in_use

    found = holders(url)
    if found:
        raise PortInUse(in_use(url, found))


@dataclass(frozen=True)
class DeviceInfo:
    """What the device says about itself in HELLO (units in the names)."""

    protocol: int
    firmware: str
    spec_hash: int
    config_hash: int
    lut_capacity: int
    feet_capacity: int
    knot_rate_hz: int
    output_rate_hz: int
    vmax_code: int
    resolution_bits: int
    kv_per_code: float
    boot_reason: int

    @property
    def vmax_kv(self) -> float:
        return self.vmax_code * self.kv_per_code

    @classmethod
    def from_hello(cls, frame: Frame) -> DeviceInfo:
        f = frame.fields
        return cls(
            protocol=f["protocol"],
            firmware=f"{f['fw_major']}.{f['fw_minor']}.{f['fw_patch']}",
            spec_hash=f["spec_hash"],
            config_hash=f["config_hash"],
            lut_capacity=f["lut_capacity"],
            feet_capacity=f["feet_capacity"],
            knot_rate_hz=f["knot_rate_hz"],
            output_rate_hz=f["output_rate_hz"],
            vmax_code=f["vmax_code"],
            resolution_bits=f["resolution_bits"],
            kv_per_code=f["uv_per_code"] * 1e-9,
            boot_reason=f["boot_reason"],
        )

    def to_dict(self) -> dict:
        out = dict(self.__dict__)
        out["spec_hash"] = f"{self.spec_hash:08x}"
        out["config_hash"] = f"{self.config_hash:08x}"
        out["vmax_kv"] = self.vmax_kv
        return out


@dataclass(frozen=True)
class PingSample:
    t_send: float  # host monotonic s
    device_us: int  # device clock, uint32 µs
    t_recv: float  # host monotonic s

    @property
    def rtt(self) -> float:
        return self.t_recv - self.t_send


class Link:
    """A session with one device.  Use :meth:`open`; close with ``with`` or :meth:`close`.

    Parameters
    ----------
    port : serial.SerialBase
        An open pyserial port.
    reply_timeout : float
        Seconds to wait for a reply before retrying.
    retries : int
        Retries per request after the first attempt.
    backoff : float
        Factor by which the wait grows on each retry.
    clock : callable
        Host clock (s); ``time.monotonic`` by default.
    """

    def __init__(self, port, reply_timeout: float = 0.25, retries: int = 4, backoff: float = 1.6, clock=time.monotonic):
        self.port = port
        self.reply_timeout = reply_timeout
        self.retries = retries
        self.backoff = backoff
        self.clock = clock
        self._decoder = FrameDecoder()
        self._seq = 0
        self._replies: dict[int, Frame] = {}
        self._garbled = 0  # ERROR replies saying the device could not read a frame
        self.events: collections.deque[Frame] = collections.deque()
        self.info: DeviceInfo | None = None
        self.bad_frames = 0
        self.resets = 0
        self._expect_hello = False
        self._last_rx_time: float | None = None
        #: (length, CRC-32) of the table this session uploaded and the device verified; ARM names it
        self.table: tuple[int, int] | None = None

    # ------------------------------------------------------------ opening
    @classmethod
    def open(cls, url: str, baud: int = DEFAULT_BAUD, hello_timeout: float = 4.0, **kwargs) -> Link:
        """Open ``url`` (a device path or any pyserial URL) and complete the handshake.

        Raises
        ------
        PortError
            The port cannot be opened (names the port and what to check); :class:`PortInUse` where another
            process holds it (names that process where it can be read).
        HandshakeError, SpecMismatch
            No HELLO, or a device generated from another protocol spec.
        """
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:  # sim:// would ignore it silently
            raise PortError(f"{url}: baud={baud!r} is not a baud rate; give a positive whole number, e.g. 250000")
        # a device path is opened exclusively (an flock): a second host-ilc on the port is refused, not let in
        # to share it and break both. URLs are not asked to: host-ilc's own open no port of the caller's
        # (sim://, native://) or lock the pty they open themselves (emu://); pyserial's loop:// and socket://
        # have no device (its spy://, alt:// and hwgrep://, around a device path, are left as they were)
        exclusive = {} if _scheme(url) else {"exclusive": True}
        try:
            port = serial.serial_for_url(url, baudrate=baud, timeout=0.02, write_timeout=2.0, **exclusive)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise port_error(url, exc) from None
        link = cls(port, **kwargs)
        try:
            link.handshake(hello_timeout)
        except BaseException:
            port.close()
            raise
        return link

    def handshake(self, timeout: float) -> DeviceInfo:
        """Wait for the HELLO sent after reset; ask for one if none comes within a third of ``timeout``."""
        deadline = self.clock() + timeout
        next_ask = self.clock() + timeout / 3  # a UNO announces itself after its bootloader; else ask
        while self.clock() < deadline:
            hello = self._take_hello()
            if hello is not None:
                return self._accept_hello(hello)
            if self.clock() >= next_ask:
                self._write(encode("INFO_REQ", self._next_seq()))
                next_ask = self.clock() + max(0.2, timeout / 10)
            self._pump(0.05)
        raise HandshakeError(
            f"no HELLO from {getattr(self.port, 'port', self.port)!r} within {timeout:g} s. Check that the host-ilc "
            f"firmware is flashed (host-ilc firmware flash), that the baud rate is {getattr(self.port, 'baudrate', '?')}, "
            "and that the board powers up (LED)."
        )

    def check_config(self, config) -> None:
        """Refuse a device whose firmware was generated from another robot configuration.

        Raises :class:`ConfigMismatch` naming what differs (the config hash, and the Vmax code the
        firmware clamps to) and how to fix it.
        """
        info = self._require_info()
        if info.config_hash == config.config_hash and info.vmax_code == config.vmax_code:
            return
        ours = f"{config.source} (config hash {config.config_hash:08x}, Vmax code {config.vmax_code})"
        theirs = f"config hash {info.config_hash:08x}, Vmax code {info.vmax_code}"
        url = getattr(self.port, "port", None)
        scheme = _scheme(url) if isinstance(url, str) else ""
        if scheme in OWN_SCHEMES:
            raise ConfigMismatch(_stand_in_mismatch(url, scheme, config.source, ours, theirs))
        raise ConfigMismatch(
            f"the device's firmware was generated from another robot configuration ({theirs}) than {ours}. Flash "
            f"the firmware for this configuration: host-ilc firmware flash --config {config.source} --port ..."
        )

    def _take_hello(self) -> Frame | None:
        for i, frame in enumerate(self.events):
            if frame.name == "HELLO":
                del self.events[i]
                return frame
        for seq, frame in list(self._replies.items()):
            if frame.name == "HELLO":
                del self._replies[seq]
                return frame
        return None

    def _accept_hello(self, hello: Frame) -> DeviceInfo:
        info = DeviceInfo.from_hello(hello)
        if info.spec_hash != SPEC_HASH or info.protocol != PROTOCOL_VERSION:
            raise SpecMismatch(
                f"the device's firmware speaks protocol {info.protocol} with spec hash {info.spec_hash:08x}, this "
                f"host-ilc speaks protocol {PROTOCOL_VERSION} with spec hash {SPEC_HASH:08x}. Regenerate and flash "
                "the firmware with this host-ilc (host-ilc firmware generate --config robot.toml, then host-ilc "
                "firmware flash --port ...)."
            )
        self.info = info
        return info

    # ------------------------------------------------------------ low level I/O
    def _next_seq(self) -> int:
        self._seq = self._seq % 255 + 1  # 1..255; 0 is the device's boot HELLO and unreadable-frame errors
        return self._seq

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise PortError(f"writing to the device failed: {exc}. The USB cable may be unplugged.") from None

    def _pump(self, wait: float) -> None:
        """Read what arrives within ``wait`` seconds and sort it into replies and events."""
        deadline = self.clock() + wait
        while True:
            try:
                data = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise PortError(f"reading from the device failed: {exc}. The USB cable may be unplugged.") from None
            if data:
                self._last_rx_time = self.clock()
                for item in self._decoder.feed(data):
                    self._dispatch(item)
            if self.clock() >= deadline:
                return
            if data and not self.port.in_waiting:
                return

    def _dispatch(self, item) -> None:
        if isinstance(item, BadFrame):
            self.bad_frames += 1
            return
        try:
            frame = decode(item, direction="device")
        except ProtocolError:
            self.bad_frames += 1
            return
        if frame.name in EVENTS:
            self.events.append(frame)
        elif frame.name == "HELLO" and frame.seq == 0:
            self.events.append(frame)  # boot announcement
        elif frame.name == "ERROR" and frame.seq == 0 and frame["ref_type"] == 0:
            self._garbled += 1
        else:
            self._replies[frame.seq] = frame

    def _check_reset(self) -> None:
        if self.info is None:
            return
        for frame in self.events:
            if frame.name == "HELLO":
                self.events.remove(frame)
                self.resets += 1
                self.table = None  # the device forgot it
                code = frame["boot_reason"]
                reason = BootReason(code) if code in BootReason._value2member_map_ else code
                what = reason.name.lower().replace("_", " ") if isinstance(reason, BootReason) else f"code {code}"
                raise DeviceReset(
                    f"the device reset during the session (boot reason: {what}); its outputs are off and its table "
                    "is gone. A watchdog reset means the firmware stalled; otherwise check the power supply and the "
                    "USB cable. The trial must be repeated.",
                    boot_reason=reason,
                )

    def request(self, name: str, tail=(), expect: int | None = None, restamp=None, **values) -> Frame:
        """Send one request and return its reply, retrying with backoff.

        ``restamp``, if given, is called before every send (the first and each resend) and returns fields that
        replace ``values``' (ARM's start time: a resend then starts as far ahead as the first did). A resend
        keeps the seq, so a device that did get the first answers the resend with its cached reply.

        A reply counts only when it is the request's own (its type, and for ACK and ERROR the request's type
        in ``ref_type``): one with the same seq but another type is a stale reply from 255 requests ago and is
        ignored. ``expect``, if given, is the value the request's ACK must carry.

        Raises
        ------
        DeviceError
            The device answered ERROR.
        ReplyMismatch
            The ACK carried another value than ``expect``.
        DeviceTimeout
            No reply after every retry.
        """
        seq = self._next_seq()
        self._replies.pop(seq, None)  # a stale duplicate reply from 255 requests ago
        frame_bytes = encode(name, seq, tail=tail, **values)

        def send() -> None:
            self._write(frame_bytes if restamp is None else encode(name, seq, tail=tail, **{**values, **restamp()}))

        wait = self.reply_timeout
        attempts = 0
        for _attempt in range(self.retries + 1):
            send()
            attempts += 1
            last_write = self.clock()
            garbled = self._garbled
            deadline = last_write + wait
            while self.clock() < deadline:
                self._pump(min(0.01, max(deadline - self.clock(), 0)))
                self._check_reset()
                reply = self._take_reply(seq, name)
                if reply is not None:
                    if reply.name == "ERROR":
                        raise DeviceError(name, reply["code"], reply["detail"])
                    _check_ack(name, reply, expect)
                    return reply
                # the device reported a frame it could not read: perhaps ours, so resend at once, but at most
                # every 20 ms (a burst of such reports from earlier line garbage must not flood the line)
                if self._garbled != garbled and self.clock() - last_write >= 0.02:
                    send()
                    attempts += 1
                    last_write = self.clock()
                    garbled = self._garbled
            wait *= self.backoff
        raise DeviceTimeout(
            f"no reply to {name} after {attempts} attempts. Check the USB cable and that the device runs the "
            "host-ilc firmware (host-ilc info --port ...)."
        )

    def _take_reply(self, seq: int, name: str) -> Frame | None:
        """The reply to request ``name`` sent with ``seq``, if it came (a stale one with that seq is dropped)."""
        reply = self._replies.pop(seq, None)
        if reply is None:
            return None
        ident = SPEC.by_name(name).id
        if reply.name in ("ACK", "ERROR"):
            if reply["ref_type"] != ident:
                return None
        elif reply.name != SPEC.by_name(name).reply:
            return None
        return reply

    # ------------------------------------------------------------ operations
    def ping(self) -> PingSample:
        """One PING/PONG round trip with host timestamps taken around it.

        The device can stamp the ping only once its last byte has arrived, and
        the reply's bytes take time on the line after the stamp.  Both
        serialisation times (10 bits a byte at the port's baud) are removed
        from ``t_send``/``t_recv`` so that the midpoint of the interval is
        unbiased when the link latency is the same in both directions.
        """
        token = int(np.random.default_rng().integers(1 << 32))
        byte_time = 10.0 / float(getattr(self.port, "baudrate", None) or DEFAULT_BAUD)
        for _attempt in range(self.retries + 1):
            seq = self._next_seq()
            data = encode("PING", seq, token=token)
            self._replies.pop(seq, None)
            t_send = self.clock()
            self._write(data)
            deadline = t_send + self.reply_timeout
            while self.clock() < deadline:
                self._pump(0.002)
                self._check_reset()
                reply = self._replies.pop(seq, None)
                if reply is not None and reply.name == "PONG" and reply["token"] == token:
                    t_recv = self._last_rx_time or self.clock()
                    reply_len = len(encode("PONG", seq, reply.device_time_us, token=token))
                    out_s, back_s = len(data) * byte_time, reply_len * byte_time
                    rtt = t_recv - t_send
                    if out_s + back_s >= rtt:
                        # faster than the nominal baud allows (a pseudo-terminal, an emulator catching up):
                        # keep the causal interval, which holds the device's stamp whatever the line did
                        out_s = back_s = 0.0
                    return PingSample(t_send + out_s, reply.device_time_us, t_recv - back_s)
        raise DeviceTimeout("no reply to PING; check the USB cable and the firmware")

    def lab_clock(self) -> tuple[Callable[[], float], Callable[[float], None]]:
        """``(clock, sleep)`` for the host's deliberate waits between trials (``--rest``, the settle wait): the
        host's own (:attr:`clock`, :func:`time.sleep`) on a real port; on a simulated device (``sim://``), its
        lab time, in which only these waits rest the robot between trials, so that the host's own work and its
        machine's load do not reach the simulation (:mod:`host_ilc.device.simdevice.device`)."""
        sim = getattr(self.port, "sim", None)
        if sim is not None and hasattr(sim, "lab_sleep"):
            return sim.lab_time, sim.lab_sleep
        return self.clock, time.sleep

    def sync(self, seconds: float = 1.0, rate_hz: float = 50.0, clock_sync=None):
        """Ping for ``seconds`` at ``rate_hz`` and fit offset and drift (see :mod:`host_ilc.device.clocksync`)."""
        from host_ilc.device.clocksync import ClockSync

        # the link's units are right by construction; a simulated device with a speed factor
        # shows up as a "drift" of (speed - 1), so the drift guard is widened
        cs = clock_sync if clock_sync is not None else ClockSync(max_drift_ppm=1e9)
        period = 1.0 / rate_hz
        end = self.clock() + seconds
        next_t = self.clock()
        while self.clock() < end:
            sample = self.ping()
            cs.add(sample.t_send, sample.device_us, sample.t_recv)
            next_t += period
            sleep = next_t - self.clock()
            if sleep > 0:
                time.sleep(sleep)
        self.clock_sync = cs
        return cs.fit()

    def upload_lut(self, codes, window: int = 6) -> tuple[int, int]:
        """Upload a table of output codes, pipelining chunks, then commit it by name; returns its name.

        The table is named by its length and CRC-32 (IEEE, of the codes as little-endian u16). COMMIT
        carries the name, and the device acknowledges it only when the table it received since that
        upload's LUT_BEGIN is complete and its CRC-32, read back as stored, is the one named; every ACK's
        value is checked (BEGIN and COMMIT: the length; a chunk: the next index). The name is kept in
        :attr:`table`, and :meth:`arm` sends it: the device plays no other table.

        Raises
        ------
        ValueError
            A code outside ``[0, vmax_code]`` or a table longer than the device's capacity
            (checked on the host before anything is sent).
        DeviceTimeout
            The table could not be uploaded and verified after several attempts.
        """
        codes = np.asarray(codes)
        info = self._require_info()
        if codes.ndim != 1 or codes.size < 2:
            raise ValueError("a LUT needs at least two knots")
        if not np.issubdtype(codes.dtype, np.integer):
            bad = np.flatnonzero(~np.isfinite(codes) | (codes != np.round(np.nan_to_num(codes))))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"LUT knot {i} is {float(codes[i])!r}: codes must be whole numbers 0..{info.vmax_code} "
                    "(output codes, not kV; convert with the device's kV per code and round)"
                )
        bad = np.flatnonzero((codes < 0) | (codes > info.vmax_code))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"LUT knot {i} has code {codes[i]:.10g}, outside 0..{info.vmax_code} (the device's Vmax code, "
                f"{info.vmax_kv:.3f} kV); clamp the voltage before converting it to codes."
            )
        codes = codes.astype(np.int64)
        if codes.size > info.lut_capacity:
            raise ValueError(f"the table has {codes.size} knots; the device holds {info.lut_capacity}")
        table = codes.astype("<u2")
        name = {"length": int(table.size), "crc32": zlib.crc32(table.tobytes())}
        per = SPEC.by_name("LUT_CHUNK").max_tail
        frames = [("LUT_BEGIN", name, (), table.size)]
        frames += [
            ("LUT_CHUNK", {"offset": off}, [int(v) for v in table[off : off + per]], min(off + per, table.size))
            for off in range(0, table.size, per)
        ]
        frames.append(("LUT_COMMIT", name, (), table.size))
        # BEGIN, chunks and COMMIT stream back to back; the device handles them in order, and each is
        # idempotent, so a lost acknowledgement only costs a resend
        restartable = (
            ErrorCode.OUT_OF_ORDER,  # a chunk whose BEGIN was lost
            ErrorCode.PAST_END,  # the same, past the end of the table the device still has
            ErrorCode.INCOMPLETE,
            ErrorCode.CRC_MISMATCH,
            ErrorCode.WRONG_TABLE,
        )
        self.table = None
        refused_in_transit = None  # OVER_VMAX or TOO_LARGE for a table the host checked: a frame corrupted on the way
        for _round in range(self.retries + 1):
            try:
                self._pipeline(frames, window)
                self.table = (name["length"], name["crc32"])
                return self.table
            except (DeviceError, ReplyMismatch) as exc:
                # a lost BEGIN or chunk shows up as one of these: let the line drain and stream it all again
                if isinstance(exc, DeviceError) and exc.code in (ErrorCode.OVER_VMAX, ErrorCode.TOO_LARGE):
                    # every code is within 0..vmax_code and the length within the capacity (checked above), so
                    # the device read another table than the one sent: a frame changed on the line whose CRC-16
                    # still held. Once is bad luck: upload again from BEGIN; twice is the line or the device
                    if refused_in_transit is not None:
                        raise DeviceError(exc.request, exc.code, exc.detail, hint=_refused_in_transit(
                            exc, int(table.size), int(codes.max()), info)) from None  # fmt: skip
                    refused_in_transit = exc
                elif isinstance(exc, DeviceError) and exc.code not in restartable:
                    raise
                self._pump(2 * self.reply_timeout)
                self._replies.clear()
        raise DeviceTimeout("the LUT could not be uploaded completely after several attempts; check the USB cable")

    def upload_feet(self, events, window: int = 4) -> None:
        """Upload the foot sequence: (knot index, feet bitmask) pairs in increasing index order."""
        events = [(int(s), int(st)) for s, st in events]
        info = self._require_info()
        if len(events) > info.feet_capacity:
            raise ValueError(f"{len(events)} foot events; the device holds {info.feet_capacity}")
        per = SPEC.by_name("FEET_CHUNK").max_tail
        frames = [("FEET_BEGIN", {"count": len(events)}, (), 0)]
        frames += [
            ("FEET_CHUNK", {"offset": off}, events[off : off + per], min(off + per, len(events)))
            for off in range(0, len(events), per)
        ]
        self._pipeline(frames, 1)  # foot chunks must arrive in order: one at a time

    def _pipeline(self, frames, window: int) -> None:
        """Send ``(name, fields, tail, ack_value)`` requests in order with up to ``window`` unacknowledged.

        A request whose acknowledgement does not come in time (or that the
        device reports unreadable) is resent with the same seq, with backoff.
        Every acknowledgement must carry its request's ``ack_value``. The
        acknowledgement of the last request ends the transfer: the device
        handles requests in order, so every earlier one was handled too (and
        the last request must be one whose ACK proves the whole transfer, as
        LUT_COMMIT's does by naming the table).
        """
        pending = collections.deque(frames)
        outstanding: dict[int, list] = {}  # seq -> [name, frame, deadline, attempts, wait]
        last_seq = None
        last_garbled_resend = -1.0
        while pending or outstanding:
            while pending and len(outstanding) < window:
                name, values, tail, ack_value = pending.popleft()
                seq = self._next_seq()
                self._replies.pop(seq, None)
                data = encode(name, seq, tail=tail, **values)
                self._write(data)
                outstanding[seq] = [name, data, self.clock() + self.reply_timeout, 0, self.reply_timeout, ack_value]
                if not pending:
                    last_seq = seq
            garbled = self._garbled
            self._pump(0.005)
            self._check_reset()
            for seq in list(outstanding):
                reply = self._take_reply(seq, outstanding[seq][0])
                if reply is None:
                    continue
                if reply.name == "ERROR":
                    raise DeviceError(outstanding[seq][0], reply["code"], reply["detail"])
                _check_ack(outstanding[seq][0], reply, outstanding[seq][5])
                del outstanding[seq]
                if seq == last_seq:
                    outstanding.clear()
            now = self.clock()
            if self._garbled != garbled and now - last_garbled_resend >= 0.02:
                # the device could not read a frame: resend the oldest unacknowledged one at once (at most every
                # 20 ms, so a burst of such reports cannot flood the line); this does not count as an attempt
                oldest = min(outstanding.values(), key=lambda e: e[2], default=None)
                if oldest is not None:
                    self._write(oldest[1])
                    last_garbled_resend = now
            for entry in sorted(outstanding.values(), key=lambda e: e[2]):
                if now >= entry[2]:
                    if entry[3] >= self.retries:
                        raise DeviceTimeout(
                            f"no acknowledgement for {entry[0]} after {self.retries + 1} attempts; check the USB cable"
                        )
                    entry[3] += 1
                    entry[4] *= self.backoff
                    entry[2] = now + entry[4]
                    self._write(entry[1])

    def arm(self, start_us, table: tuple[int, int] | None = None) -> int:
        """Schedule knot 0 of the table ``table`` (length, CRC-32; default: the one :meth:`upload_lut`
        verified, :attr:`table`) at device time ``start_us`` (uint32 µs); returns the start time last sent.

        ``start_us`` may be a callable, called at every send: a resent ARM (its first frame lost) is then
        stamped anew, as far ahead as the first, instead of arriving after its start time. Whichever ARM the
        device took, its TRIAL_STARTED event reports the start it plays from.

        The device refuses to arm any other table (WRONG_TABLE) or none (NOT_READY): it can never play a
        table other than the one named.

        Raises
        ------
        LinkError
            No table was uploaded in this session (or the device reset since).
        DeviceError
            The device refused (WRONG_TABLE, NOT_READY, START_IN_PAST, ...).
        """
        table = table if table is not None else self.table
        if table is None:
            raise LinkError("no verified table to arm: upload one first (upload_lut), since a reset forgets it")
        length, crc32 = table
        sent = []

        def stamp() -> dict:
            sent.append(int(start_us() if callable(start_us) else start_us) & 0xFFFFFFFF)
            return {"start_us": sent[-1]}

        try:
            self.request("ARM", expect=int(length), restamp=stamp, start_us=0, length=int(length), crc32=crc32)
        except ReplyMismatch:
            self.abort()  # the device armed, but not as meant: stop it before it plays
            raise
        return sent[-1]

    def abort(self) -> None:
        """Stop any trial: output zero, feet off."""
        self.request("ABORT", expect=0)

    def status(self) -> dict:
        return dict(self.request("STATUS_REQ").fields)

    def heartbeat(self) -> None:
        self.request("HEARTBEAT", expect=0)

    def device_now_us(self) -> int:
        """The device clock now, from one ping (midpoint; better: :meth:`sync`)."""
        s = self.ping()
        return s.device_us

    def wait_event(self, name: str, timeout: float, heartbeat_s: float | None = 0.5, beat=None) -> Frame:
        """Wait for an event, sending heartbeats meanwhile (none with ``heartbeat_s=None``); earlier events
        stay queued in :attr:`events`.  ``beat``, if given, is called instead of :meth:`heartbeat` (e.g. a
        ping that also feeds the clock sync: any request keeps the device from judging the host gone)."""
        deadline = self.clock() + timeout
        next_beat = float("inf") if heartbeat_s is None else self.clock() + heartbeat_s
        while True:
            for frame in self.events:
                if frame.name == name:
                    self.events.remove(frame)
                    return frame
            self._check_reset()
            now = self.clock()
            if now >= deadline:
                raise DeviceTimeout(f"no {name} from the device within {timeout:g} s")
            if now >= next_beat:
                (beat or self.heartbeat)()
                next_beat = self.clock() + heartbeat_s
            self._pump(0.01)

    def _require_info(self) -> DeviceInfo:
        if self.info is None:
            raise HandshakeError("no handshake yet")
        return self.info

    # ------------------------------------------------------------ closing
    def close(self) -> None:
        """Abort any trial (best effort) and close the port."""
        try:
            if self.port.is_open and self.info is not None:
                try:
                    self.abort()
                except LinkError:
                    pass
        finally:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _stand_in_mismatch(url: str, scheme: str, source: str, ours: str, theirs: str) -> str:
    """Why a sim://, emu:// or native:// device reports another configuration than ``source``, and the URL to use."""
    parts = urllib.parse.urlsplit(url)
    query = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
    given = [value for key, value in query if key == "config"]
    options = "&".join([f"config={source}"] + [f"{k}={v}" for k, v in query if k != "config"])
    fixed = f"{scheme}://{parts.netloc}{parts.path}?{options}"
    if scheme == "sim" and not given:
        what = "the simulated device reports the default configuration unless it is given config=PATH"
    elif scheme == "native" and not given:
        what = "native:// runs the firmware core for examples/robot.toml unless it is given config=PATH"
    else:
        device = {"sim": "the simulated device", "emu": "the emulated firmware", "native": "the native core"}[scheme]
        what = f"{device} was made from config={given[-1]}, another configuration than --config"
    return f"{url!r} reports another robot configuration ({theirs}) than {ours}: {what}. Use --port '{fixed}'"


def _refused_in_transit(exc: DeviceError, length: int, top: int, info: DeviceInfo) -> str:
    """Why the device refused, twice, a table the host had checked: the advice of that :class:`DeviceError`."""
    what = (
        f"a code above its Vmax code {info.vmax_code} at knot {exc.detail}"
        if exc.code == ErrorCode.OVER_VMAX
        else f"a table longer than its capacity {info.lut_capacity}"
    )
    return (
        f"the device read {what}, but the table sent has {length} knots and codes up to {top}, within its limits: "
        "a frame arrived changed with a valid CRC-16, twice (uploaded again from LUT_BEGIN once). The table is "
        "not at fault: check the USB cable, its ground and electrical noise near the high-voltage amplifier "
        "(host-ilc info --port ... shows the line's error counts), or the firmware if it persists"
    )


def _check_ack(request: str, reply: Frame, expected: int | None) -> None:
    """Refuse an ACK whose value is not the one the request means (:class:`ReplyMismatch`)."""
    if expected is not None and reply.name == "ACK" and reply["value"] != expected:
        what = "length" if request in ("LUT_BEGIN", "LUT_COMMIT", "ARM") else "next index"
        raise ReplyMismatch(request, what, int(expected), int(reply["value"]))
