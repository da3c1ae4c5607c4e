"""pyserial URL handler for ``sim://``: the simulated device as a serial port.

``serial.serial_for_url("sim://?clock_ppm=1300&latency_ms=4")`` (after
``import host_ilc.device.link``, which registers this handler) returns a port whose
other end is a :class:`~host_ilc.device.simdevice.device.SimDevice`.  Options:

=================  =======================================================
``clock_ppm``      device clock error in ppm (default 0)
``clock_offset_us`` device clock reading at open (default 0)
``speed``          device time runs this many times faster (default 1)
``latency_ms``     base one-way latency (default 0)
``jitter_ms``      mean of the exponential jitter added per write (default 0)
``corrupt``        probability that a byte gets one bit flipped (default 0)
``drop``           probability that a byte is lost (default 0)
``reset_on_open``  1: the board resets when the port opens, like an UNO (default 1)
``boot_ms``        bootloader delay before HELLO after a reset (default 0)
``host_silence_s`` abort a running trial after this much host silence (default 2)
``mocap_noise_cm`` motion-capture noise, standard deviation (default 0)
``mocap_rate_hz``  motion-capture frame rate (default 120)
``mocap_offset_s`` motion-capture clock minus host clock (default 0)
``seed``           random seed (default 0): the camera's noise of trial n is drawn from (seed, n), so a
                   seeded run is the same run whatever the host's load
``gap_s``          lab time (device s) the host's own work between two trials takes: the robot rests
                   this long before each trial, plus the host's deliberate waits (``--rest``, the
                   settle wait), never the host's clock (default 1)
``natnet``         ``HOST:PORT``: stream the motion capture as NatNet frames, as Motive does
                   (:mod:`.natnet_tx`; default: none)
``amp_rc_hz``      the analogue chain after the output, outside host-ilc's model: the PWM's RC
                   low-pass corner, Hz (default 0: none; README's wiring: 16)
``amp_lag_ms``     and the HV amplifier's first-order lag, ms (default 0: none)
``plant``          robot preset or plant TOML path (default ``default``); a robot file (a TOML with a
                   ``[dynamics]`` table, ``examples/robots/``) also selects its dynamics
``robot``          the simulated robot's dynamics (``docs/robots.md``): ``module:Class`` (an importable
                   class, called as ``Class(params=..., seed=...)``) or a robot file's path, e.g.
                   ``robot=examples/robots/hysteresis.toml`` (default: the plant file's ``[dynamics]``
                   if it has one, else host-ilc's own model, from rest every trial)
``config``         robot configuration TOML: the device takes its capabilities, Vmax, host
                   silence and config hash from it, as firmware generated from it would
``slip``           the planar robot (host_ilc.robot.planar, docs/crawling.md): fraction of grip
                   each foot loses, ``a,b,c,d`` for feet 1-4 (default 0.05,0.05,0.3,0.05)
``heading_bias_deg`` every step's direction turned by this, degrees CCW (default 6)
``yaw_deg_per_cm`` the body turns by this per cm it travels, degrees CCW (default 1.5)
``floor_drag``     fraction of the motion along the floor's x and y lost, ``x,y`` (default 0,0.08)
``radius_cm``      body centre to each foot at rest, cm (default 5)
``ideal``          1: every planar imperfection off (slip, bias, yaw, drag), before the options above
``start_x_cm``, ``start_y_cm``, ``start_heading_deg``: where the robot stands at power-on (default 0)
``hand_cm``, ``hand_deg``: the error of the simulated hand that puts the robot back at its start between
                   crawl runs (``crawl --start hand``), one σ: cm on each axis, degrees of heading
                   (default 0.05, 0.7: host_ilc.robot.planar.HAND_SIGMA_CM, HAND_SIGMA_DEG)
``lut_capacity``, ``knot_rate_hz``, ``output_rate_hz``, ``vmax_kv``, ``kv_full_scale``,
``resolution_bits``, ``feet_capacity``: device capabilities
=================  =======================================================

The baud rate of the port is the simulated line rate (default 250 000).
"""

from __future__ import annotations

