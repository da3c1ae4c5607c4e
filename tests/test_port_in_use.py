"""One port, one host-ilc: a second process on a port another holds is refused in one line naming the holder.

host-ilc opens a device path exclusively (pyserial's ``exclusive=True``, an flock); ``firmware flash`` checks
that no process has the port open before avrdude (which takes no lock) does. The holder is named from /proc
(:mod:`host_ilc.device.portuse`). The processes here are real: ``host-ilc sim-device`` serves a pseudo-terminal,
a first process holds it, a second is refused.
"""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from conftest import require_emulator, sim_device_pty
from host_ilc.cli import main
from host_ilc.device import link as link_module
from host_ilc.device import portuse
from host_ilc.device.link import Link, PortError, PortInUse
from host_ilc.device.portuse import Holder, command, holders, in_use, lockers, openers

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
WAIT = 120  # s: generous, for a loaded machine; every wait below ends on a condition, not on the time

linux_only = pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals and /proc as on Linux")

#: A first process: holds the port with Link.open (its lock) until its stdin closes; pings the device for each line.
HOLD_LINK = (
    "import sys\nfrom host_ilc.device.link import Link\n"
    "with Link.open(sys.argv[1]) as dev:\n    print('open', flush=True)\n"
    "    for _line in sys.stdin:\n        dev.ping()\n        print('ping', flush=True)\n"
)
#: A first process that opens the port without a lock, as avrdude or screen does.
HOLD_FILE = (
    "import os, sys\nfd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)\nprint('open', flush=True)\nsys.stdin.read()\n"
)
#: A first process with an flock on a file, until its stdin closes.
HOLD_FLOCK = (
    "import fcntl, sys\nf = open(sys.argv[1], 'rb')\nfcntl.flock(f, fcntl.LOCK_EX)\nprint('open', flush=True)\n"
    "sys.stdin.read()\n"
)


@contextlib.contextmanager
def holding(code: str, path: str):
    """A separate process running ``code`` on ``path``: yields it once it says it holds the path."""
    proc = subprocess.Popen([sys.executable, "-c", code, path], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
    try:
        line = proc.stdout.readline()  # blocks until it holds the port (or dies)
        assert line.strip() == "open", proc.stderr.read()
        yield proc
    finally:
        proc.stdin.close()
        proc.wait(timeout=WAIT)


def still_talks(first: subprocess.Popen) -> None:
    """The first process's session is whole: a ping through its link is answered (the refusal broke nothing)."""
    first.stdin.write("\n")
    first.stdin.flush()
    assert first.stdout.readline().strip() == "ping", first.stderr.read() if first.poll() is not None else ""


def host_ilc(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "host_ilc", *argv], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)  # fmt: skip


def assert_refused(stderr: str, port: str, pid: int) -> None:
    """One line: the port, that it is in use, the holder's pid, what to do; never the cable's advice."""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    line = lines[0]
    assert line.startswith("host-ilc: error: ") and f"the serial port {port!r} is in use by pid {pid} (" in line, line
    assert "close that program" in line and "another --port" in line, line
    assert "reconnect" not in line and "plugged in" not in line and "cable" not in line, line


@pytest.fixture(scope="module")
def pty_port():
    """``host-ilc sim-device`` (the robot configuration's firmware) on a pseudo-terminal, for this module."""
    if sys.platform != "linux":
        pytest.skip("pseudo-terminals as on Linux")
    with sim_device_pty(f"config={ROBOT}", "--duration", "1800", module="host_ilc") as (port, _server):
        yield port


# ---------------------------------------------------------------- two processes on one sim-device pty
@linux_only
@pytest.mark.parametrize("command_name", ["info", "learn", "identify", "crawl"])
def test_a_second_process_on_a_held_pty_is_refused_in_one_line_naming_the_first(pty_port, tmp_path, command_name):
    mocap = f"csv:{tmp_path}?sync=sync&wait=5"
    argv = {
        "info": ["info", "--port", pty_port],
        "learn": ["learn", "--port", pty_port, "--config", str(ROBOT), "--trajectory", "S", "--trials", "1",
                  "--mocap", mocap, "--run-dir", str(tmp_path / "run")],
        "identify": ["identify", "--port", pty_port, "--config", str(ROBOT), "--mocap", mocap, "--run-dir",
                     str(tmp_path / "run")],
        "crawl": ["crawl", "--port", pty_port, "--config", str(ROBOT), "--path", "line", "--run-dir",
                  str(tmp_path / "run")],
    }[command_name]  # fmt: skip
    with holding(HOLD_LINK, pty_port) as first:
        second = host_ilc(*argv)
        still_talks(first)
    assert second.returncode == 2, second.stdout + second.stderr
    assert_refused(second.stderr, pty_port, first.pid)
    assert not (tmp_path / "run").exists()  # refused before a run directory was made


