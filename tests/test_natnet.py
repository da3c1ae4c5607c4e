"""OptiTrack NatNet: the decoder (measure.natnet) against bytes packed by hand from the layout and against the
simulated device's encoder (device.simdevice.natnet_tx), and the live sources over UDP on loopback."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest

from host_ilc.device.simdevice import natnet_tx as tx
from host_ilc.device.simdevice.device import MocapStream
from host_ilc.measurement import natnet as nn
from host_ilc.measurement.base import Measurement, MeasurementError, MeasurementSettingError, TrialTiming, align

F32 = dict(rel=1e-6, abs=1e-7)  # what a float32 keeps of a number


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


# ---------------------------------------------------------------- bytes packed by hand, straight from the layout
def hand_frame(version: tuple[int, int]) -> bytes:
    """A NAT_FRAMEOFDATA datagram written field by field (docs/natnet.md's table), not with the encoder."""
    v41 = version >= (4, 1)

    def section(count: int, items: bytes) -> bytes:
        return struct.pack("<i", count) + (struct.pack("<i", len(items)) if v41 else b"") + items

    rb1 = struct.pack("<i", 1) + struct.pack("<fff", 0.25, 0.015, -0.5) + struct.pack("<ffff", 0.0, 0.6, 0.0, 0.8)
    rb1 += struct.pack("<f", 0.0004) + struct.pack("<h", 1)
    rb7 = struct.pack("<i", 7) + struct.pack("<fff", 1.0, 2.0, 3.0) + struct.pack("<ffff", 0, 0, 0, 1)
    rb7 += struct.pack("<f", 0.0) + struct.pack("<h", 0)  # not tracked
    lm = b""
    for marker, xyz in ((1, (0.3, 0.0, -0.5)), (3, (0.2, 0.0, -0.5))):
        lm += struct.pack("<i", (1 << 16) | marker) + struct.pack("<fff", *xyz) + struct.pack("<f", 0.012)
        lm += struct.pack("<h", 0) + struct.pack("<f", 0.0001)
    out = struct.pack("<i", 4242)  # frame number
    out += section(1, b"robot\0" + struct.pack("<i", 2) + struct.pack("<6f", 1, 2, 3, 4, 5, 6))  # marker sets
    out += section(1, struct.pack("<3f", 9.0, 8.0, 7.0))  # legacy other markers
    out += section(2, rb1 + rb7)  # rigid bodies
    out += section(1, struct.pack("<ii", 30, 1) + rb7)  # skeletons: id, its rigid bodies
    if v41:  # assets: id, rigid bodies, markers
        asset = struct.pack("<ii", 50, 1) + rb1 + struct.pack("<i", 1) + lm[:26]
        out += section(1, asset)
    out += section(2, lm)  # labeled markers
    out += section(1, struct.pack("<ii", 11, 2) + struct.pack("<i2f", 2, 1.5, 2.5) + struct.pack("<i1f", 1, 3.5))
    out += section(0, b"")  # devices
    out += struct.pack("<II", 0x01020304, 5)  # timecode, subframe
    out += struct.pack("<d", 1234.5678125)  # timestamp, s
    out += struct.pack("<QQQ", 1000, 2000, 3000)  # mid-exposure, data received, transmit
    if v41:
        out += struct.pack("<II", 77, 88)  # precision timestamp
    out += struct.pack("<h", 1)  # params (recording)
    out += struct.pack("<i", 0)  # end-of-data tag
    return struct.pack("<HH", 7, len(out)) + out


@pytest.mark.parametrize("version", [(3, 0), (3, 1), (4, 0), (4, 1)])
def test_the_decoder_reads_a_frame_packed_by_hand(version):
    frame = nn.decode_packet(hand_frame(version), version).body
    assert isinstance(frame, nn.Frame)
    assert frame.frame_number == 4242 and frame.version == version
    assert frame.marker_sets == (("robot", ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))),)
    assert frame.other_markers == ((9.0, 8.0, 7.0),)
    rb = frame.rigid_body(1)
    assert rb.position == pytest.approx((0.25, 0.015, -0.5), **F32)
    assert rb.rotation == pytest.approx((0.0, 0.6, 0.0, 0.8), **F32)
    assert rb.mean_error == pytest.approx(0.0004, **F32) and rb.tracking_valid
    assert not frame.rigid_body(7).tracking_valid and frame.rigid_body(2) is None
    assert frame.skeletons[0].id == 30 and frame.skeletons[0].rigid_bodies[0].id == 7
    if version >= (4, 1):
        (asset,) = frame.assets
        assert asset.id == 50 and asset.rigid_bodies[0].id == 1 and asset.markers[0].marker_id == 1
        assert (frame.precision_timestamp_secs, frame.precision_timestamp_frac_secs) == (77, 88)
    else:
        assert frame.assets == () and frame.precision_timestamp_secs == 0
    m1, m3 = frame.markers(1, 1), frame.markers(3, 1)
    assert m1[0].position == pytest.approx((0.3, 0.0, -0.5), **F32) and m1[0].model_id == 1
    assert m3[0].size == pytest.approx(0.012, **F32) and m3[0].residual == pytest.approx(0.0001, **F32)
    assert frame.markers(1, 2) == [] and len(frame.markers(3, None)) == 1
    assert frame.force_plates == (nn.AnalogData(11, ((1.5, 2.5), (3.5,))),) and frame.devices == ()
    assert (frame.timecode, frame.timecode_sub) == (0x01020304, 5)
    assert frame.timestamp == 1234.5678125
    assert (frame.stamp_mid_exposure, frame.stamp_data_received, frame.stamp_transmit) == (1000, 2000, 3000)
    assert frame.params == 1 and frame.end_tag == 0


