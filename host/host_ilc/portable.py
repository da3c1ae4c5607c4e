"""What differs between the lab's Linux PC and its Windows PC (the one that runs OptiTrack Motive), in one place.

Everything else in host-ilc is written once for both: paths through :mod:`pathlib`, text files UTF-8 with
``\\n`` newlines whatever the platform, serial ports by pyserial (``/dev/ttyACM0`` or ``COM3``). What cannot be
written once is here, chosen at run time by what the platform has, never by an ``ImportError`` elsewhere:

- :func:`lock_file` / :func:`unlock_file`: the exclusive lock on a run directory's ``.lock`` (``fcntl.flock``
  on POSIX, ``msvcrt.locking`` on Windows; either is freed by the operating system when the process dies, so a
  killed run never leaves a stale lock);
- :func:`read_line`: a line from stdin that waits at most a given time, so that a prompt can also watch the
  live view's Abort (a reader thread: ``select`` takes no console on Windows);
- :data:`PTY` and :func:`require_pty`: the simulated device on a pseudo-terminal (``host-ilc sim-device``)
  exists on POSIX only; elsewhere it is refused in one line that names ``sim://``, which needs no terminal.

``tests/test_portable.py`` imports every module of the package with the POSIX-only modules blocked, and runs
``learn``, ``report``, ``plan`` and ``crawl`` that way (``tests/posixless.py``), so the Windows branches here
run in the suite. What that cannot cover (a real console, a COM port, Motive) is listed in ``docs/windows.md``.
"""

from __future__ import annotations

import os
import queue
import threading
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None
    import msvcrt
else:
    msvcrt = None

try:
    import termios  # noqa: F401  (only asked whether it exists)
except ImportError:
    PTY = False
else:
    PTY = True
#: Whether this platform has pseudo-terminals (``host-ilc sim-device``, ``emu://``'s UART bridge).

LOCKING = "flock" if fcntl is not None else "msvcrt"
#: How :func:`lock_file` locks here: ``"flock"`` (POSIX) or ``"msvcrt"`` (Windows).


def lock_file(path: str | Path) -> int | None:
    """Create or open ``path`` and lock it exclusively, without waiting.

    Returns
    -------
    int or None
        The open descriptor holding the lock (give it to :func:`unlock_file`), or None when another process
        holds the lock. The operating system frees the lock when the process ends, however it ends.
    """
    fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        else:
            os.lseek(fd, 0, os.SEEK_SET)
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)  # its first byte: a lock, not a record
    except OSError:  # BlockingIOError (flock), PermissionError or EDEADLOCK (msvcrt): held elsewhere
        os.close(fd)
        return None
    return fd


def unlock_file(fd: int, path: str | Path, remove: bool = False) -> None:
    """Release the lock :func:`lock_file` returned as ``fd``; ``remove`` also deletes ``path``.

    On POSIX the file is deleted while still held, so no other process can have taken it meanwhile; Windows
    cannot delete an open file, so there it is closed first and deleted if nobody opened it since.
    """
    if fcntl is not None:
        if remove:
            _unlink(path)
        os.close(fd)
        return
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)
    except OSError:
        pass  # closing frees it too
    os.close(fd)
    if remove:
        try:
            _unlink(path)
        except PermissionError:
            pass  # another process opened it meanwhile: its lock file now


def _unlink(path: str | Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


class _Lines:
    """A daemon thread that reads ``stream`` line by line into a queue (one per stream, for the process)."""

    def __init__(self, stream):
        self.stream = stream  # held, so that no other stream can take its id() while it is registered
        self.lines: queue.Queue[str] = queue.Queue()
        self.ended = False
        threading.Thread(target=self._read, args=(stream,), name="host-ilc stdin", daemon=True).start()

    def _read(self, stream) -> None:
        while True:
            try:
                line = stream.readline()
            except (OSError, ValueError):  # closed under us
                line = ""
            self.lines.put(line)
            if line == "":
                return


_readers: dict[int, _Lines] = {}
_readers_lock = threading.Lock()


def read_line(stream, timeout_s: float) -> str | None:
    """The next line of ``stream`` (with its newline; ``""`` once it has ended), or None if none came within
    ``timeout_s`` seconds.

    The same on every platform: a reader thread per stream, so it works on a Windows console (where ``select``
    takes sockets only), a pipe and a pseudo-terminal alike. A line typed while nobody asks is kept for the
    next call, as a terminal keeps it.
    """
    with _readers_lock:
        reader = _readers.get(id(stream))
        if reader is None:
            reader = _readers[id(stream)] = _Lines(stream)
    if reader.ended:
        return ""
    try:
        line = reader.lines.get(timeout=max(timeout_s, 0.0))
    except queue.Empty:
        return None
    if line == "":
        reader.ended = True
    return line


def require_pty(what: str, error: type[Exception] | None = None) -> None:
    """Refuse ``what`` (a feature that serves a pseudo-terminal) in one line where the platform has none.

    Raises
    ------
    error (default :class:`host_ilc.errors.HostILCError`)
        On Windows: naming ``sim://``, the simulated device in the host's own process, which needs no terminal.
    """
    if PTY:
        return
    if error is None:
        from host_ilc.errors import HostILCError as error
    raise error(
        f"{what} needs a pseudo-terminal, which this platform (Windows) does not have: give the simulated device "
        "as the port instead, --port 'sim://?config=robot.toml' (it runs inside host-ilc and needs no terminal)"
    )
