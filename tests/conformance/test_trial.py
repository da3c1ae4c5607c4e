"""Trials: ARM at a device time, playback of the table, the end of a trial, and refusals while armed."""

from __future__ import annotations

import pytest

from host_ilc.device.link import DeviceError, Link
from host_ilc.protocol.spec import DeviceState, DoneReason, ErrorCode, LutState

from .conftest import (
    WRAP,
    arm_soon,
    events_until,
    knots,
    make_probe,
    output_mismatch,
    played_codes,
    trapezoid,
    wrap_diff,
)


def refused(link, code: ErrorCode, fn, *args, **kwargs) -> DeviceError:
    with pytest.raises(DeviceError) as err:
        fn(*args, **kwargs)
    assert err.value.code == code, f"expected {code.name}, got {err.value}"
    return err.value


def test_trial_starts_at_the_armed_time_and_completes(link):
    n = knots(link)
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([])
    assert link.status()["feet_count"] == 0
    start = arm_soon(link, lead_us=100_000)
    assert link.status()["state"] in (DeviceState.ARMED, DeviceState.RUNNING)
    events = events_until(link, "TRIAL_DONE")
    names = [e.name for e in events]
    assert names == ["TRIAL_STARTED", "TRIAL_DONE"], names
    started, done = events
    assert abs(wrap_diff(started["start_us"], start)) <= 4, (started["start_us"], start)
    assert done["reason"] == DoneReason.COMPLETE
    assert done["samples"] == n
    assert wrap_diff(done.device_time_us, started["start_us"]) >= 0
    st = link.status()
    assert st["state"] == DeviceState.READY and st["lut_state"] == LutState.VERIFIED
    assert (st["output_code"], st["feet"]) == (0, 0)


def test_outputs_follow_the_table_and_end_at_zero(link, probe):
    n = knots(link)
    codes = trapezoid(link, n)
    link.upload_lut(codes)
    link.upload_feet([(0, 0xF)])
    log_start = len(probe.output_log())
    arm_soon(link)
    events = events_until(link, "TRIAL_DONE")
    started, done = events[0], events[-1]
    assert started.name == "TRIAL_STARTED"
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == n
    log = probe.output_log()[log_start:]
    assert log, "the probe saw no output during the trial"
    played = played_codes(log)
    vmax = link.info.vmax_code
    assert max(code for _t, code, _f in log) <= vmax
    assert max(played) == vmax  # the plateau was reached
    assert output_mismatch(link, probe, log, codes, started["start_us"]) is None
    assert len(set(played)) >= n // 2
    assert log[-1][1:] == (0, 0)
    assert probe.outputs() == (0, 0)
    assert any(feet == 0xF for _t, _c, feet in log)


def test_abort_mid_trial_stops_at_once(link, probe):
    n = 30
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([(0, 0x3), (2, 0xF)])
    arm_soon(link)
    events = events_until(link, "FOOT")  # knot 0
    events += events_until(link, "FOOT")  # knot 2: under way, output and feet on
    assert [e["sample"] for e in events if e.name == "FOOT"] == [0, 2]
    assert probe.outputs()[0] > 0 and probe.outputs()[1] == 0xF
    link.abort()
    assert probe.outputs() == (0, 0)
    done = events_until(link, "TRIAL_DONE")[-1]
    assert done["reason"] == DoneReason.ABORTED
    assert 3 <= done["samples"] < n
    st = link.status()
    assert (st["output_code"], st["feet"]) == (0, 0)
    assert st["state"] == DeviceState.READY and st["lut_state"] == LutState.VERIFIED
    assert probe.output_log()[-1][1:] == (0, 0)


def test_abort_while_armed_cancels_the_trial_and_keeps_the_table(link, probe):
    link.upload_lut(trapezoid(link, 10))
    link.upload_feet([(0, 0xF)])
    arm_soon(link, lead_us=500_000)
    link.abort()
    events = events_until(link, "TRIAL_DONE")
    assert [e.name for e in events] == ["TRIAL_DONE"]
    assert events[0]["reason"] == DoneReason.ABORTED and events[0]["samples"] == 0
    assert link.status()["state"] == DeviceState.READY
    assert all((c, f) == (0, 0) for _t, c, f in probe.output_log())
    # the same table plays again
    arm_soon(link, lead_us=30_000)
    done = events_until(link, "TRIAL_DONE")[-1]
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == 10
    assert probe.outputs() == (0, 0)