def test_a_41_byte_count_that_disagrees_with_its_section_is_an_error():
    data = bytearray(hand_frame((4, 1)))
    # the rigid bodies' byte count follows frame number (4), marker sets (4+4+6+4+24), other markers (4+4+12), count
    at = 4 + 4 + (4 + 4 + 6 + 4 + 24) + (4 + 4 + 12) + 4
    assert struct.unpack_from("<i", data, at)[0] == 2 * 38
    struct.pack_into("<i", data, at, 2 * 38 + 2)
    with pytest.raises(nn.NatNetDecodeError, match="rigid bodies: the byte count says 78 bytes, its 2 items took 76"):
        nn.decode_packet(bytes(data), (4, 1))
    struct.pack_into("<i", data, at, 2 * 38 - 2)  # too few for its two bodies
    with pytest.raises(nn.NatNetDecodeError, match="rigid bodies count = 2 cannot fit"):
        nn.decode_packet(bytes(data), (4, 1))


def test_a_frame_in_another_versions_layout_does_not_decode():
    with pytest.raises(nn.NatNetDecodeError):
        nn.decode_packet(hand_frame((4, 1)), (3, 0))
    with pytest.raises(nn.NatNetDecodeError):
        nn.decode_packet(hand_frame((3, 0)), (4, 1))


def test_every_truncation_raises_the_decode_error_and_nothing_else():
    for version in tx.TX_VERSIONS:
        data = hand_frame(version)
        payload = data[4:]
        for k in range(len(payload) - 4):  # the end-of-data tag (last 4 bytes) is optional
            with pytest.raises(nn.NatNetDecodeError):
                nn.decode_frame(payload[:k], version)
            with pytest.raises(nn.NatNetDecodeError):
                nn.decode_packet(data[: 4 + k], version)  # the header's byte count says more
        assert nn.decode_frame(payload[:-4], version).end_tag is None


def test_the_server_info_packed_by_hand():
    body = b"Motive".ljust(256, b"\0") + bytes((3, 1, 2, 0)) + bytes((4, 1, 0, 0))
    body += struct.pack("<QHB", 10_000_000, 1511, 1) + bytes((239, 255, 42, 99))
    info = nn.decode_packet(struct.pack("<HH", 1, len(body)) + body, None).body
    assert info == nn.ServerInfo("Motive", (3, 1, 2, 0), (4, 1, 0, 0), 10_000_000, 1511, True, "239.255.42.99")
    assert info.version == (4, 1)
    short = nn.decode_server_info(body[:264])  # an older server: name and versions only
    assert short.clock_hz is None and short.version == (4, 1)


def test_a_connect_request_has_the_sdk_samples_layout():
    data = nn.connect_request((4, 1))
    mid, n = struct.unpack_from("<HH", data)
    assert (mid, n, len(data)) == (0, 271, 275)
    assert data[4:8] == b"Ping" and data[4 + 265 : 4 + 269] == bytes((4, 1, 0, 0))


