"""The README's two commands stay true: CI runs the second verbatim."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```\n(.*?)\n```", text, flags=re.S)
    return [b.strip() for b in blocks[:2]]


def test_readme_starts_with_two_single_line_commands():
    main_cmd, test_cmd = readme_commands()
    assert "\n" not in main_cmd and "\n" not in test_cmd
    assert "host-ilc" in main_cmd and "pytest" in test_cmd


def test_ci_runs_the_readme_test_command_verbatim():
    _, test_cmd = readme_commands()
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_cmd in [line.strip() for line in ci.splitlines()]


def test_readme_main_command_is_a_valid_cli_call():
    from host_ilc.cli import build_parser

    main_cmd, _ = readme_commands()
    argv = main_cmd.split("host-ilc ", 1)[1].split()
    args = build_parser().parse_args(argv)
    assert args.command == "learn" and args.report
    assert (ROOT / args.config).exists() and "config=" + str(
        args.config
    ) in args.port  # the sim device runs that firmware


def test_every_subpackage_ships_in_the_wheel():
    """pyproject lists packages explicitly (templates/ is mapped in); a new subpackage must be added there."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {
        "host_ilc"
        + (
            "." + ".".join(p.parent.relative_to(ROOT / "host" / "host_ilc").parts)
            if p.parent != ROOT / "host" / "host_ilc"
            else ""
        )
        for p in (ROOT / "host" / "host_ilc").rglob("__init__.py")
    }
    assert on_disk <= listed, f"add to [tool.setuptools] packages: {sorted(on_disk - listed)}"
    assert "host_ilc.firmware.templates" in listed


def _installed_copy(site: Path) -> Path:
    """A copy of the package laid out as the wheel installs it (templates/ inside host_ilc.firmware)."""
    import shutil

    pkg = site / "host_ilc"
    shutil.copytree(ROOT / "host" / "host_ilc", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "templates", pkg / "firmware" / "templates", ignore=shutil.ignore_patterns("__pycache__"))
    return pkg


def _pytest_with(site: Path, **env):
    import os
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "tests/test_layers.py::test_no_module_sits_outside_a_room"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(site), **env},
    )  # fmt: skip


def test_the_test_run_refuses_a_stale_installed_copy(tmp_path):
    """Editing host/ after a non-editable install must not silently test the old copy."""
    pkg = _installed_copy(tmp_path)
    same = _pytest_with(tmp_path)
    assert same.returncode == 0, same.stdout + same.stderr
    assert f"installed at {pkg.resolve()}, identical to this tree" in same.stdout
    units = pkg / "robot" / "units.py"
    units.write_text(units.read_text() + "# an older copy\n")
    stale = _pytest_with(tmp_path)
    assert stale.returncode == 4
    assert "differs from this tree" in stale.stderr and "host/host_ilc/robot/units.py" in stale.stderr
    assert "pip install -e" in stale.stderr
    asked = _pytest_with(tmp_path, HOST_ILC_TEST_INSTALLED="1")
    assert asked.returncode == 0 and "HOST_ILC_TEST_INSTALLED=1" in asked.stdout
