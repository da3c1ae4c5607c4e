"""Hostile input gets a one-line error naming the file, key or option and the fix (exit 2, nothing written):
binary and UTF-16 files, absurd nesting, huge CSV fields, numbers that do not fit the device's fields, a
disabled host-silence abort, sim:// options no device can have. Property-based where it fits."""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_ilc.cli import main
from host_ilc.device.link import Link, PortError
from host_ilc.device.simdevice.protocol_sim import BOUNDS, SimURLError, parse_url
from host_ilc.errors import HostILCError, ParameterError, TrajectoryError
from host_ilc.firmware.robotconfig import ConfigError, RobotConfig
from host_ilc.robot.params import DEAParams
from host_ilc.robot.trajectory import from_csv

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
ROBOT_TEXT = ROBOT.read_text(encoding="utf-8")

UNREADABLE = {
    "binary": b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)) * 4,
    "utf-16": ROBOT_TEXT.encode("utf-16"),
    "latin-1": "# Réglage du robot\n".encode("latin-1") + ROBOT_TEXT.encode(),
}
NESTED = "a = " + "[" * 5000 + "]" * 5000 + "\n"


def one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("host-ilc: error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def robot_with(tmp_path, old: str, new: str) -> Path:
    assert old in ROBOT_TEXT, old
    path = tmp_path / "robot.toml"
    path.write_text(ROBOT_TEXT.replace(old, new), encoding="utf-8")
    return path


# ---------------------------------------------------------------- unreadable files
@pytest.mark.parametrize("kind", sorted(UNREADABLE))
def test_a_robot_configuration_that_is_not_utf8_text(tmp_path, capsys, kind):
    path = tmp_path / "robot.toml"
    path.write_bytes(UNREADABLE[kind])
    with pytest.raises(ConfigError, match=f"{path}: the robot configuration is not UTF-8 text"):
        RobotConfig.from_toml(path)
    out = tmp_path / "fw"
    err = one_line_error(capsys, ["firmware", "generate", "--config", str(path), "--out", str(out)])
    assert str(path) in err and ("UTF-16" in err if kind == "utf-16" else "UTF-8" in err)
    assert not out.exists()
    run = tmp_path / "run"
    err = one_line_error(capsys, ["learn", "--port", "sim://", "--config", str(path), "--trajectory", "S",
                                  "--run-dir", str(run)])  # fmt: skip
    assert str(path) in err and not run.exists()


def test_a_robot_configuration_nested_absurdly_deep(tmp_path, capsys):
    path = tmp_path / "robot.toml"
    path.write_text(NESTED, encoding="utf-8")
    err = one_line_error(capsys, ["firmware", "generate", "--config", str(path), "--out", str(tmp_path / "fw")])
    assert str(path) in err and "nested too deeply" in err
    assert not (tmp_path / "fw").exists()


@pytest.mark.parametrize("content", [UNREADABLE["binary"], UNREADABLE["utf-16"], NESTED.encode()])
def test_a_plant_file_that_is_not_a_plant(tmp_path, capsys, content):
    path = tmp_path / "plant.toml"
    path.write_bytes(content)
    with pytest.raises(ParameterError, match=str(path)):
        DEAParams.from_toml(path)
    assert str(path) in one_line_error(capsys, ["plant", "check", str(path)])


@pytest.mark.parametrize("encoding", ["utf-16", "utf-32"])
def test_a_trajectory_csv_that_is_not_utf8(tmp_path, capsys, encoding):
    path = tmp_path / "traj.csv"
    path.write_text("t,y\n0,0\n1,0.1\n2,0\n", encoding=encoding)
    with pytest.raises(TrajectoryError, match=f"{path}: the trajectory is not UTF-8 text"):
        from_csv(path)
    argv = ["simulate", "--trajectory", str(path), "--law", "d2", "--iterations", "1", "--out", str(tmp_path / "o")]
    assert str(path) in one_line_error(capsys, argv)
    assert not (tmp_path / "o").exists()


def test_a_trajectory_csv_with_a_field_over_the_csv_limit(tmp_path):
    path = tmp_path / "traj.csv"
    path.write_text("t,y\n0,0\n1," + "1" * 200_000 + "\n2,0\n", encoding="utf-8")
    with pytest.raises(TrajectoryError, match=rf"{path}:3: not a 't,y' CSV line"):
        from_csv(path)


def test_a_spreadsheets_bom_is_still_read(tmp_path):
    path = tmp_path / "traj.csv"
    path.write_text("\ufefft,y\n0,0\n10,0.1\n20,0\n", encoding="utf-8")
    assert from_csv(path).duration == 20


# ---------------------------------------------------------------- numbers the device cannot carry
@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("1e308", "kv_full_scale = 1e+308 kV is no high-voltage amplifier"),
        ("1e30", "kv_full_scale = 1e+30 kV is no high-voltage amplifier"),
        ("1e-9", "kv_full_scale = 1e-09 kV is no high-voltage amplifier"),
    ],
)
def test_a_full_scale_that_no_field_can_carry_is_refused(tmp_path, capsys, value, says):
    old = next(line for line in ROBOT_TEXT.splitlines() if line.startswith("kv_full_scale"))
    path = robot_with(tmp_path, old, f"kv_full_scale = {value}")
    with pytest.raises(ConfigError) as exc:
        RobotConfig.from_toml(path)
    assert says in str(exc.value)
    err = one_line_error(capsys, ["firmware", "generate", "--config", str(path), "--out", str(tmp_path / "fw")])
    assert "amplifier.kv_full_scale" in err and not (tmp_path / "fw").exists()