def test_unknown_versions_are_refused_with_the_known_ones():
    with pytest.raises(nn.NatNetDecodeError, match=r"NatNet 2\.9 is not a version.*3\.0, 3\.1, 4\.0, 4\.1"):
        nn.decode_frame(hand_frame((3, 0))[4:], (2, 9))
    with pytest.raises(MeasurementSettingError, match=r"version='5\.0'.*Motive 3\.1 and later: 4\.1"):
        nn.NatNetOptions.parse("natnet:127.0.0.1?version=5.0")
    with pytest.raises(ValueError):
        tx.encode_frame(tx.TxFrame(1, 0.0), (4, 2))


# ---------------------------------------------------------------- the encoder against the decoder
def full_frame() -> tx.TxFrame:
    body = tx.TxRigidBody(1, (0.1, 0.02, -0.3), (0.0, math.sin(0.2), 0.0, math.cos(0.2)), 0.0003, 1)
    lost = tx.TxRigidBody(4, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0)
    marker = tx.TxMarker(tx.marker_id(1, 2), (0.5, 0.6, 0.7), 0.014, 0x04, 0.0002)
    return tx.TxFrame(
        number=99,
        timestamp=86_399.123456789,
        marker_sets=[("robot", [(1.0, 2.0, 3.0)]), ("all", [])],
        other_markers=[(0.1, 0.2, 0.3), (0.4, 0.5, 0.6)],
        rigid_bodies=[body, lost],
        skeletons=[(3, [lost, body]), (4, [])],
        assets=[(8, [body], [marker, marker])],
        labeled_markers=[marker, tx.TxMarker(tx.marker_id(0xFFFF, 0xFFFF), (0.0, 0.0, 0.0))],
        force_plates=[(1, [[1.0, 2.0], [], [3.0]])],
        devices=[(2, [[4.0]]), (3, [])],
        timecode=123,
        timecode_sub=45,
        stamps=(2**40, 2**40 + 5, 2**63 + 7),
        precision=(1_700_000_000, 123_456),
        params=3,
        end_tag=0,
    )


@pytest.mark.parametrize("version", tx.TX_VERSIONS)
def test_the_encoder_and_the_decoder_agree_on_every_version(version):
    sent = full_frame()
    got = nn.decode_packet(tx.encode_frame(sent, version), version).body
    assert got.frame_number == 99 and got.timestamp == sent.timestamp
    assert got.marker_sets == (("robot", ((1.0, 2.0, 3.0),)), ("all", ()))
    assert np.array(got.other_markers) == pytest.approx(np.array(sent.other_markers), **F32)
    assert [rb.id for rb in got.rigid_bodies] == [1, 4]
    assert got.rigid_bodies[0].position == pytest.approx(sent.rigid_bodies[0].position, **F32)
    assert got.rigid_bodies[0].rotation == pytest.approx(sent.rigid_bodies[0].rotation, **F32)
    assert [rb.tracking_valid for rb in got.rigid_bodies] == [True, False]
    assert [(s.id, [rb.id for rb in s.rigid_bodies]) for s in got.skeletons] == [(3, [4, 1]), (4, [])]
    if version >= (4, 1):
        assert got.assets[0].id == 8 and len(got.assets[0].markers) == 2
        assert (got.precision_timestamp_secs, got.precision_timestamp_frac_secs) == (1_700_000_000, 123_456)
    else:
        assert got.assets == () and got.precision_timestamp_secs == 0
    m = got.labeled_markers[0]
    assert (m.model_id, m.marker_id, m.params) == (1, 2, 4)
    assert (got.labeled_markers[1].model_id, got.labeled_markers[1].marker_id) == (0xFFFF, 0xFFFF)
    assert m.size == pytest.approx(0.014, **F32) and m.residual == pytest.approx(0.0002, **F32)
    assert got.force_plates == (nn.AnalogData(1, ((1.0, 2.0), (), (3.0,))),)
    assert got.devices == (nn.AnalogData(2, ((4.0,),)), nn.AnalogData(3, ()))
    assert (got.timecode, got.timecode_sub, got.params, got.end_tag) == (123, 45, 3, 0)
    assert (got.stamp_mid_exposure, got.stamp_data_received, got.stamp_transmit) == sent.stamps


def test_the_encoders_server_info_decodes():
    info = nn.decode_packet(tx.encode_server_info(natnet_version=(3, 1, 0, 0), data_port=5000), None).body
    assert (info.app_name, info.version, info.data_port, info.clock_hz) == ("host-ilc sim", (3, 1), 5000, tx.CLOCK_HZ)
    assert info.multicast is False


