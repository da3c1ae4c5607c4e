"""Fixtures of the protocol conformance suite.

The suite runs against any device that speaks the trial protocol.  By default
that is the in-process simulated device (``sim://``).  Set
``HOST_ILC_CONFORMANCE_URL`` to run it against another port, e.g. the
emulated firmware's pseudo-terminal (``host-ilc emulate`` prints it) or a
real UNO.  Tests that look at the device's outputs use the ``probe`` fixture;
a target without a probe skips them.
"""

from __future__ import annotations

import os
import shutil
import urllib.parse
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from host_ilc.device.link import DeviceError, Link
from host_ilc.protocol.codec import Frame, decode, encode
from host_ilc.protocol.framing import BadFrame
from host_ilc.protocol.spec import ErrorCode, ProtocolError

SIM_URL = "sim://?latency_ms=1&jitter_ms=0.2&seed=7"
_ROBOT = Path(__file__).resolve().parents[2] / "examples" / "robot.toml"
#: The generated firmware core compiled for the host (host_ilc.device.native), behind the same simulated link.
NATIVE_URL = f"native://?config={_ROBOT}&latency_ms=1&jitter_ms=0.2&seed=7"
#: The generated firmware's ELF running in simavr (host_ilc.device.emulator), on a pseudo-terminal: with the
#: Timer1 PWM output, and with the MCP4725 DAC (modelled on the I2C bus).
EMU = "emu"
EMU_DAC = "emu-dac"
#: The ELF that PlatformIO builds from the project's platformio.ini (offline: host_ilc.firmware.pio), emulated.
EMU_PIO = "emu-pio"
_ROBOT_DAC = _ROBOT.with_name("robot-mcp4725.toml")


def _emulator_wanted() -> bool:
    """Run the suite on the emulated firmware where the toolchain is installed, and always in CI."""
    from host_ilc.device.emulator import missing_tools

    return not missing_tools() or bool(os.environ.get("CI"))


_TARGETS = (
    [os.environ["HOST_ILC_CONFORMANCE_URL"]]
    if os.environ.get("HOST_ILC_CONFORMANCE_URL")
    else [SIM_URL]
    + ([NATIVE_URL] if shutil.which("cc") or shutil.which("gcc") else [])
    + (
        [
            pytest.param(EMU, marks=pytest.mark.emulator),
            pytest.param(EMU_DAC, marks=pytest.mark.emulator),
            pytest.param(EMU_PIO, marks=pytest.mark.emulator),
        ]
        if _emulator_wanted()
        else []
    )
)
_EMULATOR_PROBES: dict[str, object] = {}


def _emulate(robot: Path, elf: Path | None = None):
    from host_ilc.device.emulator import Emulator, EmulatorProbe
    from host_ilc.firmware.robotconfig import RobotConfig

    with Emulator(RobotConfig.from_toml(robot), elf=elf) as emu:
        _EMULATOR_PROBES[emu.port] = EmulatorProbe(emu)
        yield emu
        _EMULATOR_PROBES.pop(emu.port, None)


@pytest.fixture(scope="module")
def emulator():
    """One emulated UNO per test module (every Link.open resets it, as on a real board); it is gone before
    the timing-sensitive tests elsewhere run."""
    yield from _emulate(_ROBOT)


@pytest.fixture(scope="module")
def emulator_dac():
    """The same with the MCP4725 output."""
    yield from _emulate(_ROBOT_DAC)


@pytest.fixture(scope="module")
def emulator_pio(pio_elves):
    """The same with the ELF PlatformIO built (``pio run -e uno``, offline)."""
    yield from _emulate(_ROBOT, pio_elves["uno"].elf)


def _target_id(param) -> str:
    return param.split(":", 1)[0]


@pytest.fixture(params=_TARGETS, ids=_target_id)
def device_url(request) -> str:
    if request.param == EMU:
        return request.getfixturevalue("emulator").port
    if request.param == EMU_DAC:
        return request.getfixturevalue("emulator_dac").port
    if request.param == EMU_PIO:
        return request.getfixturevalue("emulator_pio").port
    return request.param


#: Attempts per request on the emulated firmware: simavr on a loaded host can stall for seconds, longer than the
#: default 5 attempts' 4 s (a test that loses or corrupts frames on purpose spends some of them).
EMULATOR_RETRIES = 9


