"""Handshake: HELLO, INFO_REQ, PING, and the host's refusal of a device built from another spec."""

from __future__ import annotations

import pytest
import serial

import host_ilc.protocol as protocol
from host_ilc.device.link import DeviceInfo, HandshakeError, Link, SpecMismatch
from host_ilc.protocol.codec import decode, encode
from host_ilc.protocol.framing import FrameDecoder
from host_ilc.protocol.spec import PROTOCOL_VERSION, SPEC_HASH, BootReason

from .conftest import raw_request, wait_reply, wrap_diff


def test_hello_fields(link):
    info = link.info
    assert info is not None
    assert info.spec_hash == protocol.SPEC_HASH == SPEC_HASH
    assert info.protocol == PROTOCOL_VERSION
    assert info.lut_capacity >= 2
    assert info.feet_capacity >= 1
    assert info.knot_rate_hz > 0
    assert info.output_rate_hz >= info.knot_rate_hz
    assert info.resolution_bits > 0
    assert 0 < info.vmax_code <= (1 << info.resolution_bits) - 1
    assert info.kv_per_code > 0
    assert info.boot_reason in BootReason._value2member_map_
    assert len(info.firmware.split(".")) == 3


def test_info_req_gives_hello_again(link):
    reply = link.request("INFO_REQ")
    assert reply.name == "HELLO"
    assert DeviceInfo.from_hello(reply) == link.info


def test_ping_echoes_token(link):
    for token in (0, 1, 0xA5A51234, 0xFFFFFFFF):
        seq = raw_request(link, "PING", token=token)
        reply = wait_reply(link, seq)
        assert reply is not None, f"no PONG for token {token:#x}"
        assert reply.name == "PONG"
        assert reply["token"] == token


def test_device_time_increases_between_pings(link):
    times = [link.ping().device_us for _ in range(5)]
    steps = [wrap_diff(b, a) for a, b in zip(times, times[1:], strict=False)]
    assert all(step > 0 for step in steps), f"device clock did not advance between pings: {times}"


# ---------------------------------------------------------------- a device built from another spec
def _hello(**override) -> bytes:
    fields = dict(
        protocol=PROTOCOL_VERSION,
        fw_major=0,
        fw_minor=1,
        fw_patch=0,
        spec_hash=SPEC_HASH,
        config_hash=0,
        lut_capacity=1024,
        feet_capacity=32,
        knot_rate_hz=25,
        output_rate_hz=1000,
        vmax_code=695,
        resolution_bits=10,
        uv_per_code=4887586,
        boot_reason=int(BootReason.EXTERNAL),
    )
    fields.update(override)
    return encode("HELLO", 0, 123_456, **fields)


def _loop_port(*frames: bytes):
    port = serial.serial_for_url("loop://", timeout=0.02)
    for frame in frames:
        port.write(frame)
    return port


def _assert_regenerate_message(exc: SpecMismatch) -> None:
    msg = str(exc).lower()
    assert "regenerate" in msg and "flash" in msg, str(exc)


def test_matching_hello_is_accepted():
    port = _loop_port(_hello())
    try:
        info = Link(port).handshake(1.0)
    finally:
        port.close()
    assert info.spec_hash == SPEC_HASH and info.vmax_code == 695


def test_other_spec_hash_raises_spec_mismatch():
    other = SPEC_HASH ^ 0x5A5A0001
    port = _loop_port(_hello(spec_hash=other))
    link = Link(port)
    try:
        with pytest.raises(SpecMismatch) as err:
            link.handshake(1.0)
    finally:
        port.close()
    assert isinstance(err.value, HandshakeError)
    _assert_regenerate_message(err.value)
    assert f"{other:08x}" in str(err.value) and f"{SPEC_HASH:08x}" in str(err.value)
    assert link.info is None


def test_other_protocol_version_raises_spec_mismatch():
    port = _loop_port()
    try:
        (body,) = FrameDecoder().feed(_hello(protocol=PROTOCOL_VERSION + 1))
        with pytest.raises(SpecMismatch) as err:
            Link(port)._accept_hello(decode(body, direction="device"))
    finally:
        port.close()
    _assert_regenerate_message(err.value)


def test_open_refuses_other_spec_and_closes_the_port(monkeypatch):
    port = _loop_port(_hello(spec_hash=(SPEC_HASH + 1) & 0xFFFFFFFF))
    monkeypatch.setattr(serial, "serial_for_url", lambda url, **kwargs: port)
    with pytest.raises(SpecMismatch) as err:
        Link.open("loop://", hello_timeout=1.0)
    _assert_regenerate_message(err.value)
    assert not port.is_open
