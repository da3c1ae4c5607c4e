"""Robot configuration: the UNO's constraints, each with a message naming the key and the fix."""

import math
import tomllib
from pathlib import Path

import pytest

from host_ilc.firmware.robotconfig import ConfigError, RobotConfig, baud_setting, nearby_timer2_rates, timer2_setting

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"


def base() -> dict:
    return tomllib.loads(EXAMPLE.read_text())


def load(mutate) -> RobotConfig:
    data = base()
    mutate(data)
    return RobotConfig.from_mapping(data, "robot.toml")


def test_example_loads_with_derived_settings():
    cfg = RobotConfig.from_toml(EXAMPLE)
    assert cfg.timer2 == (64, 249)  # 16 MHz / (64 * 250) = 1000 Hz exactly
    assert cfg.ubrr == (7, 0.0)  # 16 MHz / (8 * 250000) - 1 = 7, no error
    assert cfg.vmax_code == math.floor(3.4 / (5.0 / 1023))
    assert cfg.vmax_code * cfg.kv_per_code <= cfg.v_max
    assert not hasattr(cfg, "gait")  # the gait is a per-run choice (host_ilc.robot.gait)


def test_a_gait_table_says_where_it_moved_and_shows_it_in_trial_time():
    data = tomllib.loads(EXAMPLE.read_text())
    data["gait"] = {"default": [[0, 5], [500, 10]]}
    with pytest.raises(ConfigError) as exc:
        RobotConfig.from_mapping(data, "old.toml")
    text = str(exc.value)
    assert "old.toml" in text and "[gait]" in text and "--gait" in text and "firmware flash" in text
    # the same foot sequence, in trial time at the configuration's 25 Hz: a gait file that loads
    snippet = "\n".join(line[2:] for line in text.splitlines() if line.startswith("  "))
    from host_ilc.robot import gait as gaits

    g = gaits.from_mapping(tomllib.loads(snippet), "snippet")
    assert [(s.at_s, s.feet) for s in g.switches] == [(0.0, 5), (20.0, 10)]
    # the hash no longer depends on any gait: the configuration without the table is the example's
    assert (
        RobotConfig.from_mapping(data, "old.toml", legacy_gait=True).config_hash
        == RobotConfig.from_toml(EXAMPLE).config_hash
    )


def test_m_trajectory_table_fits_the_sram_budget():
    cfg = load(lambda d: d["playback"].update(lut_capacity=1001))  # 40 s at 25 Hz, 10 bits
    budget = cfg.ram_budget()
    assert budget["lut"] == math.ceil(1001 * 10 / 8)
    assert budget["total"] <= 2048


def test_hash_is_deterministic_and_sensitive():
    a = RobotConfig.from_toml(EXAMPLE)
    assert a.config_hash == RobotConfig.from_toml(EXAMPLE).config_hash
    assert load(lambda d: d["amplifier"].update(v_max=3.3)).config_hash != a.config_hash


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d["feet"].update(pins=[0, 3, 4, 5]), "pin 0, which Serial"),
        (lambda d: d["sync"].update(pin=1), "pin 1, which Serial"),
        (lambda d: d["feet"].update(pins=[2, 3, 4, 10]), "Timer1 PWM pin"),
        (lambda d: d["feet"].update(pins=[2, 3, 4, 7]), "pin 7 is used twice"),
        (lambda d: d["feet"].update(pins=[2, 3, 4, 8]), "span ports B, D"),
        (lambda d: d["feet"].update(pins=[14, 15, 16, 12]), "span ports B, C"),
        (lambda d: d["amplifier"].update(pin=9) or d["sync"].update(pin=9), "pin 9 is used twice"),
        (lambda d: d["playback"].update(output_rate_hz=999), "cannot be made exactly by Timer2"),
        (lambda d: d["playback"].update(knot_rate_hz=30), "not a multiple of knot_rate_hz"),
        (lambda d: d["playback"].update(lut_capacity=2000), "Lower playback.lut_capacity to at most"),
        (lambda d: d["board"].update(baud=115200), "divisor error of +2.12 %"),
        (lambda d: d["amplifier"].update(v_max=6.0), "exceeds kv_full_scale"),
        (lambda d: d["amplifier"].update(v_min=3.5), "v_min"),
        (lambda d: d["amplifier"].pop("kv_full_scale"), "missing key amplifier.kv_full_scale"),
        (lambda d: d["amplifier"].update(vmax=3.4), "unknown key amplifier.vmax"),
        (lambda d: d.update(motors={"n": 2}), "unknown table [motors]"),
        (lambda d: d["amplifier"].update(output="dac"), "choose one of pwm, mcp4725"),
        (lambda d: d["safety"].update(watchdog_ms=100), "watchdog_ms"),
        (lambda d: d["feet"].update(pins=[2, 3]), "four foot pins"),
        (lambda d: d["board"].update(baud="fast"), "whole number"),
    ],
)
def test_every_bad_config_names_the_key_and_the_fix(mutate, fragment):
    with pytest.raises(ConfigError) as exc:
        load(mutate)
    assert fragment in str(exc.value)
    assert str(exc.value).startswith("robot.toml:")


def test_mcp4725_uses_the_i2c_pins_and_12_bits():
    def to_dac(d):
        d["amplifier"].update(output="mcp4725", resolution_bits=12, enable_pin=8)
        d["amplifier"].pop("pin")
        d["playback"].update(lut_capacity=800)

    cfg = load(to_dac)
    assert cfg.pwm_pin is None and cfg.i2c_address == 0x60 and cfg.max_code == 4095 and cfg.enable_pin == 8
    with pytest.raises(ConfigError, match="pin 18 is used twice"):
        load(lambda d: (to_dac(d), d["sync"].update(pin=18)))
    with pytest.raises(ConfigError, match="enable_pin is required with the MCP4725"):
        load(lambda d: (to_dac(d), d["amplifier"].pop("enable_pin")))
    with pytest.raises(ConfigError, match=r"i2c_address = 16 must lie in 96\.\.103"):
        load(lambda d: (to_dac(d), d["amplifier"].update(i2c_address=0x10)))
    with pytest.raises(ConfigError, match="pin 8 is used twice"):
        load(lambda d: (to_dac(d), d["sync"].update(pin=8)))


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["feet"].update(pins=[8, 11, 12, 13]), "feet.pins uses pin 13"),
        (lambda d: d["sync"].update(pin=13), "sync.pin uses pin 13"),
        (lambda d: d["board"].update(baud=500000), "board.baud = 500000 must lie in 1200..250000"),
        (lambda d: d["playback"].update(output_rate_hz=5000), "output_rate_hz = 5000 must lie in 1..4000"),
        (lambda d: d["safety"].update(host_silence_s=0.0001), "host_silence_s = 0.0001 must lie in 0.05 to 3600 s"),
        (lambda d: d["safety"].update(host_silence_s=7200), "host_silence_s = 7200"),
    ],
)
def test_limits_the_firmware_needs(change, message):
    with pytest.raises(ConfigError, match=message):
        load(change)


def test_timer_and_baud_helpers_by_hand():
    assert timer2_setting(1000) == (64, 249)
    assert timer2_setting(2000) == (32, 249)
    assert timer2_setting(999) is None
    assert all(timer2_setting(f) is not None for f in nearby_timer2_rates(999))
    ubrr, err = baud_setting(115200)
    assert ubrr == 16 and err == pytest.approx(100 * (16e6 / (8 * 17) - 115200) / 115200)


def test_missing_file():
    with pytest.raises(ConfigError, match="does not exist"):
        RobotConfig.from_toml("nope.toml")
