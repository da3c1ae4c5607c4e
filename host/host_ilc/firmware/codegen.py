"""Rendering templates into C sources: Jinja2 with ``StrictUndefined``, formatting in filters.

Output is deterministic: no timestamps, sorted where order is not given, and
every file starts with a do-not-edit banner naming the generator version and
the inputs' hashes.
"""

from __future__ import annotations

import re
from importlib import resources

import jinja2

from host_ilc._version import __version__, version_info
from host_ilc.protocol.spec import DEVICE_HEADER, HOST_HEADER, MAX_PAYLOAD, SPEC, SPEC_HASH


def c_hex(value: int, width: int = 2) -> str:
    """Upper-case hexadecimal without prefix, zero-padded: ``c_hex(10, 4) == '000A'``."""
    if value < 0:
        raise ValueError(f"c_hex needs a non-negative number, got {value}")
    return f"{value:0{width}X}"


def c_comment(text: str) -> str:
    """Text made safe for a ``//`` comment: one line, no comment terminators."""
    return " ".join(str(text).replace("*/", "* /").split())


def c_macro(name: str) -> str:
    """``CamelCase`` to ``CAMEL_CASE`` for macro names: ``c_macro('ErrorCode') == 'ERROR_CODE'``."""
    snake = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name)
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", snake):
        raise ValueError(f"{name!r} cannot be a C identifier")
    return snake.upper()


