"""The simulated UNO: the device side of the protocol, in Python.

:class:`SimDevice` behaves like the generated firmware: the same spec, the
same state machine, the same error replies, and the same safety rules
(output zero and feet off at boot, reset, abort, host silence, fault and the
end of every trial; it never writes a code above its Vmax code, whatever the
host sends).  It is driven by explicit host times (``now``, seconds of
``time.monotonic``), so it can be tested without threads; :mod:`.transport`
runs it live behind a pyserial port.

During a trial it interpolates the uploaded knots to the output rate, plays
the resulting voltage into the simulated DEA robot (a
:class:`~host_ilc.robot.dynamics.Dynamics`: host-ilc's own model,
:class:`host_ilc.robot.plant.VoltagePlant` from rest, unless the ``robot``
option or a robot file's ``[dynamics]`` table names another, ``docs/robots.md``)
and publishes the displacement as a motion-capture stream
(:class:`MocapStream`) with its own timestamps. The camera films from the
moment ARM is accepted (the robot resting before knot 0: the pre-roll) until
:data:`MOCAP_POST_ROLL_S` after the last knot, as a real one does; between
trials :meth:`MocapStream.latest_x` gives the robot resting, live.

The robot is physical: its dynamics' state (creep, hysteresis, drift) goes on
from trial to trial and through resets of the device.

**Lab time: a seeded simulation is the same run whatever the host's load.**
The host's own work between two trials (the law's update, saving, the upload)
takes as long as the machine makes it, so the robot's rest is not measured on
the host's clock.  A trial starts after the rest of *lab time* since the
previous one's end: :attr:`SimConfig.gap_s` (device s, the host's work between
two trials in the simulated lab) plus the host's deliberate waits (``--rest``,
the settle wait), which it passes through :meth:`SimDevice.lab_rest` (the
link's :meth:`~host_ilc.device.link.Link.lab_clock`); between trials the camera
films the robot at lab time (:meth:`SimDevice.lab_time`).  The camera's noise
is drawn from the seed, the trial's number and the frame's number relative to
knot 0 (:func:`noise`), so no host timing reaches a sample; the in-process
source reads each trial's frames on the device's timebase from its sync
(:attr:`MocapStream.record`: :data:`MOCAP_PRE_ROLL_S` before knot 0, the trial,
the post-roll), so none reaches the alignment either.
"""

from __future__ import annotations

import math
import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from host_ilc._version import version_info
from host_ilc.protocol.codec import Frame, decode, encode
from host_ilc.protocol.framing import BadFrame, FrameDecoder
from host_ilc.protocol.spec import (
    PROTOCOL_VERSION,
    SPEC_HASH,
    BootReason,
    DeviceState,
    DoneReason,
    ErrorCode,
    LutState,
    ProtocolError,
)
from host_ilc.robot.dynamics import DynamicsError, WithAmplifier, simulated_robot
from host_ilc.robot.planar import HAND_SIGMA_CM, HAND_SIGMA_DEG, PlanarParams, by_hand, integrate, masks_at
from host_ilc.robot.playback import Amplifier, slot_codes  # slot_codes: re-exported for the device's tests

US = 1_000_000
WRAP = 1 << 32
FEET_MASK = 0x0F
#: The motion capture keeps filming this long (device s) after a trial's last knot, the robot at 0 V.
MOCAP_POST_ROLL_S = 0.1
#: A trial's record (:attr:`MocapStream.record`) starts this long (device s) before knot 0: the settle check's
#: window (:data:`host_ilc.lab.settle.WINDOW_S`) of the robot resting, whenever the host armed.
MOCAP_PRE_ROLL_S = 0.5
#: The streams of random numbers (:func:`noise`): each draws from the seed, the trial's number and one of these.
NOISE_X, NOISE_X_PRE, NOISE_POSE, NOISE_POSE_PRE, NOISE_REST, NOISE_REST_POSE = range(0x51, 0x57)