@linux_only
def test_a_second_host_ilc_info_is_refused_while_the_first_runs_and_gets_the_port_after_it(pty_port):
    first = subprocess.Popen([sys.executable, "-m", "host_ilc", "info", "--port", pty_port, "--sync-seconds", "600"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
    try:
        deadline = time.monotonic() + WAIT
        while first.pid not in lockers(pty_port):  # the first has opened (and locked) the port
            assert first.poll() is None and time.monotonic() < deadline, first.stderr.read() if first.poll() else ""
            time.sleep(0.05)
        second = host_ilc("info", "--port", pty_port)
        assert second.returncode == 2, second.stdout + second.stderr
        assert_refused(second.stderr, pty_port, first.pid)
        assert f"pid {first.pid} (python" in second.stderr and f"host_ilc info --port {pty_port}" in second.stderr
    finally:
        first.terminate()
        first.wait(timeout=WAIT)
    # the kernel dropped the first's lock with it, and the pty's server holds none: the port is free again
    again = host_ilc("info", "--port", pty_port, "--json")
    assert again.returncode == 0, again.stderr


# ---------------------------------------------------------------- firmware flash: avrdude takes no lock
@pytest.fixture
def fake_pio(tmp_path, monkeypatch):
    """A ``pio`` on PATH that records that it was run."""
    record = tmp_path / "pio-ran"
    pio = tmp_path / "bin" / "pio"
    pio.parent.mkdir()
    pio.write_text(f'#!/bin/sh\necho "$@" > {record}\n')
    pio.chmod(0o755)
    monkeypatch.setenv("PATH", f"{pio.parent}:{os.environ['PATH']}")
    return record


@linux_only
@pytest.mark.parametrize("hold", [HOLD_LINK, HOLD_FILE], ids=["host-ilc-lock", "open-without-lock"])
def test_flash_refuses_a_port_another_process_holds(pty_port, fake_pio, capsys, hold):
    with holding(hold, pty_port) as first:
        code = main(["firmware", "flash", "--port", pty_port, "--project", str(ROOT)])
        if hold == HOLD_LINK:
            still_talks(first)
    assert code == 2
    assert_refused(capsys.readouterr().err, pty_port, first.pid)
    assert not fake_pio.exists()  # PlatformIO never ran


@linux_only
def test_flash_goes_ahead_on_a_port_only_its_pty_server_holds(pty_port, fake_pio, capsys):
    assert main(["firmware", "flash", "--port", pty_port, "--project", str(ROOT)]) == 0
    assert f"--upload-port {pty_port}" in fake_pio.read_text()


# ---------------------------------------------------------------- the link asks for the lock, and says what refused it
def test_link_open_locks_a_device_path_and_leaves_urls_to_their_handlers(monkeypatch):
    asked = {}

    def record(url, **kwargs):
        asked[url] = kwargs.get("exclusive")
        raise serial.SerialException(f"could not open port {url}: stop here")

    monkeypatch.setattr(link_module.serial, "serial_for_url", record)
    for url in ("/dev/ttyACM0", "sim://?latency_ms=1", "loop://"):
        with pytest.raises(PortError):
            Link.open(url, hello_timeout=0.1)
    assert asked == {"/dev/ttyACM0": True, "sim://?latency_ms=1": None, "loop://": None}


def test_a_refused_lock_says_in_use_and_who_not_the_cable(monkeypatch):
    def refuse(url, **_kwargs):
        raise serial.SerialException(
            errno.EAGAIN, f"Could not exclusively lock port {url}: [Errno 11] Resource temporarily unavailable"
        )

    monkeypatch.setattr(link_module.serial, "serial_for_url", refuse)
    monkeypatch.setattr(portuse, "holders", lambda path: [Holder(4321, "host-ilc learn --port /dev/ttyACM0")])
    with pytest.raises(PortInUse) as err:
        Link.open("/dev/ttyACM0", hello_timeout=0.1)
    assert str(err.value) == (
        "the serial port '/dev/ttyACM0' is in use by pid 4321 (host-ilc learn --port /dev/ttyACM0): close that "
        "program (another host-ilc, the Arduino IDE's serial monitor, pio device monitor, screen or minicom) or "
        "give another --port."
    )


def test_in_use_without_a_readable_holder_still_says_what_to_do():
    line = in_use("/dev/ttyACM0", [])
    assert "is in use by another program" in line and "fuser -v /dev/ttyACM0" in line and "another --port" in line
    two = in_use("/dev/ttyACM0", [Holder(1, "a"), Holder(2)])
    assert "in use by pid 1 (a) and pid 2:" in two


# ---------------------------------------------------------------- who holds it: /proc, faked and real
def fake_proc(root: Path, locks: str = "", procs: dict | None = None) -> Path:
    """A /proc with ``locks`` and, per pid, ``{"cmdline": bytes, "comm": str, "fd": {n: target}, "fdinfo": {n: text}}``."""
    root.mkdir()
    (root / "locks").write_text(locks)
    for pid, parts in (procs or {}).items():
        d = root / str(pid)
        (d / "fd").mkdir(parents=True)
        (d / "fdinfo").mkdir()
        if "cmdline" in parts:
            (d / "cmdline").write_bytes(parts["cmdline"])
        if "comm" in parts:
            (d / "comm").write_text(parts["comm"] + "\n")
        for n, target in parts.get("fd", {}).items():
            (d / "fd" / str(n)).symlink_to(target)
        for n, text in parts.get("fdinfo", {}).items():
            (d / "fdinfo" / str(n)).write_text(text)
    (root / "self").mkdir()  # not a pid
    return root


def fake_port(tmp_path):
    """A file standing for a port, its /proc/locks key (MAJOR:MINOR:INODE, hex device numbers) and another
    inode's key on the same device."""
    port = tmp_path / "ttyACM0"
    port.write_text("")
    st = os.stat(port)
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}"
    return port, f"{dev}:{st.st_ino}", f"{dev}:{st.st_ino + 1}"


@linux_only
def test_lockers_reads_the_flocks_on_the_ports_inode_from_proc_locks(tmp_path):
    port, key, other = fake_port(tmp_path)
    locks = (
        f"1: FLOCK  ADVISORY  WRITE 101 {key} 0 EOF\n"
        f"1: -> FLOCK  ADVISORY  WRITE 102 {key} 0 EOF\n"  # waiting for it, not holding it
        f"2: POSIX  ADVISORY  WRITE 103 {key} 0 EOF\n"  # a record lock: not what refuses an flock
        f"3: FLOCK  ADVISORY  WRITE 104 {other} 0 EOF\n"  # another file
        "4: FLOCK  ADVISORY  WRITE garbage\n"
        f"5: FLOCK  ADVISORY  WRITE 0 {key} 0 EOF\n"  # a holder in another pid namespace
    )
    proc = fake_proc(tmp_path / "proc", locks)
    assert lockers(str(port), proc) == {101}
    assert lockers(str(tmp_path / "gone"), proc) == set()
    assert lockers(str(port), tmp_path / "no-proc") == set()


@linux_only
def test_openers_follow_the_fd_links_skip_this_process_and_a_ptys_server(tmp_path):
    port = tmp_path / "ttyACM0"
    port.write_text("")
    proc = fake_proc(tmp_path / "proc", procs={
        200: {"fd": {0: "/dev/null", 3: str(port)}},
        201: {"fd": {5: str(port)}},
        202: {"fd": {1: "/dev/null"}},
        os.getpid(): {"fd": {3: str(port)}},
    })  # fmt: skip
    assert openers(str(port), proc) == {200, 201}
    (proc / "203").mkdir()  # a process whose fds cannot be read
    assert openers(str(port), proc) == {200, 201}
    # a pseudo-terminal: who holds its master (tty-index N on a ptmx descriptor) serves it and is no holder
    pts = "/dev/pts/7"
    proc = fake_proc(tmp_path / "proc-pty", procs={
        300: {"fd": {3: "/dev/ptmx", 4: pts}, "fdinfo": {3: "pos:\t0\nflags:\t02\ntty-index:\t7\n"}},
        301: {"fd": {3: pts}},
        302: {"fd": {3: "/dev/ptmx", 4: pts}, "fdinfo": {3: "tty-index:\t8\n"}},  # another pty's master
    })  # fmt: skip
    assert openers(pts, proc) == {301, 302}


def test_command_is_the_short_command_line_on_one_line(tmp_path):
    proc = fake_proc(tmp_path / "proc", procs={
        1: {"cmdline": b"/venv/bin/python3.11\0/venv/bin/host-ilc\0learn\0--port\0/dev/ttyACM0\0"},
        2: {"cmdline": b"/usr/bin/python3\0-c\0import sys\nprint(1)\0/dev/pts/3\0"},
        3: {"cmdline": b"", "comm": "kworker"},
        4: {"cmdline": b"/usr/bin/screen\0" + b"x" * 300 + b"\0"},
        5: {},
    })  # fmt: skip
    assert command(1, proc) == "host-ilc learn --port /dev/ttyACM0"
    assert command(2, proc) == "python3 -c import sys print(1) /dev/pts/3"
    assert command(3, proc) == "kworker"
    assert len(command(4, proc)) == portuse.COMMAND_CHARS and command(4, proc).endswith("…")
    assert command(5, proc) == "" and command(99, proc) == ""


@linux_only
def test_holders_prefers_the_locker_to_those_that_only_have_it_open(tmp_path):
    port, key, _other = fake_port(tmp_path)
    procs = {400: {"fd": {3: str(port)}, "cmdline": b"minicom\0"}, 401: {"fd": {3: str(port)}, "cmdline": b"hi\0"}}
    locked = fake_proc(tmp_path / "a", f"1: FLOCK  ADVISORY  WRITE 401 {key} 0 EOF\n", procs)
    assert holders(str(port), locked) == [Holder(401, "hi")]
    unlocked = fake_proc(tmp_path / "b", "", procs)
    assert holders(str(port), unlocked) == [Holder(400, "minicom"), Holder(401, "hi")]
    gone = fake_proc(tmp_path / "c", f"1: FLOCK  ADVISORY  WRITE 999 {key} 0 EOF\n", procs)  # not visible here
    assert [h.pid for h in holders(str(port), gone)] == [400, 401]


@linux_only
def test_the_real_proc_names_a_process_that_locks_or_opens_a_file(tmp_path):
    path = tmp_path / "port"
    path.write_text("")
    with holding(HOLD_FLOCK, str(path)) as first:
        assert lockers(str(path)) == {first.pid}
        assert openers(str(path)) == {first.pid}
        (found,) = holders(str(path))
        # the interpreter as it was started (python, python3, python3.11: however pytest was launched)
        assert found.pid == first.pid and found.command.startswith(
            f"{Path(sys.executable).name} -c import fcntl, sys f = open("
        )
    with holding(HOLD_FILE, str(path)) as first:
        assert lockers(str(path)) == set() and [h.pid for h in holders(str(path))] == [first.pid]
    assert holders(str(path)) == []
    import fcntl

    with open(path) as f:  # this process's own open file is not another's
        fcntl.flock(f, fcntl.LOCK_EX)
        assert openers(str(path)) == set() and lockers(str(path)) == {os.getpid()}


@pytest.mark.emulator
def test_an_emu_port_locks_the_emulators_pty():
    """``emu://`` opens the emulated UNO's pseudo-terminal exclusively: opening that pty again is refused."""
    require_emulator()
    with Link.open(f"emu://?config={ROBOT}") as link:
        pty = link.port.emulator.port
        with pytest.raises(PortInUse) as err:
            Link.open(pty, hello_timeout=1.0)
    assert f"the serial port {pty!r} is in use by pid {os.getpid()} (" in str(err.value)
