"""Foot sequences: upload, playback (FOOT events and the feet outputs), and refusals."""

from __future__ import annotations

import pytest

from host_ilc.device.link import DeviceError
from host_ilc.protocol.spec import DeviceState, DoneReason, ErrorCode

from .conftest import arm_soon, events_until, trapezoid, wrap_diff


def refused(link, code: ErrorCode, fn, *args, **kwargs) -> DeviceError:
    with pytest.raises(DeviceError) as err:
        fn(*args, **kwargs)
    assert err.value.code == code, f"expected {code.name}, got {err.value}"
    return err.value


def dedupe(values) -> list:
    out = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


def test_foot_events_play_at_their_knots(link, probe):
    n = 16
    feet = [(0, 0x1), (3, 0x3), (7, 0xC), (10, 0x0), (12, 0xF), (15, 0x5)]
    link.upload_lut(trapezoid(link, n))
    link.upload_feet(feet)
    assert link.status()["feet_count"] == len(feet)
    log_start = len(probe.output_log())
    start = arm_soon(link)
    events = events_until(link, "TRIAL_DONE")
    started = [e for e in events if e.name == "TRIAL_STARTED"]
    assert len(started) == 1
    foots = [e for e in events if e.name == "FOOT"]
    assert [(e["sample"], e["state"]) for e in foots] == feet
    assert events.index(started[0]) < events.index(foots[0])
    # each foot switched at its knot's device time (within one output period)
    knot_us = 1e6 / link.info.knot_rate_hz
    slack = 1e6 / link.info.output_rate_hz + 8
    for e in foots:
        at = wrap_diff(e.device_time_us, started[0]["start_us"])
        assert abs(at - e["sample"] * knot_us) <= slack, f"FOOT {e['sample']} at {at} µs after knot 0"
    assert abs(wrap_diff(started[0]["start_us"], start)) <= 4
    done = events[-1]
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == n
    # the probe saw the feet take each state in turn, and go off at the end
    bits = [b for _t, _code, b in probe.output_log()[log_start:]]
    assert dedupe([0, *bits]) == dedupe([0, *(s for _i, s in feet), 0])
    assert probe.outputs() == (0, 0)


@pytest.mark.parametrize(
    "feet",
    [
        [(0, 1), (5, 2), (3, 4)],  # unsorted
        [(4, 1), (2, 0)],  # unsorted
        [(1, 1), (1, 2)],  # the same knot twice
        [(0, 0x10)],  # a fifth foot
        [(0, 1), (2, 0x80)],
        [(0, 0xFF)],
    ],
)
def test_bad_foot_sequence_is_refused(link, feet):
    link.upload_lut(trapezoid(link, 10))
    refused(link, ErrorCode.BAD_FEET, link.upload_feet, feet)
    # and the partial sequence cannot be played
    refused(link, ErrorCode.NOT_READY, arm_soon, link)
    st = link.status()
    assert (st["output_code"], st["feet"]) == (0, 0)


def test_arm_with_incomplete_foot_sequence_is_not_ready(link):
    link.upload_lut(trapezoid(link, 10))
    link.request("FEET_BEGIN", count=3)
    link.request("FEET_CHUNK", offset=0, tail=[(1, 0x1)])
    refused(link, ErrorCode.NOT_READY, arm_soon, link)
    link.request("FEET_CHUNK", offset=1, tail=[(4, 0x2), (6, 0x0)])
    arm_soon(link)  # complete now
    link.abort()


def test_foot_event_beyond_the_table_is_refused(link):
    link.upload_lut(trapezoid(link, 10))
    link.upload_feet([(2, 0x1), (10, 0x0)])  # knot 10 of a 10-knot table
    refused(link, ErrorCode.BAD_FEET, arm_soon, link)
    assert link.status()["state"] not in (DeviceState.ARMED, DeviceState.RUNNING)


def test_foot_sequence_above_capacity_is_too_large(link):
    cap = link.info.feet_capacity
    refused(link, ErrorCode.TOO_LARGE, link.request, "FEET_BEGIN", count=cap + 1)
    ack = link.request("FEET_BEGIN", count=cap)
    assert ack.name == "ACK"


def test_foot_chunk_out_of_order(link):
    link.request("FEET_BEGIN", count=4)
    refused(link, ErrorCode.OUT_OF_ORDER, link.request, "FEET_CHUNK", offset=2, tail=[(1, 1)])


def test_foot_chunk_past_the_announced_count(link):
    link.request("FEET_BEGIN", count=2)
    refused(link, ErrorCode.PAST_END, link.request, "FEET_CHUNK", offset=0, tail=[(1, 1), (2, 2), (3, 3)])