def environment() -> jinja2.Environment:
    """The Jinja2 environment over the shipped ``templates/``."""
    env = jinja2.Environment(
        loader=jinja2.FunctionLoader(_load_template),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters.update(c_hex=c_hex, c_comment=c_comment, c_macro=c_macro)
    return env


def _load_template(name: str) -> str:
    return resources.files("host_ilc.firmware.templates").joinpath(name).read_text(encoding="utf-8")


def field_offsets() -> dict[str, dict[str, int]]:
    """Byte offset of every fixed field inside its message payload."""
    out = {}
    for m in SPEC.messages:
        pos = m.header_size
        out[m.name] = {}
        for f in m.fields:
            out[m.name][f.name] = pos
            pos += f.size
    return out


#: How users regenerate the firmware's files (printed in each banner).
FIRMWARE_REGENERATE = "host-ilc firmware generate --config <robot.toml>"


def render(template: str, source: str, regenerate: str = FIRMWARE_REGENERATE, **context) -> str:
    """Render ``template`` with the banner's context (C comments, generator version, source, how to regenerate)."""
    return (
        environment()
        .get_template(template)
        .render(comment="//", regenerate=regenerate, version=__version__, source=source, **context)
    )


def render_protocol_header() -> str:
    """The firmware's ``protocol.h`` rendered from :mod:`host_ilc.protocol.spec`."""
    return render(
        "protocol.h.j2",
        f"host_ilc/protocol/spec.py (spec hash {SPEC_HASH:08x})",
        regenerate="host-ilc protocol header --out firmware/protocol.h",
        spec=SPEC,
        spec_hash=SPEC_HASH,
        max_payload=MAX_PAYLOAD,
        host_header=HOST_HEADER,
        device_header=DEVICE_HEADER,
        offsets=field_offsets(),
        max_device_frame=max_device_frame(),
    )


def max_device_frame() -> int:
    """Longest device-to-host frame on the wire: payload, one COBS code byte per 254 and the delimiter."""
    sizes = [m.fixed_size + m.max_tail * m.tail_record_size for m in SPEC.messages if m.direction == "device"]
    return max(n + 1 + n // 254 + 1 for n in sizes)


def render_config_header(config) -> str:
    """The firmware's ``config.h`` for a validated :class:`~host_ilc.firmware.robotconfig.RobotConfig`."""
    ubrr, err = config.ubrr
    return render(
        "config.h.j2",
        f"{config.source} (config hash {config.config_hash:08x})",
        config=config,
        config_hash=config.config_hash,
        ubrr=ubrr,
        baud_error=err,
        uv_per_code=round(config.kv_per_code * 1e9),
        timer2=config.timer2,
        timer2_lead=config.timer2_lead,
        budget=config.ram_budget(),
        fw=version_info(),
    )


def generate_firmware(config, out_dir) -> list:
    """Write the generated firmware (headers, core, Arduino glue) into ``out_dir`` atomically; returns the paths."""
    from pathlib import Path

    from host_ilc.atomic import write_text

    out = Path(out_dir)
    files = {"config.h": render_config_header(config), "protocol.h": render_protocol_header()}
    files.update(render_sources())
    files["hilc_main.cpp"] = render_main(config)
    paths = []
    for name, text in files.items():
        write_text(out / name, text)
        paths.append(out / name)
    return paths


#: Firmware sources rendered from templates/ as they are (banner only), by output name.
SOURCE_TEMPLATES = {
    "hilc_frame.h": "hilc_frame.h.j2",
    "hilc_frame.c": "hilc_frame.c.j2",
    "hilc_device.h": "hilc_device.h.j2",
    "hilc_core.h": "hilc_core.h.j2",
    "hilc_device.c": "hilc_device.c.j2",  # the protocol
    "hilc_playback.c": "hilc_playback.c.j2",
    "hilc_feet.c": "hilc_feet.c.j2",
    "hilc_table.c": "hilc_table.c.j2",
}
#: The firmware core's C units (the Arduino glue hilc_main.cpp comes on top).
CORE_UNITS = tuple(name for name in SOURCE_TEMPLATES if name.endswith(".c"))


def crc32_nibble_table() -> list[int]:
    """CRC-32 (reflected polynomial 0xEDB88320) of each 4-bit value: the firmware's table-driven CRC."""
    table = []
    for i in range(16):
        crc = i
        for _ in range(4):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
        table.append(crc)
    return table


def render_sources() -> dict:
    """The firmware's fixed sources (banner added), by file name."""
    return {
        name: render(template, f"templates/{template}", crc32_nibbles=crc32_nibble_table())
        for name, template in SOURCE_TEMPLATES.items()
    }


WDT_CONSTANTS = {15: "WDTO_15MS", 30: "WDTO_30MS", 60: "WDTO_60MS", 120: "WDTO_120MS", 250: "WDTO_250MS",
                 500: "WDTO_500MS", 1000: "WDTO_1S", 2000: "WDTO_2S", 4000: "WDTO_4S", 8000: "WDTO_8S"}  # fmt: skip
TIMER2_CS = {1: "(1 << CS20)", 8: "(1 << CS21)", 32: "(1 << CS21) | (1 << CS20)", 64: "(1 << CS22)",
             128: "(1 << CS22) | (1 << CS20)", 256: "(1 << CS22) | (1 << CS21)",
             1024: "(1 << CS22) | (1 << CS21) | (1 << CS20)"}  # fmt: skip


def uno_port(pin: int) -> tuple[str, int]:
    """(port letter, bit) of an UNO digital pin: 0–7 PORTD, 8–13 PORTB, 14–19 (A0–A5) PORTC."""
    if 0 <= pin <= 7:
        return "D", pin
    if 8 <= pin <= 13:
        return "B", pin - 8
    if 14 <= pin <= 19:
        return "C", pin - 14
    raise ValueError(f"pin {pin} is not an UNO digital pin")


def render_main(config) -> str:
    """The Arduino glue ``hilc_main.cpp`` for a configuration."""
    ports: dict[str, list] = {}
    for foot, pin in enumerate(config.foot_pins):
        port, bit = uno_port(pin)
        ports.setdefault(port, []).append((foot, bit))
    masks = {port: sum(1 << bit for _f, bit in bits) for port, bits in ports.items()}
    sync_port, sync_bit = uno_port(config.sync_pin)
    enable_port, enable_bit = uno_port(config.enable_pin) if config.enable_pin is not None else (None, None)
    return render(
        "hilc_main.cpp.j2",
        f"templates/hilc_main.cpp.j2 for {config.source}",
        config=config,
        feet_ports=dict(sorted(ports.items())),
        port_masks=masks,
        timer2_cs=TIMER2_CS[config.timer2[0]],
        wdt_const=WDT_CONSTANTS[config.watchdog_ms],
        sync_port=sync_port,
        sync_bit=sync_bit,
        enable_port=enable_port,
        enable_bit=enable_bit,
    )