@pytest.mark.parametrize("up", ["y", "z"])
def test_the_axes_and_the_heading_round_trip(up):
    for heading in np.linspace(-3.1, 3.1, 13):
        q = tx.yaw_quaternion(heading, up)
        assert nn.heading_of(q, up) == pytest.approx(heading, abs=1e-12)
        p = tx.floor_to_natnet(12.5, -3.25, 1.5, up)
        assert nn.to_floor(p, up) == pytest.approx((12.5, -3.25, 1.5))
    if up == "y":
        assert tx.floor_to_natnet(1.0, 2.0, 3.0, "y") == pytest.approx((0.01, 0.03, -0.02))  # y -> -Z, height -> Y
    # a body tilted about its own x axis keeps its heading
    tilt = (math.sin(0.15), 0.0, 0.0, math.cos(0.15))
    yaw = tx.yaw_quaternion(0.7, up)
    q = _qmul(yaw, tilt)
    assert nn.heading_of(q, up) == pytest.approx(0.7, abs=1e-12)


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


# ---------------------------------------------------------------- options
def test_the_spec_and_its_defaults():
    o = nn.NatNetOptions.parse("natnet:192.168.1.10")
    assert (o.server, o.data_port, o.command_port, o.multicast, o.body, o.up, o.zero) == (
        "192.168.1.10", 1511, 1510, "239.255.42.99", 1, "y", True
    )  # fmt: skip
    # the default is the DEA's displacement: the markers on its rim beside feet 1 and 3, not the feet
    assert (o.x.op, [str(p) for p in o.x.points], o.axis) == ("distance", ["marker:5", "marker:6"], None)
    o = nn.NatNetOptions.parse("natnet:127.0.0.1:6001?body=3&up=z&version=4.0&multicast=0&markers=2,4&model=any")
    assert (o.data_port, o.command_port, o.body, o.up, o.version, o.multicast, o.x.markers, o.model) == (
        6001, 6000, 3, "z", (4, 0), None, [2, 4], None
    )  # fmt: skip
    assert nn.NatNetOptions.parse("natnet:h?body=5").model == 5  # the feet are the body's markers by default
    with pytest.raises(MeasurementSettingError, match="did you mean 'body'"):
        nn.NatNetOptions.parse("natnet:127.0.0.1?bodyy=1")
    with pytest.raises(MeasurementSettingError, match="address of the PC that runs Motive"):
        nn.NatNetOptions.parse("natnet:")
    with pytest.raises(MeasurementSettingError, match="up axis is y"):
        nn.NatNetOptions.parse("natnet:h?up=x")


# ---------------------------------------------------------------- live, on loopback
def free_pair() -> int:
    """A UDP port P on loopback with P - 1 free too (the simulated server's command port)."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
                try:
                    b.bind(("127.0.0.1", port - 1))
                except OSError:
                    continue
        return port
    raise RuntimeError("no free pair of UDP ports")


class Pumped:
    """A NatNetSender on a MocapStream made by hand, pumped from a thread."""

    def __init__(self, mocap, port, **kw):
        self.sender = tx.NatNetSender(mocap, ("127.0.0.1", port), **kw).start()

    def close(self):
        self.sender.close()


def transits(receiver, offset: float):
    """The receiver's buffered frames and each one's transit, s: its arrival on the host's clock less its transmit
    stamp read on the host's clock (the mocap clock less ``offset``). A loaded machine makes these long, never
    negative; the receiver's offset estimate is ``offset`` less the least of them."""
    frames = receiver.snapshot()
    hz = receiver.server_info.clock_hz
    sent = [f.frame.timestamp + (f.frame.stamp_transmit - f.frame.stamp_mid_exposure) / hz for f in frames]
    return frames, np.array([f.recv_host - (s - offset) for f, s in zip(frames, sent, strict=True)])


def planar_stream(t0: float, offset: float, n: int = 60, rate: float = 120.0):
    """A MocapStream with a planar pose published by hand: frames from host time t0 on."""
    mocap = MocapStream()
    t = t0 + np.arange(n) / rate
    k = np.arange(n)
    heading = 0.3 + 0.01 * k
    x, y = 10.0 + 0.05 * k, -4.0 + 0.02 * k
    feet = np.stack(
        [np.stack([x + 5.0 * np.cos(heading + i * np.pi / 2), y + 5.0 * np.sin(heading + i * np.pi / 2)], -1)
         for i in range(4)], 1,
    )  # fmt: skip
    pose = {"x": x, "y": y, "heading": heading, "feet": feet}
    pose.update({"true_" + key: v for key, v in pose.items()})
    mocap.publish(t, np.zeros(n), t0, offset, pose=pose)
    return mocap, t, pose


