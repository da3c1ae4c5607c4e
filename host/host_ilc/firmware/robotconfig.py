"""The robot configuration: what the firmware is generated from (TOML).

``host-ilc config init`` writes a commented one to start from (the example
robot is ``examples/robot.toml``).  Every key is checked; an error names
the file, the key and what to change.  Tables and keys (units in the names)::

    [board]      name = "uno", baud = 250000
    [amplifier]  output = "pwm" | "mcp4725", pin = 9 | 10 (pwm), resolution_bits,
                 kv_full_scale (kV at the largest code), v_max, v_min (kV), i2c_address (mcp4725),
                 enable_pin (the amplifier enable, high only during a trial; required with the mcp4725)
    [playback]   knot_rate_hz, output_rate_hz, lut_capacity
    [feet]       pins = [four pins], active_high
    [sync]       pin, pulse_ms
    [safety]     watchdog_ms, host_silence_s (0.05 to 3600 s; the trial ends when the host is silent that long)

The gait is not here: the firmware plays whatever foot sequence the host uploads with each trial, so it is a
per-run choice (:mod:`host_ilc.robot.gait`, ``host-ilc learn --gait``). A configuration that still has host-ilc
0.2's ``[gait]`` table is refused with where it moved to, and the same sequence as a gait file.

The UNO's constraints are checked here: pins 0/1 belong to Serial, Timer1's
pins 9/10 cannot drive a foot while Timer1 makes the amplifier's PWM, no pin
twice, the output rate must be one Timer2 makes exactly from 16 MHz and a
multiple of the knot rate, the baud rate's divisor error must be small, and
the table with every buffer and the stack must fit the 2 KB of SRAM.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from host_ilc.errors import HostILCError
from host_ilc.protocol.spec import hello_uv_per_code
from host_ilc.textfile import parse_toml, read_text

#: kV at the largest code that an amplifier configuration may state (a sanity range: the codes then fit
#: every field of the protocol at 8 to 16 bits).
KV_FULL_SCALE_RANGE = (0.001, 100.0)

F_CPU = 16_000_000
SRAM_BYTES = 2048
#: Static RAM besides the table, bytes: the Arduino core with Serial and its two 64-byte ring buffers
#: (about 210 B), a receive and a transmit frame buffer (2 × 64 B) and the firmware's state (64 B).
FIXED_RAM_BYTES = 210 + 2 * 64 + 64
#: Foot events the firmware holds (3 bytes each).
FEET_CAPACITY = 32
#: Stack reserve, bytes.
STACK_RESERVE_BYTES = 256
TIMER2_PRESCALERS = (1, 8, 32, 64, 128, 256, 1024)
#: The output-rate interrupt fires this many cycles (or more) before each output slot and waits for
#: it, so that no other interrupt shorter than this delays the output write (hilc_main.cpp).
OUTPUT_LEAD_CYCLES = 320
WATCHDOG_MS = (15, 30, 60, 120, 250, 500, 1000, 2000, 4000, 8000)
ANALOG_PINS = range(14, 20)  # A0..A5 as digital pins


class ConfigError(HostILCError, ValueError):
    """A robot configuration key is missing, malformed or impossible on the board."""


@dataclass(frozen=True)
class RobotConfig:
    """A validated robot configuration (see the module docstring)."""

    board: str
    baud: int
    output: str
    pwm_pin: int | None
    i2c_address: int | None
    resolution_bits: int
    kv_full_scale: float
    v_max: float
    v_min: float
    knot_rate_hz: int
    output_rate_hz: int
    lut_capacity: int
    foot_pins: tuple[int, int, int, int]
    feet_active_high: bool
    sync_pin: int
    sync_pulse_ms: int
    watchdog_ms: int
    host_silence_s: float
    source: str = "<config>"
    enable_pin: int | None = None

    # ------------------------------------------------------------ derived
    @property
    def max_code(self) -> int:
        return (1 << self.resolution_bits) - 1

    @property
    def kv_per_code(self) -> float:
        return self.kv_full_scale / self.max_code

    @property
    def vmax_code(self) -> int:
        """Largest code the firmware will ever write (its own clamp)."""
        return min(self.max_code, math.floor(self.v_max / self.kv_per_code + 1e-9))

    @property
    def timer2(self) -> tuple[int, int]:
        """(prescaler, OCR2A) that make the output rate exactly (CTC mode)."""
        return timer2_setting(self.output_rate_hz)  # validated at load

    @property
    def ubrr(self) -> tuple[int, float]:
        """(UBRR0 with U2X0 = 1, baud error in percent)."""
        return baud_setting(self.baud)

    @property
    def timer2_lead(self) -> int:
        """Timer2 counts between the compare-B interrupt and the output slot it plays (see hilc_main.cpp)."""
        return timer2_lead(self.timer2[0])

    def ram_budget(self) -> dict[str, int]:
        """Static RAM estimate in bytes, as the generator checks it (avr-size checks the build).

        The table is stored packed at the output resolution (10-bit codes take
        10 bits): 1 001 knots of the 40 s M trajectory at 25 Hz need 1 252 B.
        """
        table = math.ceil(self.lut_capacity * self.resolution_bits / 8)
        feet = 3 * FEET_CAPACITY
        total = table + feet + FIXED_RAM_BYTES + STACK_RESERVE_BYTES
        return {"lut": table, "feet": feet, "fixed": FIXED_RAM_BYTES, "stack": STACK_RESERVE_BYTES, "total": total}

    def canonical_json(self) -> str:
        data = asdict(self)
        data.pop("source")
        return json.dumps(data, sort_keys=True, separators=(",", ":"))

    @property
    def config_hash(self) -> int:
        """32-bit hash of the canonical configuration (reported in the firmware's HELLO)."""
        return int.from_bytes(hashlib.sha256(self.canonical_json().encode()).digest()[:4], "big")

    # ------------------------------------------------------------ loading
    @classmethod
    def from_toml(cls, path: str | Path, legacy_gait: bool = False) -> RobotConfig:
        """The configuration in the TOML file ``path`` (``legacy_gait``: see :meth:`from_mapping`)."""
        path = Path(path)
        try:
            text = read_text(path, ConfigError, "robot configuration")
        except FileNotFoundError:
            raise ConfigError(
                f"robot config {str(path)!r} does not exist; start from 'host-ilc config init --out robot.toml'"
            ) from None
        except OSError as exc:
            raise ConfigError(f"robot config {str(path)!r} cannot be read: {exc.strerror}") from None
        data = parse_toml(text, path, ConfigError, "robot configuration")
        return cls.from_mapping(data, str(path), legacy_gait=legacy_gait)

    @classmethod
    def from_mapping(cls, data: dict, source: str = "<config>", legacy_gait: bool = False) -> RobotConfig:
        """The configuration in ``data``; ``legacy_gait=True`` skips a 0.2 ``[gait]`` table (see :func:`legacy_gait`)."""
        if "gait" in data:
            if not legacy_gait:
                raise ConfigError(gait_moved_message(data["gait"], source, data))
            data = {k: v for k, v in data.items() if k != "gait"}
        r = _Reader(data, source)
        board = r.choice("board.name", ("uno",), "uno")
        # the output interrupt keeps interrupts off for up to ~1000 cycles: above 250000 baud the UART's
        # 2-byte receive buffer could overrun meanwhile
        baud = r.integer("board.baud", 250_000, 1200, 250_000)
        output = r.choice("amplifier.output", ("pwm", "mcp4725"), "pwm")
        pwm_pin = r.choice("amplifier.pin", (9, 10), 9) if output == "pwm" else None
        # an MCP4725 answers at 0x60-0x67 (A2 A1 fixed by the part, A0 by its pin)
        i2c = r.integer("amplifier.i2c_address", 0x60, 0x60, 0x67) if output == "mcp4725" else None
        enable_pin = r.optional_integer("amplifier.enable_pin", 2, 19)
        if output == "mcp4725" and enable_pin is None:
            raise ConfigError(
                f"{source}: amplifier.enable_pin is required with the MCP4725: the DAC keeps its last code through "
                "resets and the bootloader, so the amplifier's enable input (with a pull-down) must be driven by a "
                "pin that the firmware raises only during a trial; 'host-ilc config init --output mcp4725' writes a configuration with one"
            )
        if output == "pwm":
            bits = r.integer("amplifier.resolution_bits", 10, 8, 16)
        else:
            bits = r.integer("amplifier.resolution_bits", 12, 12, 12)
        kv_full = r.number("amplifier.kv_full_scale", None, positive=True)
        v_max = r.number("amplifier.v_max", None, positive=True)
        v_min = r.number("amplifier.v_min", 1.8, positive=False)
        knot = r.integer("playback.knot_rate_hz", 25, 1, 1000)
        # the interrupt takes up to ~1000 cycles (a quarter of a period at 4 kHz); the DAC is written
        # from the main loop, ~75 µs a write
        out_rate = r.integer("playback.output_rate_hz", 1000, 1, 4000 if output == "pwm" else 2000)
        capacity = r.integer("playback.lut_capacity", 1024, 2, 4096)
        pins = r.pins("feet.pins")
        active_high = r.boolean("feet.active_high", True)
        sync_pin = r.integer("sync.pin", 7, 0, 19)
        pulse = r.integer("sync.pulse_ms", 10, 1, 1000)
        wdt = r.choice("safety.watchdog_ms", WATCHDOG_MS, 250)
        silence = r.number("safety.host_silence_s", 2.0, positive=False)
        if silence == 0:
            raise ConfigError(
                f"{source}: safety.host_silence_s = 0 (never abort) is refused: after a crash of the host the output "
                "would stay on until the table ends, tens of seconds at a 4 kV actuator; give 0.05 to 3600 s (2 is "
                "typical; host-ilc sends a heartbeat every 0.5 s)"
            )
        if not 0.05 <= silence <= 3600:
            raise ConfigError(f"{source}: safety.host_silence_s = {silence} must lie in 0.05 to 3600 s; 2 is typical")
        r.no_unknown_keys()

        if not KV_FULL_SCALE_RANGE[0] <= kv_full <= KV_FULL_SCALE_RANGE[1]:
            raise ConfigError(
                f"{source}: amplifier.kv_full_scale = {kv_full:g} kV is no high-voltage amplifier's full scale; give "
                f"the kV its output reaches at the largest code, {KV_FULL_SCALE_RANGE[0]:g} to "
                f"{KV_FULL_SCALE_RANGE[1]:g} kV (10 for the paper's 10 kV amplifiers)"
            )
        if v_max > kv_full:
            raise ConfigError(
                f"{source}: amplifier.v_max = {v_max} kV exceeds kv_full_scale = {kv_full} kV; lower v_max"
            )
        if not 0 <= v_min < v_max:
            raise ConfigError(f"{source}: amplifier.v_min = {v_min} kV must lie in [0, v_max = {v_max} kV)")
        used = {"feet.pins": list(pins), "sync.pin": [sync_pin]}
        if enable_pin is not None:
            used["amplifier.enable_pin"] = [enable_pin]
        for key, plist in used.items():
            if 13 in plist:
                raise ConfigError(
                    f"{source}: {key} uses pin 13, which the UNO's bootloader flashes (LED) at every reset; choose "
                    "another pin"
                )
        if output == "pwm":
            used["amplifier.pin"] = [pwm_pin]
        else:
            used["amplifier (I2C SDA/SCL)"] = [18, 19]
        seen: dict[int, str] = {}
        for key, plist in used.items():
            for pin in plist:
                if pin in (0, 1):
                    raise ConfigError(
                        f"{source}: {key} uses pin {pin}, which Serial (USB) needs; choose pins 2–13 or A0–A5 (14–19)"
                    )
                if pin in seen:
                    raise ConfigError(
                        f"{source}: pin {pin} is used twice ({seen[pin]} and {key}); give every signal its own pin"
                    )
                seen[pin] = key
        if output == "pwm":
            for pin in pins:
                if pin in (9, 10):
                    raise ConfigError(
                        f"{source}: feet.pins includes pin {pin}, a Timer1 PWM pin, while Timer1 makes the amplifier's "
                        "PWM; move that foot to another pin"
                    )
        feet_ports = sorted({_port_letter(p) for p in pins})
        if len(feet_ports) > 1:
            raise ConfigError(
                f"{source}: feet.pins {list(pins)} span ports {', '.join(feet_ports)}; the feet must switch together in "
                "one port write, so put all four on one port: pins 2–7 (PORTD), 8–13 (PORTB; not 9/10 with the PWM "
                "output) or A0–A5 = 14–19 (PORTC)"
            )
        if timer2_setting(out_rate) is None:
            raise ConfigError(
                f"{source}: playback.output_rate_hz = {out_rate} cannot be made exactly by Timer2 from 16 MHz; "
                f"nearby exact rates: {', '.join(str(f) for f in nearby_timer2_rates(out_rate))} Hz"
            )
        pre, ocr = timer2_setting(out_rate)
        if ocr < timer2_lead(pre) + 2:
            raise ConfigError(
                f"{source}: playback.output_rate_hz = {out_rate} leaves Timer2 {ocr + 1} counts a period, too few for the "
                f"output interrupt's lead of {timer2_lead(pre)} counts; choose a lower output rate"
            )
        if out_rate % knot:
            raise ConfigError(
                f"{source}: playback.output_rate_hz = {out_rate} is not a multiple of knot_rate_hz = {knot}; the firmware "
                "interpolates a whole number of output steps per knot"
            )
        _, err = baud_setting(baud)
        if abs(err) > 1.0:
            raise ConfigError(
                f"{source}: board.baud = {baud} has a divisor error of {err:+.2f} % at 16 MHz; use 250000, 500000 or "
                "1000000 (0 %)"
            )
        cfg = cls(
            board, baud, output, pwm_pin, i2c, bits, kv_full, v_max, v_min, knot, out_rate, capacity, pins,
            active_high, sync_pin, pulse, wdt, silence, source, enable_pin,
        )  # fmt: skip
        if hello_uv_per_code(cfg.kv_per_code) is None:
            raise ConfigError(
                f"{source}: amplifier.kv_full_scale = {kv_full:g} kV at {bits} bits is {cfg.kv_per_code * 1e9:.4g} µV "
                "per code, which the device's HELLO cannot carry (a 32-bit count of µV); check kv_full_scale"
            )
        if cfg.vmax_code < 1:
            raise ConfigError(
                f"{source}: amplifier.v_max = {v_max:g} kV is below one output code ({cfg.kv_per_code:.4g} kV): the "
                "firmware could write nothing but 0; check v_max and kv_full_scale"
            )
        budget = cfg.ram_budget()
        if budget["total"] > SRAM_BYTES:
            room = (SRAM_BYTES - budget["total"] + budget["lut"]) * 8 // bits
            raise ConfigError(
                f"{source}: the table of {capacity} knots needs {budget['lut']} B; with the other buffers and the stack "
                f"the firmware would need {budget['total']} of the UNO's {SRAM_BYTES} B of SRAM. Lower "
                f"playback.lut_capacity to at most {room}, or the knot rate."
            )
        return cfg


def legacy_gait(data: dict) -> list[tuple[int, int]] | None:
    """The ``(knot, bitmask)`` events of a host-ilc 0.2 ``[gait] default`` table in ``data``, or None."""
    gait = data.get("gait")
    if not isinstance(gait, dict) or not isinstance(gait.get("default"), list):
        return None
    try:
        return [(int(k), int(m)) for k, m in gait["default"]]
    except (TypeError, ValueError):
        return None


def gait_moved_message(table, source: str, data: dict) -> str:
    """Where the ``[gait]`` table went, with the same foot sequence written as a gait file in trial time."""
    events = legacy_gait(data) or []
    rate = data.get("playback", {}).get("knot_rate_hz", 25) if isinstance(data.get("playback"), dict) else 25
    lines = [
        f"{source}: the [gait] table is no longer part of the robot configuration (host-ilc 0.3): the firmware never "
        "used it, it only made every new trajectory length a re-flash. Delete the [gait] table from "
        f"{source} (the firmware's configuration hash changes: run host-ilc firmware flash once) and give the gait "
        "per run: host-ilc learn --gait default (feet 1 and 3 hold while the body expands, 2 and 4 while it "
        "contracts), --gait none, --gait all, or --gait FILE.toml."
    ]
    if events and isinstance(rate, int) and rate > 0:
        lines.append(f"Your table as a gait file (in trial time at {rate} Hz), to save as gait.toml:")
        lines.append('  name = "from-robot-config"')
        for k, m in events:
            feet = [f for f in range(1, 5) if m & (1 << (f - 1))]
            lines += ["  [[switch]]", f"  at_s = {k / rate:g}", f"  feet = {feet}"]
    return "\n".join(lines)


def _port_letter(pin: int) -> str:
    return "D" if pin <= 7 else "B" if pin <= 13 else "C"


def timer2_setting(rate_hz: int) -> tuple[int, int] | None:
    """(prescaler, OCR2A) with ``F_CPU / (prescaler·(OCR2A+1)) == rate_hz`` exactly, smallest prescaler first."""
    for pre in TIMER2_PRESCALERS:
        ticks, rem = divmod(F_CPU, pre * rate_hz)
        if rem == 0 and 1 <= ticks <= 256:
            return pre, ticks - 1
    return None


def timer2_lead(prescaler: int) -> int:
    """Counts of Timer2 that cover :data:`OUTPUT_LEAD_CYCLES` at ``prescaler``."""
    return max(1, math.ceil(OUTPUT_LEAD_CYCLES / prescaler))


def nearby_timer2_rates(rate_hz: int, count: int = 4) -> list[int]:
    rates = sorted(
        {F_CPU // (pre * t) for pre in TIMER2_PRESCALERS for t in range(1, 257) if F_CPU % (pre * t) == 0},
        key=lambda f: abs(f - rate_hz),
    )
    return sorted(rates[:count])


def baud_setting(baud: int) -> tuple[int, float]:
    """UBRR0 for double-speed mode (U2X0 = 1) and the resulting baud error in percent."""
    ubrr = max(0, round(F_CPU / (8 * baud) - 1))
    actual = F_CPU / (8 * (ubrr + 1))
    return ubrr, 100.0 * (actual - baud) / baud


class _Reader:
    """Reads dotted keys from nested TOML tables and remembers which were read."""

    def __init__(self, data: dict, source: str):
        self.data = data
        self.source = source
        self.read: set[str] = set()

    def _get(self, key: str, default: Any):
        self.read.add(key)
        node: Any = self.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is None:
                    raise ConfigError(
                        f"{self.source}: missing key {key}; 'host-ilc config init' prints a configuration with every key"
                    )
                return default
            node = node[part]
        return node

    def integer(self, key: str, default, lo: int, hi: int) -> int:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{self.source}: {key} = {value!r} must be a whole number")
        if not lo <= value <= hi:
            raise ConfigError(f"{self.source}: {key} = {value} must lie in {lo}..{hi}")
        return value

    def optional_integer(self, key: str, lo: int, hi: int) -> int | None:
        marker = object()
        if self._get(key, marker) is marker:
            return None
        return self.integer(key, None, lo, hi)

    def number(self, key: str, default, positive: bool) -> float:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{self.source}: {key} = {value!r} must be a finite number")
        if positive and value <= 0 or value < 0:
            raise ConfigError(f"{self.source}: {key} = {value} must be {'positive' if positive else '≥ 0'}")
        return float(value)

    def boolean(self, key: str, default: bool) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise ConfigError(f"{self.source}: {key} = {value!r} must be true or false")
        return value

    def choice(self, key: str, options, default):
        value = self._get(key, default)
        if value not in options or isinstance(value, bool):
            raise ConfigError(f"{self.source}: {key} = {value!r}; choose one of {', '.join(map(str, options))}")
        return value

    def pins(self, key: str) -> tuple[int, int, int, int]:
        value = self._get(key, [2, 3, 4, 5])
        if not isinstance(value, list) or len(value) != 4:
            raise ConfigError(f"{self.source}: {key} must list the four foot pins, e.g. [2, 3, 4, 5]")
        for pin in value:
            if isinstance(pin, bool) or not isinstance(pin, int) or not 0 <= pin <= 19:
                raise ConfigError(f"{self.source}: {key} has {pin!r}; pins are 0–19 (A0–A5 are 14–19)")
        return tuple(value)  # type: ignore[return-value]

    def no_unknown_keys(self) -> None:
        known_tables = {k.split(".")[0] for k in self.read}
        for table, content in self.data.items():
            if table not in known_tables:
                raise ConfigError(f"{self.source}: unknown table [{table}]; known: {', '.join(sorted(known_tables))}")
            if not isinstance(content, dict):
                raise ConfigError(f"{self.source}: {table} must be a table")
            for key in content:
                if f"{table}.{key}" not in self.read:
                    raise ConfigError(
                        f"{self.source}: unknown key {table}.{key}; check the spelling against 'host-ilc config init'"
                    )
