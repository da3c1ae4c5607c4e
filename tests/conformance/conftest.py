"""Fixtures of the protocol conformance suite.

The suite runs against any device that speaks the trial protocol.  By default
that is the in-process simulated device (``sim://``).  Set
``HOST_ILC_CONFORMANCE_URL`` to run it against another port, e.g. the
emulated firmware's pseudo-terminal (``host-ilc emulate`` prints it) or a
real UNO.  Tests that look at the device's outputs use the ``probe`` fixture;
a target without a probe skips them.
"""

from __future__ import annotations

import os

import pytest

from host_ilc.link import Link

SIM_URL = "sim://?latency_ms=1&jitter_ms=0.2&seed=7"


@pytest.fixture
def device_url() -> str:
    return os.environ.get("HOST_ILC_CONFORMANCE_URL", SIM_URL)


@pytest.fixture
def link(device_url):
    with Link.open(device_url) as dev:
        yield dev


class SimProbe:
    """Reads the simulated device's outputs directly (the emulator records pins instead)."""

    def __init__(self, link: Link):
        self.device = link.port.sim.device

    def outputs(self) -> tuple[int, int]:
        return self.device.outputs()

    def output_log(self) -> list[tuple[float, int, int]]:
        return list(self.device.output_log)


@pytest.fixture
def probe(link):
    if hasattr(link.port, "sim"):
        return SimProbe(link)
    pytest.skip("this target has no output probe")


def send_raw(link: Link, data: bytes) -> None:
    """Write raw bytes (possibly malformed) to the device."""
    link.port.write(data)


def wait_reply(link: Link, seq: int, timeout: float = 1.0):
    """The device's reply with ``seq``, or None."""
    deadline = link.clock() + timeout
    while link.clock() < deadline:
        link._pump(0.01)
        reply = link._replies.pop(seq, None)
        if reply is not None:
            return reply
    return None


def wait_garbled(link: Link, before: int, timeout: float = 1.0) -> bool:
    """True once the device has reported an unreadable frame (ERROR with seq 0) since ``before``."""
    deadline = link.clock() + timeout
    while link.clock() < deadline:
        link._pump(0.01)
        if link._garbled > before:
            return True
    return False