@pytest.fixture
def link(request, device_url):
    emulated = request.node.callspec.params.get("device_url") in (EMU, EMU_DAC, EMU_PIO)
    with Link.open(device_url, **({"retries": EMULATOR_RETRIES} if emulated else {})) as dev:
        yield dev


class SimProbe:
    """Reads the simulated device's outputs directly (the emulator records pins instead)."""

    def __init__(self, link: Link):
        self.device = link.port.sim.device

    def outputs(self) -> tuple[int, int]:
        return self.device.outputs()

    def output_log(self) -> list[tuple[float, int, int]]:
        """(time, output code, feet) at every change; the time is the probe's own (here host seconds)."""
        return list(self.device.output_log)

    def device_us(self, t: float) -> int:
        """The device clock (µs) at probe time ``t`` (optional: lets the suite check *when* codes were written)."""
        return self.device.device_us(t)


def make_probe(link: Link):
    """The output probe of ``link``'s target, or None if it has none."""
    if hasattr(link.port, "sim"):
        return SimProbe(link)
    return _EMULATOR_PROBES.get(getattr(link.port, "port", None))


@pytest.fixture
def probe(link):
    p = make_probe(link)
    if p is None:
        pytest.skip("this target has no output probe")
    return p


def send_raw(link: Link, data: bytes) -> None:
    """Write raw bytes (possibly malformed) to the device."""
    link.port.write(data)


def wait_reply(link: Link, seq: int, timeout: float = 10.0):
    """The device's reply with ``seq``, or None after ``timeout`` s (generous: a loaded machine slows the
    emulated firmware, and the reply is taken the moment it is there)."""
    deadline = link.clock() + timeout
    while link.clock() < deadline:
        link._pump(0.01)
        reply = link._replies.pop(seq, None)
        if reply is not None:
            return reply
    return None


def wait_garbled(link: Link, before: int, timeout: float = 1.0) -> bool:
    """True once the device has reported an unreadable frame (ERROR with seq 0) since ``before``."""
    deadline = link.clock() + timeout
    while link.clock() < deadline:
        link._pump(0.01)
        if link._garbled > before:
            return True
    return False


# ---------------------------------------------------------------- more helpers
WRAP = 1 << 32


def is_sim(url: str) -> bool:
    return url.startswith("sim://")


def with_options(url: str, **options) -> str:
    """``url`` with ``options`` appended to its query (later values win)."""
    query = urllib.parse.urlencode(options)
    return url + ("&" if "?" in url else "?") + query


def wrap_diff(a: int, b: int) -> int:
    """``a - b`` on the device's 32-bit µs clock, as a signed number."""
    d = (a - b) % WRAP
    return d - WRAP if d >= WRAP // 2 else d


def raw_seq(link: Link) -> int:
    """A fresh seq for a hand-built request (from the link's own counter, so it collides with nothing)."""
    return link._next_seq()


def raw_request(link: Link, name: str, seq: int | None = None, tail=(), **fields) -> int:
    """Send request ``name`` as a raw frame (no retry, no host-side checks); returns its seq."""
    seq = raw_seq(link) if seq is None else seq
    send_raw(link, encode(name, seq, tail=tail, **fields))
    return seq


def pump(link: Link, seconds: float) -> None:
    """Read and sort what arrives for ``seconds`` without sending anything."""
    deadline = link.clock() + seconds
    while link.clock() < deadline:
        link._pump(0.01)


def pump_until(link: Link, predicate: Callable[[], bool], timeout: float = 2.0) -> bool:
    """Read (without sending) until ``predicate()`` holds; False on timeout."""
    deadline = link.clock() + timeout
    while not predicate():
        if link.clock() >= deadline:
            return False
        link._pump(0.01)
    return True


def drain(link: Link, quiet: float = 0.05, timeout: float = 2.0) -> None:
    """Read (without sending) until nothing has arrived for ``quiet`` seconds."""
    deadline = link.clock() + timeout
    while link.clock() < deadline:
        before = (link.bad_frames, link._garbled, len(link._replies), len(link.events))
        pump(link, quiet)
        if (link.bad_frames, link._garbled, len(link._replies), len(link.events)) == before:
            return


