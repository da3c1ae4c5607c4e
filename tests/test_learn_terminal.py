"""What ``learn`` shows in a real terminal (a pseudo-terminal): the header, the status line, the rest countdown,
the closing lines; and that something is on the screen before the slow imports."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"


def _run_in_pty(args, columns=80, timeout=120) -> str:
    """Run ``host-ilc args`` with stdout and stderr on a pseudo-terminal; returns everything it wrote."""
    master, slave = pty.openpty()
    import fcntl
    import struct
    import termios

    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    env = {**os.environ, "COLUMNS": str(columns), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "host_ilc.cli", *args], stdin=slave, stdout=slave, stderr=slave,
                            env=env, close_fds=True)  # fmt: skip
    os.close(slave)
    chunks = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.5)
        if ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    proc.wait(timeout=10)
    os.close(master)
    assert proc.returncode == 0, b"".join(chunks).decode(errors="replace")
    return b"".join(chunks).decode()


def _screens(text: str) -> list[str]:
    """Every state a line of the terminal went through: split at newlines and carriage returns."""
    return [part for line in text.replace("\r\n", "\n").split("\n") for part in line.split("\r")]


def test_learn_in_a_terminal_shows_where_the_run_is(tmp_path):
    url = f"sim://?config={ROBOT}&speed=4&mocap_noise_cm=0.002"
    out = _run_in_pty(["learn", "--port", url, "--config", str(ROBOT), "--trajectory", "S", "--duration", "8",
                       "--trials", "2", "--rest", "2", "--run-dir", str(tmp_path / "run-with-a-long-name")])  # fmt: skip
    states = _screens(out)
    # nothing wraps in 80 columns: not the header (the long port URL is shortened), not the status line
    assert all(len(s) < 80 for s in states if not s.startswith("report:")), [s for s in states if len(s) >= 80]
    assert states[0].startswith("host-ilc learn: trajectory S on sim://?config=…/robot.toml&…")
    assert any(s.startswith("law model-update (v2 domain), gait default, ITN 0 to 1") for s in states)
    # while a trial plays: its ITN, the playing time, and (from the second trial) the run's time left
    playing = [s for s in states if re.match(r"ITN [01]/1\s+playing\s+\d+\.\d / 8\.0 s", s)]
    assert playing, states
    assert any(s.startswith("ITN 1/1") and re.search(r"run: ~0:\d\d left", s) for s in playing)
    # the rest is a countdown
    rests = [int(m.group(1)) for s in states if (m := re.search(r"resting, (\d+) s to go", s))]
    assert rests and rests[0] >= rests[-1]
    # one line per trial, then what the numbers mean
    lines = [s for s in states if re.match(r"ITN [01]/1  MAER +\d+\.\d{3} % \(true +\d+\.\d{3} %\)  Vmax +\d+  "
                                          r"0 V +\d+  <Vmin +\d+/201$", s)]  # fmt: skip
    assert len(lines) == 2, states
    assert any(s.startswith("true MAER (without the camera's noise): final") for s in states)
    assert any(s.startswith("final MAER") and "(ITN 1)" in s and "best" in s for s in states)
    assert any(s.startswith("noise: σ 0.002 cm is") and "noise alone" in s for s in states)
    assert any(s.startswith("each ITN: MAER (true: without the camera's noise)") for s in states)


def test_the_first_line_comes_before_numpy_is_imported(tmp_path):
    """``host-ilc learn`` prints where it starts before it pays for numpy and scipy (about a second)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    done = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "host_ilc.cli", "learn", "--port", "sim://?config=nope.toml",
         "--config", str(tmp_path / "missing.toml"), "--trajectory", "S", "--json"],
        capture_output=True, text=True, env=env, timeout=60,
    )  # fmt: skip
    lines = done.stderr.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("host-ilc learn: trajectory S"))
    numpy = next(i for i, line in enumerate(lines) if re.search(r"\|\s+numpy$", line))
    assert first < numpy
    assert done.returncode == 2 and "missing.toml" in done.stderr


def test_closing_lines_say_what_the_noise_means():
    from host_ilc.cli.console import closing_lines

    base = {"final_maer": 6.3, "final_itn": 10, "best_maer": 4.9, "best_itn": 9, "final_clamp": None, "run_dir": "r"}
    quiet = closing_lines({**base, "noise_cm": 0.0, "noise_floor_maer": 0.0, "noise_maer": 0.0})
    assert any("noise-free" in line and "true one" in line for line in quiet)
    noisy = "\n".join(closing_lines({**base, "noise_cm": 0.002, "noise_floor_maer": 2.78, "noise_maer": 5.4}))
    assert "5.40 %" in noisy and "final ITN need not" in noisy.replace("\n  ", " ")
    unknown = closing_lines({**base, "noise_cm": None, "noise_floor_maer": None, "noise_maer": None})
    assert any("--mocap-noise" in line for line in unknown)
    assert all(len(line) < 80 for line in quiet + noisy.splitlines() + unknown[:-1])
