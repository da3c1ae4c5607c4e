"""Runs a :class:`~.device.SimDevice` live between two simulated wires.

Each direction models what lies between a PC and an UNO: a base latency plus
random jitter per write (USB-serial), the serial line's byte time at the
configured baud (10 bits a byte), and optional byte corruption and drops.
Bytes keep their order.  A background thread feeds the device and polls its
timers; the host side reads and writes through :meth:`SimTransport.host_read`
and :meth:`SimTransport.host_write`.
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from host_ilc.device.simdevice.device import SimConfig, SimDevice
from host_ilc.protocol.spec import BootReason


class Disconnected(OSError):
    """The simulated USB cable was pulled."""


class Wire:
    """One direction of the link (FIFO of bytes with delivery times)."""

    def __init__(self, baud: int, latency_s: float, jitter_s: float, corrupt: float, drop: float, rng):
        self.byte_time = 10.0 / baud
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.corrupt = corrupt
        self.drop = drop
        self.rng = rng
        self.queue: collections.deque[tuple[float, int]] = collections.deque()
        self.free_at = 0.0
        self.sent = 0

    def send(self, data: bytes, now: float) -> None:
        if not data:
            return
        jitter = self.rng.exponential(self.jitter_s) if self.jitter_s > 0 else 0.0
        t = max(self.free_at, now + self.latency_s + jitter)
        for byte in data:
            t += self.byte_time
            if self.drop and self.rng.random() < self.drop:
                continue
            if self.corrupt and self.rng.random() < self.corrupt:
                byte ^= 1 << int(self.rng.integers(8))
            self.queue.append((t, byte))
        self.free_at = t
        self.sent += len(data)

    def take(self, now: float) -> bytes:
        out = bytearray()
        while self.queue and self.queue[0][0] <= now:
            out.append(self.queue.popleft()[1])
        return bytes(out)

    def take_frames(self, now: float) -> list[tuple[float, bytes]]:
        """The bytes delivered by ``now``, cut after each frame delimiter, each piece with the delivery time
        of its last byte (the device handles a frame when its delimiter arrives, not when its thread wakes)."""
        pieces: list[tuple[float, bytes]] = []
        chunk = bytearray()
        t_last = now
        while self.queue and self.queue[0][0] <= now:
            t_last, byte = self.queue.popleft()
            chunk.append(byte)
            if byte == 0:
                pieces.append((t_last, bytes(chunk)))
                chunk = bytearray()
        if chunk:
            pieces.append((t_last, bytes(chunk)))
        return pieces

    def next_time(self) -> float | None:
        return self.queue[0][0] if self.queue else None

    def pending(self, now: float) -> int:
        return sum(1 for t, _ in self.queue if t <= now)


class SimTransport:
    """A simulated device plus both wires, running in a daemon thread."""

    def __init__(
        self,
        config: SimConfig | None = None,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        corrupt: float = 0.0,
        drop: float = 0.0,
        reset_on_open: bool = True,
        clock=time.monotonic,
        device=None,
        natnet: tuple[str, int] | None = None,
    ):
        self.config = config or SimConfig()
        self.clock = clock
        rng = np.random.default_rng(self.config.seed + 1)
        baud = self.config.baud
        self.to_device = Wire(baud, latency_s, jitter_s, corrupt, drop, rng)
        self.to_host = Wire(baud, latency_s, jitter_s, corrupt, drop, rng)
        self.device = device if device is not None else SimDevice(self.config)
        self._cond = threading.Condition()
        self._closed = False
        self._unplugged = False
        now = self.clock()
        if reset_on_open:
            self.device.boot(now, BootReason.EXTERNAL)
        else:
            self.device.boot(now, BootReason.POWER_ON)
            self.device._hello_due = None  # already running: no HELLO until asked
            self.device.take_output()
        self._thread = threading.Thread(target=self._run, name="sim-device", daemon=True)
        self._thread.start()
        self.natnet = None  # natnet=(HOST, PORT): the motion capture as a NatNet stream, from a thread of its own
        if natnet is not None:
            from host_ilc.device.simdevice.natnet_tx import NatNetSender

            try:
                sender = NatNetSender(
                    self.device.mocap,
                    natnet,
                    rate_hz=self.config.mocap_rate_hz,
                    clock=clock,
                    radius_cm=self.config.planar.radius_cm,
                    rest_clock=self.lab_time,
                )
            except BaseException:
                self.close()
                raise
            self.natnet = sender.start()

    # ---------------------------------------------------------------- host side
    def host_write(self, data: bytes) -> int:
        with self._cond:
            self._check()
            self.to_device.send(bytes(data), self.clock())
            self._cond.notify_all()
        return len(data)

    def host_read(self, size: int, timeout: float | None) -> bytes:
        deadline = None if timeout is None else self.clock() + timeout
        out = bytearray()
        with self._cond:
            while True:
                self._check()
                out += self.to_host.take(self.clock())
                if len(out) >= size:
                    # put back what was not asked for
                    extra = out[size:]
                    for byte in reversed(extra):
                        self.to_host.queue.appendleft((0.0, byte))
                    return bytes(out[:size])
                now = self.clock()
                if deadline is not None and now >= deadline:
                    return bytes(out)
                nxt = self.to_host.next_time()
                wait = 0.05 if nxt is None else max(nxt - now, 0.0)
                if deadline is not None:
                    wait = min(wait, deadline - now)
                self._cond.wait(max(wait, 1e-4))

    def host_wait_s(self, limit_s: float, poll_s: float = 0.0002) -> float:
        """How long a server of this device on a port (:class:`~host_ilc.device.simdevice.pty.PtyServer`) may wait
        for the host before it must pass on the device's next byte, s (at most ``limit_s``): until that byte is
        due, ``poll_s`` while a request is still on its way to the device (its reply comes soon after), else
        ``limit_s``.  So a reply is not held back by the server's own polling (which would skew the clock sync's
        round trips: the reply later than the request by half the poll on average)."""
        with self._cond:
            now = self.clock()
            due = self.to_host.next_time()
            if due is not None:
                return min(max(due - now, 0.0), limit_s)
            return min(poll_s, limit_s) if self.to_device.queue else limit_s

    def host_in_waiting(self) -> int:
        with self._cond:
            return self.to_host.pending(self.clock())

    def host_reset_input(self) -> None:
        with self._cond:
            self.to_host.take(self.clock())

    # ---------------------------------------------------------------- the lab's time
    def lab_time(self) -> float:
        """The host time at which the camera films the robot now, in lab time (:meth:`SimDevice.lab_time`)."""
        with self._cond:
            return self.device.lab_time(self.clock())

    def lab_sleep(self, seconds: float) -> None:
        """The host waits ``seconds`` on purpose: it sleeps them, and the robot rests them in lab time
        (:meth:`SimDevice.lab_rest`), however long the sleep really took."""
        time.sleep(max(float(seconds), 0.0))
        with self._cond:
            self.device.lab_rest(seconds)

    # ---------------------------------------------------------------- the lab's hand
    def place(self, x: float, y: float, heading: float) -> tuple[float, float, float]:
        """Put the planar robot down by hand at ``(x, y)`` cm, heading rad (:meth:`SimDevice.place`)."""
        with self._cond:
            return self.device.place(self.clock(), x, y, heading)

    # ---------------------------------------------------------------- faults
    def reset(self, reason: BootReason = BootReason.EXTERNAL) -> None:
        """Reset the device now (outputs go safe, HELLO follows)."""
        with self._cond:
            self.device.boot(self.clock(), reason)
            self._cond.notify_all()

    def unplug(self) -> None:
        """Pull the cable: host I/O fails from now on; the device stops hearing the host."""
        with self._cond:
            self._unplugged = True
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=2)
        if getattr(self, "natnet", None) is not None:
            self.natnet.close()

    def _check(self) -> None:
        if self._unplugged:
            raise Disconnected("simulated device disconnected (USB cable pulled)")
        if self._closed:
            raise Disconnected("port closed")

    # ---------------------------------------------------------------- device thread
    def _run(self) -> None:
        with self._cond:
            while not self._closed:
                now = self.clock()
                if not self._unplugged:
                    # each frame at the time its last byte arrived: a late thread must not shift the device's
                    # timestamps (they would then carry the host's scheduling jitter into clock sync)
                    for t, chunk in self.to_device.take_frames(now):
                        self.device.receive(chunk, t)
                        out = self.device.take_output()
                        if out:
                            self.to_host.send(out, t)
                            self._cond.notify_all()
                self.device.poll(now)
                out = self.device.take_output()
                if out and not self._unplugged:
                    self.to_host.send(out, now)
                    self._cond.notify_all()
                nxt = self.to_device.next_time()
                active = self.device.trial is not None or self.device._hello_due is not None
                wait = 0.001 if active else 0.05
                if nxt is not None:
                    wait = min(wait, max(nxt - now, 0.0))
                if self.device.busy_until > now:
                    wait = min(wait, self.device.busy_until - now)
                self._cond.wait(max(wait, 1e-4))
