"""The README's transcript of the main command has the shape of what ``learn`` prints today (issue 26, item 6).

``tools/readme_transcript.py`` rewrites the block and the duration from a real run; this test keeps a hand edit
or a change of learn's output from leaving the block stale: every kind of line in the block (its words, with
the numbers and paths taken out) is one ``learn`` prints for the same command today, and every kind that run
prints is in the block.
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


def kind(line: str) -> str:
    """A line's shape: numbers (and the counts and spans they form), paths and spacing taken out."""
    line = re.sub(r"\S*/\S*", "PATH", line)  # a path or a URL
    line = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", line)
    return re.sub(r"\s+", " ", line).strip()


def logical_lines(text: str) -> list[str]:
    """The lines with a wrapped sentence's continuation (indented by exactly two spaces) joined to it, so that
    where the wrap falls, which moves with the numbers' widths, does not change the kinds."""
    out: list[str] = []
    for line in text.splitlines():
        if re.match(r"  \S", line) and out:
            out[-1] += " " + line.strip()
        elif line.strip():
            out.append(line)
    return out


def test_wrapped_lines_are_joined_before_they_are_compared():
    assert logical_lines("true MAER: final 0.1 %, at ITN 8 (the best\n  measured) 0.1 %\n    4.6 s  0.0 cm") == [
        "true MAER: final 0.1 %, at ITN 8 (the best measured) 0.1 %",
        "    4.6 s  0.0 cm",
    ]


def test_the_shape_kinds_ignore_the_numbers_only():
    assert kind("ITN  0/10  MAER   4.574 % (true   0.05 %)") == kind("ITN 3/4  MAER 12.5 % (true 1.25 %)")
    assert kind("ITN 0/10  MAER") != kind("ITN 0/10  FAILED")


def test_the_tool_finds_the_readme_command_and_block():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    argv = tool.main_command(text)
    assert argv[0] == "learn" and "--report" in argv
    start, end = tool.transcript_span(text)
    assert text[start:end].startswith("host-ilc learn: ") and tool.DURATION.search(text)
    rewritten = tool.rewrite(text, "new\nlines\n", 61.0, (1.0, 1.0, 1.0))
    assert "```\nnew\nlines\n```" in rewritten and "in 1 min 1 s on a" in rewritten


@pytest.mark.slow
def test_the_readme_block_has_the_shape_of_what_learn_prints_now(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start, end = tool.transcript_span(text)
    block = {kind(line) for line in logical_lines(text[start:end])}
    argv = tool.main_command(text)
    argv[argv.index("--trials") + 1] = "3"  # the same command, fewer trials: the same kinds of line
    port = argv.index("--port") + 1
    argv[port] = argv[port].replace("speed=10", "speed=40")
    out = subprocess.run([sys.executable, "-m", "host_ilc", *argv, "--run-dir", str(tmp_path / "run")], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert out.returncode == 0, out.stderr
    printed = {kind(line) for line in logical_lines(out.stdout)}
    # lines that depend on the run: a step shrunk, a knot in the dead zone; and what a loaded machine adds (a
    # trial failed and played again, a wait for the robot to settle, an ARM armed again): not the block's shape
    optional = {k for k in block ^ printed if k.startswith(("next:", "ITN # played", "ITN PATH FAILED",
                                                           "ITN PATH REFUSED", "ITN #:", "waited #",
                                                           "the robot did not settle"))}  # fmt: skip
    stale = sorted(block - printed - optional)
    missing = sorted(printed - block - optional)
    assert not stale and not missing, (
        f"the README's block is stale: rerun python tools/readme_transcript.py\nonly in the README: {stale}\n"
        f"only in learn's output: {missing}\n(command: host-ilc {shlex.join(argv)})"
    )
