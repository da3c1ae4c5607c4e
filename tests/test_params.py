"""Tests for host_ilc.robot.params (plant parameters), host_ilc.errors and host_ilc.robot.units.

Expected values come from Chi et al., Table 1 (typed in here by hand), from the
defining equations of the derivation written out in the test, or from hand
arithmetic; none is copied from the library's output.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host_ilc.errors import HostILCError, ParameterError, VoltageDriveError
from host_ilc.robot.params import DEAParams, derive_alpha_beta
from host_ilc.robot.units import STANDARD_GRAVITY, mass_kg_to_model, weight_n

# Chi et al., Table 1 ("The identified model parameters"), verbatim.
TABLE1 = {
    "m": 0.12,
    "k": 3.456,
    "alpha": 3.6,
    "beta": -0.25,
    "k1": 34.64,
    "k2": 15.2,
    "k3": 0.0396,
    "c1": 0.4,
    "c2": 5.067,
    "c3": 12.0,
}
G = 9.80665  # standard gravity, m/s²
PAPER_ZETA = 0.1 * 0.12 * G  # zeta = 0.1·m̃·g  = 0.1176798 N

# Raw TOML right-hand sides of a structurally valid plant file (Table 1).
VALID_RAW = {
    "m": "0.12",
    "zeta": "0.1176798",
    "k": "3.456",
    "alpha": "3.6",
    "beta": "-0.25",
    "k1": "34.64",
    "k2": "15.2",
    "k3": "0.0396",
    "c1": "0.4",
    "c2": "5.067",
    "c3": "12.0",
}


def write_plant(tmp_path: Path, overrides: dict[str, str | None] | None = None, name: str = "plant.toml") -> Path:
    """Write a plant TOML file: VALID_RAW with ``overrides`` (raw TOML values; None drops the key)."""
    raw = dict(VALID_RAW)
    for key, value in (overrides or {}).items():
        if value is None:
            raw.pop(key, None)
        else:
            raw[key] = value
    path = tmp_path / name
    path.write_text("".join(f"{key} = {value}\n" for key, value in raw.items()), encoding="utf-8")
    return path


def default() -> DEAParams:
    return DEAParams.preset("default")


def table1() -> DEAParams:
    return DEAParams.preset("paper-table1")


def numbers_before(unit: str, text: str) -> list[float]:
    """Every number in ``text`` that is directly followed by `` <unit>``."""
    return [float(x) for x in re.findall(r"(-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?) " + re.escape(unit), text)]


def assert_names(exc: pytest.ExceptionInfo, key: str, path: Path) -> str:
    msg = str(exc.value)
    assert str(path) in msg, msg
    assert re.search(rf"(?<![A-Za-z0-9_]){re.escape(key)}(?![A-Za-z0-9_])", msg), msg
    return msg


# --------------------------------------------------------------------- presets


def test_both_presets_load():
    for name in ("default", "paper-table1"):
        p = DEAParams.preset(name)
        assert isinstance(p, DEAParams)
        assert p.name == name
        assert DEAParams.load(name).to_dict() == p.to_dict()


def test_paper_table1_is_table1_verbatim():
    p = table1()
    for key, value in TABLE1.items():
        assert getattr(p, key) == value, key
    assert p.zeta == pytest.approx(0.1 * p.m * G, abs=1e-6)
    assert p.zeta == pytest.approx(0.1176798, abs=1e-6)
    assert (p.v_min, p.v_max) == (1.8, 3.4)


def test_default_alpha_beta_are_derived():
    p = default()
    alpha, beta = derive_alpha_beta(p.k, p.zeta, p.v_min, p.v_max, 0.3)
    assert p.alpha == pytest.approx(alpha, rel=1e-12)
    assert p.beta == pytest.approx(beta, rel=1e-12)


def test_default_satisfies_the_two_defining_facts():
    p = default()
    # 1. the robot just leaves rest at v_min: beta·v_min² = zeta
    assert p.beta * p.v_min**2 == pytest.approx(p.zeta, rel=1e-9)
    # 2. static crept equilibrium at v_max lies at x = 0.3 cm
    x = 0.3
    residual = (p.alpha * x + p.beta) * p.v_max**2 - p.k * x - p.zeta
    assert residual == pytest.approx(0.0, abs=1e-9)
    # and it is a stable equilibrium (below pull-in): slope alpha·V² − k < 0
    assert p.alpha * p.v_max**2 < p.k
    assert p.pull_in_voltage() > p.v_max


@pytest.mark.parametrize(
    "k, zeta, v_min, v_max, x",
    [(3.456, PAPER_ZETA, 1.8, 3.4, 0.3), (2.0, 0.05, 1.0, 2.5, 0.5), (10.0, 0.0, 0.5, 4.0, 0.1)],
)
def test_derive_alpha_beta_defining_facts(k, zeta, v_min, v_max, x):
    alpha, beta = derive_alpha_beta(k, zeta, v_min, v_max, x)
    assert beta * v_min**2 == pytest.approx(zeta, abs=1e-12)
    assert (alpha * x + beta) * v_max**2 - k * x - zeta == pytest.approx(0.0, abs=1e-9)


def test_derive_alpha_beta_by_hand():
    # k=2, zeta=1, v_min=1, v_max=2, x=0.5: beta = 1/1 = 1;
    # alpha = (2 − (1·4 − 1)/0.5)/4 = (2 − 6)/4 = −1
    assert derive_alpha_beta(2.0, 1.0, 1.0, 2.0, 0.5) == pytest.approx((-1.0, 1.0))


def test_default_keeps_table1_viscoelastic_part():
    d, t = default(), table1()
    for key in ("m", "zeta", "k", "k1", "k2", "k3", "c1", "c2", "c3", "v_min", "v_max"):
        assert getattr(d, key) == getattr(t, key), key
    assert (d.alpha, d.beta) != (t.alpha, t.beta)


# ------------------------------------------------------------ voltage drive


def test_default_can_be_voltage_driven():
    assert default().check_voltage_drive() is None


def test_paper_table1_cannot_be_voltage_driven():
    with pytest.raises(VoltageDriveError) as exc:
        table1().check_voltage_drive()
    msg = str(exc.value)
    assert "no stable operating point" in msg
    v_pull = math.sqrt(3.456 / 3.6)  # = 0.9798 kV
    assert any(abs(v - v_pull) < 0.006 for v in numbers_before("kV", msg)), msg
    assert "--model linear" in msg
    assert "'default'" in msg
    assert table1().pull_in_voltage() == pytest.approx(v_pull, rel=1e-12)


def test_voltage_drive_error_is_a_parameter_error_and_value_error():
    assert issubclass(VoltageDriveError, ParameterError)
    assert issubclass(ParameterError, ValueError)
    assert issubclass(ParameterError, HostILCError)
    with pytest.raises(ValueError):
        table1().check_voltage_drive()


def test_pull_in_exactly_at_v_max_is_rejected():
    # alpha·v_max² == k exactly (dividing by 4 is exact in binary floating point)
    p = default().replace(v_min=1.0, v_max=2.0, alpha=3.456 / 4.0, beta=0.2)
    assert p.alpha * p.v_max**2 == p.k
    with pytest.raises(VoltageDriveError, match="no stable operating point"):
        p.check_voltage_drive()


def test_non_positive_alpha_has_no_pull_in():
    p = default().replace(alpha=-0.5)
    assert p.pull_in_voltage() == math.inf
    p.check_voltage_drive()


@pytest.mark.parametrize("beta", [0.0, -0.25, -1e-9])
def test_non_positive_beta_never_moves(beta):
    p = default().replace(beta=beta)
    with pytest.raises(VoltageDriveError) as exc:
        p.check_voltage_drive()
    msg = str(exc.value)
    assert "x = 0" in msg
    assert "never moves" in msg
    assert "beta" in msg


def test_force_at_rest_below_friction_is_rejected():
    p = default().replace(zeta=1.0)  # beta·v_max² ≈ 0.0363·11.56 ≈ 0.42 N < 1 N
    with pytest.raises(VoltageDriveError) as exc:
        p.check_voltage_drive()
    msg = str(exc.value)
    assert "zeta" in msg
    assert "never leaves rest" in msg


def test_force_at_rest_equal_to_friction_is_rejected():
    # beta·v_max² = 0.25·4 = 1 = zeta exactly: the force does not *exceed* friction.
    p = default().replace(v_min=1.0, v_max=2.0, alpha=0.1, beta=0.25, zeta=1.0)
    with pytest.raises(VoltageDriveError, match="never leaves rest"):
        p.check_voltage_drive()
    p.replace(zeta=0.99).check_voltage_drive()


# ---------------------------------------------------------------- bad input


def test_valid_file_loads(tmp_path):
    path = write_plant(tmp_path)
    p = DEAParams.from_toml(path)
    assert p.source == str(path)
    for key, value in TABLE1.items():
        assert getattr(p, key) == value
    assert (p.v_min, p.v_max) == (1.8, 3.4)  # the documented defaults
    assert DEAParams.load(path).to_dict() == p.to_dict()
    assert DEAParams.load(str(path)).to_dict() == p.to_dict()


def test_integer_values_are_accepted_as_floats(tmp_path):
    p = DEAParams.from_toml(write_plant(tmp_path, {"c3": "12", "k": "3"}))
    assert p.c3 == 12.0 and isinstance(p.c3, float)
    assert p.k == 3.0 and isinstance(p.k, float)


@pytest.mark.parametrize("key", ["m", "zeta", "k", "alpha", "beta", "k1", "k2", "k3", "c1", "c2", "c3"])
def test_missing_key(tmp_path, key):
    path = write_plant(tmp_path, {key: None})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = assert_names(exc, key, path)
    assert "missing" in msg


@pytest.mark.parametrize("typo", ["k_1", "K1", "mass", "Zeta", "plant"])
def test_unknown_key(tmp_path, typo):
    path = write_plant(tmp_path, {typo: "1.0"})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = assert_names(exc, typo, path)
    assert "unknown" in msg


def test_typo_in_place_of_a_key(tmp_path):
    path = write_plant(tmp_path, {"k1": None, "k_1": "34.64"})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    assert_names(exc, "k_1", path)


@pytest.mark.parametrize(
    "key, raw",
    [
        ("v_max", '"3.4"'),
        ("k", '"3.456"'),
        ("m", "true"),
        ("zeta", "false"),
        ("c2", "[5.067]"),
        ("alpha", "{ value = 3.6 }"),
        ("v_min", "1979-05-27"),
    ],
)
def test_non_number_value(tmp_path, key, raw):
    path = write_plant(tmp_path, {key: raw})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = assert_names(exc, key, path)
    assert "number" in msg


@pytest.mark.parametrize("raw", ["nan", "inf", "-inf", "+nan"])
@pytest.mark.parametrize("key", ["m", "alpha", "beta", "zeta", "v_max"])
def test_non_finite_value(tmp_path, key, raw):
    path = write_plant(tmp_path, {key: raw})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = assert_names(exc, key, path)
    assert "finite" in msg


@pytest.mark.parametrize("value", ["0", "0.0", "-0.0", "-1", "-1e-12"])
@pytest.mark.parametrize("key", ["m", "k", "k1", "k2", "k3", "c1", "c2", "c3"])
def test_non_positive_value(tmp_path, key, value):
    path = write_plant(tmp_path, {key: value})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = assert_names(exc, key, path)
    assert re.search(rf"\b{key} = ", msg), msg
    assert "positive" in msg


def test_negative_zeta(tmp_path):
    path = write_plant(tmp_path, {"zeta": "-0.01"})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    assert_names(exc, "zeta", path)


def test_zero_zeta_is_allowed(tmp_path):
    assert DEAParams.from_toml(write_plant(tmp_path, {"zeta": "0.0"})).zeta == 0.0


@pytest.mark.parametrize(
    "overrides, first, second",
    [
        ({"c1": "20.0"}, "c1/k1", "c2/k2"),  # 20/34.64 = 0.577 s > 5.067/15.2 = 0.333 s
        ({"k1": "10.0", "c1": "5.0", "k2": "10.0", "c2": "5.0"}, "c1/k1", "c2/k2"),  # equal: 0.5 s = 0.5 s
        ({"c3": "0.01"}, "c2/k2", "c3/k3"),  # 0.01/0.0396 = 0.253 s < 0.333 s
        ({"k3": "15.2", "c3": "5.067"}, "c2/k2", "c3/k3"),  # equal: 0.333 s = 0.333 s
    ],
)
def test_creep_ordering_violated(tmp_path, overrides, first, second):
    path = write_plant(tmp_path, overrides)
    raw = {**VALID_RAW, **overrides}
    tau = {h: float(raw[f"c{h}"]) / float(raw[f"k{h}"]) for h in (1, 2, 3)}
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert first in msg and second in msg
    for name in (first, second):
        h = int(name[1])
        shown = float(re.search(rf"{re.escape(name)} = ([0-9.eE+-]+) s", msg).group(1))
        assert shown == pytest.approx(tau[h], rel=1e-5)


@pytest.mark.parametrize("v_min, v_max", [("1.8", "1.8"), ("1.8", "1.0"), ("3.0", "2.999")])
def test_v_max_must_exceed_v_min(tmp_path, v_min, v_max):
    path = write_plant(tmp_path, {"v_min": v_min, "v_max": v_max})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = assert_names(exc, "v_max", path)
    assert "v_min" in msg


def test_negative_v_min(tmp_path):
    path = write_plant(tmp_path, {"v_min": "-0.5"})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    assert_names(exc, "v_min", path)


def test_non_string_name(tmp_path):
    path = write_plant(tmp_path, {"name": "3"})
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    assert_names(exc, "name", path)


def test_bad_toml_syntax(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('m = 0.12\nk = = 3.456\nname = "unterminated\n', encoding="utf-8")
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert "TOML" in msg


def test_nonexistent_file(tmp_path):
    path = tmp_path / "no-such-plant.toml"
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(path)
    assert str(path) in str(exc.value)
    with pytest.raises(ParameterError):
        DEAParams.load(str(path))


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(ParameterError) as exc:
        DEAParams.from_toml(tmp_path)
    assert str(tmp_path) in str(exc.value)


@pytest.mark.parametrize("name", ["defualt", "paper", "Default", "paper_table1", ""])
def test_unknown_preset(name):
    with pytest.raises(ParameterError) as exc:
        DEAParams.preset(name)
    msg = str(exc.value)
    assert repr(name) in msg
    assert "default" in msg and "paper-table1" in msg


def test_load_of_a_misspelt_preset_mentions_the_presets():
    with pytest.raises(ParameterError) as exc:
        DEAParams.load("defualt")
    msg = str(exc.value)
    assert "defualt" in msg
    assert "default" in msg and "paper-table1" in msg


# ---------------------------------------------------------- round trip, API


@pytest.mark.parametrize("preset", ["default", "paper-table1"])
def test_to_toml_round_trip(tmp_path, preset):
    p = DEAParams.preset(preset)
    path = tmp_path / "out.toml"
    path.write_text(p.to_toml(), encoding="utf-8")
    q = DEAParams.from_toml(path)
    assert q.to_dict() == p.to_dict()
    assert q.source == str(path)


def test_to_toml_round_trip_with_quotes_and_backslashes(tmp_path):
    p = default().replace(name='my "robot"', description="C:\\plants\\r1 — ∆ß")
    path = tmp_path / "out.toml"
    path.write_text(p.to_toml(), encoding="utf-8")
    assert DEAParams.from_toml(path).to_dict() == p.to_dict()


def test_to_toml_round_trip_with_newline_in_description(tmp_path):
    p = default().replace(description="first line\nsecond line")
    path = tmp_path / "out.toml"
    path.write_text(p.to_toml(), encoding="utf-8")
    assert DEAParams.from_toml(path).description == "first line\nsecond line"


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
positive = st.floats(min_value=1e-300, max_value=1e300, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(m=positive, k=positive, zeta=st.floats(min_value=0.0, max_value=1e300), alpha=finite, beta=finite)
def test_to_toml_round_trips_any_valid_floats(m, k, zeta, alpha, beta):
    # repr() of a float can be '1e-05', '1e+16', '-0.0', '5e-324' ...: all must read back exactly.
    p = default().replace(m=m, k=k, zeta=zeta, alpha=alpha, beta=beta)
    q = DEAParams.from_mapping(tomllib.loads(p.to_toml()))
    assert q.to_dict() == p.to_dict()


def test_plant_table_wrapper_loads(tmp_path):
    flat = write_plant(tmp_path, name="flat.toml")
    wrapped = tmp_path / "wrapped.toml"
    wrapped.write_text("[plant]\n" + flat.read_text(encoding="utf-8"), encoding="utf-8")
    assert DEAParams.from_toml(wrapped).to_dict() == DEAParams.from_toml(flat).to_dict()


def test_plant_table_with_other_tables_is_not_unwrapped(tmp_path):
    path = tmp_path / "two.toml"
    body = "".join(f"{key} = {value}\n" for key, value in VALID_RAW.items())
    path.write_text("[plant]\n" + body + "[other]\nx = 1\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="unknown key"):
        DEAParams.from_toml(path)


def test_time_constants():
    for p in (default(), table1()):
        assert p.time_constants() == pytest.approx((0.4 / 34.64, 5.067 / 15.2, 12.0 / 0.0396), rel=1e-15)
        # by hand: 0.01155 s, 0.3334 s, 303.0 s
        assert p.time_constants() == pytest.approx((0.011547, 0.333355, 303.0303), rel=1e-4)
    assert table1().spring_stiffness == (34.64, 15.2, 0.0396)
    assert table1().dashpot_damping == (0.4, 5.067, 12.0)


def test_replace_changes_only_what_is_asked():
    p = default()
    q = p.replace(k=4.0, name="stiffer")
    assert q.k == 4.0 and q.name == "stiffer"
    assert p.k == 3.456 and p.name == "default"  # the original is untouched (frozen)
    for key in ("m", "zeta", "alpha", "beta", "k1", "k2", "k3", "c1", "c2", "c3", "v_min", "v_max"):
        assert getattr(q, key) == getattr(p, key)


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"k": -1.0}, "k"),
        ({"m": 0.0}, "m"),
        ({"c2": 0.0}, "c2"),
        ({"zeta": -0.1}, "zeta"),
        ({"c1": 20.0}, "c1/k1"),
        ({"c3": 0.01}, "c3/k3"),
        ({"v_max": 1.0}, "v_max"),
        ({"v_min": -1.0}, "v_min"),
    ],
)
def test_replace_revalidates(changes, key):
    with pytest.raises(ParameterError) as exc:
        default().replace(**changes)
    assert key in str(exc.value)
    assert "preset 'default'" in str(exc.value)


@pytest.mark.parametrize("changes", [{"alpha": math.nan}, {"beta": math.inf}, {"v_max": math.inf}, {"zeta": math.nan}])
def test_replace_rejects_non_finite(changes):
    with pytest.raises(ParameterError):
        default().replace(**changes)


def test_constructor_validates():
    values = {key: float(value) for key, value in VALID_RAW.items()}
    DEAParams(**values)
    with pytest.raises(ParameterError):
        DEAParams(**{**values, "k2": -15.2})


# -------------------------------------------------------------------- units


def test_mass_conversion():
    # 1 kg = 1 N·s²/m = 0.01 N·s²/cm
    assert mass_kg_to_model(1.0) == pytest.approx(0.01, rel=1e-15)
    assert mass_kg_to_model(0.12) == pytest.approx(0.0012, rel=1e-12)
    assert mass_kg_to_model(12.0) == pytest.approx(0.12, rel=1e-12)


def test_mass_model_uses_the_conversion():
    for p in (default(), table1(), default().replace(m=2.5)):
        assert p.mass_model == mass_kg_to_model(p.m)
        assert p.mass_model == pytest.approx(p.m / 100.0, rel=1e-12)
    assert table1().mass_model == pytest.approx(0.0012, rel=1e-12)


def test_gravity_and_weight():
    assert STANDARD_GRAVITY == 9.80665
    assert weight_n(0.12) == pytest.approx(1.176798, rel=1e-12)
    assert 0.1 * weight_n(table1().m) == pytest.approx(table1().zeta, abs=1e-6)