class FrameRecorder:
    """Records every frame the link receives (including the ERRORs with seq 0 that Link only counts)."""

    def __init__(self, link: Link):
        self.frames: list[Frame] = []
        self.bad = 0
        inner = link._dispatch

        def dispatch(item):
            if isinstance(item, BadFrame):
                self.bad += 1
            else:
                try:
                    self.frames.append(decode(item, direction="device"))
                except ProtocolError:
                    self.bad += 1
            inner(item)

        link._dispatch = dispatch

    def named(self, name: str) -> list[Frame]:
        return [f for f in self.frames if f.name == name]

    def unreadable_errors(self) -> list[Frame]:
        """ERROR replies for frames the device could not read (seq 0, ref_type 0)."""
        return [f for f in self.named("ERROR") if f.seq == 0 and f["ref_type"] == 0]


def events_until(link: Link, name: str, timeout: float = 60.0, heartbeat_s: float | None = 0.5) -> list[Frame]:
    """Every event up to and including the first ``name``, in arrival order (taken off ``link.events``).

    ``timeout`` (host seconds) is a bound for a device that never sends it, generous on purpose: on a loaded
    host the emulated firmware runs slower than real time, and a passing test never waits for it.

    Sends heartbeats every ``heartbeat_s`` (None: stay silent).
    """
    deadline = link.clock() + timeout
    next_beat = None if heartbeat_s is None else link.clock() + heartbeat_s
    while True:
        names = [f.name for f in link.events]
        if name in names:
            out = []
            while True:
                frame = link.events.popleft()
                out.append(frame)
                if frame.name == name:
                    return out
        link._check_reset()
        now = link.clock()
        if now >= deadline:
            raise AssertionError(f"no {name} within {timeout} s; events so far: {names}")
        if next_beat is not None and now >= next_beat:
            link.heartbeat()
            next_beat = link.clock() + heartbeat_s
        link._pump(0.01)


def knots(link: Link, seconds: float = 0.4) -> int:
    """A short table length: ``seconds`` at the device's knot rate, 10..50 knots."""
    return int(min(50, max(10, round(seconds * link.info.knot_rate_hz) + 1)))


def trapezoid(link: Link, n: int, top: int | None = None) -> np.ndarray:
    """A table rising from vmax/5 to a plateau at ``top`` (default vmax_code) and falling to vmax/3.

    It ends above zero, so a zero output afterwards is the device's doing.
    """
    v = link.info.vmax_code if top is None else top
    x = [0, 0.4 * (n - 1), 0.6 * (n - 1), n - 1]
    y = [v / 5, v, v, v / 3]
    return np.round(np.interp(np.arange(n), x, y)).astype(int)


def lut_crc(codes) -> int:
    return zlib.crc32(np.asarray(codes, dtype="<u2").tobytes())


def device_table(link: Link) -> list[int] | None:
    """The knots the device holds, read from the device itself (sim:// and native://), else None."""
    device = getattr(getattr(link.port, "sim", None), "device", None)
    if device is None:
        return None
    if hasattr(device, "table"):
        return device.table()
    return [int(v) for v in device.lut]


