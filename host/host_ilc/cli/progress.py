"""Progress on stderr, in place (only when stderr is a terminal): `simulate`'s iteration line, `learn`'s status line."""

from __future__ import annotations

import sys
import time


class ProgressLine:
    """Prints ``label k/N  MAER x %  elapsed s`` in place; silent when not a TTY."""

    def __init__(self, total: int, label: str = "ITN", stream=None, enabled: bool | None = None):
        self.total = total
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.start = time.monotonic()

    def __call__(self, k: int, maer: float) -> None:
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        self.stream.write(f"\r{self.label} {k}/{self.total}  MAER {maer:8.3f} %  {elapsed:6.1f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


class StatusLine:
    """Where a learning run is, in place on one line of a terminal (stderr; silent when it is not a TTY).

    Called with a :class:`host_ilc.lab.learn.Status`: ``ITN 3/10  playing  12.3 / 20.0 s  run: ~2:10 left``, or
    during a rest ``ITN 4/10  resting, 3 s to go``. The line stays under 80 columns.
    """

    WIDTH = 79

    def __init__(self, stream=None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._shown = False

    def __call__(self, status) -> None:
        if not self.enabled:
            return
        head = f"ITN {status.itn}/{status.last_itn}" if status.last_itn > 0 else f"ITN {status.itn}"
        if status.attempt:  # the failed attempts so far: this is the next one
            head += f" (attempt {status.attempt + 1})"
        if status.phase == "probing":
            head = "probe before ITN 0"
            body = f"playing {min(status.elapsed_s, status.duration_s):6.1f} / {status.duration_s:.1f} s"
        elif status.phase == "playing":
            body = f"playing {min(status.elapsed_s, status.duration_s):6.1f} / {status.duration_s:.1f} s"
        elif status.phase == "resting":
            body = f"resting, {max(0.0, status.duration_s - status.elapsed_s):.0f} s to go"
        elif status.phase == "settling":
            body = f"waiting for the robot to settle, {status.elapsed_s:.0f} of at most {status.duration_s:.0f} s"
        else:
            body = "uploading and syncing"
        eta = "" if status.eta_s is None else f"  run: ~{clock(status.eta_s)} left"
        text = f"{head}  {body}{eta}"[: self.WIDTH]
        self.stream.write("\r" + text.ljust(self.WIDTH))
        self.stream.flush()
        self._shown = True

    def clear(self) -> None:
        """Blank the line (before a printed line, and at the end)."""
        if self.enabled and self._shown:
            self.stream.write("\r" + " " * self.WIDTH + "\r")
            self.stream.flush()
            self._shown = False


def clock(seconds: float) -> str:
    """``2:05`` or ``1:02:05`` for a duration in s."""
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"
