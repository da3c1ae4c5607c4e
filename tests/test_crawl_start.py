"""The start of each crawl run (``host_ilc.lab.crawl_start``): put back by hand until the robot is within the
tolerances of the start pose, heading included; what a person at the robot is told; the simulated hands."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from host_ilc.errors import HostILCError
from host_ilc.lab.crawl_start import (
    HAND_HEADING_TOL_DEG,
    HAND_TRIES,
    HAND_XY_TOL_CM,
    Placement,
    StartError,
    at_start,
    heading_offset_deg,
    put_back,
)
from host_ilc.measurement.pose import Pose
from host_ilc.robot.planar import HAND_SIGMA_CM, HAND_SIGMA_DEG, by_hand

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
START = (np.array([1.0, 2.0]), math.radians(30.0))


def pose(x, y, heading_deg) -> Pose:
    return Pose(0.0, x, y, math.radians(heading_deg))


def test_heading_offsets_wrap_to_the_short_way_round():
    assert heading_offset_deg(math.radians(359.0), math.radians(1.0)) == pytest.approx(-2.0)
    assert heading_offset_deg(math.radians(1.0), math.radians(359.0)) == pytest.approx(2.0)
    assert heading_offset_deg(math.radians(30.0 + 720.0 + 5.0), math.radians(30.0)) == pytest.approx(5.0)
    assert heading_offset_deg(math.radians(211.0), math.radians(30.0)) == pytest.approx(-179.0)
    assert heading_offset_deg(math.radians(209.0), math.radians(30.0)) == pytest.approx(179.0)


def test_the_start_takes_both_tolerances():
    xy, heading = START
    assert at_start(pose(1.0, 2.0, 30.0), xy, heading)
    assert at_start(pose(1.0 + 0.99 * HAND_XY_TOL_CM, 2.0, 30.0 - 0.99 * HAND_HEADING_TOL_DEG), xy, heading)
    assert not at_start(pose(1.0 + 1.01 * HAND_XY_TOL_CM, 2.0, 30.0), xy, heading)  # the centre off
    assert not at_start(pose(1.0, 2.0, 30.0 + 1.01 * HAND_HEADING_TOL_DEG), xy, heading)  # turned, on the spot


def test_a_robot_at_its_start_is_not_touched_and_one_off_it_is_put_back_until_it_is_there():
    xy, heading = START
    asked = []
    assert put_back(lambda: pytest.fail("measured again"), asked.append, 2, xy, heading,
                    pose(1.05, 2.0, 31.0)) == (pose(1.05, 2.0, 31.0), 0)  # fmt: skip
    assert asked == []
    # turned 14 deg (a run's yaw): asked; the first placement misses by 3 deg, the second is within
    where = iter([pose(1.0, 2.0, 33.0), pose(1.01, 2.0, 30.5)])
    got, placements = put_back(lambda: next(where), asked.append, 3, xy, heading, pose(1.2, 2.1, 44.0))
    assert placements == 2 and got == pose(1.01, 2.0, 30.5)
    assert [a.attempt for a in asked] == [1, 2] and all(a.run == 3 for a in asked)
    assert asked[0].offset_deg == pytest.approx(14.0) and asked[1].offset_deg == pytest.approx(3.0)
    text = asked[0].describe()
    for words in ("centre at (1.00, 2.00) cm", "heading 30.0°", "0.22 cm from there", "turned 14.0° counter-clockwise",
                  f"within {HAND_HEADING_TOL_DEG:g}°"):  # fmt: skip
        assert words in text, text


def test_no_hand_or_a_hand_that_keeps_missing_is_an_error_that_says_what_to_do():
    xy, heading = START
    with pytest.raises(StartError, match=r"run 2 starts from the start pose.*turned 10\.0° clockwise.*--start walk"):
        put_back(lambda: None, None, 2, xy, heading, pose(1.0, 2.0, 20.0))
    asked = []
    with pytest.raises(StartError, match=rf"run 4: the robot is not at its start after {HAND_TRIES} placements"):
        put_back(lambda: pose(1.0, 2.0, 40.0), asked.append, 4, xy, heading, pose(1.0, 2.0, 40.0))
    assert len(asked) == HAND_TRIES


def test_the_simulated_hand_misses_as_a_hand_does():
    rng = np.random.default_rng(7)
    placed = np.array([by_hand((1.0, 2.0, 0.5), rng) for _ in range(4000)])
    assert placed[:, :2].mean(0) == pytest.approx([1.0, 2.0], abs=0.005)
    assert placed[:, :2].std(0) == pytest.approx([HAND_SIGMA_CM] * 2, rel=0.05)
    assert np.degrees(placed[:, 2]).std() == pytest.approx(HAND_SIGMA_DEG, rel=0.05)
    # within the tolerances nearly always: a second placement is the exception, not the rule
    inside = [at_start(Pose(0.0, x, y, th), (1.0, 2.0), 0.5) for x, y, th in placed]
    assert 0.97 < np.mean(inside) < 1.0


def test_the_simulated_device_is_put_back_between_trials_only_and_its_camera_films_it_there():
    from host_ilc.device.link import Link
    from host_ilc.measurement.pose import SimPoseSource

    with Link.open(f"sim://?config={CONFIG}&speed=20&hand_cm=0&hand_deg=0") as link:
        source = SimPoseSource()
        source.place(link, (0.7, -0.3), math.radians(-20.0))
        p = source.pose(link)
        assert (p.x, p.y, p.heading) == pytest.approx((0.7, -0.3, math.radians(-20.0)))
        assert link.port.sim.device.pose == pytest.approx((0.7, -0.3, math.radians(-20.0)))
        link.port.sim.device.trial = object()  # a trial armed: hands off
        with pytest.raises(RuntimeError, match="a hand must not touch it"):
            source.place(link, (0.0, 0.0), 0.0)
        link.port.sim.device.trial = None


def test_the_hand_option_is_checked():
    from host_ilc.device.simdevice.protocol_sim import SimURLError, parse_url

    assert parse_url("sim://?hand_cm=0.1&hand_deg=2")[0].hand_sigma == (0.1, 2.0)
    assert parse_url("sim://")[0].hand_sigma == (HAND_SIGMA_CM, HAND_SIGMA_DEG)
    with pytest.raises(SimURLError, match="option hand_deg='-1' is a standard deviation: give 0 or more"):
        parse_url("sim://?hand_deg=-1")


class Terminal:
    """stdin as a terminal, fed through a pipe (``select`` needs a file descriptor)."""

    def __init__(self, text: str):
        import os

        r, w = os.pipe()
        os.write(w, text.encode())
        os.close(w)
        self._f = os.fdopen(r)

    def isatty(self):
        return True

    def fileno(self):
        return self._f.fileno()

    def readline(self):
        return self._f.readline()


class Camera:  # a pose source that cannot move the robot (natnet, udp)
    name = "natnet"


def test_a_real_pose_source_without_a_terminal_has_no_hand(monkeypatch):
    from host_ilc.cli.live import hand

    monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
    assert hand(Camera(), None, None) is None
    assert hand(Camera(), None, None, {"start": "walk", "runs": 5}) is None
    assert hand(Camera(), None, None, {"start": "hand", "runs": 1}) is None  # one run: nothing to put back
    with pytest.raises(HostILCError, match="stdin is not a terminal: run crawl in a terminal, or give --start walk"):
        hand(Camera(), None, None, {"start": "hand", "runs": 5})


def test_the_person_at_the_robot_is_asked_on_stderr_and_abort_or_a_closed_stdin_ends_the_wait(capsys):
    from host_ilc.cli.live import hand
    from host_ilc.lab.live import LiveAbort, LiveHub

    asked = Placement(2, np.array([0.0, 0.0]), 0.0, pose(0.4, 0.0, 12.0), 1)
    hand(Camera(), None, None, stdin=Terminal("\n"))(asked)  # Enter: back to the crawl
    out = capsys.readouterr()
    assert out.out == ""  # stdout is --json's
    assert out.err.startswith("run 2: put the robot back at its start: centre at (0.00, 0.00) cm")
    assert "Press Enter" in out.err
    with pytest.raises(StartError, match="run 2: stdin closed while waiting.*--resume --start walk"):
        hand(Camera(), None, None, stdin=Terminal(""))(asked)
    # with the live view: a banner says what the terminal waits for, Abort ends the wait, the banner goes
    hub = LiveHub(client_queue=1000)
    client, _snapshot = hub.subscribe()
    hub.request_abort("the test")  # pressed while the terminal waits
    with pytest.raises(LiveAbort):
        hand(Camera(), None, hub, stdin=Terminal(""))(asked)
    banners = []
    while not client.queue.empty():
        m = json.loads(client.queue.get_nowait())
        if m["kind"] == "banner":
            banners.append(m["banner"])
    assert len(banners) == 2 and "run 2: put the robot back" in banners[0]["text"] and banners[1] is None
    assert "waits for Enter" in banners[0]["text"] and hub.state["banner"] is None


def test_the_commands_choices_are_the_starts():
    import argparse

    from host_ilc.cli import crawl as cli_crawl
    from host_ilc.lab.crawl_start import STARTS

    sub = argparse.ArgumentParser().add_subparsers()
    cli_crawl.register(sub)
    (action,) = [a for a in sub.choices["crawl"]._actions if "--start" in a.option_strings]
    assert tuple(action.choices) == STARTS