def test_the_pose_source_reads_the_simulated_stream_over_udp():
    port = free_pair()
    offset = 1234.5
    t0 = time.monotonic() + 0.3
    mocap, t, pose = planar_stream(t0, offset)
    sender = Pumped(mocap, port, rate_hz=120.0)
    try:
        source = nn.NatNetPoseSource(f"natnet:127.0.0.1:{port}?multicast=0")
        try:
            assert source.receiver.server_info.app_name == "host-ilc sim"  # asked on the command port
            assert source.receiver.version == (4, 1)
            i = 30
            got = source.pose(None, after_host=float(t[i]) - 1e-4)
            j = int(np.argmin(abs(t - got.t_host)))
            frames, transit = transits(source.receiver, offset)
            assert transit.min() >= -1e-6 and transit.max() < 1.0
            # the frame's exposure, on the host's clock: late by the offset's error, the least transit at most
            assert 0.0 - 1e-6 <= got.t_host - t[j] <= transit.max() + 1e-6
            assert j >= i - 1
            assert (got.x, got.y) == pytest.approx((pose["x"][j], pose["y"][j]), abs=2e-5)  # float32 of metres
            assert got.heading == pytest.approx(pose["heading"][j], abs=1e-6)
            assert got.feet == pytest.approx(pose["feet"][j], abs=2e-5)
            assert got.truth is None
            frames, transit = transits(source.receiver, offset)
            assert source.receiver.offset_s(frames) == pytest.approx(offset - transit.min(), abs=1e-6)
            # after the stream's last frame the camera keeps filming the robot where it stopped
            last = source.pose(None, after_host=float(t[-1]) + 0.1)
            assert (last.x, last.heading) == pytest.approx((pose["x"][-1], pose["heading"][-1]), abs=2e-5)
            assert source.receiver.stats.malformed == 0
        finally:
            source.close()
    finally:
        sender.close()


def test_a_1d_stream_is_sent_as_feet_1_and_3_and_the_source_measures_their_distance():
    port = free_pair()
    mocap = MocapStream()
    offset = -50.0
    t0 = time.monotonic() + 0.3
    n = 72
    t = t0 + np.arange(n) / 120.0
    x = 0.4 * np.sin(np.arange(n) / 10.0)  # cm
    mocap.publish(t, x, t0, offset)  # no pose: a 1D robot
    sender = Pumped(mocap, port, version=(3, 1))
    try:
        source = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0")
        try:
            assert source.receiver.version == (3, 1)
            source.before_trial(0)
            knots = t0 + np.arange(13) / 25.0  # a 0.48 s trial at 25 Hz from t0
            timing = TrialTiming(0, 0, 25, knots, 0.0)
            meas = source.collect(timing, None)
            assert meas.sync_t is None and meas.timebase == "host"
            frames, transit = transits(source.receiver, offset)
            assert transit.min() >= -1e-6 and transit.max() < 1.0
            # the offset the trial used: offset less the least transit of the frames it had (some of these)
            assert offset - transit.max() - 1e-6 <= meas.host_offset_s <= offset + 1e-6
            late = offset - meas.host_offset_s  # s: the host times of the frames are this much late
            t_m = t + offset  # the frames' NatNet times
            inside = meas.t >= t_m[0]
            k = np.round((meas.t[inside] - t_m[0]) * 120.0).astype(int)
            assert meas.t[inside] == pytest.approx(t_m[k], abs=1e-9)  # the stream's own frames, in order
            assert np.all(np.diff(k) == 1) and k[0] == 0  # each once, none lost
            assert t[k[-1]] >= knots[-1] + source.options.post_roll_s  # up to the post-roll after the last knot
            assert meas.x[inside] == pytest.approx(x[k], abs=1e-5)  # float32 of metres
            assert np.all(meas.t[~inside] < t_m[0])  # before: the camera filming the robot at rest
            assert meas.x[~inside] == pytest.approx(0.0, abs=1e-5)
            y, method = align(meas, timing)
            assert method == "timestamps"
            slope = 0.4 * 12.0  # cm/s at most: the frames' host times are `late` s late
            assert y == pytest.approx(np.interp(knots, t, x), abs=slope * late + 1e-5)
        finally:
            source.close()
    finally:
        sender.close()


