"""Bad input: every malformed or misdirected frame gets a defined ERROR and changes nothing."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from host_ilc.protocol.codec import encode
from host_ilc.protocol.framing import FrameDecoder, cobs_encode, crc16, pack_frame
from host_ilc.protocol.spec import MAX_FRAME, SPEC, DoneReason, ErrorCode, LutState

from .conftest import (
    FrameRecorder,
    arm_soon,
    drain,
    events_until,
    lut_crc,
    make_probe,
    output_mismatch,
    pump_until,
    raw_seq,
    send_raw,
    state_snapshot,
    trapezoid,
    wait_reply,
)

ID = {m.name: m.id for m in SPEC.messages}
DEVICE_MESSAGES = [m.name for m in SPEC.messages if m.direction == "device"]


@pytest.fixture
def ready(link):
    """A device with a verified table and a foot sequence, its state snapshot, and a frame recorder."""
    link.upload_lut(trapezoid(link, 12))
    link.upload_feet([(0, 0x1), (5, 0x0)])
    probe = make_probe(link)
    return link, probe, state_snapshot(link, probe), FrameRecorder(link)


def unpacked_frame(body: bytes) -> bytes:
    """``body`` with a good CRC, COBS-encoded and delimited, without pack_frame's size check."""
    return cobs_encode(body + crc16(body).to_bytes(2, "little")) + b"\x00"


def ping_answered(link, token: int = 0x1234ABCD) -> bool:
    seq = raw_seq(link)
    send_raw(link, encode("PING", seq, token=token))
    reply = wait_reply(link, seq)
    return reply is not None and reply.name == "PONG" and reply["token"] == token


def unreadable_reply(link, rec: FrameRecorder, before: int):
    assert pump_until(link, lambda: len(rec.unreadable_errors()) > before), "no ERROR for an unreadable frame"
    return rec.unreadable_errors()[before]


def test_bad_crc(ready):
    link, probe, snap, rec = ready
    rx_before = link.status()["rx_errors"]
    start = (link.device_now_us() + 50_000) & 0xFFFFFFFF
    body = struct.pack("<BBIHI", ID["ARM"], raw_seq(link), start, *(link.table or (2, 0)))
    wrong_crc = crc16(body) ^ 0x4000
    send_raw(link, cobs_encode(body + wrong_crc.to_bytes(2, "little")) + b"\x00")
    err = unreadable_reply(link, rec, 0)
    assert (err.seq, err["ref_type"], err["code"]) == (0, 0, ErrorCode.BAD_CRC)
    assert link.status()["rx_errors"] > rx_before
    assert state_snapshot(link, probe) == snap  # not armed, nothing changed


BAD_FRAMES = {
    "cobs_block_past_end": b"\x05\x11\x22\x00",
    "cobs_second_block_past_end": b"\x03\x11\x01\x05\x00",
    "empty_payload": b"\x01\x00",
    "one_byte": cobs_encode(b"\x02") + b"\x00",
    "three_bytes": cobs_encode(b"\x02\x07\x99") + b"\x00",
    "over_long_garbage": bytes([0x11] * 100) + b"\x00",
    "over_long_just": bytes([0x22] * MAX_FRAME) + b"\x00",  # 65 bytes with the delimiter
}


@pytest.mark.parametrize("case", sorted(BAD_FRAMES))
def test_bad_frame_then_resynchronisation(ready, case):
    link, probe, snap, rec = ready
    data = BAD_FRAMES[case]
    assert all(not isinstance(x, bytes) for x in FrameDecoder().feed(data)), "test premise: the frame is bad"
    seq = raw_seq(link)
    token = 0xC0FFEE00 + len(data)
    send_raw(link, data + encode("PING", seq, token=token))  # the good frame follows at once
    err = unreadable_reply(link, rec, 0)
    assert (err.seq, err["ref_type"], err["code"]) == (0, 0, ErrorCode.BAD_FRAME)
    reply = wait_reply(link, seq)
    assert reply is not None and reply.name == "PONG" and reply["token"] == token
    assert state_snapshot(link, probe) == snap