class LossyWrites:
    """Loses or corrupts chosen writes of the host (one frame each): ``drop`` and ``corrupt`` are sets of
    write indices counted from entering the block; every other write goes through unchanged."""

    def __init__(self, link: Link, drop=(), corrupt=()):
        self.link, self.drop, self.corrupt = link, set(drop), set(corrupt)
        self.writes: list[bytes] = []

    def __enter__(self):
        port = self.link.port
        self._inner = port.write

        def write(data):
            k = len(self.writes)
            self.writes.append(bytes(data))
            if k in self.drop:
                return len(data)
            if k in self.corrupt:
                data = bytearray(data)
                data[len(data) // 2] ^= 0x5A  # inside the frame, never its delimiter
                data = bytes(data)
            return self._inner(data)

        port.write = write
        return self

    def __exit__(self, *exc):
        self.link.port.write = self._inner


def table_name(codes, crc: int | None = None) -> dict:
    """The fields that name a table in LUT_BEGIN, LUT_COMMIT and ARM: its length and CRC-32."""
    return {"length": len(codes), "crc32": lut_crc(codes) if crc is None else crc}


def arm_soon(link: Link, lead_us: int = 50_000, table=None, max_lead_us: int = 4_000_000) -> int:
    """Arm ``table`` (default: the verified one) for ``lead_us`` device µs from now; returns the start time
    armed.  A loaded host can take longer than the lead between its ping and the device reading ARM: after a
    START_IN_PAST the lead doubles, up to ``max_lead_us``, so that no test depends on an idle CPU."""
    while True:
        start = (link.device_now_us() + lead_us) % WRAP
        try:
            link.arm(start, table=table)
            return start
        except DeviceError as err:
            if err.code != ErrorCode.START_IN_PAST or 2 * lead_us > max_lead_us:
                raise
            lead_us *= 2


def interpolated(link: Link, codes) -> np.ndarray:
    """The output codes a device plays for ``codes``: linear interpolation at the output rate, in the firmware's
    exact integer arithmetic (rounded half away from zero), written out here independently of the devices."""
    info = link.info
    codes = [int(c) for c in codes]
    if info.output_rate_hz % info.knot_rate_hz:
        t_knot = np.arange(len(codes)) / info.knot_rate_hz
        t_out = np.arange(int(np.floor(t_knot[-1] * info.output_rate_hz + 1e-9)) + 1) / info.output_rate_hz
        return np.floor(np.interp(t_out, t_knot, np.asarray(codes, dtype=float)) + 0.5)
    steps = info.output_rate_hz // info.knot_rate_hz
    out = []
    for a, b in zip(codes[:-1], codes[1:], strict=True):
        d = b - a
        for s in range(steps):
            q = (abs(d) * s + steps // 2) // steps
            out.append(a + q if d >= 0 else a - q)
    out.append(codes[-1])
    return np.asarray(out, dtype=float)


def first_mismatch(observed, expected, tol: float = 1.0) -> int | None:
    """Index of the first observed code that does not follow ``expected``, or None if all do.

    ``observed`` is the device's output sampled at increasing times (the
    probe's log), so it must be an ordered selection of the expected slot
    values (repeats allowed, within ``tol``), and every slot skipped between
    two observations must lie between them (linear interpolation cannot jump
    out and back unseen, except over a peak, which these tables' plateaus make
    visible).
    """
    expected = np.asarray(expected, dtype=float)
    j = None
    prev = None
    for k, value in enumerate(observed):
        start = 0 if j is None else j
        m = start
        while m < expected.size and abs(expected[m] - value) > tol:
            m += 1
        if m == expected.size:
            return k
        if j is not None:
            lo, hi = min(prev, value) - tol, max(prev, value) + tol
            skipped = expected[j : m + 1]
            if skipped.size and (skipped.min() < lo or skipped.max() > hi):
                return k
        j, prev = m, value
    return None


def output_mismatch(link: Link, probe, log, codes, start_us: int, tol: float = 0.0) -> str | None:
    """Why the trial's slice of the probe log does not follow the interpolated ``codes``, or None.

    With a probe that maps its times to the device clock (``device_us``), every
    code change must equal the interpolated table at its output slot (± one
    slot in time, exactly in value: every target computes the firmware's integer
    interpolation); otherwise the codes must follow the table in order
    (:func:`first_mismatch`).
    """
    expected = interpolated(link, codes)
    if not hasattr(probe, "device_us"):
        played = played_codes(log)
        k = first_mismatch(played, expected, tol)
        return None if k is None else f"output {played[k]} (change {k}) does not follow the interpolated table"
    slot_us = 1e6 / link.info.output_rate_hz
    prev = 0
    for t, code, _feet in log[:-1]:
        if code == prev:
            continue  # a feet change
        prev = code
        slot = int(np.floor(wrap_diff(probe.device_us(t), start_us) / slot_us))
        near = expected[max(slot - 1, 0) : max(slot + 2, 1)]
        if slot < -1 or slot > expected.size or not np.any(np.abs(near - code) <= tol):
            return f"output {code} at slot {slot} of the trial; the table gives {near.round(1).tolist()} there"
    return None


def played_codes(log) -> list[int]:
    """Output codes of a trial's slice of the probe's log: the entries before the final (0, 0),
    without leading zeros (the idle output, still there when the feet of knot 0 switch)."""
    codes = [code for _t, code, _feet in log[:-1]]
    while codes and codes[0] == 0:
        codes.pop(0)
    return codes


def state_snapshot(link: Link, probe=None) -> tuple:
    """What no refused request may change: device state and outputs (STATUS, and the probe's log if any)."""
    st = link.status()
    keys = ("state", "lut_state", "lut_length", "feet_count", "output_code", "feet")
    return tuple(st[k] for k in keys), (None if probe is None else probe.output_log())