def test_a_learn_trial_on_the_sim_device_measured_over_natnet():
    from host_ilc.device.link import Link
    from host_ilc.lab.trial import TrialClock, run_trial

    port = free_pair()
    offset = 2.5
    codes = np.round(600 * np.sin(np.linspace(0, np.pi, 26)) ** 2).astype(int)  # 1 s at 25 Hz
    with Link.open(f"sim://?natnet=127.0.0.1:{port}&mocap_offset_s={offset}") as link:
        source = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0")
        try:
            res = run_trial(link, 0, codes, [], source, TrialClock(), lead_s=0.2)
            assert res.status == "ok", res.reason
            assert res.alignment == "timestamps"
            frames, transit = transits(source.receiver, offset)
            assert transit.min() >= -1e-6 and transit.max() < 1.0
            assert offset - transit.max() - 1e-6 <= res.measurement.host_offset_s <= offset + 1e-6
            late = offset - res.measurement.host_offset_s  # s: the host times of the frames are this much late
            # the same trial as the simulated device's own stream measures it, aligned on its sync pulse
            mocap = link.port.sim.device.mocap
            _n, t, x = mocap.frames(time.monotonic())
            own, _ = align(Measurement(t, x, mocap.sync_times[-1], "host"), res.timing)
            assert np.ptp(own) > 0.01  # it moved
            slope = np.max(np.abs(np.diff(x) / np.diff(t)))  # cm/s: a timing error of `late` s is this × late
            assert res.y == pytest.approx(own, abs=2e-3 * np.ptp(own) + slope * late + 1e-5)
            assert res.y[0] == pytest.approx(0.0, abs=1e-6)  # the displacement at knot 0 is the origin
            assert source.receiver.stats.malformed == 0
        finally:
            source.close()


# ---------------------------------------------------------------- when things go wrong
def test_nothing_arriving_names_the_port_and_the_fixes():
    port = free_pair()
    source = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0&version=4.1&wait=0.2&command=0")
    try:
        now = time.monotonic()
        timing = TrialTiming(0, 0, 25, now + np.arange(5) / 25.0, 0.0)
        with pytest.raises(MeasurementError) as err:
            source.collect(timing, None)
        msg = str(err.value)
        assert f"no NatNet packet arrived on 0.0.0.0:{port}" in msg
        assert "Broadcast Frame Data" in msg and "firewall" in msg and "multicast=" in msg
        pose_source = nn.NatNetPoseSource(f"natnet:127.0.0.1:{port}?multicast=0&version=4.1&command=0", source.receiver)
        with pytest.raises(MeasurementError, match="no NatNet packet arrived"):
            pose_source.pose(None)
    finally:
        source.close()


def test_a_server_that_does_not_answer_asks_for_the_version():
    port = free_pair()
    with pytest.raises(MeasurementError, match=rf"no NatNet server answered at 127\.0\.0\.1:{port - 1}.*version="):
        nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0&connect=0.3")


def test_a_server_streaming_an_unknown_version_is_refused():
    port = free_pair()
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", port - 1))
    server.settimeout(2.0)

    def answer():
        try:
            _data, addr = server.recvfrom(1024)
            server.sendto(tx.encode_server_info(app_name="Motive", natnet_version=(4, 2, 0, 0)), addr)
        except OSError:
            pass

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    try:
        with pytest.raises(MeasurementError, match=r"'Motive'.*NatNet 4\.2 is not a version.*bitstream"):
            nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0")
    finally:
        thread.join(timeout=3)
        server.close()


def test_malformed_packets_are_counted_and_skipped_and_the_receiver_goes_on():
    port = free_pair()
    source = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0&version=4.1&command=0")
    try:
        good = tx.encode_frame(tx.TxFrame(1, 10.0, rigid_bodies=[tx.TxRigidBody(1, (0.0, 0.0, 0.0))]), (4, 1))
        bad = [b"\x07", b"\xff" * 40, good[:-20], struct.pack("<HH", 7, 4) + struct.pack("<i", -5), good[:4] + good]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for data in bad:
                s.sendto(data, ("127.0.0.1", port))
            s.sendto(good, ("127.0.0.1", port))
        assert source.receiver.wait(lambda frames: len(frames) == 1, 2.0)
        st = source.receiver.stats
        assert st.malformed == len(bad) and st.frames == 1 and st.packets == len(bad) + 1
        assert st.last_error.startswith("NatNetDecodeError")
        assert source.receiver._thread.is_alive()
    finally:
        source.close()