def test_every_accepted_full_scale_fits_the_hello_fields(tmp_path):
    """Across the accepted range and resolutions, the µV per code fits HELLO's u32 and Vmax is at least a code."""
    data = tomllib.loads(ROBOT_TEXT)
    data["playback"] = dict(data["playback"], lut_capacity=600)  # 16-bit knots: room in the UNO's SRAM
    for bits in (8, 10, 12, 16):
        for kv in (0.001, 0.01, 1.0, 5.0, 10.0, 100.0):
            amp = dict(data["amplifier"], resolution_bits=bits, kv_full_scale=kv, v_max=min(kv, 3.4), v_min=0.0)
            cfg = RobotConfig.from_mapping({**data, "amplifier": amp}, "x")
            assert 1 <= round(cfg.kv_per_code * 1e9) < 1 << 32 and cfg.vmax_code >= 1


def test_a_vmax_below_one_code_is_refused(tmp_path):
    old = next(line for line in ROBOT_TEXT.splitlines() if line.startswith("v_max"))
    old_min = next(line for line in ROBOT_TEXT.splitlines() if line.startswith("v_min"))
    path = robot_with(tmp_path, old, "v_max = 0.0001")
    path.write_text(path.read_text().replace(old_min, "v_min = 0.0"))
    with pytest.raises(ConfigError, match="amplifier.v_max = 0.0001 kV is below one output code"):
        RobotConfig.from_toml(path)


@pytest.mark.parametrize("value", ["0", "0.0"])
def test_host_silence_cannot_be_switched_off(tmp_path, value):
    old = next(line for line in ROBOT_TEXT.splitlines() if line.startswith("host_silence_s"))
    path = robot_with(tmp_path, old, f"host_silence_s = {value}")
    with pytest.raises(ConfigError, match="safety.host_silence_s = 0 .never abort. is refused"):
        RobotConfig.from_toml(path)


def test_the_firmware_itself_refuses_a_host_silence_under_50_ms():
    """A hand-edited config.h cannot switch the abort off either: the core has a #error for it."""
    source = (ROOT / "templates" / "hilc_device.c.j2").read_text(encoding="utf-8")
    assert "#if HILC_HOST_SILENCE_MS < 50\n#error" in source


# ---------------------------------------------------------------- sim:// options
BAD_OPTIONS = [
    "speed=nan", "speed=inf", "speed=0", "speed=-1", "clock_ppm=nan", "vmax_kv=1e308", "resolution_bits=64",
    "resolution_bits=0", "lut_capacity=-1", "lut_capacity=70000", "corrupt=nan", "corrupt=2", "drop=-0.1",
    "jitter_ms=nan", "latency_ms=-5", "host_silence_s=0", "kv_full_scale=inf", "feet_capacity=300",
    "mocap_noise_cm=-1", "boot_ms=nan", "knot_rate_hz=0", "output_rate_hz=70000",
]  # fmt: skip


