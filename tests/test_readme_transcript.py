"""The README's transcript of the main command is what ``learn`` prints today, to the digit (issue 37).

``tools/readme_transcript.py`` rewrites the block and the duration from a real run; this test keeps a hand edit
or a change of learn's output from leaving the block stale: the command, rerun, prints the block line for line.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("readme_transcript", ROOT / "tools" / "readme_transcript.py")
tool = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tool)


def test_the_tool_finds_the_readme_command_and_block():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    argv = tool.main_command(text)
    assert argv[0] == "learn" and "--report" in argv
    start, end = tool.transcript_span(text)
    assert text[start:end].startswith("host-ilc learn: ") and tool.DURATION.search(text)
    rewritten = tool.rewrite(text, "new\nlines\n", 61.0, (1.0, 1.0, 1.0))
    assert "```\nnew\nlines\n```" in rewritten and "in 1 min 1 s on a" in rewritten


@pytest.mark.slow
def test_the_readme_transcript_is_what_the_command_prints_to_the_digit(tmp_path):
    """A seeded simulation is the same run every time (docs/learn.md, the simulated device's lab time): the README's
    main command, rerun, prints the README's block line for line, every number to its last digit.  It runs at
    ``speed=40`` instead of 10 (the device's clock only; the robot rests in lab time, so the run is the same) and
    in a folder of its own (its run directory named as the README's); lines a loaded machine adds (an ARM armed again, a trial failed and played
    again) are the only ones allowed to differ."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start, end = tool.transcript_span(text)
    argv = tool.main_command(text)
    port = argv.index("--port") + 1
    argv[port] = argv[port].replace("speed=10", "speed=40")
    # run from a folder of its own that sees the checkout's examples/, so that the run directory is the README's
    # own relative runs/readme (learn shortens a long path to fit 80 columns) and the checkout stays clean
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    out = subprocess.run([sys.executable, "-m", "host_ilc", *argv, "--run-dir", tool.RUN_DIR], cwd=tmp_path,
                         capture_output=True, text=True, timeout=1200)  # fmt: skip
    assert out.returncode == 0, out.stderr

    def lines(block: str) -> list[str]:
        # what a loaded machine adds: not the run's
        return [line for line in block.splitlines() if not re.match(r"ITN +\d+(/\d+)?: |ITN .*(FAILED|REFUSED)", line)]

    readme, printed = lines(text[start:end]), lines(out.stdout)
    assert readme == printed, (
        "the README's block is not what its command prints: rerun python tools/readme_transcript.py\n"
        + "\n".join(f"README: {a!r}\nnow:    {b!r}" for a, b in zip(readme, printed, strict=False) if a != b)
        + f"\n(command: host-ilc {shlex.join(argv)})"
    )