def test_frames_in_another_version_say_so():
    port = free_pair()
    source = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0&version=3.0&command=0&wait=0.3")
    try:
        frame = tx.TxFrame(1, 10.0, rigid_bodies=[tx.TxRigidBody(1, (0.0, 0.0, 0.0))], assets=[(1, [], [])])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(3):
                s.sendto(tx.encode_frame(frame, (4, 1)), ("127.0.0.1", port))
        now = time.monotonic()
        with pytest.raises(MeasurementError, match=r"3 could not be decoded as NatNet 3\.0.*version="):
            source.collect(TrialTiming(0, 0, 25, now + np.arange(3) / 25.0, 0.0), None)
    finally:
        source.close()


def test_a_body_that_is_not_in_the_frames_is_named_with_those_that_are():
    port = free_pair()
    t0 = time.monotonic()
    mocap, _t, _pose = planar_stream(t0, 0.0)
    sender = Pumped(mocap, port, body_id=2)
    try:
        source = nn.NatNetPoseSource(f"natnet:127.0.0.1:{port}?multicast=0")
        try:
            with pytest.raises(MeasurementError, match=r"none holds rigid body 1 \(bodies in the frames: 2\).*body="):
                source.pose(None)
        finally:
            source.close()
    finally:
        sender.close()


def test_the_sim_device_option_and_the_sender_refuse_a_bad_address():
    from host_ilc.device.simdevice.protocol_sim import SimURLError, parse_url

    _config, link = parse_url("sim://?natnet=127.0.0.1:7001")
    assert link["natnet"] == ("127.0.0.1", 7001)
    with pytest.raises(SimURLError, match="natnet='nope' must be HOST:PORT"):
        parse_url("sim://?natnet=nope")
    port = free_pair()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", port - 1))
        with pytest.raises(tx.NatNetSendError, match=f"command port 127.0.0.1:{port - 1}"):
            tx.NatNetSender(MocapStream(), ("127.0.0.1", port))


def test_the_clock_offset_is_the_largest_lead_whatever_the_jitter():
    """Frames exposed on a grid, each arriving 1 ms + a random jitter later: the estimate is the true offset less
    the least latency (1 ms, given as latency_ms), not the mean; the server's own latency comes off the stamps."""
    port = free_pair()
    receiver = nn.NatNetReceiver(nn.NatNetOptions.parse(f"natnet:127.0.0.1:{port}?multicast=0&version=4.1&command=0"))
    try:
        receiver.server_info = nn.ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), clock_hz=1_000_000)
        rng = np.random.default_rng(1)
        offset = 777.25
        for k in range(600):
            exposure = 100.0 + k / 120.0  # host s
            server = 0.004 + 0.003 * rng.random()  # exposure to transmit, s: in the stamps
            network = 0.001 + rng.exponential(0.004)
            mid = 5_000_000 + k * 10_000
            frame = nn.Frame((4, 1), k, timestamp=exposure + offset, stamp_mid_exposure=mid,
                             stamp_transmit=mid + round(server * 1e6))  # fmt: skip
            with receiver._cond:
                receiver._add(frame, exposure + server + network)
        assert receiver.offset_s() == pytest.approx(offset - 0.001, abs=2e-5)
        receiver.options.latency_s = 0.001
        assert receiver.offset_s() == pytest.approx(offset, abs=2e-5)
        # a repeat and a frame out of order are dropped; a clock that starts again empties the buffer
        with receiver._cond:
            receiver._add(nn.Frame((4, 1), 1, timestamp=100.0 + 590 / 120.0 + offset), 200.0)
        assert receiver.stats.stale == 1 and len(receiver.snapshot()) == 600
        with receiver._cond:
            receiver._add(nn.Frame((4, 1), 1, timestamp=0.5), 201.0)
        assert receiver.stats.restarts == 1 and len(receiver.snapshot()) == 1
    finally:
        receiver.close()


