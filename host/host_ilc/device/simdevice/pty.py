"""Serve the simulated device on a pseudo-terminal (``host-ilc sim-device``).

A second process (``host-ilc info --port /dev/pts/N``, a serial terminal,
``learn``) then talks to it as to a real UNO, one at a time: host-ilc locks
the port it opens, so another host-ilc on the same pseudo-terminal is refused,
naming the first (:mod:`host_ilc.device.portuse`).  The motion-capture stream of
the simulated robot can be sent as UDP datagrams (``--mocap-udp HOST:PORT``),
one line per frame: ``frame,time_s,x_cm``, or written after each trial as
a CSV export ``take-NNNN.csv`` into a directory (``--mocap-dir DIR``) with
columns ``time,x,sync`` (s, cm, the device's sync output 0/1), as a
motion-capture system with a sync input exports a take; ``learn --mocap
csv:DIR?sync=sync`` reads it.  For a planar robot, ``--pose-udp HOST:PORT`` sends the body's pose as lines
``frame,time_s,x_cm,y_cm,heading_rad,foot1_x_cm,foot1_y_cm,...,foot4_y_cm``, and the CSV takes carry the same
as columns ``body_x,body_y,heading,foot1_x,...,foot4_y`` after ``time,x,sync`` (which stay as they were).
``--natnet HOST:PORT`` streams it as OptiTrack Motive does, NatNet frames
(:mod:`.natnet_tx`), which ``learn``/``crawl --mocap natnet:HOST:PORT`` read.
"""

from __future__ import annotations

import os
import select
import socket
import time
from pathlib import Path

import numpy as np

from host_ilc.atomic import write_csv
from host_ilc.device.simdevice.transport import SimTransport
from host_ilc.portable import require_pty

try:
    import termios
    import tty
except ImportError:  # Windows: PtyServer refuses in one line; write_take and the rest of this module still work
    termios = tty = None

#: Frames of the robot at rest recorded before the sync pulse in a CSV take (at least), s.
PRE_ROLL_S = 0.25