def draws(seed: int, trial: int, stream: int, index: int | None = None) -> np.random.Generator:
    """The random numbers of trial ``trial``'s ``stream`` (and ``index`` within it): the same for the same
    arguments, whatever the host did or when (a counter-based draw, not a generator's running state)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(trial), int(stream), *([] if index is None else [index])])


def noise(seed: int, trial: int, stream: int, sigma: float, shape, index: int | None = None) -> np.ndarray:
    """The camera's noise (cm, deviation ``sigma``) for trial ``trial``'s frames of one ``stream`` (see
    :func:`draws`)."""
    if not sigma > 0:
        return np.zeros(shape)
    return sigma * draws(seed, trial, stream, index).standard_normal(shape)


def _revised(t_host, x, true, after_host, true_at):
    """Frames ``x`` (as filmed) and ``true`` (without the noise) at host times ``t_host``, those after
    ``after_host`` moved to ``true_at(host times)`` with the noise they had: new arrays (the old ones where none
    is later)."""
    later = t_host > after_host
    if not later.any():
        return x, true
    new = np.asarray(true_at(t_host[later]), dtype=float)
    x, true = x.copy(), true.copy()
    x[later] += new - true[later]
    true[later] = new
    return x, true


@dataclass
class SimConfig:
    """Settings of the simulated device (units in the names).

    The device's capabilities mirror a robot configuration: a 10-bit output
    whose full scale is ``kv_full_scale`` kV, Vmax ``vmax_kv``.
    """

    lut_capacity: int = 1024
    feet_capacity: int = 32
    knot_rate_hz: int = 25
    output_rate_hz: int = 1000
    resolution_bits: int = 10
    kv_full_scale: float = 5.0
    vmax_kv: float = 3.4
    baud: int = 250_000
    config_hash: int = 0
    host_silence_s: float = 2.0  # abort a trial after this many host seconds without a host frame (0: never)
    max_arm_ahead_s: float = 60.0
    commit_busy_s: float = 0.010  # CRC-32 over the table on a 16 MHz AVR
    rx_buffer: int = 64
    boot_s: float = 0.0  # bootloader delay before HELLO after a reset
    speed: float = 1.0  # device time runs this many times faster than host time
    clock_ppm: float = 0.0  # device clock error
    clock_offset_us: int = 0  # device clock reading at host time of boot (mod 2**32)
    plant: str = "default"
    mocap_rate_hz: float = 120.0
    mocap_noise_cm: float = 0.0
    mocap_offset_s: float = 0.0  # mocap clock minus host clock
    amp_rc_hz: float = 0.0  # the analogue chain after the output (robot.playback.Amplifier): RC corner, Hz (0: none)
    amp_lag_ms: float = 0.0  # and the HV amplifier's first-order lag, ms (0: none)
    #: the simulated robot's dynamics (host_ilc.robot.dynamics.load_dynamics): module:Class or a robot file;
    #: None: the plant file's [dynamics] table if it has one, else host-ilc's model
    robot: str | None = None
    seed: int = 0
    #: Lab time (device s) the host's own work between two trials takes (the law's update, saving, the upload, the
    #: clock sync): the robot rests this long before a trial, plus the host's deliberate waits (``--rest``, the
    #: settle wait), whatever the machine's load (see the module's docstring)
    gap_s: float = 1.0
    #: Whether the robot rests in lab time (the host in this process tells its waits: ``sim://``, ``emu://``); False
    #: for a device served on a port of its own (``host-ilc sim-device``), whose host says nothing of its waits:
    #: the robot then rests as long as the host really took between two trials, as a real robot does (a run is
    #: then as reproducible as the host's timing)
    lab_time: bool = True
    #: The planar robot (host_ilc.robot.planar): its geometry and imperfections, and where it starts.
    planar: PlanarParams = field(default_factory=PlanarParams)
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x cm, y cm, heading rad
    #: The simulated hand that puts the robot back (:meth:`SimDevice.place`): its error, σ (cm, degrees).
    hand_sigma: tuple[float, float] = (HAND_SIGMA_CM, HAND_SIGMA_DEG)

    @property
    def kv_per_code(self) -> float:
        return self.kv_full_scale / ((1 << self.resolution_bits) - 1)

    @property
    def vmax_code(self) -> int:
        return min((1 << self.resolution_bits) - 1, int(math.floor(self.vmax_kv / self.kv_per_code + 1e-9)))

    @property
    def rate(self) -> float:
        """Device seconds per host second."""
        return self.speed * (1.0 + self.clock_ppm * 1e-6)


class MocapStream:
    """Motion-capture frames of the simulated robot: (frame number, mocap time s, displacement cm).

    Frames become readable once their time has passed.  ``sync_times``
    holds the mocap times at which the device's sync pulse (knot 0) was seen.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._t = np.empty(0)
        self._x = np.empty(0)
        self._true = np.empty(0)
        self._period = 0.0  # host s between frames
        self._frame0 = 0
        #: The robot's true displacement (cm) at a host time between trials (SimDevice.rest_displacement): the
        #: camera goes on filming it after the latest trial's frames (:meth:`latest_x`); None: it does not.
        self.rest_source: Callable[[float], float] | None = None
        self.rest_noise_cm = 0.0
        self.rest_seed = 0
        self.sync_times: list[float] = []
        self.offset_s = 0.0
        #: The latest trial's true displacement at its knots, cm: the simulated robot without the camera's noise
        #: (what a measurement is compared with to tell its error from the tracking error).
        self.truth_at_knots: np.ndarray | None = None
        #: The planar pose at every frame of the latest trial (see :meth:`pose_frames`), or None for a 1D robot.
        self._pose: dict[str, np.ndarray] | None = None
        #: The latest trial's frames on the device's timebase, as the in-process source reads them: ``t`` (device s
        #: after knot 0, from -:data:`MOCAP_PRE_ROLL_S`), ``x`` (cm, as filmed), ``true`` (cm, without the noise);
        #: None before any trial.  The same frames as the stream's, whenever the host armed.
        self.record: dict[str, np.ndarray] | None = None
        self._record_clock = (0.0, 1.0)  # (host time of knot 0, host s per device s): the record's frames in host time
        self._key = 0  # the latest trial's number: the rest frames' noise after it is drawn from it
        #: Host time of the latest trial's last knot (its pose after the trial: :meth:`latest_pose`).
        self.last_knot_host = -math.inf

    def publish(
        self,
        t_host: np.ndarray,
        x: np.ndarray,
        sync_host: float | None,
        offset_s: float,
        pose: dict | None = None,
        true_x: np.ndarray | None = None,
        period_s: float | None = None,
        key: int = 0,
        record: dict[str, np.ndarray] | None = None,
        record_clock: tuple[float, float] | None = None,
        last_knot_host: float = -math.inf,
    ) -> None:
        """A trial's frames (host times, displacement cm as filmed; ``true_x`` without the camera's noise, ``x``
        by default; ``period_s`` host s between frames); ``pose``, for a planar robot: arrays ``x``, ``y``
        (body centre, cm), ``heading`` (rad), ``feet`` (n, 4, 2) cm, as the camera sees them, and the same keys
        prefixed ``true_`` without its noise.  ``key``: the trial's number (the rest frames after it draw their
        noise from it); ``record``: its frames on the device's timebase (:attr:`record`), ``record_clock`` the
        host time of its knot 0 and host s per device s; ``last_knot_host``: the host time of its last knot."""
        with self._lock:
            self._key = int(key)
            self.last_knot_host = float(last_knot_host)
            if record is not None:
                self.record = {k: np.asarray(v, dtype=float) for k, v in record.items()}
                self._record_clock = record_clock or (0.0, 1.0)
            self.offset_s = offset_s
            self._frame0 += self._t.size
            self._t = np.asarray(t_host) + offset_s
            self._x = np.asarray(x)
            self._true = self._x if true_x is None else np.asarray(true_x)
            if period_s is not None:
                self._period = float(period_s)
            elif self._t.size > 1:
                self._period = float(np.median(np.diff(self._t)))
            self._pose = None if pose is None else {k: np.asarray(v) for k, v in pose.items()}
            if sync_host is not None:  # None: frames of the robot at rest, no trial
                self.sync_times.append(sync_host + offset_s)

    @property
    def end_host(self) -> float:
        """Host time of the latest trial's last frame (its post-roll included)."""
        with self._lock:
            return float(self._t[-1] - self.offset_s) if self._t.size else float("-inf")

    def frames(self, now_host: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frames of the latest trial whose mocap time has passed by host time ``now_host``."""
        with self._lock:
            ready = self._t <= now_host + self.offset_s
            n = int(np.count_nonzero(ready))
            return np.arange(self._frame0, self._frame0 + n), self._t[:n].copy(), self._x[:n].copy()

    def latest_x(self, now_host: float) -> tuple[float, float, float] | None:
        """``(host time s, x cm as filmed, true x cm)`` of the latest frame taken by host time ``now_host``;
        None before any.

        Between trials too: after the latest trial's frames (its post-roll), the camera goes on filming the
        robot at rest on the same frame grid (:attr:`rest_source`, with the camera's noise), so a host can
        watch it settle before it arms the next trial.
        """
        with self._lock:
            t = self._t
            off = self.offset_s
            n = int(np.count_nonzero(t <= now_host + off))
            source, period = self.rest_source, self._period
            if n < t.size or source is None or not period > 0:
                if n == 0:
                    return None
                i = n - 1
                return float(t[i] - off), float(self._x[i]), float(self._true[i])
            k = math.floor((now_host + off - t[-1]) / period + 1e-9)
            if k <= 0:
                return float(t[-1] - off), float(self._x[-1]), float(self._true[-1])
            t_host = float(t[-1] - off + k * period)
            sigma, seed, key = self.rest_noise_cm, self.rest_seed, self._key
        true = float(source(t_host))  # outside the lock: it asks the device
        # the k-th frame after the latest trial's: its noise from the seed, that trial and k (not from a count of the
        # frames published, which depends on when the host armed)
        return t_host, true + float(noise(seed, key, NOISE_REST, sigma, 1, index=k)[0]), true

    def revise(self, after_host: float, true_at: Callable[[np.ndarray], np.ndarray]) -> None:
        """The robot's true displacement changed after host time ``after_host`` (a trial ended early): the
        latest frames after it show ``true_at(host times)`` (cm), with the noise they had."""
        with self._lock:
            self._x, self._true = _revised(self._t - self.offset_s, self._x, self._true, after_host, true_at)
            if self.record is not None:
                knot0, per_host = self._record_clock
                rec = self.record
                x, true = _revised(knot0 + rec["t"] * per_host, rec["x"], rec["true"], after_host, true_at)
                self.record = {"t": rec["t"], "x": x, "true": true}

    def pose_frames(self, now_host: float) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]] | None:
        """(frame numbers, mocap times s, pose arrays as given to :meth:`publish`) of the latest trial's frames
        whose time has passed by host time ``now_host``; None when the robot is not planar."""
        with self._lock:
            if self._pose is None:
                return None
            n = int(np.count_nonzero(self._t <= now_host + self.offset_s))
            return (
                np.arange(self._frame0, self._frame0 + n),
                self._t[:n].copy(),
                {k: v[:n].copy() for k, v in self._pose.items()},
            )

    def freeze_pose_after(self, t_host: float) -> None:
        """The robot stopped at host time ``t_host`` (a trial ended early): later frames show it there."""
        with self._lock:
            if self._pose is None or not self._t.size:
                return
            i = max(int(np.searchsorted(self._t, t_host + self.offset_s, side="right")) - 1, 0)
            for v in self._pose.values():
                v[i + 1 :] = v[i]

    def latest_pose(self, now_host: float, at_or_after: float | None = None):
        """``(host time s, x cm, y cm, heading rad, feet (4, 2) cm, truth)`` of the latest frame taken by
        ``now_host`` (``truth``: ``(x, y, heading, feet)`` without the camera's noise); None before any.  With
        ``at_or_after`` (host s), the first frame taken at or after it instead (None until it is taken): the same
        frame however late the host asks."""
        with self._lock:
            if self._pose is None or not self._t.size:
                return None
            n = int(np.count_nonzero(self._t <= now_host + self.offset_s))
            if at_or_after is not None:
                i = int(np.searchsorted(self._t, at_or_after + self.offset_s - 1e-9))
                if i >= n:
                    return None
                n = i + 1
            if n == 0:
                return None
            i = n - 1
            p = self._pose
            truth = (
                float(p["true_x"][i]),
                float(p["true_y"][i]),
                float(p["true_heading"][i]),
                p["true_feet"][i].copy(),
            )
            return (
                float(self._t[i] - self.offset_s),
                float(p["x"][i]),
                float(p["y"][i]),
                float(p["heading"][i]),
                p["feet"][i].copy(),
                truth,
            )


@dataclass
class Trial:
    start_host: float
    knot_host: np.ndarray  # host time of each knot
    out_host: np.ndarray  # host time of each output update
    out_codes: np.ndarray
    feet_events: list[tuple[int, int]]
    next_foot: int = 0
    started_sent: bool = False
    end_host: float = 0.0


@dataclass(frozen=True)
class RobotRecord:
    """Where the simulated robot is between its trials (host times): the dynamics' ``state`` after its latest
    run, resting since ``free_host`` (-inf: never played); for the latest trial, the record ``before`` it,
    its knot 0 ``start_host``, its run (``t_host``, ``x`` cm and ``volts`` kV at each output slot of ``dt``
    device s) and the rest it started after (``rest_s``, device s)."""

    state: object
    free_host: float = -math.inf
    before: RobotRecord | None = None
    start_host: float = math.nan
    t_host: np.ndarray | None = None
    x: np.ndarray | None = None
    volts: np.ndarray | None = None
    rest_s: float = math.inf
    dt: float = 0.0


@dataclass
class SimDevice:
    """The device state machine.  Feed bytes with :meth:`receive`, advance time with :meth:`poll`,
    collect bytes to send with :meth:`take_output`."""

    config: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        c = self.config
        self._hand_rng = np.random.default_rng([c.seed, 0x4A4D])  # the hand's error (place)
        #: Trials prepared (ARM accepted) so far: trial n's camera noise is drawn from (seed, n) (:func:`noise`).
        self.trials_prepared = 0
        self._placements = 0  # the robot put down by hand, or filmed at rest before any trial (its frame's noise)
        #: Lab time the host has waited on purpose since the robot's latest trial ended, device s (:meth:`lab_rest`).
        self.lab_rest_s = 0.0
        self.mocap = MocapStream()
        #: The plant parameters, and the robot's dynamics (host_ilc.robot.dynamics): what plays every trial.
        self.params, self.dynamics = simulated_robot(c.plant, c.robot, c.seed)
        if c.amp_rc_hz > 0 or c.amp_lag_ms > 0:
            self.dynamics = WithAmplifier(self.dynamics, Amplifier(c.amp_rc_hz, c.amp_lag_ms / 1000.0))
        self._robot = RobotRecord(self.dynamics.initial_state())
        self.mocap.rest_source = self.rest_displacement
        self.mocap.rest_noise_cm = c.mocap_noise_cm
        self.mocap.rest_seed = c.seed
        self.boot_count = 0
        self.rx_errors = 0
        self._out = bytearray()
        #: The planar robot's true pose (x cm, y cm, heading rad): it stays where it is through resets.
        self.pose = tuple(float(v) for v in self.config.start_pose)
        self._track: dict | None = None  # the latest trial's planar motion at its frames (true, host times)
        self.boot(0.0, BootReason.POWER_ON)
        self._publish_rest(0.0)

    # ------------------------------------------------------------ clock
    def device_us(self, now: float) -> int:
        """Device clock (µs, uint32, 4 µs resolution like ``micros()``) at host time ``now``."""
        us = self.config.clock_offset_us + (now - self.boot_host) * self.config.rate * US
        return (int(math.floor(us)) & ~3) % WRAP

    def host_time_of(self, device_us: int, now: float) -> float:
        """Host time at which the device clock reads ``device_us`` (the occurrence nearest ``now``)."""
        delta = (device_us - self.device_us(now)) % WRAP
        if delta >= WRAP // 2:
            delta -= WRAP
        return now + delta / (self.config.rate * US)

    # ------------------------------------------------------------ lab time
    def lab_rest(self, host_s: float) -> None:
        """The host waits ``host_s`` host seconds on purpose (``--rest``, a settle poll): between trials the robot
        rests that long more in lab time (speed × as many device s).  During a trial it changes nothing."""
        if self.trial is None and self._robot.free_host > -math.inf and host_s > 0:
            self.lab_rest_s += float(host_s) * self.config.rate

    def lab_time(self, now: float) -> float:
        """The host time at which the camera films the robot now in lab time (see the module's docstring): between
        trials, the latest trial's end plus :attr:`SimConfig.gap_s` and the host's deliberate waits since (in host
        s); the host's clock ``now`` while a trial is armed or playing, or before the robot's first trial (it has
        rested for ever then)."""
        rec = self._robot
        if self.trial is not None or rec.free_host == -math.inf or not self.config.lab_time:
            return now
        return rec.free_host + (self.config.gap_s + self.lab_rest_s) / self.config.rate

    def _lab_rest_s(self, record: RobotRecord, start: float) -> float:
        """Device seconds the robot of ``record`` rests before a trial whose knot 0 is at host time ``start``, in lab
        time (inf: it never played); without lab time (:attr:`SimConfig.lab_time`), on the host's clock."""
        if record.free_host == -math.inf:
            return math.inf
        if not self.config.lab_time:
            return self._rest_s(record, start)
        return self.config.gap_s + self.lab_rest_s

    # ------------------------------------------------------------ life cycle
    def boot(self, now: float, reason: BootReason) -> None:
        """Reset: safe outputs, everything forgotten; HELLO after the bootloader delay.  (The robot is not the
        UNO: a trial cut short by the reset leaves it where the voltage dropped, its creep as it was.)"""
        trial = getattr(self, "trial", None)
        if trial is not None:
            self._robot_stopped(now, trial)
        self.boot_host = now
        self.boot_reason = BootReason(reason)
        self.boot_count += 1
        self.state = DeviceState.IDLE
        self.lut_state = LutState.EMPTY
        self.lut = np.zeros(0, dtype=np.uint16)
        self.lut_expected_crc = 0
        #: a LUT_BEGIN naming the verified table arrived since it was verified: its chunks may be checked
        #: against it (without one, a chunk belongs to an upload whose BEGIN was lost, and is refused)
        self._begun_again = False
        self.lut_received = np.zeros(0, dtype=bool)
        self._crc_run = (0, 0)
        self.feet_events: list[tuple[int, int]] = []
        self.feet_expected = 0
        self.feet_loaded = False
        self._feet_begun = False
        self.trial: Trial | None = None
        self.output_code = 0
        self.feet = 0
        self.last_host_frame = now
        self.busy_until = now
        self.event_seq = 0
        self._last_request: tuple[int, int, bytes] | None = None
        self._reply = bytearray()
        self._decoder = FrameDecoder()
        self._pending = bytearray()  # bytes received while the main loop was busy
        self._hello_due = now + self.config.boot_s
        self.output_log: list[tuple[float, int, int]] = [(now, 0, 0)]

    def _set_outputs(self, now: float, code: int, feet: int) -> None:
        code = min(int(code), self.config.vmax_code)  # the device's own clamp
        feet &= FEET_MASK
        if (code, feet) != (self.output_code, self.feet):
            self.output_code, self.feet = code, feet
            self.output_log.append((now, code, feet))

    def safe(self, now: float) -> None:
        self._set_outputs(now, 0, 0)

    # ------------------------------------------------------------ I/O
    def take_output(self) -> bytes:
        data = bytes(self._out)
        self._out.clear()
        return data

    def _send(self, name: str, now: float, seq: int, **values) -> bytes:
        frame = encode(name, seq, self.device_us(now), **values)
        self._out += frame
        self._reply += frame
        return frame

    def _event(self, name: str, now: float, **values) -> None:
        self.event_seq = (self.event_seq + 1) & 0xFF
        self._out += encode(name, self.event_seq, self.device_us(now), **values)

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host arriving at host time ``now``."""
        self.poll(now)
        if now < self.busy_until:
            # the main loop is busy (e.g. verifying a table): bytes pile up in the 64-byte RX buffer
            room = self.config.rx_buffer - len(self._pending)
            if len(data) > room:
                self.rx_errors += 1
            self._pending += data[: max(room, 0)]
            return
        pending = bytes(self._pending)
        self._pending.clear()
        for item in self._decoder.feed(pending + data):
            self._handle(item, now)

    def poll(self, now: float) -> None:
        """Advance the device to host time ``now``: HELLO after boot, trial start, feet, end, host silence."""
        if self._hello_due is not None and now >= self._hello_due:
            self._hello_due = None
            self._send_hello(self.boot_host + self.config.boot_s, 0)
        if now >= self.busy_until and self._pending:
            pending = bytes(self._pending)
            self._pending.clear()
            for item in self._decoder.feed(pending):
                self._handle(item, now)
        trial = self.trial
        if trial is None:
            return
        silence = self.config.host_silence_s
        # judged in host seconds: the host runs in real time whatever the speed factor
        silent_since = self.last_host_frame + silence if silence > 0 else None
        if (
            self.state == DeviceState.ARMED
            and silent_since is not None
            and now > silent_since
            and silent_since < trial.start_host
        ):
            self._finish(silent_since, DoneReason.HOST_SILENT)  # never starts: the host is gone
            return
        if self.state == DeviceState.ARMED and now >= trial.start_host:
            self.state = DeviceState.RUNNING
            trial.started_sent = True
            self._event("TRIAL_STARTED", trial.start_host, start_us=self.device_us(trial.start_host))
        if self.state != DeviceState.RUNNING:
            return
        while trial.next_foot < len(trial.feet_events):
            sample, state = trial.feet_events[trial.next_foot]
            t_foot = trial.knot_host[min(sample, trial.knot_host.size - 1)]
            if t_foot > now:
                break
            trial.next_foot += 1
            self._set_outputs(t_foot, self.output_code, state)
            self._event("FOOT", t_foot, sample=sample, state=state)
        # the earlier of the two ends wins: a device thread that polls late (a loaded host) must not turn a trial
        # that completed before the silence limit into a HOST_SILENT one (the firmware judges both as they come)
        if silent_since is not None and now > silent_since and silent_since < trial.end_host:
            self._finish(max(silent_since, trial.start_host), DoneReason.HOST_SILENT)
            return
        if now >= trial.end_host:
            self._finish(trial.end_host, DoneReason.COMPLETE)
            return
        idx = int(np.searchsorted(trial.out_host, now, side="right")) - 1
        self._set_outputs(now, int(trial.out_codes[max(idx, 0)]), self.feet)

    def _finish(self, when: float, reason: DoneReason) -> None:
        trial = self.trial
        assert trial is not None
        played = int(np.searchsorted(trial.knot_host, when, side="right")) if trial.started_sent else 0
        self.safe(when)
        self._robot_stopped(when, trial)
        self._stop_robot(when, trial)
        self.state = DeviceState.READY if self.lut_state == LutState.VERIFIED else DeviceState.IDLE
        self.trial = None
        self._event("TRIAL_DONE", when, reason=int(reason), samples=played, overruns=0, worst_latency_us=0)

    # ------------------------------------------------------------ requests
    def _handle(self, item: bytes | BadFrame, now: float) -> None:
        if isinstance(item, BadFrame):
            self.rx_errors += 1
            self._send("ERROR", now, 0, ref_type=0, code=int(item.code), detail=0)
            return
        try:
            frame = decode(item, direction="host")
        except ProtocolError as exc:
            self.rx_errors += 1
            self._send("ERROR", now, item[1] if len(item) > 1 else 0, ref_type=item[0], code=int(exc.code), detail=0)
            return
        self.last_host_frame = now
        key = (frame.message.id, frame.seq)
        if self._last_request is not None and self._last_request[:2] == key and frame.name not in ("PING",):
            self._out += self._last_request[2]  # a retry: same reply, not executed twice
            return
        self._reply = bytearray()
        handler = getattr(self, "_on_" + frame.name.lower())
        handler(frame, now)
        self._last_request = (key[0], key[1], bytes(self._reply))  # the reply only, never events

    def _ack(self, frame: Frame, now: float, value: int = 0) -> None:
        self._send("ACK", now, frame.seq, ref_type=frame.message.id, value=value)

    def _error(self, frame: Frame, now: float, code: ErrorCode, detail: int = 0) -> None:
        self._send("ERROR", now, frame.seq, ref_type=frame.message.id, code=int(code), detail=detail & 0xFFFF)

    def _busy(self) -> bool:
        return self.state in (DeviceState.ARMED, DeviceState.RUNNING)

    def _send_hello(self, now: float, seq: int) -> None:
        major, minor, patch = version_info()
        c = self.config
        self._send(
            "HELLO",
            now,
            seq,
            protocol=PROTOCOL_VERSION,
            fw_major=major,
            fw_minor=minor,
            fw_patch=patch,
            spec_hash=SPEC_HASH,
            config_hash=c.config_hash,
            lut_capacity=c.lut_capacity,
            feet_capacity=c.feet_capacity,
            knot_rate_hz=c.knot_rate_hz,
            output_rate_hz=c.output_rate_hz,
            vmax_code=c.vmax_code,
            resolution_bits=c.resolution_bits,
            uv_per_code=int(round(c.kv_per_code * 1e9)),
            boot_reason=int(self.boot_reason),
        )

    def _on_info_req(self, frame: Frame, now: float) -> None:
        self._send_hello(now, frame.seq)

    def _on_ping(self, frame: Frame, now: float) -> None:
        self._send("PONG", now, frame.seq, token=frame["token"])

    def _on_heartbeat(self, frame: Frame, now: float) -> None:
        self._ack(frame, now)

    def _on_status_req(self, frame: Frame, now: float) -> None:
        self._send(
            "STATUS",
            now,
            frame.seq,
            state=int(self.state),
            lut_state=int(self.lut_state),
            lut_length=int(self.lut.size),
            feet_count=len(self.feet_events),
            output_code=self.output_code,
            feet=self.feet,
            rx_errors=self.rx_errors & 0xFFFF,
        )

    def _on_abort(self, frame: Frame, now: float) -> None:
        if self.trial is not None:
            self._ack(frame, now)
            self._finish(now, DoneReason.ABORTED)
            return
        self.safe(now)
        self._ack(frame, now)

    def _on_lut_begin(self, frame: Frame, now: float) -> None:
        if self._busy():
            return self._error(frame, now, ErrorCode.BUSY)
        length = frame["length"]
        if length > self.config.lut_capacity or length < 2:
            return self._error(frame, now, ErrorCode.TOO_LARGE, self.config.lut_capacity)
        if self.lut_state != LutState.EMPTY and (length, frame["crc32"]) == (self.lut.size, self.lut_expected_crc):
            # the same table again (a resent BEGIN, or an identical upload): keep what is there
            self._begun_again = True
            return self._ack(frame, now, length)
        self._begun_again = False
        self._crc_run = (0, 0)  # (next index, CRC-32 so far) while chunks arrive in order
        self.lut = np.zeros(length, dtype=np.uint16)
        self.lut_received = np.zeros(length, dtype=bool)
        self.lut_expected_crc = frame["crc32"]
        self.lut_state = LutState.LOADING
        self.state = DeviceState.LOADING
        self._ack(frame, now, length)

    def _on_lut_chunk(self, frame: Frame, now: float) -> None:
        if self._busy():
            return self._error(frame, now, ErrorCode.BUSY)
        if self.lut_state == LutState.EMPTY or (self.lut_state == LutState.VERIFIED and not self._begun_again):
            return self._error(frame, now, ErrorCode.OUT_OF_ORDER)  # no LUT_BEGIN for the table this belongs to
        offset = frame["offset"]
        codes = [r[0] for r in frame.tail]
        if offset + len(codes) > self.lut.size:
            return self._error(frame, now, ErrorCode.PAST_END, self.lut.size)
        for i, code in enumerate(codes):
            if code > self.config.vmax_code:
                # refuse the whole table: a value above Vmax means the host is wrong
                self.lut_state = LutState.EMPTY
                self.state = DeviceState.IDLE
                return self._error(frame, now, ErrorCode.OVER_VMAX, offset + i)
        if self.lut_state == LutState.VERIFIED:
            if np.array_equal(self.lut[offset : offset + len(codes)], codes):
                return self._ack(frame, now, offset + len(codes))  # identical to the verified table: nothing to do
            return self._error(frame, now, ErrorCode.OUT_OF_ORDER)
        self.lut[offset : offset + len(codes)] = codes
        self.lut_received[offset : offset + len(codes)] = True
        nxt, crc = self._crc_run
        if offset == nxt:  # in order: the CRC is computed as the chunks arrive, so COMMIT costs nothing
            self._crc_run = (
                nxt + len(codes),
                zlib.crc32(self.lut[offset : offset + len(codes)].astype("<u2").tobytes(), crc),
            )
        elif offset < nxt:
            self._crc_run = (-1, 0)  # a resent chunk: verify the whole table at COMMIT
        self._ack(frame, now, offset + len(codes))

    def _on_lut_commit(self, frame: Frame, now: float) -> None:
        if self._busy():
            return self._error(frame, now, ErrorCode.BUSY)
        if self.lut_state == LutState.EMPTY:
            return self._error(frame, now, ErrorCode.OUT_OF_ORDER)
        if (frame["length"], frame["crc32"]) != (self.lut.size, self.lut_expected_crc):
            return self._error(frame, now, ErrorCode.WRONG_TABLE, self.lut.size)  # not the table it received
        if self.lut_state == LutState.VERIFIED:
            self._begun_again = False
            return self._ack(frame, now, self.lut.size)  # a resent COMMIT, or the same table uploaded again
        missing = np.flatnonzero(~self.lut_received)
        if missing.size:
            return self._error(frame, now, ErrorCode.INCOMPLETE, int(missing[0]))
        nxt, crc = self._crc_run
        if nxt != self.lut.size:
            self.busy_until = now + self.config.commit_busy_s / self.config.speed
            crc = zlib.crc32(self.lut.astype("<u2").tobytes())
        if crc != self.lut_expected_crc:
            self.lut_state = LutState.EMPTY
            self.state = DeviceState.IDLE
            return self._error(frame, self.busy_until, ErrorCode.CRC_MISMATCH)
        self.lut_state = LutState.VERIFIED
        self.state = DeviceState.READY
        self._ack(frame, self.busy_until, self.lut.size)

    def _on_feet_begin(self, frame: Frame, now: float) -> None:
        if self._busy():
            return self._error(frame, now, ErrorCode.BUSY)
        count = frame["count"]
        if count > self.config.feet_capacity:
            return self._error(frame, now, ErrorCode.TOO_LARGE, self.config.feet_capacity)
        self.feet_events = []
        self.feet_expected = count
        self.feet_loaded = count == 0
        self._feet_begun = True
        self._ack(frame, now, 0)

    def _on_feet_chunk(self, frame: Frame, now: float) -> None:
        if self._busy():
            return self._error(frame, now, ErrorCode.BUSY)
        if not self._feet_begun or self.feet_loaded or frame["offset"] != len(self.feet_events):
            return self._error(frame, now, ErrorCode.OUT_OF_ORDER, len(self.feet_events))
        events = [(int(s), int(st)) for s, st in frame.tail]
        if len(self.feet_events) + len(events) > self.feet_expected:
            return self._error(frame, now, ErrorCode.PAST_END, self.feet_expected)
        last = self.feet_events[-1][0] if self.feet_events else -1
        for i, (sample, state) in enumerate(events):
            if sample <= last or state & ~FEET_MASK:
                return self._error(frame, now, ErrorCode.BAD_FEET, frame["offset"] + i)
            last = sample
        self.feet_events += events
        self.feet_loaded = len(self.feet_events) == self.feet_expected
        self._ack(frame, now, len(self.feet_events))

    def _on_arm(self, frame: Frame, now: float) -> None:
        if self._busy():
            return self._error(frame, now, ErrorCode.BUSY)
        if self.lut_state != LutState.VERIFIED:
            return self._error(frame, now, ErrorCode.NOT_READY, 0)
        if (frame["length"], frame["crc32"]) != (self.lut.size, self.lut_expected_crc):
            return self._error(frame, now, ErrorCode.WRONG_TABLE, self.lut.size)  # it holds another table
        if self.feet_expected and not self.feet_loaded:
            return self._error(frame, now, ErrorCode.NOT_READY, 1)
        if any(s >= self.lut.size for s, _ in self.feet_events):
            return self._error(frame, now, ErrorCode.BAD_FEET, self.lut.size)
        start = self.host_time_of(frame["start_us"], now)
        if start < now or start - now > self.config.max_arm_ahead_s / self.config.speed:
            return self._error(frame, now, ErrorCode.START_IN_PAST)
        self.trial = self._prepare(start, armed=now)
        self.state = DeviceState.ARMED
        self._ack(frame, now, self.lut.size)

    def _prepare(self, start: float, armed: float | None = None) -> Trial:
        """Interpolate the knots to the output rate and run the robot for the whole trial (and its post-roll);
        the camera's frames from host time ``armed`` (ARM accepted; ``start`` by default) to the post-roll's end."""
        c = self.config
        per_host = 1.0 / c.rate  # host seconds per device second
        knots = self.lut.astype(float)
        n_knots = knots.size
        t_knot = np.arange(n_knots) / c.knot_rate_hz
        t_end = t_knot[-1]
        t_out = np.arange(int(np.floor(t_end * c.output_rate_hz + 1e-9)) + 1) / c.output_rate_hz
        if t_end - t_out[-1] > 1e-12:
            t_out = np.append(t_out, t_end)  # the last knot is always played
        codes = np.minimum(slot_codes(self.lut, c.output_rate_hz, c.knot_rate_hz, t_out, t_knot), c.vmax_code)
        # the robot (and the camera) go on after the last knot: the post-roll at 0 V
        dt = 1.0 / c.output_rate_hz
        post = np.arange(1, int(round(MOCAP_POST_ROLL_S * c.output_rate_hz)) + 1) / c.output_rate_hz
        t_robot = np.concatenate([t_out, t_out[-1] + post])
        volts = np.concatenate([codes, np.zeros(post.size, dtype=int)]) * c.kv_per_code
        before = self._robot
        before = RobotRecord(before.state, before.free_host)
        rest_s = self._lab_rest_s(before, start)  # lab time: not the host's clock (see the module's docstring)
        self.lab_rest_s = 0.0
        n = self.trials_prepared
        self.trials_prepared += 1
        x, state = self._play(volts, dt, rest_s, before.state)
        self._robot = RobotRecord(
            state,
            start + (t_robot[-1] + dt) * per_host,
            before,
            start,
            start + t_robot * per_host,
            x,
            volts,
            rest_s,
            dt,
        )
        frame_dt = 1.0 / c.mocap_rate_hz
        sigma = c.mocap_noise_cm
        t_mocap = np.arange(0.0, t_robot[-1] + 1e-12, frame_dt)
        true_x = np.interp(t_mocap, t_robot, x)
        self.mocap.truth_at_knots = np.interp(t_knot, t_robot, x)
        x_frames = true_x + noise(c.seed, n, NOISE_X, sigma, true_x.size)
        # the planar robot: the feet the firmware switches at their knots, off after the last knot
        masks = masks_at(t_robot.size, self.feet_events, c.output_rate_hz / c.knot_rate_hz)
        masks[t_out.size :] = 0
        track = integrate(x, masks, c.planar, self.pose)
        pose = self._frames_of(track, t_robot, t_mocap, draws(c.seed, n, NOISE_POSE))
        self._track = {"t_host": start + t_mocap * per_host, **{k[5:]: v for k, v in pose.items() if k[:5] == "true_"}}
        # the pre-roll, the robot resting on the camera's frame grid before knot 0: the stream's from the moment the
        # trial was armed; the record's MOCAP_PRE_ROLL_S of it, whenever that was.  Frame -j's noise is the j-th
        # draw, so that a longer pre-roll only adds earlier frames.
        n_rec = int(np.floor(min(MOCAP_PRE_ROLL_S, rest_s) / frame_dt + 1e-9))
        n_host = int(np.floor((start - (start if armed is None else armed)) * c.rate / frame_dt + 1e-9))
        n_pre = max(n_rec, n_host)
        t_pre = -frame_dt * np.arange(n_pre, 0, -1)
        # (the record's frames on their own: a rest path may be integrated in one pass from its first time)
        pre_true = np.concatenate(
            [self._rest_path(before, rest_s + t) if t.size else np.zeros(0) for t in np.split(t_pre, [n_pre - n_rec])]
        )
        pre_x = pre_true + noise(c.seed, n, NOISE_X_PRE, sigma, n_pre)[::-1]
        pre = slice(n_pre - n_rec, None)
        record = {
            "t": np.concatenate([t_pre[pre], t_mocap]),
            "x": np.concatenate([pre_x[pre], x_frames]),
            "true": np.concatenate([pre_true[pre], true_x]),
        }
        host = slice(n_pre - n_host, None)
        t_pre, pre_true, pre_x = t_pre[host], pre_true[host], pre_x[host]
        if n_host:
            track_pre = integrate(
                np.append(pre_true, pre_true[-1]), np.zeros(n_host + 1, dtype=int), c.planar, self.pose
            )
            t_track = np.append(t_pre, 0.0)
            pose_pre = self._frames_of(track_pre, t_track, t_pre, draws(c.seed, n, NOISE_POSE_PRE))
            pose = {k: np.concatenate([pose_pre[k], v]) for k, v in pose.items()}
            true_x = np.concatenate([pre_true, true_x])
            x_frames = np.concatenate([pre_x, x_frames])
        t_frames = start + np.concatenate([t_pre, t_mocap]) * per_host
        self.mocap.publish(
            t_frames,
            x_frames,
            start,
            c.mocap_offset_s,
            pose=pose,
            true_x=true_x,
            period_s=frame_dt * per_host,
            key=n,
            record=record,
            record_clock=(start, per_host),
            last_knot_host=start + t_knot[-1] * per_host,
        )
        return Trial(
            start_host=start,
            knot_host=start + t_knot * per_host,
            out_host=start + t_out * per_host,
            out_codes=codes,
            feet_events=list(self.feet_events),
            end_host=start + t_out[-1] * per_host,
        )

    # ------------------------------------------------------------ the robot's dynamics
    def _play(self, volts: np.ndarray, dt: float, rest_s: float, state: object) -> tuple[np.ndarray, object]:
        x, state = self.dynamics.trial(volts, dt, rest_s, state)
        x = np.asarray(x, dtype=float)
        if x.shape != volts.shape:
            raise DynamicsError(
                f"the robot {type(self.dynamics).__name__}.trial returned {x.shape[0] if x.ndim else 0} "
                f"displacements for {volts.size} output slots; it must give one per slot"
            )
        return x, state

    def _rest_s(self, record: RobotRecord, now: float) -> float:
        """Device seconds the robot of ``record`` has rested by host time ``now`` (inf: it never played)."""
        if record.free_host == -math.inf:
            return math.inf
        return max((now - record.free_host) * self.config.rate, 0.0)

    def _rest_path(self, record: RobotRecord, rest_s: np.ndarray) -> np.ndarray:
        """The robot's true displacement (cm) after resting ``rest_s`` (device s, increasing) from ``record``."""
        rest_s = np.maximum(np.asarray(rest_s, dtype=float), 0.0)
        path = getattr(self.dynamics, "rest_path", None)  # SimRobot's: one pass
        if path is not None:
            return np.asarray(path(record.state, rest_s), dtype=float)
        return np.array([float(self.dynamics.rest_displacement(record.state, float(r))) for r in rest_s])

    def rest_displacement(self, now: float) -> float:
        """The robot's true displacement (cm) at host time ``now``: resting between trials (its dynamics'
        ``rest_displacement``), or during the latest trial's run, where that run has it."""
        rec = self._robot
        if rec.t_host is not None and now < rec.free_host:
            if now >= rec.start_host:
                return float(np.interp(now, rec.t_host, rec.x))
            rec = rec.before
        return float(self.dynamics.rest_displacement(rec.state, self._rest_s(rec, now)))

    def _robot_stopped(self, when: float, trial: Trial) -> None:
        """A trial ended at host time ``when``: the robot played only what it was given until then."""
        rec = self._robot
        if rec.before is None or rec.t_host is None or rec.start_host != trial.start_host:
            return
        if not trial.started_sent or when <= rec.start_host:
            self._robot = rec.before  # it never played: it rests on as before
            return
        if when >= trial.end_host - 1e-9:
            return  # complete
        played = int(np.searchsorted(rec.t_host, when, side="right"))  # slots begun by then keep their voltage
        volts = rec.volts.copy()
        volts[played:] = 0.0
        x, state = self._play(volts, rec.dt, rec.rest_s, rec.before.state)
        self._robot = RobotRecord(
            state, rec.free_host, rec.before, rec.start_host, rec.t_host, x, volts, rec.rest_s, rec.dt
        )
        # the camera's frames after it, and the displacement at the knots: the robot as it was stopped
        rate = self.config.rate
        rel = (rec.t_host - rec.start_host) * rate  # device s after knot 0 of each slot
        truth = self.mocap.truth_at_knots
        if truth is not None:
            self.mocap.truth_at_knots = np.interp(np.arange(truth.size) / self.config.knot_rate_hz, rel, x)
        self.mocap.revise(when, lambda t_host: np.interp((t_host - rec.start_host) * rate, rel, x))

    # ------------------------------------------------------------ the planar robot
    def _frames_of(self, track, t_robot: np.ndarray, t_frames: np.ndarray, rng: np.random.Generator) -> dict:
        """The planar motion at the camera's frames: true and as filmed (the camera's noise on every marker,
        drawn from ``rng``: :func:`draws` of the trial)."""
        true = {
            "x": np.interp(t_frames, t_robot, track.x),
            "y": np.interp(t_frames, t_robot, track.y),
            "heading": np.interp(t_frames, t_robot, track.heading),
            "feet": np.stack(
                [np.stack([np.interp(t_frames, t_robot, track.feet[:, f, a]) for a in (0, 1)], -1) for f in range(4)],
                1,
            ),
        }
        out = {"true_" + k: v for k, v in true.items()}
        sigma = self.config.mocap_noise_cm
        noise = (lambda shape: sigma * rng.standard_normal(shape)) if sigma > 0 else (lambda shape: 0.0)
        out["x"] = true["x"] + noise(t_frames.shape)
        out["y"] = true["y"] + noise(t_frames.shape)
        # the heading of a rigid body whose markers sit at the feet' radius
        out["heading"] = true["heading"] + noise(t_frames.shape) / self.config.planar.radius_cm
        out["feet"] = true["feet"] + noise(true["feet"].shape)
        return out

    def _publish_rest(self, now: float) -> None:
        """The camera sees the robot at rest (before any trial; after a reset it keeps its last frames): one frame
        at host time ``now``, its noise drawn from the seed and the count of such frames, then the rest frames."""
        c = self.config
        t_frames = np.zeros(1)
        t_robot = np.array([0.0, 1.0])
        x = float(self.dynamics.rest_displacement(self._robot.state, math.inf))
        track = integrate(np.full(2, x), np.zeros(2, dtype=int), c.planar, self.pose)
        pose = self._frames_of(track, t_robot, t_frames, draws(c.seed, self._placements, NOISE_REST_POSE))
        self._placements += 1
        self._track = None
        self.mocap.publish(
            now + t_frames,
            np.full(t_frames.size, x),
            None,
            c.mocap_offset_s,
            pose=pose,
            period_s=1.0 / c.mocap_rate_hz,
            key=self.trials_prepared,
        )

    def place(self, now: float, x: float, y: float, heading: float) -> tuple[float, float, float]:
        """A hand puts the planar robot down at centre ``(x, y)`` cm, heading ``heading`` rad, with the hand's
        error (:attr:`SimConfig.hand_sigma`); the camera films it there from host time ``now``.  Returns the true
        pose.  Only between trials: a trial armed or playing raises :class:`RuntimeError` (hands off a robot at
        high voltage; abort it first)."""
        if self.trial is not None:
            raise RuntimeError(
                "the simulated robot has a trial armed or playing: a hand must not touch it; abort it first"
            )
        self.pose = by_hand((x, y, heading), self._hand_rng, *self.config.hand_sigma)
        self._publish_rest(now)
        return self.pose

    def _stop_robot(self, when: float, trial: Trial) -> None:
        """The trial ended at host time ``when``: the robot's pose from then on (feet off: it stays there)."""
        track = self._track
        if track is None:
            return
        if when >= trial.end_host - 1e-9:
            i = -1  # complete: where the post-roll leaves it (the feet are off then; it does not move)
        else:  # ended early: the feet let go, the robot stops where it was
            i = max(int(np.searchsorted(track["t_host"], when, side="right")) - 1, 0)
            self.mocap.freeze_pose_after(when)
        self.pose = (float(track["x"][i]), float(track["y"][i]), float(track["heading"][i]))

    # ------------------------------------------------------------ introspection
    def outputs(self) -> tuple[int, int]:
        """(output code, feet bitmask) being written now."""
        return self.output_code, self.feet