import math
import urllib.parse

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from host_ilc.device.simdevice.device import SimConfig
from host_ilc.device.simdevice.transport import Disconnected, SimTransport
from host_ilc.errors import HostILCError
from host_ilc.protocol.spec import hello_uv_per_code

FLOAT_OPTIONS = {
    "clock_ppm": "clock_ppm",
    "speed": "speed",
    "host_silence_s": "host_silence_s",
    "mocap_noise_cm": "mocap_noise_cm",
    "vmax_kv": "vmax_kv",
    "kv_full_scale": "kv_full_scale",
    "mocap_offset_s": "mocap_offset_s",
    "mocap_rate_hz": "mocap_rate_hz",
    "amp_rc_hz": "amp_rc_hz",
    "amp_lag_ms": "amp_lag_ms",
    "gap_s": "gap_s",
}
INT_OPTIONS = {
    "clock_offset_us": "clock_offset_us",
    "seed": "seed",
    "lut_capacity": "lut_capacity",
    "knot_rate_hz": "knot_rate_hz",
    "output_rate_hz": "output_rate_hz",
    "resolution_bits": "resolution_bits",
    "feet_capacity": "feet_capacity",
}
LINK_OPTIONS = ("latency_ms", "jitter_ms", "corrupt", "drop", "reset_on_open", "boot_ms", "natnet")


class SimURLError(HostILCError, ValueError):
    """A ``sim://`` URL with an unknown or malformed option."""


def unknown_option(url: str, scheme: str, key: str, known) -> str:
    """The message for an unknown option ``key`` of a ``scheme://`` URL: the nearest known one, and all of them."""
    import difflib

    near = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return f"{url}: unknown {scheme}:// option {key!r}{hint} ({scheme}:// options: {', '.join(sorted(known))})"


def parse_url(url: str, baud: int = 250_000) -> tuple[SimConfig, dict]:
    """Split a ``sim://`` URL into a :class:`SimConfig` and link options."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "sim":
        raise SimURLError(f"{url!r} is not a sim:// URL")
    config = SimConfig(baud=baud)
    link = {"latency_s": 0.0, "jitter_s": 0.0, "corrupt": 0.0, "drop": 0.0, "reset_on_open": True}
    allowed = sorted([*FLOAT_OPTIONS, *INT_OPTIONS, *LINK_OPTIONS, *PLANAR_OPTIONS, "plant", "config", "robot"])
    query = urllib.parse.parse_qs(parts.query, keep_blank_values=True, strict_parsing=False)
    planar: dict = {}
    for key, values in query.items():
        value = values[-1]
        try:
            if key in PLANAR_OPTIONS:
                planar[key] = value
            elif key in FLOAT_OPTIONS:
                setattr(config, FLOAT_OPTIONS[key], float(value))
            elif key in INT_OPTIONS:
                setattr(config, INT_OPTIONS[key], int(value))
            elif key == "plant":
                config.plant = value
            elif key == "robot":
                config.robot = value
            elif key == "config":
                _apply_robot_config(config, value, url)
            elif key == "latency_ms":
                link["latency_s"] = float(value) / 1000
            elif key == "jitter_ms":
                link["jitter_s"] = float(value) / 1000
            elif key in ("corrupt", "drop"):
                link[key] = float(value)
            elif key == "reset_on_open":
                link["reset_on_open"] = value not in ("0", "false", "no")
            elif key == "boot_ms":
                config.boot_s = float(value) / 1000
            elif key == "natnet":  # the motion capture as an OptiTrack NatNet stream (natnet_tx)
                from host_ilc.device.simdevice.natnet_tx import parse_dest

                try:
                    link["natnet"] = parse_dest(value)
                except ValueError as exc:
                    raise SimURLError(f"{url}: option {exc}") from None
            else:
                raise SimURLError(unknown_option(url, "sim", key, allowed))
        except ValueError as exc:
            if isinstance(exc, SimURLError):
                raise
            raise SimURLError(f"{url}: option {key}={value!r} is not a number") from None
    _check_options(url, config, link)
    _apply_planar(config, planar, url)
    _check_robot(url, config)
    return config, link


def _check_robot(url: str, config: SimConfig) -> None:
    """Load the plant and the robot's dynamics once, so that a bad one is refused here, naming its option."""
    from host_ilc.robot.dynamics import simulated_robot

    if config.robot is not None and not config.robot.strip():
        raise SimURLError(
            f"{url}: option robot= is empty; give module:Class (e.g. mypkg.fem:FemRobot) or a robot file "
            "(e.g. robot=examples/robots/hysteresis.toml), or leave the option out for host-ilc's model"
        )
    try:
        simulated_robot(config.plant, config.robot, config.seed)
    except (HostILCError, ValueError, OSError) as exc:
        key = "robot" if config.robot is not None else "plant"
        value = config.robot if config.robot is not None else config.plant
        raise SimURLError(f"{url}: option {key}={value!r}: {exc}") from None