def test_over_long_frame_with_a_good_crc_is_not_executed(ready):
    """A frame above 64 bytes is refused even though its COBS and CRC are valid."""
    link, probe, snap, rec = ready
    seq = raw_seq(link)
    body = struct.pack("<BBH", ID["LUT_CHUNK"], seq, 0) + struct.pack("<29H", *range(1, 30))
    frame = unpacked_frame(body)
    assert len(frame) > MAX_FRAME
    send_raw(link, frame)
    err = unreadable_reply(link, rec, 0)
    assert err["code"] == ErrorCode.BAD_FRAME
    assert wait_reply(link, seq, timeout=0.1) is None
    assert ping_answered(link)
    assert state_snapshot(link, probe) == snap


def test_frame_of_exactly_64_bytes_is_accepted(link):
    codes = list(range(1, 29))
    link.request("LUT_BEGIN", length=28, crc32=lut_crc(codes))
    seq = raw_seq(link)
    frame = encode("LUT_CHUNK", seq, offset=0, tail=codes)
    assert len(frame) == MAX_FRAME
    send_raw(link, frame)
    reply = wait_reply(link, seq)
    assert reply is not None and reply.name == "ACK" and reply["value"] == 28
    link.request("LUT_COMMIT", length=28, crc32=lut_crc(codes))
    assert link.status()["lut_state"] == LutState.VERIFIED


@pytest.mark.parametrize("type_id", [0x03, 0x13, 0x24, 0x55, 0x7F, 0xA0, 0xFF])
def test_unknown_type(ready, type_id):
    link, probe, snap, _rec = ready
    seq = raw_seq(link)
    send_raw(link, pack_frame(bytes([type_id, seq]) + b"\x01\x02\x03\x04"))
    reply = wait_reply(link, seq)
    assert reply is not None and reply.name == "ERROR"
    assert (reply["ref_type"], reply["code"]) == (type_id, ErrorCode.UNKNOWN_TYPE)
    assert ping_answered(link)
    assert state_snapshot(link, probe) == snap


@pytest.mark.parametrize("name", DEVICE_MESSAGES)
def test_device_message_sent_by_the_host_is_unknown(ready, name):
    link, probe, snap, _rec = ready
    msg = SPEC.by_name(name)
    seq = raw_seq(link)
    fields = {f.name: 0 for f in msg.fields}
    send_raw(link, encode(name, seq, device_time_us=0, **fields))
    reply = wait_reply(link, seq)
    assert reply is not None and reply.name == "ERROR"
    assert (reply["ref_type"], reply["code"]) == (msg.id, ErrorCode.UNKNOWN_TYPE)
    assert state_snapshot(link, probe) == snap


WRONG_LENGTHS = {
    "INFO_REQ+1": ("INFO_REQ", b"\x00"),
    "PING-2": ("PING", b"\x01\x02"),
    "PING+2": ("PING", b"\x01\x02\x03\x04\x05\x06"),
    "ARM-0": ("ARM", b""),
    "ARM-1": ("ARM", b"\x10\x27\x00\x00\x0a\x00\x01\x02\x03"),
    "ARM+1": ("ARM", b"\x10\x27\x00\x00\x0a\x00\x01\x02\x03\x04\x05"),
    "ARM-protocol-1": ("ARM", b"\x10\x27\x00\x00"),  # start_us alone, as protocol 1 sent it
    "ABORT+2": ("ABORT", b"\x01\x01"),
    "STATUS_REQ+1": ("STATUS_REQ", b"\x01"),
    "HEARTBEAT+4": ("HEARTBEAT", b"\x01\x02\x03\x04"),
    "LUT_BEGIN-1": ("LUT_BEGIN", b"\x0a\x00\x01\x02\x03"),
    "LUT_CHUNK-odd": ("LUT_CHUNK", b"\x00\x00\x01\x00\x02"),
    "LUT_CHUNK-no-offset": ("LUT_CHUNK", b"\x00"),
    "LUT_COMMIT+1": ("LUT_COMMIT", b"\x0a\x00\x01\x02\x03\x04\x05"),
    "LUT_COMMIT-1": ("LUT_COMMIT", b"\x0a\x00\x01\x02\x03"),
    "LUT_COMMIT-protocol-1": ("LUT_COMMIT", b""),  # no table name, as protocol 1 sent it
    "FEET_BEGIN-1": ("FEET_BEGIN", b"\x01"),
    "FEET_CHUNK-partial": ("FEET_CHUNK", b"\x00\x00\x01\x00\x0f\x02"),
}


