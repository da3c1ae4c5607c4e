"""``host-ilc config init``: the commented starting robot configurations, shipped inside the package."""

from __future__ import annotations

import fnmatch
import tomllib
from importlib.resources import files
from pathlib import Path

import pytest

from host_ilc.cli import main
from host_ilc.cli.config import TEMPLATES
from host_ilc.firmware.robotconfig import ConfigError, RobotConfig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = {"pwm": ROOT / "examples" / "robot.toml", "mcp4725": ROOT / "examples" / "robot-mcp4725.toml"}


def init(capsys, *argv):
    try:
        code = main(["config", "init", *argv])
    except SystemExit as stop:  # a usage error (an --out that cannot be written is one)
        code = stop.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("output", ["pwm", "mcp4725"])
def test_init_prints_a_configuration_that_parses(capsys, output):
    code, out, _ = init(capsys, "--output", output)
    assert code == 0
    config = RobotConfig.from_mapping(tomllib.loads(out), "config init")
    assert config.output == output
    assert "gait" not in tomllib.loads(out)  # the gait is chosen per run, not in the robot configuration
    assert out.count("\n# ") + out.startswith("# ") >= 3 and "CHECK" in out  # commented, with what to check


def test_init_defaults_to_pwm(capsys):
    code, out, _ = init(capsys)
    assert code == 0 and RobotConfig.from_mapping(tomllib.loads(out)).output == "pwm"


@pytest.mark.parametrize("output", ["pwm", "mcp4725"])
def test_init_out_writes_a_file_from_toml_reads(tmp_path, capsys, output):
    path = tmp_path / "sub" / "robot.toml"
    code, out, _ = init(capsys, "--output", output, "--out", str(path))
    assert code == 0 and f"wrote {path}" in out
    config = RobotConfig.from_toml(path)
    assert config.output == output and config.source == str(path)


def test_init_refuses_to_overwrite_without_force(tmp_path, capsys):
    path = tmp_path / "robot.toml"
    path.write_text("# mine\n")
    code, out, err = init(capsys, "--out", str(path))
    assert code == 2 and "exists" in err and "--force" in err and out == ""
    assert path.read_text() == "# mine\n"
    code, _, _ = init(capsys, "--out", str(path), "--force", "--output", "mcp4725")
    assert code == 0 and RobotConfig.from_toml(path).output == "mcp4725"
    code, _, err = init(capsys, "--out", str(tmp_path), "--force")
    assert code == 2 and "is a directory" in err


def test_init_rejects_an_unknown_output(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["config", "init", "--output", "dac"])
    assert exc.value.code == 2 and "invalid choice: 'dac'" in capsys.readouterr().err


@pytest.mark.parametrize("output, name", sorted(TEMPLATES.items()))
def test_the_templates_read_from_the_package_without_installing(output, name):
    """importlib.resources finds them as an installed wheel would hold them (package data, not the checkout)."""
    text = files("host_ilc.firmware.robot_templates").joinpath(name).read_text(encoding="utf-8")
    config = RobotConfig.from_mapping(tomllib.loads(text), name)
    assert config.output == output
    # the same robot as the example in the checkout (the examples may carry more comments)
    assert config.config_hash == RobotConfig.from_toml(EXAMPLES[output]).config_hash


def test_pyproject_ships_the_templates_as_package_data():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    package = "host_ilc.firmware.robot_templates"
    assert package in tool["packages"]
    patterns = tool["package-data"][package]
    for name in TEMPLATES.values():
        assert (ROOT / "host" / "host_ilc" / "firmware" / "robot_templates" / name).is_file()
        assert any(fnmatch.fnmatch(name, pattern) for pattern in patterns), f"{name} is not package data"


# ---------------------------------------------------------------- robotconfig's advice names config init
def config_error(path: Path) -> str:
    with pytest.raises(ConfigError) as err:
        RobotConfig.from_toml(path)
    return str(err.value)


def starter(tmp_path, output="pwm", old=None, new=None) -> Path:
    text = files("host_ilc.firmware.robot_templates").joinpath(TEMPLATES[output]).read_text(encoding="utf-8")
    if old is not None:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "case",
    ["missing file", "missing key", "unknown key", "mcp4725 without enable_pin"],
)
def test_robot_configuration_errors_point_to_config_init(tmp_path, case):
    if case == "missing file":
        path = tmp_path / "nope.toml"
    elif case == "missing key":
        path = starter(tmp_path, old="v_max = 3.4", new="")
    elif case == "unknown key":
        path = starter(tmp_path, old="pulse_ms = 10", new="pulse_ms = 10\npulse_width_ms = 10")
    else:
        path = starter(tmp_path, "mcp4725", old="enable_pin = 8", new="")
    message = config_error(path)
    assert "host-ilc config init" in message and "examples/" not in message, message
