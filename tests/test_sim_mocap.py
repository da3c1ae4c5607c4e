"""The simulated device drives the simulated robot and publishes a motion-capture stream."""

import numpy as np
import pytest

from host_ilc.device.link import Link
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant


def run_trial(url, codes, lead_s=0.3):
    with Link.open(url) as dev:
        dev.upload_lut(codes)
        fit = dev.sync(seconds=0.5)
        now_host = dev.clock()
        start_host = now_host + lead_s
        dev.arm(int(fit.host_to_device_us(start_host)))
        started = dev.wait_event("TRIAL_STARTED", timeout=5)
        done = dev.wait_event("TRIAL_DONE", timeout=60)
        device = dev.port.sim.device
        frames = device.mocap.frames(dev.clock())
        end = start_host + (codes.size - 1) / dev.info.knot_rate_hz / dev.port.sim.config.rate  # the last knot
        t_host = frames[1] - device.mocap.offset_s
        # leave out the pre-roll filmed from ARM on, before knot 0 (the sync), and the post-roll after the last knot
        keep = (frames[1] >= device.mocap.sync_times[-1] - 1e-9) & (t_host <= end + 1e-9)
        frames = tuple(f[keep] for f in frames)
        return dev.info, fit, start_host, started, done, frames, device


@pytest.mark.parametrize("speed", [1.0, 8.0])
def test_trial_moves_the_robot_and_mocap_sees_it(speed):
    knots = 26  # 1 s at 25 Hz
    codes = np.round(np.linspace(0, 1, knots) * 600).astype(int)
    url = f"sim://?speed={speed}&clock_ppm=1300&latency_ms=1&mocap_offset_s=2.5"
    info, fit, start_host, started, done, (frame_no, t_mocap, x), device = run_trial(url, codes)
    rate = speed * (1 + 1300e-6)
    assert done["reason"] == 0 and done["samples"] == knots
    # the device started where it was asked (clock sync accurate to well below a knot)
    assert abs(fit.device_us_to_host(started["start_us"]) - start_host) < 1e-3
    # frames span the trial in the mocap's own clock (offset 2.5 s), compressed by the speed factor
    duration_device = (knots - 1) / info.knot_rate_hz
    assert t_mocap[0] == pytest.approx(start_host + 2.5, abs=2e-3)
    assert t_mocap[-1] - t_mocap[0] == pytest.approx(duration_device / rate, rel=0.02)
    assert frame_no.size == pytest.approx(duration_device * 120, abs=2)
    assert device.mocap.sync_times[-1] == pytest.approx(t_mocap[0])
    # the displacement is the default robot's response to the interpolated voltage
    plant = VoltagePlant(DEAParams.preset("default"), 1.0 / info.output_rate_hz)
    t_out = np.arange((knots - 1) * info.output_rate_hz // info.knot_rate_hz + 1) / info.output_rate_hz
    volts = np.round(np.interp(t_out, np.arange(knots) / info.knot_rate_hz, codes)) * info.kv_per_code
    expected = np.interp((t_mocap - t_mocap[0]) * rate, t_out, plant.run(volts).x)
    assert x == pytest.approx(expected, abs=1e-7)  # frame times rebuilt through the clock rate
    assert x.max() > 0.01  # it moved
    assert device.outputs() == (0, 0)


def test_mocap_noise_option():
    codes = np.full(26, 500)
    *_, (frame_no, t_mocap, x), device = run_trial("sim://?mocap_noise_cm=0.01&seed=3&speed=4", codes)
    assert x.size == t_mocap.size
    assert np.std(np.diff(x)) > 0.005  # noise of 0.01 cm per frame shows up frame to frame