class PtyServer:
    """Bridges a pseudo-terminal to a :class:`SimTransport`."""

    def __init__(
        self,
        transport: SimTransport,
        mocap_udp: tuple[str, int] | None = None,
        mocap_dir: str | Path | None = None,
        natnet: tuple[str, int] | None = None,
        pose_udp: tuple[str, int] | None = None,
    ):
        require_pty("host-ilc sim-device (the simulated device on a serial port of its own)")
        self.transport = transport
        self.natnet = None
        if natnet is not None:
            from host_ilc.device.simdevice.natnet_tx import NatNetSender

            self.natnet = NatNetSender(
                transport.device.mocap,
                natnet,
                rate_hz=transport.config.mocap_rate_hz,
                clock=transport.clock,
                radius_cm=transport.config.planar.radius_cm,
                rest_clock=transport.lab_time,
            )
        # the slave end stays open here (the master sees no hang-up when a client closes) and unlocked: each
        # client opens the path anew and locks its own open file (Link.open's exclusive=True), so the first
        # client gets the port and a second is refused; a lock taken here would refuse the first
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave, termios.TCSANOW)
        self.path = os.ttyname(self.slave)
        self.mocap_udp = mocap_udp
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if mocap_udp else None
        self._sent_frames = -1
        self.pose_udp = pose_udp
        self._pose_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if pose_udp else None
        self._sent_pose = -1
        self.mocap_dir = Path(mocap_dir) if mocap_dir is not None else None
        if self.mocap_dir is not None:
            self.mocap_dir.mkdir(parents=True, exist_ok=True)
        self._takes = 0

    def serve(self, duration: float | None = None) -> None:
        """Run until ``duration`` seconds have passed (forever if None) or KeyboardInterrupt."""
        end = None if duration is None else time.monotonic() + duration
        try:
            while end is None or time.monotonic() < end:
                ready, _, _ = select.select([self.master], [], [], self.transport.host_wait_s(0.002))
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
                self._write_take()
                if self.natnet is not None:
                    self.natnet.pump()
        finally:
            self.close()

    def _publish_pose(self) -> None:
        if self._pose_sock is None:
            return
        got = self.transport.device.mocap.pose_frames(time.monotonic())
        if got is None:
            return
        frames, t, pose = got
        new = frames > self._sent_pose
        if not new.any():
            return
        lines = []
        for i in np.flatnonzero(new):
            feet = ",".join(f"{v:.6f}" for v in pose["feet"][i].ravel())
            lines.append(
                f"{int(frames[i])},{t[i]:.6f},{pose['x'][i]:.6f},{pose['y'][i]:.6f},{pose['heading'][i]:.6f},{feet}"
            )
        for i in range(0, len(lines), 20):
            self._pose_sock.sendto(("\n".join(lines[i : i + 20]) + "\n").encode(), self.pose_udp)
        self._sent_pose = int(frames[new][-1])

    def _publish_mocap(self) -> None:
        self._publish_pose()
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

    def _write_take(self) -> None:
        """After each trial, its frames as a CSV take (with pre-roll at rest and the sync pulse)."""
        if self.mocap_dir is None:
            return
        device = self.transport.device
        mocap = device.mocap
        with self.transport._cond:  # the device thread arms under this lock: see the trial and its frames together
            if len(mocap.sync_times) <= self._takes or device.trial is not None or time.monotonic() < mocap.end_host:
                return  # no new trial, or still playing (or filming its post-roll)
            _frames, t, x = mocap.frames(time.monotonic())
            planar = mocap.pose_frames(time.monotonic())
            sync_t = mocap.sync_times[-1]
            takes = len(mocap.sync_times)
        if t.size < 2:
            return
        self._takes = takes
        step = float(np.median(np.diff(t)))
        # the camera filmed from ARM on (the robot resting before knot 0); a take holds at least PRE_ROLL_S of
        # it, the first frame's robot repeated before it where ARM came later than that
        filmed = max(sync_t - t[0], 0.0)
        pre = t[0] - step * np.arange(max(1 if filmed < step else 0, round((PRE_ROLL_S - filmed) / step)), 0, -1)
        pulse_s = 0.010 / device.config.speed
        times = np.concatenate([pre, t])
        sync = ((times >= sync_t - 1e-9) & (times < sync_t + max(pulse_s, step))).astype(float)
        pose = None
        if planar is not None and planar[1].size == t.size:
            p = planar[2]
            pose = {"body_x": p["x"], "body_y": p["y"], "heading": p["heading"]}
            for f in range(4):
                pose[f"foot{f + 1}_x"], pose[f"foot{f + 1}_y"] = p["feet"][:, f, 0], p["feet"][:, f, 1]
            pose = {k: np.concatenate([np.full(pre.size, v[0]), v]) for k, v in pose.items()}  # at rest before
        write_take(
            self.mocap_dir / f"take-{self._takes:04d}.csv",
            times,
            np.concatenate([np.full(pre.size, x[0]), x]),
            sync,
            pose,
        )

    def close(self) -> None:
        self.transport.close()
        if self.natnet is not None:
            self.natnet.close()
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        for sock in (self._sock, self._pose_sock):
            if sock is not None:
                sock.close()


def write_take(path: Path, t: np.ndarray, x_cm: np.ndarray, sync: np.ndarray, pose: dict | None = None) -> None:
    """Write frames as a motion-capture take (columns ``time,x,sync``; s, cm, 0/1), atomically.

    The columns are the defaults of ``host_ilc.measurement.sources.CsvSource``, so ``learn --mocap csv:DIR?sync=sync``
    reads these takes as it reads a real system's exports.
    """
    write_csv(path, {"time": t, "x": x_cm, "sync": sync, **(pose or {})}, fmt="%.12g")