#: The planar robot's options (host_ilc.robot.planar.PlanarParams and the start pose).
PLANAR_OPTIONS = (
    "slip", "heading_bias_deg", "yaw_deg_per_cm", "floor_drag", "radius_cm", "ideal",
    "start_x_cm", "start_y_cm", "start_heading_deg", "hand_cm", "hand_deg",
)  # fmt: skip


def _apply_planar(config: SimConfig, options: dict, url: str) -> None:
    from host_ilc.robot.planar import PlanarParams

    def numbers(key: str, count: int) -> tuple[float, ...]:
        parts = options[key].split(",")
        try:
            values = tuple(float(v) for v in parts)
        except ValueError:
            values = ()
        if len(values) != count or not all(math.isfinite(v) for v in values):
            example = {"slip": "0.05,0.05,0.3,0.05", "floor_drag": "0,0.08"}.get(key, "0")
            raise SimURLError(f"{url}: option {key}={options[key]!r} must be {count} number(s), e.g. {key}={example}")
        return values

    ideal = options.get("ideal", "0") not in ("0", "false", "no", "")
    base = PlanarParams.ideal() if ideal else PlanarParams()
    changes: dict = {}
    if "slip" in options:
        changes["slip"] = numbers("slip", 4)
    if "floor_drag" in options:
        changes["floor_drag"] = numbers("floor_drag", 2)
    for key in ("heading_bias_deg", "yaw_deg_per_cm", "radius_cm"):
        if key in options:
            changes[key] = numbers(key, 1)[0]
    try:
        config.planar = base.with_(**changes)
    except ValueError as exc:
        raise SimURLError(f"{url}: {exc}") from None
    start = [numbers(k, 1)[0] if k in options else 0.0 for k in ("start_x_cm", "start_y_cm", "start_heading_deg")]
    config.start_pose = (start[0], start[1], math.radians(start[2]))
    hand = list(config.hand_sigma)
    for i, key in enumerate(("hand_cm", "hand_deg")):
        if key in options:
            hand[i] = numbers(key, 1)[0]
            if hand[i] < 0:
                raise SimURLError(f"{url}: option {key}={options[key]!r} is a standard deviation: give 0 or more")
    config.hand_sigma = (hand[0], hand[1])


#: option -> (lowest, highest) it may take, both included; every value must also be finite (speed and
#: clock_ppm: :mod:`host_ilc.device.rates`, shared with emu:// and host-ilc emulate).
BOUNDS = {
    "host_silence_s": (0.05, 3600.0),
    "mocap_noise_cm": (0.0, 10.0),
    "gap_s": (0.0, 86_400.0),
    "vmax_kv": (1e-6, 100.0),
    "kv_full_scale": (0.001, 100.0),
    "mocap_offset_s": (-86_400.0, 86_400.0),
    "mocap_rate_hz": (1.0, 10_000.0),
    "clock_offset_us": (0, (1 << 32) - 1),
    "seed": (0, (1 << 32) - 1),
    "lut_capacity": (2, 0xFFFF),
    "knot_rate_hz": (1, 0xFFFF),
    "output_rate_hz": (1, 0xFFFF),
    "resolution_bits": (1, 16),
    "feet_capacity": (0, 0xFF),
    "latency_ms": (0.0, 1000.0),
    "jitter_ms": (0.0, 1000.0),
    "corrupt": (0.0, 1.0),
    "drop": (0.0, 1.0),
    "boot_ms": (0.0, 10_000.0),
}


