"""Odd NatNet frames (issue 26, item 3): stamped in the future, not finite, or too many items to decode."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_ilc.device.simdevice import natnet_tx as tx
from host_ilc.measurement import natnet as nn

OFFSET = 777.25
RATE = 120.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def receiver():
    r = nn.NatNetReceiver(nn.NatNetOptions.parse(f"natnet:127.0.0.1:{free_port()}?multicast=0&version=4.1&command=0"))
    r.server_info = nn.ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), clock_hz=1_000_000)
    yield r
    r.close()


def feed(receiver, n, ahead: dict[int, float], seed: int = 1):
    """Frames on a 120 Hz grid, each arriving after a random latency; frame k in ``ahead`` stamped that many
    seconds in the future. Returns the least latency of the frames stamped right."""
    rng = np.random.default_rng(seed)
    least = math.inf
    for k in range(n):
        exposure = 100.0 + k / RATE
        network = 0.001 + rng.exponential(0.003)
        if k not in ahead:
            least = min(least, network)
        frame = nn.Frame((4, 1), k, timestamp=exposure + OFFSET + ahead.get(k, 0.0))
        with receiver._cond:
            receiver._add(frame, exposure + network)
    return least


def test_one_frame_stamped_half_a_second_ahead_is_dropped_and_biases_nothing(receiver):
    least = feed(receiver, 600, {300: 0.5})
    frames = receiver.snapshot()
    assert receiver.stats.future == 1 and receiver.stats.stale == 0  # only the outlier is lost (it cost 94)
    assert [f.frame.frame_number for f in frames] == [k for k in range(600) if k != 300]
    assert receiver.offset_s() == pytest.approx(OFFSET - least, abs=1e-9)  # was OFFSET + 0.5 for 10 s


def test_the_newest_frame_stamped_ahead_does_not_move_the_offset_before_the_next_gives_it_away(receiver):
    least = feed(receiver, 300, {299: 0.5})
    assert receiver.stats.future == 0 and len(receiver.snapshot()) == 300  # not yet known for an outlier
    assert receiver.offset_s() == pytest.approx(OFFSET - least, abs=1e-9)


def test_a_clock_that_moves_on_is_followed_not_dropped(receiver):
    feed(receiver, 300, {k: 0.5 for k in range(150, 300)})  # the server's clock jumped 0.5 s at frame 150
    assert receiver.stats.future == 0 and receiver.stats.stale == 0
    assert receiver.offset_s() == pytest.approx(OFFSET + 0.5, abs=0.01)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    outliers=st.dictionaries(st.integers(5, 395), st.floats(0.1, 1e4), max_size=8),
    seed=st.integers(0, 2**16),
)
def test_frames_stamped_ahead_at_random_never_bias_the_offset(receiver, outliers, seed):
    """Any few frames, each stamped 0.1 s to 3 h ahead (no two in a row), anywhere in the stream: each is
    dropped when the next arrives, the others are kept, and the offset is the true one less the least latency
    of the frames stamped right. (Closer to FUTURE_S plus a frame period ahead, an outlier cannot be told from
    jitter for sure: it may be kept, and then biases the offset by at most its lead.)"""
    outliers = {k: v for k, v in outliers.items() if k - 1 not in outliers}
    with receiver._cond:
        receiver._frames.clear()
        receiver.stats = nn.ReceiverStats()
    least = feed(receiver, 400, outliers, seed)
    kept = [f.frame.frame_number for f in receiver.snapshot()]
    assert kept == [k for k in range(400) if k not in outliers]
    assert receiver.stats.future == len(outliers) and receiver.stats.restarts == 0
    assert receiver.offset_s() == pytest.approx(OFFSET - least, abs=1e-9)


# ---------------------------------------------------------------- not finite
def pose_frame(position, rotation=(0.0, 0.0, 0.0, 1.0), feet=None):
    feet = feet if feet is not None else [(0.05, 0.0, 0.0), (0.0, 0.0, -0.05), (-0.05, 0.0, 0.0), (0.0, 0.0, 0.05)]
    markers = [nn.LabeledMarker((1 << 16) | (i + 1), p, 0.01, 0, 0.0) for i, p in enumerate(feet)]
    markers += [nn.LabeledMarker((1 << 16) | 5, (0.06, 0.0, 0.0), 0.01, 0, 0.0)]
    markers += [nn.LabeledMarker((1 << 16) | 6, (-0.06, 0.0, 0.0), 0.01, 0, 0.0)]
    body = nn.RigidBody(1, position, rotation, 0.0, 1)
    return nn.Frame((4, 1), 1, rigid_bodies=(body,), labeled_markers=tuple(markers), timestamp=1.0)


BAD = st.sampled_from([math.nan, math.inf, -math.inf])


@settings(max_examples=100, deadline=None)
@given(where=st.integers(0, 6), value=BAD)
def test_a_pose_that_is_not_finite_is_no_pose(where, value):
    """A NaN or infinity anywhere in the body's position or rotation: the pose source takes the body for
    untracked (None), never a Pose of NaN; a finite frame still gives its pose."""
    src = nn.NatNetPoseSource.__new__(nn.NatNetPoseSource)
    src.options = nn.NatNetOptions.parse("natnet:h")
    state = [0.1, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0]
    good = src.pose_of(nn.Received(0.0, pose_frame(tuple(state[:3]), tuple(state[3:])), 0.0), 0.0)
    assert good is not None and all(math.isfinite(v) for v in (good.x, good.y, good.heading))
    state[where] = value
    rec = nn.Received(0.0, pose_frame(tuple(state[:3]), tuple(state[3:])), 0.0)
    assert src.pose_of(rec, 0.0) is None


@settings(max_examples=100, deadline=None)
@given(foot=st.integers(0, 3), axis=st.integers(0, 2), value=BAD)
def test_a_foot_or_a_rim_marker_that_is_not_finite_is_a_lost_marker(foot, axis, value):
    src = nn.NatNetSource.__new__(nn.NatNetSource)
    src.options = nn.NatNetOptions.parse("natnet:h")
    pose = nn.NatNetPoseSource.__new__(nn.NatNetPoseSource)
    pose.options = src.options
    feet = [[0.05, 0.0, 0.0], [0.0, 0.0, -0.05], [-0.05, 0.0, 0.0], [0.0, 0.0, 0.05]]
    feet[foot][axis] = value
    frame = pose_frame((0.1, 0.0, -0.2), feet=[tuple(f) for f in feet])
    got = pose.pose_of(nn.Received(0.0, frame, 0.0), 0.0)
    assert got is not None and got.feet is None  # the body's pose, no feet
    assert src.value(frame) == pytest.approx(12.0)  # the rim markers are fine
    rim = nn.Frame((4, 1), 1, labeled_markers=(nn.LabeledMarker((1 << 16) | 5, (value, 0.0, 0.0), 0.01, 0, 0.0),
                                             nn.LabeledMarker((1 << 16) | 6, (0.0, 0.0, 0.0), 0.01, 0, 0.0)))  # fmt: skip
    assert math.isnan(src.value(rim))  # a lost point: a gap, never an infinite displacement


# ---------------------------------------------------------------- decode time
SECTIONS = ("marker_sets", "other_markers", "rigid_bodies", "skeletons", "labeled_markers", "force_plates")


@settings(max_examples=80, deadline=None)
@given(counts=st.fixed_dictionaries({k: st.integers(0, 1500) for k in SECTIONS}), nested=st.integers(0, 3))
def test_no_packet_makes_the_decoder_read_more_than_its_item_budget(counts, nested):
    """Frames of any mix of sections (nested items too): one the datagram can carry decodes exactly when it
    holds at most MAX_ITEMS items, and is refused with the budget named when it holds more; the decoder never
    reads past the budget."""
    body = tx.TxRigidBody(1, (0.1, 0.0, 0.0))
    marker = tx.TxMarker(tx.marker_id(1, 1), (0.1, 0.0, 0.0))
    frame = tx.TxFrame(
        1,
        1.0,
        marker_sets=[("m", [(0.0, 0.0, 0.0)] * nested)] * counts["marker_sets"],
        other_markers=[(0.0, 0.0, 0.0)] * counts["other_markers"],
        rigid_bodies=[body] * counts["rigid_bodies"],
        skeletons=[(1, [body] * nested)] * counts["skeletons"],
        labeled_markers=[marker] * counts["labeled_markers"],
        force_plates=[(1, [[0.5] * nested])] * counts["force_plates"],
    )
    payload = tx.encode_frame_payload(frame, (4, 1))
    if len(payload) > 65535 - 4:
        return  # more than a datagram holds
    items = (
        counts["marker_sets"] * (1 + nested) + counts["other_markers"] + counts["rigid_bodies"]
        + counts["skeletons"] * (1 + nested) + counts["labeled_markers"] + counts["force_plates"] * (1 + 1 + nested)
    )  # fmt: skip
    data = tx.message(tx.FRAMEOFDATA, payload)
    if items <= nn.MAX_ITEMS:
        got = nn.decode_packet(data, (4, 1)).body
        assert len(got.marker_sets) == counts["marker_sets"] and len(got.labeled_markers) == counts["labeled_markers"]
        assert len(got.skeletons) == counts["skeletons"] and len(got.rigid_bodies) == counts["rigid_bodies"]
    else:
        with pytest.raises(nn.NatNetDecodeError, match=f"more than the {nn.MAX_ITEMS} a packet may hold"):
            nn.decode_packet(data, (4, 1))


def test_thirteen_thousand_empty_marker_sets_are_refused_at_their_count():
    data = tx.encode_frame(tx.TxFrame(1, 1.0, marker_sets=[("", [])] * 13000), (4, 1))
    assert len(data) <= 65535
    with pytest.raises(nn.NatNetDecodeError, match="marker sets count: 13000 items"):
        nn.decode_packet(data, (4, 1))


@pytest.mark.parametrize("field", ["t_host", "x", "y", "heading"])
def test_crawl_refuses_a_pose_that_is_not_finite_from_any_source(field):
    from host_ilc.measurement.base import MeasurementError
    from host_ilc.measurement.pose import Pose

    values = {"t_host": 1.0, "x": 2.0, "y": 3.0, "heading": 0.5}
    assert Pose(**values).finite("here") == Pose(**values)
    values[field] = math.nan
    with pytest.raises(MeasurementError, match=f"here: the robot's pose has {field}=nan"):
        Pose(**values).finite("here")
