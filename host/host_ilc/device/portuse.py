"""Who holds a serial port: the processes that lock it or have it open, read from ``/proc`` (Linux, best effort).

host-ilc opens a device path with pyserial's ``exclusive=True`` (an ``flock(LOCK_EX | LOCK_NB)`` on its file
descriptor), so a second host-ilc on the same port is refused instead of sharing it and breaking both.
:func:`holders` names who holds it for that refusal's message (:func:`in_use`): the processes with an flock on
the port (``/proc/locks``: what refused ours), else those with it open (``/proc/PID/fd``), which is what
``host-ilc firmware flash`` checks before avrdude, which takes no lock, opens the port.

A pseudo-terminal's server (``host-ilc sim-device``, ``host-ilc emulate``) keeps its slave end open beside the
master and is no holder of it: it holds no lock there (one would refuse its first client) and a process that
also holds the pty's master is not counted as having the slave open. What cannot be read (another user's
processes, no ``/proc``) is skipped: the answer may be empty, never an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

PROC = Path("/proc")
#: What to do about a port another program holds.
ADVICE = (
    "close that program (another host-ilc, the Arduino IDE's serial monitor, pio device monitor, screen or "
    "minicom) or give another --port"
)
#: The longest command line a message quotes, characters.
COMMAND_CHARS = 100


@dataclass(frozen=True)
class Holder:
    """A process that holds a port: its pid and its command line (``""`` where it cannot be read)."""

    pid: int
    command: str = ""

    def __str__(self) -> str:
        return f"pid {self.pid} ({self.command})" if self.command else f"pid {self.pid}"


def lockers(path: str, proc: Path = PROC) -> set[int]:
    """The pids holding an flock on ``path`` (its file system and inode in ``proc/locks``); waiters are not."""
    try:
        st = os.stat(path)
        lines = (proc / "locks").read_text().splitlines()
    except (OSError, ValueError):
        return set()
    want = (os.major(st.st_dev), os.minor(st.st_dev), st.st_ino)
    pids = set()
    for line in lines:  # "1: FLOCK  ADVISORY  WRITE 1234 00:19:3 0 EOF" (a waiter: "1: -> FLOCK ...")
        fields = line.split()
        if len(fields) < 6 or fields[1] != "FLOCK":
            continue
        try:
            major, minor, inode = fields[5].split(":")
            if (int(major, 16), int(minor, 16), int(inode)) == want and int(fields[4]) > 0:
                pids.add(int(fields[4]))
        except ValueError:
            continue
    return pids


def openers(path: str, proc: Path = PROC) -> set[int]:
    """The pids other than this one with ``path`` open, less the server of a pseudo-terminal (who holds its master)."""
    target = os.path.realpath(path)
    index = target.removeprefix("/dev/pts/") if target.startswith("/dev/pts/") else None
    found = set()
    try:
        pids = [int(p.name) for p in proc.iterdir() if p.name.isdigit()]
    except OSError:
        return found
    for pid in pids:
        if pid == os.getpid():
            continue
        holds = serves = False
        try:
            fds = list((proc / str(pid) / "fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link == target:
                holds = True
            elif index is not None and link.endswith("ptmx") and _tty_index(proc, pid, fd.name) == index:
                serves = True
        if holds and not serves:
            found.add(pid)
    return found


def _tty_index(proc: Path, pid: int, fd: str) -> str | None:
    """The pty number a ``ptmx`` descriptor is the master of (its fdinfo's ``tty-index``), if it can be read."""
    try:
        for line in (proc / str(pid) / "fdinfo" / fd).read_text().splitlines():
            key, _, value = line.partition(":")
            if key == "tty-index":
                return value.strip()
    except OSError:
        pass
    return None


def command(pid: int, proc: Path = PROC) -> str:
    """``pid``'s command line, short: ``host-ilc info --port /dev/pts/3`` for ``/venv/bin/python /venv/bin/host-ilc
    info --port /dev/pts/3``; its name (``comm``) where it has none; ``""`` where neither can be read."""
    try:
        argv = [a.decode(errors="replace") for a in (proc / str(pid) / "cmdline").read_bytes().split(b"\0") if a]
    except OSError:
        argv = []
    if not argv:
        try:
            return (proc / str(pid) / "comm").read_text().strip()
        except OSError:
            return ""
    if os.path.basename(argv[0]).startswith("python") and len(argv) > 1 and not argv[1].startswith("-"):
        argv = argv[1:]  # a script run by the interpreter (an entry point such as host-ilc): name the script
    line = " ".join(" ".join([os.path.basename(argv[0]), *argv[1:]]).split())  # one line (python -c "...\n...")
    return line if len(line) <= COMMAND_CHARS else line[: COMMAND_CHARS - 1] + "…"


def holders(path: str, proc: Path = PROC) -> list[Holder]:
    """Who holds ``path``: the processes locking it where any can be seen, else those with it open; by pid."""
    pids = {pid for pid in lockers(path, proc) if (proc / str(pid)).is_dir()} or openers(path, proc)
    return [Holder(pid, command(pid, proc)) for pid in sorted(pids)]


def in_use(path: str, found: list[Holder]) -> str:
    """The one line for a port in use: the port, who holds it (where that can be read) and what to do."""
    if not found:
        return (
            f"the serial port {path!r} is in use by another program (which one cannot be read here; 'fuser -v "
            f"{path}' may name it): {ADVICE}."
        )
    who = " and ".join(str(h) for h in found)
    return f"the serial port {path!r} is in use by {who}: {ADVICE}."