def test_abort_when_idle_is_acknowledged(link):
    link.abort()
    st = link.status()
    assert (st["output_code"], st["feet"]) == (0, 0)


def test_requests_refused_while_armed_and_running(link, probe):
    # a 4 s trial: the six refusals while it runs take a few round trips, which a loaded host can stretch past
    # a short one (a 0.4 s trial had ended, and the ARM was judged on its start time, not refused as BUSY)
    n = int(min(link.info.lut_capacity, 4 * link.info.knot_rate_hz + 1))
    codes = trapezoid(link, n)
    link.upload_lut(codes)
    link.upload_feet([(1, 0x1)])
    log_start = len(probe.output_log())
    arm_soon(link, lead_us=1_000_000)  # armed a while: the status below comes before the start, however loaded

    def busy_checks():
        refused(link, ErrorCode.BUSY, link.arm, (link.device_now_us() + 100_000) % WRAP)
        refused(link, ErrorCode.BUSY, link.request, "LUT_BEGIN", length=10, crc32=0)
        refused(link, ErrorCode.BUSY, link.request, "LUT_CHUNK", offset=0, tail=[0, 0])
        refused(link, ErrorCode.BUSY, link.request, "LUT_COMMIT", length=n, crc32=link.table[1])
        refused(link, ErrorCode.BUSY, link.request, "FEET_BEGIN", count=0)
        refused(link, ErrorCode.BUSY, link.request, "FEET_CHUNK", offset=0, tail=[(0, 0)])

    assert link.status()["state"] == DeviceState.ARMED
    busy_checks()
    events = events_until(link, "FOOT")  # running now
    assert link.status()["state"] == DeviceState.RUNNING
    busy_checks()
    assert link.status()["state"] == DeviceState.RUNNING  # still: every refusal above was made while it ran
    events += events_until(link, "TRIAL_DONE")
    # the refusals changed nothing: the trial played the whole table
    done = events[-1]
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == n
    assert [e.name for e in events].count("TRIAL_STARTED") == 1
    log = probe.output_log()[log_start:]
    assert output_mismatch(link, probe, log, codes, events[0]["start_us"]) is None
    st = link.status()
    assert (st["lut_state"], st["lut_length"]) == (LutState.VERIFIED, n)


def test_start_in_the_past_or_too_far_ahead(link, probe):
    link.upload_lut(trapezoid(link, 10))
    link.upload_feet([])
    log = probe.output_log()
    now = link.device_now_us()
    refused(link, ErrorCode.START_IN_PAST, link.arm, (now - 100_000) % WRAP)
    refused(link, ErrorCode.START_IN_PAST, link.arm, (now - 1000) % WRAP)
    refused(link, ErrorCode.START_IN_PAST, link.arm, (now + 0x7000_0000) % WRAP)  # ~31 minutes ahead
    assert link.status()["state"] == DeviceState.READY
    assert probe.output_log() == log
    arm_soon(link)  # still armable
    link.abort()


@pytest.mark.parametrize("exc_type", [RuntimeError, KeyboardInterrupt])
def test_leaving_the_with_block_by_an_exception_aborts(device_url, exc_type):
    probe = None
    with pytest.raises(exc_type):
        with Link.open(device_url) as dev:
            probe = make_probe(dev)
            if probe is None:
                pytest.skip("this target has no output probe")
            dev.upload_lut(trapezoid(dev, 40))
            dev.upload_feet([(0, 0xF), (1, 0x5)])
            arm_soon(dev)
            events_until(dev, "FOOT")
            events_until(dev, "FOOT")  # knot 1: under way
            assert probe.outputs()[0] > 0 and probe.outputs()[1] == 0x5
            raise exc_type("boom")
    assert probe.outputs() == (0, 0)
    assert probe.output_log()[-1][1:] == (0, 0)


def test_the_trial_ends_when_the_host_goes_silent(link):
    """Host silence on every target (the C core on native:// too): no frame from the host for the configured
    time ends the trial with reason HOST_SILENT, outputs zero and feet off."""
    n = 4 * link.info.knot_rate_hz + 1  # 4 s: longer than the targets' 2 s host-silence limit
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([(0, 0xF)])
    arm_soon(link)
    events = events_until(link, "TRIAL_DONE", heartbeat_s=None)  # silent from here on
    done = events[-1]
    assert done["reason"] == DoneReason.HOST_SILENT, done
    assert 0 < done["samples"] < n
    st = link.status()
    assert (st["output_code"], st["feet"]) == (0, 0)
