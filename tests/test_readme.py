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
