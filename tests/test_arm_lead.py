"""ARM survives one lost frame and a stalled host.

A resent ARM is stamped when it is written, so losing the first ARM frame costs a resend (250 ms), not the
trial (the lead is 50-80 ms). If ARM still reaches the device after its start (START_IN_PAST: the host stalled
between stamping and writing), the trial is armed again with twice the lead, up to a bound, and says so; only
beyond the bound does the trial fail, with a message that names it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from host_ilc.device.link import DeviceError, Link
from host_ilc.lab.trial import TrialClock, arm_ahead, run_trial
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.protocol.codec import decode
from host_ilc.protocol.framing import FrameDecoder
from host_ilc.protocol.spec import ErrorCode

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
URL = f"sim://?config={ROBOT}&latency_ms=1"


def frame_name(data: bytes) -> str:
    return decode(next(iter(FrameDecoder().feed(data))), direction="host").name


class ArmWrites:
    """Watches the host's ARM frames: drops the first ``drop`` of them, and holds each ARM ``stall_s`` before
    writing it (a host descheduled between stamping and writing)."""

    def __init__(self, link, drop: int = 0, stall_s: float = 0.0):
        self.link, self.drop, self.stall_s = link, drop, stall_s
        self.starts: list[int] = []

    def __enter__(self):
        self._inner = self.link.port.write

        def write(data):
            if frame_name(data) == "ARM":
                frame = decode(next(iter(FrameDecoder().feed(data))), direction="host")
                self.starts.append(int(frame["start_us"]))
                if self.stall_s:
                    time.sleep(self.stall_s)
                if len(self.starts) <= self.drop:
                    return len(data)
            return self._inner(data)

        self.link.port.write = write
        return self

    def __exit__(self, *exc):
        self.link.port.write = self._inner


def near(start_us: int, stamp_us: int, link) -> bool:
    """The device starts from the stamp, on its own µs grid: within one output period (the other stamps are
    a reply timeout, 250 ms, away)."""
    diff = (start_us - stamp_us + (1 << 31)) % (1 << 32) - (1 << 31)
    return abs(diff) < 1e6 / link.info.output_rate_hz


def codes(link, n: int = 40) -> np.ndarray:
    return np.linspace(0, link.info.vmax_code // 2, n).round().astype(int)


def test_a_lost_arm_frame_is_resent_stamped_anew_and_the_trial_plays():
    with Link.open(URL) as link:
        c = codes(link)
        with ArmWrites(link, drop=1) as arms:
            res = run_trial(link, 0, c, [], SimMocapSource(), TrialClock(), lead_s=0.08)
        assert res.status == "ok", res.reason
        assert len(arms.starts) == 2  # the lost one and its resend
        # the resend was stamped when written, a reply timeout later: as far ahead of its sending as the first
        gap_us = (arms.starts[1] - arms.starts[0]) % (1 << 32)
        assert gap_us >= 0.8 * link.reply_timeout * 1e6
        started = next(e for e in res.events if e["name"] == "TRIAL_STARTED")
        assert near(started["start_us"], arms.starts[1], link) and res.timing.start_us == started["start_us"]
        assert res.notes == []  # recovered by the resend alone
        assert np.max(np.abs(res.y - res.y_true)) < 0.01  # the record is placed on the right start


def test_a_stalled_host_gets_a_longer_lead_and_the_trial_plays():
    with Link.open(URL) as link:
        c = codes(link)
        with ArmWrites(link, stall_s=0.2) as arms:  # every ARM written 200 ms after its stamp; the lead is 80 ms
            res = run_trial(link, 0, c, [], SimMocapSource(), TrialClock(), lead_s=0.08)
        assert res.status == "ok", res.reason
        assert len(arms.starts) >= 3
        assert res.notes and "armed again with a 160 ms lead" in res.notes[0]
        assert all("START_IN_PAST" not in (n or "") for n in [res.reason])
        started = next(e for e in res.events if e["name"] == "TRIAL_STARTED")
        assert near(started["start_us"], arms.starts[-1], link)


def test_past_the_bound_the_trial_fails_and_says_which_lead_was_tried():
    with Link.open(URL) as link:
        link.upload_lut(codes(link))
        link.upload_feet([])
        clock = TrialClock()
        clock.refresh(link, 6)
        notes: list[str] = []
        with ArmWrites(link, stall_s=0.5), pytest.raises(DeviceError) as err:
            arm_ahead(link, clock.sync.fit(), 0.08, max_lead_s=0.3, notes=notes)
        assert err.value.code == ErrorCode.START_IN_PAST
        assert "even with a 300 ms lead" in str(err.value)
        assert [n.split("with a ")[1] for n in notes] == ["160 ms lead", "300 ms lead"]


def test_a_learn_run_is_not_stopped_by_stalls_below_the_bound(tmp_path, capsys, monkeypatch):
    """Three stalled ARMs in a row stopped a learn run; now each trial is armed again and the run completes."""
    from host_ilc.cli import main

    real_arm = Link.arm

    def stalled_arm(self, start_us, table=None):  # the first ARM of every trial arrives 150 ms late
        def late():
            value = start_us() if callable(start_us) else start_us
            if not getattr(self, "_stalled_once", False):
                self._stalled_once = True
                time.sleep(0.15)
            return value

        self._stalled_once = False
        return real_arm(self, late, table)

    monkeypatch.setattr(Link, "arm", stalled_arm)
    url = f"sim://?config={ROBOT}&speed=20"
    code = main(["learn", "--port", url, "--config", str(ROBOT), "--trajectory", "S", "--run-dir",
                 str(tmp_path / "run"), "--trials", "3"])  # fmt: skip
    out = capsys.readouterr()
    assert code == 0, out.err
    assert (tmp_path / "run" / "trials" / "0002").is_dir()
    assert out.out.count("armed again with a") + out.err.count("armed again with a") >= 3
