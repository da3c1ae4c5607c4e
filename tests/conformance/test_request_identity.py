"""A reply, a retry and a table are each matched to the request they belong to, on every target.

- ``arm()`` after a failed upload arms nothing (the verified table of the upload before must not be armed);
- the host accepts a reply only when it names the request's type (``ref_type``), not for its seq alone;
- the device's retry cache is keyed on the request's type and seq: another request with the seq of the last
  one is executed, not answered with the last one's cached reply;
- the host's seq counter never uses 0 (the device's boot HELLO and its unreadable-frame errors carry seq 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from host_ilc.device.link import DeviceError, DeviceTimeout, LinkError
from host_ilc.protocol.codec import decode, encode
from host_ilc.protocol.framing import FrameDecoder
from host_ilc.protocol.spec import SPEC, DeviceState, ErrorCode, LutState

from .conftest import LossyWrites, arm_soon


def test_arm_after_a_failed_upload_arms_nothing(link):
    """Upload a; lose every frame of the upload of b (it raises); arm() must refuse, not arm a."""
    vmax = link.info.vmax_code
    a = np.random.default_rng(31).integers(0, vmax + 1, 50)
    b = np.random.default_rng(32).integers(0, vmax + 1, 50)
    link.upload_lut(a)
    link.upload_feet([])
    link.reply_timeout, link.retries = 0.05, 1  # every frame is lost: fail fast
    with LossyWrites(link, drop=range(100_000)), pytest.raises(DeviceTimeout):
        link.upload_lut(b)
    link.reply_timeout, link.retries = 0.25, 5
    assert link.table is None
    with pytest.raises(LinkError, match="no verified table to arm"):
        arm_soon(link, 200_000)
    st = link.status()
    assert st["state"] not in (DeviceState.ARMED, DeviceState.RUNNING) and (st["output_code"], st["feet"]) == (0, 0)
    assert st["lut_state"] == LutState.VERIFIED and st["lut_length"] == a.size  # a is there, but was not armed


def test_a_reply_naming_another_request_type_is_not_taken(link):
    """A late ACK with the request's seq but another request's type (from 255 requests ago) is ignored; the
    request's own reply is the one returned."""
    real_write, real_pump = link.port.write, link._pump
    planted, pending = [], []

    def write(data):
        frame = decode(next(iter(FrameDecoder().feed(data))), direction="host")
        if frame.name == "ABORT" and not planted:  # an ACK of HEARTBEAT with ABORT's seq, as if stale
            stale = encode("ACK", frame.seq, 0, ref_type=SPEC.by_name("HEARTBEAT").id, value=0)
            planted.append(decode(next(iter(FrameDecoder().feed(stale))), direction="device"))
            pending.append(frame.seq)
        return real_write(data)

    def pump(wait):
        real_pump(wait)
        if pending:  # it lands after whatever came: the first reply the request looks at is the stale one
            link._replies[pending.pop()] = planted[0]

    link.port.write, link._pump = write, pump
    try:
        reply = link.request("ABORT", expect=0)
    finally:
        link.port.write, link._pump = real_write, real_pump
    assert planted, "the stale reply was not planted"
    assert reply is not planted[0]
    assert reply["ref_type"] == SPEC.by_name("ABORT").id


def test_the_retry_cache_is_keyed_on_type_and_seq(link):
    """Two different requests with the same seq in a row: the second is executed and answered as itself."""
    status = link.status()
    assert "lut_state" in status
    link._seq -= 1  # the next request reuses the seq STATUS_REQ just had
    link.retries = 1
    reply = link.request("HEARTBEAT", expect=0)
    assert reply.name == "ACK" and reply["ref_type"] == SPEC.by_name("HEARTBEAT").id
    link._seq -= 1
    reply = link.request("STATUS_REQ")  # and back: executed again, the fresh status
    assert reply.name == "STATUS"


def test_the_seq_counter_never_uses_zero(link):
    """Past two wraps of the 8-bit seq, no request carries seq 0, and the link still works."""
    seqs = []
    real_write = link.port.write

    def record(data):
        seqs.append(decode(next(iter(FrameDecoder().feed(data))), direction="host").seq)
        return real_write(data)

    link.port.write = record
    try:
        for _ in range(520):
            link.heartbeat()
    finally:
        link.port.write = real_write
    assert 0 not in seqs and min(seqs) == 1 and max(seqs) == 255
    assert len(set(seqs)) == 255  # every other value is used
    a = np.arange(20) % (link.info.vmax_code + 1)
    link.upload_lut(a)
    link.upload_feet([])
    arm_soon(link, 100_000)
    link.abort()


def test_a_resent_arm_is_stamped_anew(link):
    """The first ARM frame is lost; its resend, a reply timeout later, carries a new start time as far ahead
    as the first did, and the device plays from a resent one (TRIAL_STARTED says which): on a loaded host the
    resend's reply can come after a second resend went out, which the device answers from its retry cache,
    so the start it plays from is a resend's, not always the last sent."""
    import time

    a = np.arange(20) % (link.info.vmax_code + 1)
    link.upload_lut(a)
    link.upload_feet([])
    for lead_us in (150_000, 600_000, 2_400_000):  # a loaded host: a longer lead
        base_us, base_host = link.device_now_us(), time.monotonic()
        stamps = []

        def start_us(base_us=base_us, base_host=base_host, lead_us=lead_us, stamps=stamps):
            stamps.append((base_us + int((time.monotonic() - base_host) * 1e6) + lead_us) % (1 << 32))
            return stamps[-1]

        try:
            with LossyWrites(link, drop={0}):
                sent = link.arm(start_us)
            break
        except DeviceError as err:
            if err.code != ErrorCode.START_IN_PAST:
                raise
    assert len(stamps) >= 2 and sent == stamps[-1] != stamps[0]
    started = link.wait_event("TRIAL_STARTED", timeout=10)
    period_us = 1e6 / link.info.output_rate_hz  # the firmware starts on its own tick (micros() counts by 4 µs)

    def apart(a, b):
        return abs(((a - b + (1 << 31)) % (1 << 32)) - (1 << 31))

    assert min(apart(started["start_us"], s) for s in stamps[1:]) < period_us  # a resend's start
    assert apart(started["start_us"], stamps[0]) > 0.2e6  # not the lost frame's (a reply timeout before)
    link.wait_event("TRIAL_DONE", timeout=10)