def _check_options(url: str, config: SimConfig, link: dict) -> None:
    """Refuse any option outside what a device (and the protocol's fields) can be, naming it."""
    values = {key: getattr(config, attr) for key, attr in {**FLOAT_OPTIONS, **INT_OPTIONS}.items()}
    values.update(latency_ms=link["latency_s"] * 1000, jitter_ms=link["jitter_s"] * 1000, corrupt=link["corrupt"],
                  drop=link["drop"], boot_ms=config.boot_s * 1000)  # fmt: skip
    from host_ilc.device.rates import clock_ppm_problem, speed_problem

    problem = speed_problem(config.speed) or clock_ppm_problem(config.clock_ppm)  # as emu:// and emulate
    if problem:
        raise SimURLError(f"{url}: option {problem}")
    for key, (lo, hi) in BOUNDS.items():
        value = values[key]
        if not (math.isfinite(value) and lo <= value <= hi):
            raise SimURLError(f"{url}: option {key}={value!r} must be a number from {lo:g} to {hi:g}")
    if config.vmax_kv > config.kv_full_scale:
        raise SimURLError(
            f"{url}: option vmax_kv={config.vmax_kv:g} exceeds the full scale kv_full_scale={config.kv_full_scale:g}"
        )
    if hello_uv_per_code(config.kv_per_code) is None:
        raise SimURLError(
            f"{url}: kv_full_scale={config.kv_full_scale:g} at resolution_bits={config.resolution_bits} is "
            f"{config.kv_per_code * 1e9:.4g} µV per code, which HELLO cannot carry (32 bits)"
        )
    if config.vmax_code < 1:
        raise SimURLError(f"{url}: vmax_kv={config.vmax_kv:g} is below one output code ({config.kv_per_code:.4g} kV)")


def _apply_robot_config(config: SimConfig, path: str, url: str) -> None:
    """Give the simulated device the capabilities of firmware generated from the robot configuration ``path``."""
    from host_ilc.firmware.robotconfig import ConfigError, RobotConfig

    try:
        robot = RobotConfig.from_toml(path)
    except (ConfigError, OSError) as exc:
        raise SimURLError(f"{url}: option config={path!r}: {exc}") from None
    config.lut_capacity = robot.lut_capacity
    config.knot_rate_hz = robot.knot_rate_hz
    config.output_rate_hz = robot.output_rate_hz
    config.resolution_bits = robot.resolution_bits
    config.kv_full_scale = robot.kv_full_scale
    config.vmax_kv = robot.v_max
    config.host_silence_s = robot.host_silence_s
    config.config_hash = robot.config_hash


class Serial(SerialBase):
    """The port pyserial hands out for ``sim://`` URLs.  ``.sim`` is the :class:`SimTransport`."""

    def open(self):
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        try:
            config, link = parse_url(self._port, baud=self._baudrate or 250_000)
        except SimURLError as exc:
            raise SerialException(str(exc)) from None
        self.sim = SimTransport(config, **link)
        self.is_open = True

    def close(self):
        if self.is_open:
            self.sim.close()
            self.is_open = False

    def _reconfigure_port(self, force_update=False):
        pass

    def from_url(self, url):
        return url

    @property
    def in_waiting(self):
        self._ensure_open()
        return self.sim.host_in_waiting()

    def read(self, size=1):
        self._ensure_open()
        try:
            return self.sim.host_read(size, self._timeout)
        except Disconnected as exc:
            raise SerialException(str(exc)) from None

    def write(self, data):
        self._ensure_open()
        try:
            return self.sim.host_write(bytes(data))
        except Disconnected as exc:
            raise SerialException(str(exc)) from None

    def reset_input_buffer(self):
        self._ensure_open()
        self.sim.host_reset_input()

    def reset_output_buffer(self):
        self._ensure_open()

    def flush(self):
        self._ensure_open()

    def _ensure_open(self):
        if not self.is_open:
            raise PortNotOpenError()


def register() -> None:
    """Make ``serial.serial_for_url`` know ``sim://`` and ``native://``."""
    if "host_ilc.device.simdevice" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("host_ilc.device.simdevice")
