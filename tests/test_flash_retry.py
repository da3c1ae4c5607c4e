"""firmware flash tries again when avrdude misses the bootloader's window (not in sync), and only then."""

from __future__ import annotations

import pytest

from host_ilc.firmware import pio


class FakeRun:
    def __init__(self, failures):
        self.failures = list(failures)
        self.calls = 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.failures:
            raise pio.PioError(self.failures.pop(0))
        return 0, "avrdude: 8026 bytes of flash verified\n"


@pytest.fixture
def fake(monkeypatch, tmp_path):
    monkeypatch.setattr(pio, "AVRDUDE", tmp_path)  # exists: the uploader is there

    def install(failures):
        run = FakeRun(failures)
        monkeypatch.setattr(pio, "_run", run)
        return run

    return install


SYNC = "pio run ... failed (exit 1):\navrdude warning: attempt 10 of 10: not in sync: resp=0x3f\n"


def test_a_missed_bootloader_window_is_tried_again_and_said(fake):
    run = fake([SYNC])
    log = pio.upload("/dev/ttyACM0")
    assert run.calls == 2
    assert log.splitlines()[0] == "avrdude missed the bootloader (not in sync) 1 time(s); the next open reset it"
    assert "bytes of flash verified" in log


def test_another_failure_is_not_tried_again(fake):
    run = fake(["pio run ... failed (exit 1): avrdude: ser_open(): can't open device"])
    with pytest.raises(pio.PioError, match="can't open device"):
        pio.upload("/dev/ttyACM0")
    assert run.calls == 1


def test_three_misses_give_the_last_error(fake):
    run = fake([SYNC] * pio.UPLOAD_ATTEMPTS)
    with pytest.raises(pio.PioError, match="not in sync"):
        pio.upload("/dev/ttyACM0")
    assert run.calls == pio.UPLOAD_ATTEMPTS == 3
