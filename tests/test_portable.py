"""host-ilc on the lab's Windows PC, proved on Linux: every module imports, and learn, report, plan and crawl run,
with the POSIX-only modules blocked (``tests/posixless.py``), and what only Windows says is read correctly."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import serial

from host_ilc import portable
from host_ilc.device.link import PortError, PortInUse, port_error

HERE = Path(__file__).resolve().parent
POSIXLESS = HERE / "posixless.py"
CONFIG = HERE.parent / "examples" / "robot.toml"
#: What Windows does not allow in a file name, and its reserved device names.
NOT_IN_A_WINDOWS_NAME = re.compile(r'[<>:"|?*\\\x00-\x1f]|^(CON|PRN|AUX|NUL|COM\d|LPT\d)(\..*)?$', re.IGNORECASE)


def posixless(*args: str, cwd: Path, code: str | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """``host-ilc ARGS`` (or the Python ``code``) with the POSIX-only modules blocked, as on Windows."""
    if code is not None:
        cmd = [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(HERE)!r}); import posixless; "
               f"posixless.block()\n{code}"]  # fmt: skip
    else:
        cmd = [sys.executable, str(POSIXLESS), *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_every_module_of_the_package_imports_without_the_posix_modules(tmp_path):
    code = (
        "import importlib, json, pkgutil, host_ilc, host_ilc.portable as p\n"
        "names = [m.name for m in pkgutil.walk_packages(host_ilc.__path__, 'host_ilc.') "
        "if not m.name.endswith('__main__')]\n"
        "bad = {}\n"
        "for n in names:\n"
        "    try:\n"
        "        importlib.import_module(n)\n"
        "    except Exception as exc:\n"
        "        bad[n] = repr(exc)\n"
        "import fcntl\n"  # the block holds: this must fail
    )
    out = posixless(cwd=tmp_path, code=code)
    assert "import of fcntl halted" in out.stderr, out.stderr  # the block was in force to the end
    code = code.replace("import fcntl\n", "print(json.dumps({'n': len(names), 'bad': bad, 'locking': p.LOCKING, "
                                          "'pty': p.PTY}))\n")  # fmt: skip
    out = posixless(cwd=tmp_path, code=code)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["n"] > 100  # the walk saw the package, not an empty one
    assert got["bad"] == {}
    assert (got["locking"], got["pty"]) == ("msvcrt", False)  # and took the Windows branches


def test_the_windows_lock_refuses_a_second_holder_and_is_freed(tmp_path):
    code = (
        "import os\nfrom host_ilc import portable as p\n"
        f"path = {str(tmp_path / '.lock')!r}\n"
        "a = p.lock_file(path)\nassert a is not None\n"
        "assert p.lock_file(path) is None  # a second open file: refused while the first holds it\n"
        "p.unlock_file(a, path)\nb = p.lock_file(path)\nassert b is not None  # freed\n"
        "p.unlock_file(b, path, remove=True)\nassert not os.path.exists(path)  # closed first, then removed\n"
        "print('ok')\n"
    )
    out = posixless(cwd=tmp_path, code=code)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_a_run_directory_held_by_one_process_is_refused_to_another_on_either_lock(tmp_path):
    from host_ilc.lab.rundir import RunDirError, lock_dir, unlock_dir

    held = lock_dir(tmp_path, "learn", RunDirError)  # flock, here
    try:
        code = (
            "from host_ilc.lab.rundir import RunDirError, lock_dir\n"
            f"try:\n    lock_dir({str(tmp_path)!r}, 'learn', RunDirError)\n"
            "except RunDirError as exc:\n    print(exc)\n"
        )
        out = posixless(cwd=tmp_path, code=code)  # msvcrt's stand-in, on the same file
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == f"{tmp_path} is in use by another host-ilc learn; wait for it or stop it"
    finally:
        unlock_dir(tmp_path, held, remove=True)
    assert not (tmp_path / ".lock").exists()


def test_read_line_waits_at_most_its_timeout_and_keeps_what_was_typed():
    r, w = os.pipe()
    with os.fdopen(r, "r", encoding="utf-8") as stream, os.fdopen(w, "w", encoding="utf-8") as writer:
        assert portable.read_line(stream, 0.05) is None  # nothing typed
        writer.write("first\nsecond\n")
        writer.flush()
        assert portable.read_line(stream, 30) == "first\n"
        assert portable.read_line(stream, 30) == "second\n"  # kept for the next call
        writer.close()
        assert portable.read_line(stream, 30) == ""  # the end
        assert portable.read_line(stream, 0) == ""  # and it stays ended


def test_read_line_needs_no_select_a_stream_without_a_descriptor_works():
    class Console:  # what select cannot take (as a Windows console): readline only, blocking
        def __init__(self):
            self.lines = ["go\n", ""]
            self.ready = threading.Event()

        def readline(self):
            self.ready.wait()
            return self.lines.pop(0)

    console = Console()
    assert portable.read_line(console, 0.05) is None
    console.ready.set()
    deadline = time.monotonic() + 30
    line = None
    while line is None and time.monotonic() < deadline:
        line = portable.read_line(console, 0.5)
    assert line == "go\n"
    assert portable.read_line(console, 30) == ""


@pytest.mark.parametrize(
    ("detail", "kind", "words"),
    [
        ("could not open port 'COM3': PermissionError(13, 'Access is denied.', None, 5)", PortInUse,
         "in use by another program (Windows says 'Access is denied'"),
        ("could not open port 'COM7': FileNotFoundError(2, 'The system cannot find the file specified.', None, 2)",
         PortError, "there is no such port"),
    ],
)  # fmt: skip
def test_what_windows_says_about_a_com_port_is_read(detail, kind, words):
    port = detail.split("'")[1]
    err = port_error(port, serial.SerialException(detail))
    assert type(err) is kind
    assert words in str(err) and repr(port) in str(err)
    assert "\n" not in str(err)


def test_posix_only_features_are_refused_in_one_line_naming_sim(tmp_path):
    for args in (["sim-device"], ["emulate", "--config", str(CONFIG)],
                 ["info", "--port", f"emu://?config={CONFIG}"]):  # fmt: skip
        out = posixless(*args, cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in out.stderr, (args, out.stderr)
        assert "pseudo-terminal" in lines[0] and "sim://" in lines[0], (args, lines[0])


def _windows_safe(root: Path) -> None:
    for p in root.rglob("*"):
        assert not NOT_IN_A_WINDOWS_NAME.search(p.name), f"{p}: not a Windows file name"
        if p.is_file() and p.suffix in (".json", ".csv", ".toml", ".txt", ".md", ".html"):
            assert b"\r" not in p.read_bytes(), f"{p}: newlines not written as \\n"


@pytest.mark.slow
def test_learn_report_plan_and_crawl_run_without_the_posix_modules(tmp_path):
    port = f"sim://?config={CONFIG}&speed=200"
    out = posixless("learn", "--port", port, "--config", str(CONFIG), "--trajectory", "S", "--trials", "3",
                    "--run-dir", "run", "--json", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert [t["itn"] for t in summary["trials"] if t["status"] == "ok"] == [0, 1, 2]
    assert (tmp_path / "run" / "probe" / "trial.json").is_file()  # the probe ran
    assert not (tmp_path / "run" / ".lock").exists()  # released and removed after a clean finish (msvcrt path)

    out = posixless("report", "run", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "run" / "report" / "maer.png").stat().st_size > 0

    out = posixless("plan", "--from", "run", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["identified_after_itn"] == 2

    from host_ilc.lab.crawl_step import write_step_reference

    write_step_reference(tmp_path / "step.csv")
    out = posixless("learn", "--port", port, "--config", str(CONFIG), "--trajectory", "step.csv", "--trials", "2",
                    "--law", "norm-optimal", "--run-dir", "step", "--gait", "periodic", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    out = posixless("crawl", "--port", port, "--config", str(CONFIG), "--path", "line", "--from-run", "step",
                    "--runs", "1", "--run-dir", "c", "--json", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    runs = json.loads(out.stdout)["runs"]
    assert [r["run"] for r in runs] == [1] and runs[0]["reached_end"]
    _windows_safe(tmp_path)


def test_on_windows_a_com_port_is_taken_as_given_and_its_errors_read(monkeypatch):
    """The ``os.name`` branches of the port checks, run here with ``os.name`` set to Windows' for the call (no
    path is made meanwhile: pathlib would refuse a WindowsPath here)."""
    from host_ilc.device import link as link_module

    monkeypatch.setattr(os, "name", "nt")
    try:
        link_module.check_port("COM3")  # no /dev stat, no /proc: pyserial's open says what is wrong
        link_module.check_not_in_use("COM3")
        missing = link_module.port_error("COM3", FileNotFoundError(2, "No such file"))
        denied = link_module.port_error("COM3", PermissionError(13, "Permission denied"))
    finally:
        monkeypatch.undo()
    assert "there is no such port" in str(missing)
    assert "permission denied" in str(denied)