@pytest.mark.parametrize("option", BAD_OPTIONS)
def test_each_sim_option_is_checked_and_named(option):
    key = option.split("=")[0]
    with pytest.raises(SimURLError, match=rf"option {key}=|{key}="):
        parse_url(f"sim://?{option}")
    with pytest.raises(PortError) as err:  # said at once, not as a missing HELLO seconds later
        Link.open(f"sim://?{option}", hello_timeout=30)
    assert key in str(err.value) and "HELLO" not in str(err.value)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    key=st.sampled_from(sorted(BOUNDS)),
    value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(1 << 40), 1 << 40)),
)
def test_any_option_value_is_accepted_in_bounds_or_refused_by_name(key, value):
    if key in ("seed", "clock_offset_us", "lut_capacity", "knot_rate_hz", "output_rate_hz", "resolution_bits",
               "feet_capacity") and isinstance(value, float):  # fmt: skip
        value = value if not math.isfinite(value) else int(value)
    try:
        config, _link = parse_url(f"sim://?{key}={value}")
    except SimURLError as exc:
        assert key in str(exc)
        return
    lo, hi = BOUNDS[key]
    assert lo <= float(value) <= hi
    assert 1 <= round(config.kv_per_code * 1e9) < 1 << 32 and config.vmax_code >= 1


# ---------------------------------------------------------------- property: files never raise anything else
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(content=st.binary(max_size=2000))
def test_any_bytes_as_a_robot_configuration_give_a_config_error_or_a_config(tmp_path, content):
    path = tmp_path / "robot.toml"
    path.write_bytes(content)
    try:
        RobotConfig.from_toml(path)
    except ConfigError as exc:
        assert str(path) in str(exc) or "<config>" not in str(exc)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(content=st.one_of(st.binary(max_size=2000), st.text(max_size=2000).map(str.encode)))
def test_any_bytes_as_a_trajectory_give_a_trajectory_error_or_a_trajectory(tmp_path, content):
    path = tmp_path / "traj.csv"
    path.write_bytes(content)
    try:
        from_csv(path)
    except TrajectoryError as exc:
        assert str(path) in str(exc)


# ---------------------------------------------------------------- one cache rule
@pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc")), reason="needs a C compiler")
def test_the_native_core_is_built_in_host_ilc_cache(tmp_path, monkeypatch):
    from host_ilc.device import native

    monkeypatch.setenv("HOST_ILC_CACHE", str(tmp_path / "cache"))
    lib = native.build(RobotConfig.from_toml(ROBOT))
    assert lib.is_relative_to(tmp_path / "cache" / "native")


def test_every_build_uses_the_same_cache_rule(tmp_path, monkeypatch):
    from host_ilc.device.cache import cache_dir

    monkeypatch.setenv("HOST_ILC_CACHE", str(tmp_path))
    assert [cache_dir(k) for k in ("native", "harness", "firmware")] == [
        tmp_path / k for k in ("native", "harness", "firmware")
    ]
    monkeypatch.delenv("HOST_ILC_CACHE")
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    assert cache_dir("native") == tmp_path / "tmp" / "host-ilc-cache" / "native"


def test_errors_stay_host_ilc_errors():
    """Each refusal above is a HostILCError (the CLI prints it as one line and exits 2) and a ValueError."""
    for cls in (ConfigError, ParameterError, TrajectoryError, SimURLError):
        assert issubclass(cls, HostILCError) and issubclass(cls, ValueError)


def test_hello_carries_the_microvolts_per_code_only_where_its_field_can():
    from host_ilc.protocol.spec import hello_uv_per_code

    assert hello_uv_per_code(5.0 / 1023) == round(5.0 / 1023 * 1e9)
    assert hello_uv_per_code(4.294967295) == (1 << 32) - 1  # the largest the u32 field holds
    for bad in (4.2949673, 1e-10, 0.0, -1.0, float("nan"), float("inf")):
        assert hello_uv_per_code(bad) is None, bad
    with pytest.raises(SimURLError, match="µV per code, which HELLO cannot carry"):
        parse_url("sim://?kv_full_scale=100&resolution_bits=1&vmax_kv=50")