def test_the_pty_server_streams_natnet_from_its_loop():
    from host_ilc.device.simdevice.protocol_sim import parse_url
    from host_ilc.device.simdevice.pty import PtyServer
    from host_ilc.device.simdevice.transport import SimTransport

    port = free_pair()
    config, link = parse_url("sim://?mocap_offset_s=-3&start_x_cm=20&start_y_cm=-7&start_heading_deg=30")
    server = PtyServer(SimTransport(config, **link), natnet=("127.0.0.1", port))
    thread = threading.Thread(target=server.serve, args=(1.5,), daemon=True)  # it closes itself after
    thread.start()
    try:
        source = nn.NatNetPoseSource(f"natnet:127.0.0.1:{port}?multicast=0")
        try:
            pose = source.pose(None, after_host=time.monotonic())
            assert (pose.x, pose.y) == pytest.approx((20.0, -7.0), abs=2e-5)  # the robot at rest where it starts
            assert pose.heading == pytest.approx(math.radians(30), abs=1e-6)
            assert pose.feet.shape == (4, 2)
            assert np.hypot(*(pose.feet[0] - (20.0, -7.0))) == pytest.approx(config.planar.radius_cm, abs=1e-4)
            # The stream is on the mocap clock (host + mocap_offset_s): every frame arrives after the server's
            # transmit stamp, read on that clock, and well within a second of it (the host's own clock is 3 s
            # away). The offset is the one the frames' leads give: -3 s less the least transit of a frame, however
            # long a loaded machine kept the receiver from its socket (no bound on how small that least is).
            receiver = source.receiver
            assert receiver.wait(lambda frames: len(frames) >= 30, timeout=5.0)
            frames = receiver.snapshot()
            hz = receiver.server_info.clock_hz
            transits = [
                f.recv_host - (f.frame.timestamp + (f.frame.stamp_transmit - f.frame.stamp_mid_exposure) / hz + 3.0)
                for f in frames
            ]
            assert min(transits) >= -1e-6 and max(transits) < 1.0
            assert receiver.offset_s(frames) == pytest.approx(-3.0 - min(transits), abs=1e-6)
        finally:
            source.close()
    finally:
        thread.join(timeout=5)
    assert not thread.is_alive() and server.natnet.sent > 0


def test_a_trial_with_the_default_gait_over_natnet_measures_the_deas_displacement():
    """Feet 1 and 3 hold in turn as the DEA expands and contracts (the default gait): the default measurement,
    the markers on the DEA's rim, sees the whole stroke; the feet's own distance sees only part of it."""
    from host_ilc.device.link import Link
    from host_ilc.lab.trial import TrialClock, run_trial
    from host_ilc.robot import gait as gaits

    port = free_pair()
    offset = -7.25
    n = 51  # 2 s at 25 Hz
    codes = np.round(680 * np.sin(np.linspace(0, np.pi, n)) ** 2).astype(int)
    t = np.arange(n) / 25.0
    feet = gaits.load("default").events(t, codes / 680.0)
    assert any(mask & 0b101 for _k, mask in feet)  # feet 1 or 3 hold during the trial
    with Link.open(f"sim://?natnet=127.0.0.1:{port}&mocap_offset_s={offset}") as link:
        source = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0")
        feet13 = nn.NatNetSource(f"natnet:127.0.0.1:{port}?multicast=0&markers=1,3", receiver=source.receiver)
        try:
            res = run_trial(link, 0, codes, feet, source, TrialClock(), lead_s=0.2)
            assert res.status == "ok", res.reason
            frames, transit = transits(source.receiver, offset)
            late = offset - res.measurement.host_offset_s  # s: the frames' host times are this much late
            assert 0 <= late + 1e-6 and late <= transit.max() + 1e-6
            # the simulated robot's displacement as its own camera films it, aligned on the sync pulse
            mocap = link.port.sim.device.mocap
            _n, tf, xf = mocap.frames(time.monotonic())
            own, _ = align(Measurement(tf, xf, mocap.sync_times[-1], "host"), res.timing)
            own = own - own[0]  # zero=1: the displacement from knot 0 on
            assert np.ptp(own) > 0.01  # it moved
            slope = np.max(np.abs(np.diff(xf) / np.diff(tf)))
            assert res.y == pytest.approx(own, abs=2e-3 * np.ptp(own) + slope * late + 1e-5)
            # the feet's distance, markers 1 and 3, misses what a holding foot does not pass on
            y13, _ = align(feet13.collect(res.timing), res.timing)
            assert np.max(np.abs(y13 - own)) > 0.3 * np.ptp(own)
        finally:
            source.close()
