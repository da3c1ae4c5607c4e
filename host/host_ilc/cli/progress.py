"""A minimal progress line on stderr (only when stderr is a terminal)."""

from __future__ import annotations

import sys
import time


class ProgressLine:
    """Prints ``label k/N  MAER x %  elapsed s`` in place; silent when not a TTY."""

    def __init__(self, total: int, label: str = "iteration", stream=None, enabled: bool | None = None):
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
