"""Output paths that cannot be written are refused in one line when the command starts, never with a traceback.

A run directory that is a file, a directory nobody may write in, and an output under a file: each command that
writes names the option and the path and exits 2 before it plays a trial, fits or builds anything.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess

import pytest

from host_ilc.cli.main import main
from host_ilc.outpath import OutputPathError, check_output_dir, check_output_file


@pytest.fixture
def unwritable(tmp_path):
    """A directory nobody may create files in: mode 0555, and immutable (chattr +i) where we are root."""
    d = tmp_path / "locked"
    d.mkdir()
    d.chmod(0o555)
    immutable = False
    if os.geteuid() == 0 and shutil.which("chattr"):
        immutable = subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode == 0
    try:
        (d / "probe").write_text("x")
    except OSError:
        pass
    else:
        (d / "probe").unlink()
        pytest.skip("cannot make a directory unwritable here (root without chattr on this file system)")
    yield d
    if immutable:
        subprocess.run(["chattr", "-i", str(d)], check=True)
    d.chmod(0o755)


def _run(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err
    return stop.value.code, err


#: (argv with {F} a plain file and {L} an unwritable directory, the option the message must name)
CASES = [
    (["learn", "--port", "sim://", "--trajectory", "S", "--run-dir", "{F}"], "--run-dir"),
    (["identify", "--port", "sim://", "--run-dir", "{F}"], "--run-dir"),
    (["crawl", "--port", "sim://", "--run-dir", "{F}"], "--run-dir"),
    (["learn", "--port", "sim://", "--trajectory", "S", "--run-dir", "{L}/run"], "--run-dir"),
    (["learn", "--resume", "--run-dir", "{L}"], "--run-dir"),
    (["firmware", "generate", "--config", "robot.toml", "--out", "{L}/fw"], "--out"),
    (["firmware", "generate", "--config", "robot.toml", "--out", "{F}"], "--out"),
    (["firmware", "build", "--config", "robot.toml", "--out", "{F}"], "--out"),
    (["plan", "--trajectory", "S", "--out", "{F}/x.csv"], "--out"),
    (["simulate", "--out", "{F}"], "--out"),
    (["protocol", "header", "--out", "{F}/x.h"], "--out"),
    (["identify", "--port", "sim://", "--out", "{F}/p.toml"], "--out"),
    (["config", "init", "--out", "{F}/x.toml"], "--out"),
    (["config", "init", "--out", "{L}/x.toml"], "--out"),
    (["report", "somerun", "--out", "{F}"], "--out"),
    (["emulate", "--config", "robot.toml", "--log", "{F}/log.txt"], "--log"),
]


@pytest.mark.parametrize(("argv", "option"), CASES, ids=[" ".join(a[:2]) + " " + a[-1] for a, _ in CASES])
def test_unwritable_output_is_one_line_naming_option_and_path(argv, option, tmp_path, unwritable, capsys):
    a_file = tmp_path / "afile"
    a_file.write_text("not a directory\n")
    argv = [w.replace("{F}", str(a_file)).replace("{L}", str(unwritable)) for w in argv]
    code, err = _run(argv, capsys)
    assert code == 2
    assert "Traceback" not in err
    first = err.splitlines()[0]
    assert f"argument {option}:" in first
    offending = a_file if "{F}" in " ".join(argv) or str(a_file) in " ".join(argv) else unwritable
    assert str(offending) in first
    if str(a_file) in " ".join(argv):
        assert "is a file" in first  # never "exists" or "not a directory" tracebacks
    else:
        assert "cannot write in" in first and "permissions" in first
    assert list(tmp_path.glob("**/run.json")) == [] and not (tmp_path / "runs").exists()


def test_identify_out_is_checked_before_any_trial(tmp_path, capsys, monkeypatch):
    """The output of the fit is refused before the port is opened (was: after 5 trials and the fit)."""
    a_file = tmp_path / "afile"
    a_file.write_text("x")
    opened = []
    import host_ilc.device.link as link

    monkeypatch.setattr(link.Link, "open", classmethod(lambda cls, *a, **k: opened.append(a)))
    code, err = _run(["identify", "--port", "sim://", "--out", f"{a_file}/p.toml"], capsys)
    assert code == 2 and "--out" in err and opened == []


def test_checks_accept_new_and_existing_paths(tmp_path):
    assert check_output_dir(tmp_path / "new" / "deeper", "--run-dir") == tmp_path / "new" / "deeper"
    assert check_output_dir(tmp_path, "--run-dir") == tmp_path
    assert check_output_file(tmp_path / "sub" / "x.csv") == tmp_path / "sub" / "x.csv"
    (tmp_path / "x.csv").write_text("old")
    assert check_output_file(tmp_path / "x.csv") == tmp_path / "x.csv"  # replaced atomically later
    assert list(tmp_path.glob(".host-ilc-probe*")) == []  # the write probe leaves nothing behind


def test_checks_refuse_directory_as_file_and_file_as_directory(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputPathError, match=r"--out .*f is a file, not a directory"):
        check_output_dir(tmp_path / "f")
    with pytest.raises(OutputPathError, match=r"is a directory; give --out a file name"):
        check_output_file(tmp_path)
    with pytest.raises(OutputPathError, match=r"f is a file, so nothing can be created under it"):
        check_output_dir(tmp_path / "f" / "a" / "b")
    assert isinstance(OutputPathError("x"), OSError)


def test_unforeseen_os_error_is_one_line(monkeypatch, capsys):
    """The CLI's last net: an OSError a command raises (a full disk) is one line naming the file, exit 2."""
    import host_ilc.cli.protocol as protocol

    def full_disk(args):
        raise OSError(errno.ENOSPC, "No space left on device", "runs/r/trials/0003/trial.json")

    monkeypatch.setattr(protocol, "cmd_protocol_header", full_disk)
    code = main(["protocol", "header"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "runs/r/trials/0003/trial.json" in err and "No space left" in err and "--resume" in err