@pytest.mark.parametrize("case", sorted(WRONG_LENGTHS))
def test_wrong_payload_length(ready, case):
    link, probe, snap, _rec = ready
    name, payload = WRONG_LENGTHS[case]
    seq = raw_seq(link)
    send_raw(link, pack_frame(bytes([ID[name], seq]) + payload))
    reply = wait_reply(link, seq)
    assert reply is not None and reply.name == "ERROR", reply
    assert (reply["ref_type"], reply["code"]) == (ID[name], ErrorCode.BAD_LENGTH)
    assert ping_answered(link)
    assert state_snapshot(link, probe) == snap  # e.g. a short ARM did not arm


def _garbage(seed: int, size: int = 300) -> bytes:
    rng = np.random.default_rng(seed)
    data = rng.integers(0, 256, size, dtype=np.uint8)
    data[rng.random(size) < 0.02] = 0  # some delimiters, so the device sees many short frames
    out = bytes(data)
    assert not [x for x in FrameDecoder().feed(out) if isinstance(x, bytes)], "test premise: no valid frame"
    return out


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_random_garbage_changes_nothing(ready, seed):
    link, probe, snap, rec = ready
    data = _garbage(seed)
    for i in range(0, len(data), 50):
        send_raw(link, data[i : i + 50])
    send_raw(link, b"\x00")
    assert pump_until(link, lambda: len(rec.unreadable_errors()) > 0)
    assert all(e["code"] in (ErrorCode.BAD_CRC, ErrorCode.BAD_FRAME) for e in rec.unreadable_errors())
    # the link still works, and nothing changed
    assert ping_answered(link)
    drain(link)  # let the ERRORs for the garbage arrive first (see test_burst_of_unreadable_frames...)
    assert state_snapshot(link, probe) == snap
    link.heartbeat()


@pytest.mark.parametrize("seed", [11])
def test_random_garbage_during_a_trial_changes_nothing(link, probe, seed):
    codes = trapezoid(link, 12)
    link.upload_lut(codes)
    link.upload_feet([])
    log_start = len(probe.output_log())
    arm_soon(link)
    events = events_until(link, "TRIAL_STARTED")
    data = _garbage(seed, 200)
    for i in range(0, len(data), 40):
        send_raw(link, data[i : i + 40])
    send_raw(link, b"\x00")
    drain(link)  # the ERRORs for the garbage (see test_burst_of_unreadable_frames...)
    link.heartbeat()  # the link still works
    events += events_until(link, "TRIAL_DONE")
    done = events[-1]
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == 12
    log = probe.output_log()[log_start:]
    assert output_mismatch(link, probe, log, codes, events[0]["start_us"]) is None
    assert probe.outputs() == (0, 0)


def test_burst_of_unreadable_frames_does_not_break_the_next_request(link):
    """Regression (link, fixed in ba8d14a): each ERROR seq 0 used to cost a retry attempt, so a burst of
    5+ reports for earlier garbage made the next request raise DeviceTimeout within milliseconds."""
    send_raw(link, b"\x01\x00" * 100)  # 100 empty frames: 100 ERROR BAD_FRAME replies on their way
    link.heartbeat()
    assert link.status()["rx_errors"] >= 100


@pytest.mark.parametrize("upload", ["lut", "feet"])
def test_burst_of_unreadable_frames_does_not_break_the_next_upload(link, upload):
    send_raw(link, b"\x01\x00" * 100)
    if upload == "lut":
        link.upload_lut(trapezoid(link, 60))
        assert link.status()["lut_state"] == LutState.VERIFIED
    else:
        link.upload_feet([(1, 0x1), (2, 0x2)])
        assert link.status()["feet_count"] == 2
