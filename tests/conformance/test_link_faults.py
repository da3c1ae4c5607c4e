"""Link faults that need the simulated device: host silence, reset, unplug, a noisy line, clock wrap.

These use ``sim://`` URL options and ``link.port.sim``; they skip when the
suite runs against another target.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest

from host_ilc.device.link import DeviceError, DeviceReset, Link, LinkError, PortError
from host_ilc.protocol.spec import BootReason, DeviceState, DoneReason, ErrorCode, LutState

from .conftest import (
    WRAP,
    SimProbe,
    arm_soon,
    events_until,
    is_sim,
    lut_crc,
    trapezoid,
    with_options,
    wrap_diff,
)


@pytest.fixture
def sim_url(device_url):
    if not is_sim(device_url):
        pytest.skip("needs the simulated device (sim://)")

    def make(**options) -> str:
        return with_options(device_url, **options)

    return make


@pytest.fixture
def open_sim(sim_url):
    """Open a sim link with extra URL options; closed at teardown."""
    with contextlib.ExitStack() as stack:

        def opener(hello_timeout: float = 4.0, **options) -> Link:
            return stack.enter_context(Link.open(sim_url(**options), hello_timeout=hello_timeout))

        yield opener


def off_throughout(log) -> bool:
    return all((code, feet) == (0, 0) for _t, code, feet in log)


# ---------------------------------------------------------------- host silence
def test_host_silence_ends_a_running_trial(open_sim):
    link = open_sim(host_silence_s=0.15, speed=4)  # the silence limit is in host seconds
    probe = SimProbe(link)
    n = 40  # 1.56 s of device time = 0.39 s of host time; the host falls silent after 0.15 s
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([(0, 0xF)])
    log_start = len(probe.output_log())
    arm_soon(link, lead_us=100_000)
    events = events_until(link, "TRIAL_DONE", heartbeat_s=None)  # say nothing
    assert [e.name for e in events] == ["TRIAL_STARTED", "FOOT", "TRIAL_DONE"]
    done = events[-1]
    assert done["reason"] == DoneReason.HOST_SILENT
    assert 0 < done["samples"] < n
    log = probe.output_log()[log_start:]
    assert any(feet == 0xF for _t, _c, feet in log), "the trial never got under way"
    assert log[-1][1:] == (0, 0) and probe.outputs() == (0, 0)
    st = link.status()
    assert (st["output_code"], st["feet"], st["state"]) == (0, 0, DeviceState.READY)


def test_heartbeats_keep_a_trial_alive(open_sim):
    link = open_sim(host_silence_s=0.3, speed=2)
    n = 20  # 0.76 s of device time = 0.38 s of host time, longer than the silence limit
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([])
    arm_soon(link)
    done = events_until(link, "TRIAL_DONE", heartbeat_s=0.03)[-1]
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == n


def test_host_silence_while_armed_never_energises(open_sim):
    """Regression (device, fixed in ba8d14a): host silence used to be judged only while RUNNING, so an
    ARMED trial whose host had gone still started (knot-0 feet on) and was ended only afterwards."""
    link = open_sim(host_silence_s=0.1, speed=8)
    probe = SimProbe(link)
    link.upload_lut(trapezoid(link, 12))
    link.upload_feet([(0, 0xF)])
    log_start = len(probe.output_log())
    arm_soon(link, lead_us=2_000_000)  # 0.25 s of host time: starts 0.15 s after the silence limit
    events = events_until(link, "TRIAL_DONE", heartbeat_s=None)
    assert events[-1]["reason"] == DoneReason.HOST_SILENT
    assert off_throughout(probe.output_log()[log_start:]), probe.output_log()[log_start:]


# ---------------------------------------------------------------- reset and unplug
def test_device_reset_mid_trial(sim_url, link):
    probe = SimProbe(link)
    table = link.upload_lut(trapezoid(link, 30))
    link.upload_feet([(0, 0x3), (1, 0xF)])
    arm_soon(link)
    events_until(link, "FOOT")
    events_until(link, "FOOT")  # knot 1: under way
    assert probe.outputs()[0] > 0 and probe.outputs()[1] == 0xF
    link.port.sim.reset()
    assert probe.outputs() == (0, 0)
    with pytest.raises(DeviceReset):
        link.status()
    assert link.resets == 1
    # the device came back empty and safe
    st = link.status()
    assert st["lut_state"] == LutState.EMPTY and st["state"] == DeviceState.IDLE
    assert (st["output_code"], st["feet"]) == (0, 0)
    assert link.table is None  # the host knows the device forgot its table, and arms nothing
    with pytest.raises(LinkError, match="no verified table"):
        arm_soon(link)
    with pytest.raises(DeviceError) as err:  # nor does the device arm the old table by itself
        arm_soon(link, 50_000, table=table)
    assert err.value.code == ErrorCode.NOT_READY
    assert probe.outputs() == (0, 0)


def test_unplug_mid_trial(open_sim):
    link = open_sim(host_silence_s=0.15, speed=4)
    probe = SimProbe(link)
    device = link.port.sim.device
    link.upload_lut(trapezoid(link, 40))
    link.upload_feet([(0, 0x3), (1, 0xF)])
    arm_soon(link)
    events_until(link, "FOOT")
    events_until(link, "FOOT")
    assert probe.outputs()[1] == 0xF
    link.port.sim.unplug()
    with pytest.raises(PortError):
        link.status()
    with pytest.raises(PortError):
        link.ping()
    # the device stops the trial by host silence
    deadline = link.clock() + 5.0
    while device.trial is not None and link.clock() < deadline:
        time.sleep(0.01)  # nothing to read: the cable is out
    assert device.trial is None, "the device kept playing after the host went away"
    assert probe.outputs() == (0, 0) and probe.output_log()[-1][1:] == (0, 0)
    assert device.state == DeviceState.READY
    link.close()  # does not raise with the cable out


# ---------------------------------------------------------------- handshake without a reset
def test_open_without_reset_asks_for_hello(open_sim):
    link = open_sim(hello_timeout=0.3, reset_on_open=0)
    assert link.info is not None and link.info.boot_reason == BootReason.POWER_ON
    assert link.status()["state"] == DeviceState.IDLE


def test_open_with_reset_reports_external_boot(sim_url, link):
    assert link.info.boot_reason == BootReason.EXTERNAL


# ---------------------------------------------------------------- a noisy line
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_upload_over_a_noisy_line_gives_exactly_the_table(open_sim, seed):
    link = open_sim(hello_timeout=1.5, corrupt=0.002, drop=0.001, seed=seed)
    rng = np.random.default_rng(seed)
    codes = rng.integers(0, link.info.vmax_code + 1, 200)
    link.upload_lut(codes)
    st = link.status()
    assert (st["lut_state"], st["lut_length"]) == (LutState.VERIFIED, codes.size)
    assert np.array_equal(link.port.sim.device.lut, codes)
    assert link.port.sim.device.lut_expected_crc == lut_crc(codes)
    feet = [(int(i), int(s)) for i, s in zip(range(5, 200, 9), rng.integers(0, 16, 200), strict=False)]
    link.upload_feet(feet)
    assert link.port.sim.device.feet_events == feet


# ---------------------------------------------------------------- device clock
def test_trial_across_the_device_clock_wrap(open_sim):
    link = open_sim(clock_offset_us=WRAP - 300_000)  # the device clock wraps 0.3 s after the port opens
    n = 12  # 0.44 s
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([(0, 0x1), (10, 0x2)])
    now = link.device_now_us()
    if now < WRAP // 2:
        pytest.skip("setup took too long: the clock wrapped before the trial")
    start = arm_soon(link)
    events = events_until(link, "TRIAL_DONE")
    started, foots, done = events[0], [e for e in events if e.name == "FOOT"], events[-1]
    assert abs(wrap_diff(started["start_us"], start)) <= 4
    assert done["reason"] == DoneReason.COMPLETE and done["samples"] == n
    assert done.device_time_us < started["start_us"]  # it did wrap
    at = wrap_diff(foots[1].device_time_us, started["start_us"])
    assert abs(at - 10 * 1e6 / link.info.knot_rate_hz) <= 1e6 / link.info.output_rate_hz + 8


def test_knot_rate_not_dividing_the_output_rate(open_sim):
    """Regression (device, fixed in ba8d14a): output slots were spaced by output_rate // knot_rate, so with
    a knot rate that does not divide the output rate the trial ended early, short of its last knot."""
    link = open_sim(knot_rate_hz=30)
    assert link.info.knot_rate_hz == 30 and link.info.output_rate_hz % 30
    codes = trapezoid(link, 10)
    link.upload_lut(codes)
    link.upload_feet([])
    arm_soon(link)
    events = events_until(link, "TRIAL_DONE")
    started, done = events[0], events[-1]
    assert done["reason"] == DoneReason.COMPLETE
    assert done["samples"] == 10
    # 9 knot intervals of 1/30 s of device time
    assert wrap_diff(done.device_time_us, started["start_us"]) >= 9 * 1e6 / 30 - 1e6 / link.info.output_rate_hz


def test_fast_device_plays_the_whole_table(open_sim):
    link = open_sim(speed=10)
    n = 40
    link.upload_lut(trapezoid(link, n))
    link.upload_feet([(39, 0x1)])
    start = arm_soon(link, lead_us=200_000)
    events = events_until(link, "TRIAL_DONE")
    assert abs(wrap_diff(events[0]["start_us"], start)) <= 4
    assert [(e["sample"], e["state"]) for e in events if e.name == "FOOT"] == [(39, 0x1)]
    assert events[-1]["reason"] == DoneReason.COMPLETE and events[-1]["samples"] == n
    assert SimProbe(link).outputs() == (0, 0)
