"""Serve the simulated device on a pseudo-terminal (``host-ilc sim-device``).

A second process (``host-ilc info --port /dev/pts/N``, a serial terminal,
``learn``) then talks to it as to a real UNO.  The motion-capture stream of
the simulated robot can be sent as UDP datagrams (``--mocap-udp HOST:PORT``),
one line per frame: ``frame,time_s,x_cm``.
"""

from __future__ import annotations

import os
import select
import socket
import termios
import time
import tty

from .transport import SimTransport


class PtyServer:
    """Bridges a pseudo-terminal to a :class:`SimTransport`."""

    def __init__(self, transport: SimTransport, mocap_udp: tuple[str, int] | None = None):
        self.transport = transport
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave, termios.TCSANOW)
        self.path = os.ttyname(self.slave)
        self.mocap_udp = mocap_udp
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if mocap_udp else None
        self._sent_frames = -1

    def serve(self, duration: float | None = None) -> None:
        """Run until ``duration`` seconds have passed (forever if None) or KeyboardInterrupt."""
        end = None if duration is None else time.monotonic() + duration
        try:
            while end is None or time.monotonic() < end:
                ready, _, _ = select.select([self.master], [], [], 0.002)
                if ready:
                    try:
                        data = os.read(self.master, 4096)
                    except OSError:
                        data = b""
                    if data:
                        self.transport.host_write(data)
                out = self.transport.host_read(4096, timeout=0.0)
                if out:
                    os.write(self.master, out)
                self._publish_mocap()
        finally:
            self.close()

    def _publish_mocap(self) -> None:
        if self._sock is None:
            return
        frames, t, x = self.transport.device.mocap.frames(time.monotonic())
        new = frames > self._sent_frames
        if not new.any():
            return
        lines = [f"{int(f)},{tt:.6f},{xx:.6f}" for f, tt, xx in zip(frames[new], t[new], x[new], strict=True)]
        for i in range(0, len(lines), 40):
            self._sock.sendto(("\n".join(lines[i : i + 40]) + "\n").encode(), self.mocap_udp)
        self._sent_frames = int(frames[new][-1])

    def close(self) -> None:
        self.transport.close()
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self._sock is not None:
            self._sock.close()
