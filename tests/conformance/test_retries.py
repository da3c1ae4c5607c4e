"""Retries: a request repeated with the same seq gets the same reply and is not executed twice."""

from __future__ import annotations

from host_ilc.protocol.codec import encode
from host_ilc.protocol.spec import SPEC, DeviceState, DoneReason, LutState

from .conftest import (
    WRAP,
    arm_soon,
    events_until,
    lut_crc,
    pump,
    pump_until,
    raw_seq,
    send_raw,
    trapezoid,
    wait_reply,
)

PER_CHUNK = SPEC.by_name("LUT_CHUNK").max_tail


def twice(link, name: str, tail=(), **fields):
    """Send request ``name`` twice with one seq (a retry); return both replies."""
    seq = raw_seq(link)
    frame = encode(name, seq, tail=tail, **fields)
    send_raw(link, frame)
    first = wait_reply(link, seq)
    send_raw(link, frame)
    second = wait_reply(link, seq)
    assert first is not None and second is not None, f"{name}: a reply is missing"
    return first, second


def same_reply(a, b) -> bool:
    return (a.name, a.seq, a.fields, a.tail) == (b.name, b.seq, b.fields, b.tail)


def test_arm_repeated_with_the_same_seq_arms_once(link):
    n = 10
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([])
    start = (link.device_now_us() + 80_000) % WRAP
    first, second = twice(link, "ARM", start_us=start, length=n, crc32=link.table[1])
    assert first.name == "ACK", first  # not BUSY: the retry was not executed again
    assert same_reply(first, second)
    events = events_until(link, "TRIAL_DONE")
    pump(link, 0.1)
    events += list(link.events)
    names = [e.name for e in events]
    assert names.count("TRIAL_STARTED") == 1 and names.count("TRIAL_DONE") == 1, names
    assert events[names.index("TRIAL_DONE")]["reason"] == DoneReason.COMPLETE
    assert link.status()["state"] == DeviceState.READY


def test_lut_commit_resent_is_acknowledged(link):
    codes = trapezoid(link, 40)
    link.request("LUT_BEGIN", length=40, crc32=lut_crc(codes))
    for off in range(0, 40, PER_CHUNK):
        link.request("LUT_CHUNK", offset=off, tail=[int(c) for c in codes[off : off + PER_CHUNK]])
    first, second = twice(link, "LUT_COMMIT", length=40, crc32=lut_crc(codes))
    assert first.name == "ACK" and same_reply(first, second)
    again = link.request("LUT_COMMIT", length=40, crc32=lut_crc(codes))  # a resend with a new seq is idempotent too
    assert again.name == "ACK"
    st = link.status()
    assert (st["lut_state"], st["lut_length"]) == (LutState.VERIFIED, 40)
    link.table = (40, lut_crc(codes))  # committed by hand: arm it by name
    arm_soon(link)
    link.abort()


def test_lut_begin_and_chunk_resent(link):
    codes = trapezoid(link, 2 * PER_CHUNK)
    first, second = twice(link, "LUT_BEGIN", length=codes.size, crc32=lut_crc(codes))
    assert first.name == "ACK" and same_reply(first, second)
    for off in (0, PER_CHUNK):
        first, second = twice(link, "LUT_CHUNK", offset=off, tail=[int(c) for c in codes[off : off + PER_CHUNK]])
        assert first.name == "ACK" and same_reply(first, second)
    assert link.request("LUT_COMMIT", length=codes.size, crc32=lut_crc(codes)).name == "ACK"
    assert link.status()["lut_state"] == LutState.VERIFIED


def test_feet_chunk_resent(link):
    link.upload_lut(trapezoid(link, 10))
    link.request("FEET_BEGIN", count=3)
    first, second = twice(link, "FEET_CHUNK", offset=0, tail=[(1, 0x1), (4, 0x3)])
    assert first.name == "ACK", first
    assert same_reply(first, second)  # not OUT_OF_ORDER: the retry was not applied again
    link.request("FEET_CHUNK", offset=2, tail=[(6, 0x0)])
    assert link.status()["feet_count"] == 3
    arm_soon(link)
    link.abort()


def test_status_req_resent(link):
    first, second = twice(link, "STATUS_REQ")
    assert first.name == "STATUS" and same_reply(first, second)


def test_abort_repeated_with_the_same_seq_ends_the_trial_once(link):
    """Regression (device, fixed in ba8d14a): the retry cache held every byte a request produced, so a
    retried ABORT re-sent TRIAL_DONE and the host saw a second, stale one."""
    link.upload_lut(trapezoid(link, 30))
    link.upload_feet([(1, 0x1)])
    arm_soon(link)
    events_until(link, "FOOT")
    first, second = twice(link, "ABORT")
    assert first.name == "ACK" and same_reply(first, second)
    pump(link, 0.1)
    dones = [e for e in link.events if e.name == "TRIAL_DONE"]
    assert len(dones) == 1, [(e.seq, e.fields) for e in dones]


def test_a_duplicate_reply_does_not_answer_a_later_request(link):
    """Regression (link, fixed in ba8d14a): the second answer to a retried request stayed in
    Link._replies and was returned, 255 requests later, for another request with the same seq."""
    # a retried request: the device answers both copies, the link reads the first
    seq = raw_seq(link)
    frame = encode("HEARTBEAT", seq)
    send_raw(link, frame)
    assert wait_reply(link, seq) is not None
    send_raw(link, frame)  # the retry, answered again from the device's retry cache
    assert pump_until(link, lambda: seq in link._replies)  # the second answer waits, unread
    # the seq counter comes round again (1..255) after 254 more requests
    for _ in range(254):
        link.heartbeat()
    status = link.status()  # sent with the same seq as the old HEARTBEAT
    assert "state" in status, f"STATUS_REQ was answered by a stale reply: {status}"


def test_a_retry_after_unreadable_frames_still_gets_its_own_reply(link):
    """Error replies to garbage must not replace the reply a retry is owed."""
    seq = raw_seq(link)
    frame = encode("HEARTBEAT", seq)
    send_raw(link, frame)
    first = wait_reply(link, seq)
    send_raw(link, b"\x05\x01\x02\x00")  # an unreadable frame: ERROR seq 0
    send_raw(link, encode("HEARTBEAT", 0)[:-1][:3] + b"\x00")  # a truncated one
    send_raw(link, frame)  # the retry
    second = wait_reply(link, seq)
    assert first is not None and second is not None
    assert second.name == "ACK" and same_reply(first, second)
