"""DEA plant parameters: a typed, validated object loaded from TOML.

A plant file is a flat TOML table with the eleven parameters of the paper's
knowledge-based model (Chi et al. §3, Table 1) in Table 1's units, plus the
amplifier's voltage range::

    m     = 0.12      # kg        equivalent mass m̃
    zeta  = 0.11768   # N         Coulomb friction ζ (paper: 0.1·m̃·g)
    k     = 3.456     # N/cm      static spring
    alpha = 0.2118    # N·cm⁻¹·kV⁻²   F_active = (alpha·x + beta)·V²
    beta  = 0.03632   # N·kV⁻²
    k1 = 34.64        # N/cm      Maxwell (creep) elements: spring k_h ...
    c1 = 0.4          # N·s/cm    ... in series with dashpot c_h
    k2 = 15.2
    c2 = 5.067
    k3 = 0.0396
    c3 = 12.0
    v_min = 1.8       # kV        minimum actuation voltage (optional, default 1.8)
    v_max = 3.4       # kV        highest voltage ever commanded (optional, default 3.4)

A file may also be a *robot file* (``examples/robots/``): a ``[dynamics]`` table that describes a simulated
robot outside this model (:mod:`host_ilc.robot.dynamics`, ``docs/robots.md``), beside the plant's keys or
``plant = "default"`` (a preset, whose keys the file may override).  Loaded as a plant, the table is left out.

Two presets ship with host-ilc: ``paper-table1`` (Table 1 verbatim) and
``default`` (the default simulated robot, whose alpha and beta are re-derived
so that it can be driven with voltage; see :func:`derive_alpha_beta` and
``docs/model.md``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from host_ilc.errors import ParameterError, VoltageDriveError
from host_ilc.robot.units import mass_kg_to_model, weight_n
from host_ilc.textfile import parse_toml, read_text

#: Parameters every plant file must give, in Table 1's units.
REQUIRED_KEYS = ("m", "zeta", "k", "alpha", "beta", "k1", "k2", "k3", "c1", "c2", "c3")
#: Optional keys and their defaults.
OPTIONAL_DEFAULTS: dict[str, Any] = {"v_min": 1.8, "v_max": 3.4, "name": "", "description": ""}

UNITS = {
    "m": "kg",
    "zeta": "N",
    "k": "N/cm",
    "alpha": "N/(cm·kV²)",
    "beta": "N/kV²",
    "k1": "N/cm",
    "k2": "N/cm",
    "k3": "N/cm",
    "c1": "N·s/cm",
    "c2": "N·s/cm",
    "c3": "N·s/cm",
    "v_min": "kV",
    "v_max": "kV",
}

PRESETS = ("default", "paper-table1")


@dataclass(frozen=True)
class DEAParams:
    """Parameters of the DEA knowledge-based model (paper eq. 3–12).

    Attributes are in Table 1's units: ``m`` kg, ``zeta`` N, ``k`` and
    ``k1..k3`` N/cm, ``c1..c3`` N·s/cm, ``alpha`` N·cm⁻¹·kV⁻², ``beta``
    N·kV⁻², ``v_min``/``v_max`` kV.  Construct through :meth:`from_mapping`,
    :meth:`from_toml` or :meth:`load`, which validate; the constructor itself
    validates too.
    """

    m: float
    zeta: float
    k: float
    alpha: float
    beta: float
    k1: float
    k2: float
    k3: float
    c1: float
    c2: float
    c3: float
    v_min: float = 1.8
    v_max: float = 3.4
    name: str = ""
    description: str = ""
    source: str = "<parameters>"

    def __post_init__(self) -> None:
        self._validate_structure()

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<parameters>") -> DEAParams:
        """Build from a mapping (e.g. a parsed TOML table), validating every key.

        Raises
        ------
        ParameterError
            Naming the key and the file when a key is missing, unknown, not a
            number, or physically inconsistent.
        """
        allowed = set(REQUIRED_KEYS) | set(OPTIONAL_DEFAULTS)
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ParameterError(
                f"{source}: unknown key {unknown[0]!r}. Allowed keys: "
                f"{', '.join(REQUIRED_KEYS)} and optionally v_min, v_max, name, description. "
                "Check the spelling (keys are lower case, e.g. 'zeta', 'k1')."
            )
        missing = [key for key in REQUIRED_KEYS if key not in data]
        if missing:
            raise ParameterError(
                f"{source}: missing key {missing[0]!r} ({UNITS[missing[0]]}). A plant file needs all of "
                f"{', '.join(REQUIRED_KEYS)}; copy a preset with 'host-ilc plant show default' and edit it."
            )
        values: dict[str, Any] = {}
        for key in (*REQUIRED_KEYS, "v_min", "v_max"):
            raw = data.get(key, OPTIONAL_DEFAULTS.get(key))
            values[key] = _number(raw, key, source)
        for key in ("name", "description"):
            raw = data.get(key, "")
            if not isinstance(raw, str):
                raise ParameterError(f"{source}: key {key!r} must be a string, got {raw!r}.")
            values[key] = raw
        return cls(**values, source=source)

    @classmethod
    def from_toml(cls, path: str | Path) -> DEAParams:
        """Load and validate a plant TOML file (see the module docstring)."""
        path = Path(path)
        try:
            text = read_text(path, ParameterError, "plant file")
        except FileNotFoundError:
            raise ParameterError(
                f"plant file {str(path)!r} does not exist. Give a path to a TOML file or a preset name "
                f"({', '.join(PRESETS)})."
            ) from None
        except OSError as exc:
            raise ParameterError(f"plant file {str(path)!r} cannot be read: {exc.strerror}.") from None
        data = parse_toml(text, path, ParameterError, "plant file")
        return cls.from_mapping(plant_mapping(data, str(path)), source=str(path))

    @classmethod
    def preset(cls, name: str) -> DEAParams:
        """Load a shipped preset by name (``default`` or ``paper-table1``)."""
        if name not in PRESETS:
            raise ParameterError(f"unknown plant preset {name!r}; choose one of {', '.join(PRESETS)} or a TOML path.")
        text = preset_text(name)
        return cls.from_mapping(tomllib.loads(text), source=f"preset {name!r}")

    @classmethod
    def load(cls, spec: str | Path) -> DEAParams:
        """Load a preset name or a TOML path."""
        if isinstance(spec, str) and spec in PRESETS:
            return cls.preset(spec)
        return cls.from_toml(spec)

    # -------------------------------------------------------------- properties
    @property
    def label(self) -> str:
        return self.name or self.source

    @property
    def mass_model(self) -> float:
        """Equivalent mass in the model's coherent unit N·s²/cm (see :mod:`host_ilc.robot.units`)."""
        return mass_kg_to_model(self.m)

    @property
    def spring_stiffness(self) -> tuple[float, float, float]:
        return (self.k1, self.k2, self.k3)

    @property
    def dashpot_damping(self) -> tuple[float, float, float]:
        return (self.c1, self.c2, self.c3)

    def time_constants(self) -> tuple[float, float, float]:
        """Creep (stress-relaxation) time constants c_h/k_h in s."""
        return (self.c1 / self.k1, self.c2 / self.k2, self.c3 / self.k3)

    def replace(self, **changes: Any) -> DEAParams:
        """A copy with some parameters changed (validated again)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return DEAParams(**data)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data.pop("source")
        return data

    def to_toml(self) -> str:
        """Serialise as a plant TOML file that :meth:`from_toml` reads back exactly."""
        lines = []
        if self.name:
            lines.append(f"name = {_toml_str(self.name)}")
        if self.description:
            lines.append(f"description = {_toml_str(self.description)}")
        for key in (*REQUIRED_KEYS, "v_min", "v_max"):
            lines.append(f"{key} = {getattr(self, key)!r}  # {UNITS[key]}")
        return "\n".join(lines) + "\n"

    # -------------------------------------------------------------- validation
    def _validate_structure(self) -> None:
        where = self.source
        for key in (*REQUIRED_KEYS, "v_min", "v_max"):
            object.__setattr__(self, key, _number(getattr(self, key), key, where))
        for key in ("name", "description"):
            if not isinstance(getattr(self, key), str):
                raise ParameterError(f"{where}: key {key!r} must be a string, got {getattr(self, key)!r}.")
        for key in ("m", "k", "k1", "k2", "k3", "c1", "c2", "c3"):
            value = getattr(self, key)
            if not value > 0:
                what = {"m": "mass", "k": "static stiffness"}.get(key, "stiffness" if key[0] == "k" else "damping")
                raise ParameterError(
                    f"{where}: {key} = {value!r} {UNITS[key]}: the {what} must be positive. "
                    f"Give {key} as a positive number in {UNITS[key]}."
                )
        if self.zeta < 0:
            raise ParameterError(
                f"{where}: zeta = {self.zeta!r} N: Coulomb friction cannot be negative. "
                f"Use 0 for none, or the paper's 0.1·m·g = {0.1 * weight_n(self.m):.5g} N."
            )
        taus = self.time_constants()
        for h in (0, 1):
            if not taus[h] < taus[h + 1]:
                a, b = h + 1, h + 2
                raise ParameterError(
                    f"{where}: creep ordering violated: c{a}/k{a} = {taus[h]:.6g} s is not below "
                    f"c{b}/k{b} = {taus[h + 1]:.6g} s. The paper requires c1/k1 < c2/k2 < c3/k3 "
                    f"(time constants increasing); swap (k{a}, c{a}) with (k{b}, c{b}) or re-identify."
                )
        if self.v_min < 0:
            raise ParameterError(f"{where}: v_min = {self.v_min!r} kV must be zero or positive.")
        if not self.v_max > self.v_min:
            raise ParameterError(
                f"{where}: v_max = {self.v_max!r} kV must exceed v_min = {self.v_min!r} kV. "
                "Set v_max to the highest voltage the actuator may ever see."
            )

    def pull_in_voltage(self) -> float:
        """Voltage (kV) above which alpha·V² exceeds k, i.e. the static stiffness vanishes.

        ``inf`` when ``alpha <= 0`` (the electrostatic term stiffens instead).
        """
        return math.sqrt(self.k / self.alpha) if self.alpha > 0 else math.inf

    def check_voltage_drive(self) -> None:
        """Check that the plant can be driven with voltage in [v_min, v_max].

        The static (fully crept) force balance at displacement x and voltage V
        is ``(alpha·x + beta)·V² − k·x``.  An operating point is stable when
        its slope ``alpha·V² − k`` is negative, and reachable from rest when
        the force at x = 0, ``beta·V²``, is positive and overcomes friction.

        Raises
        ------
        VoltageDriveError
            In plain words, when the parameters have no stable operating point
            in the voltage range or cannot leave rest.
        """
        where = self.source
        if self.alpha > 0 and self.alpha * self.v_max**2 >= self.k:
            v_pull = self.pull_in_voltage()
            raise VoltageDriveError(
                f"{where}: no stable operating point between v_min = {self.v_min:g} kV and v_max = {self.v_max:g} kV. "
                f"With alpha = {self.alpha:g} N/(cm·kV²), the electrostatic softening alpha·V² exceeds the spring "
                f"k = {self.k:g} N/cm above {v_pull:.3g} kV (at v_max it is {self.alpha * self.v_max**2:.3g} N/cm), "
                "so any displacement would grow without bound (pull-in) instead of settling. "
                "Table 1's alpha and beta describe the paper's virtual-input model, not a voltage-driven one: use the "
                "linear model ('--model linear'), or the 'default' preset whose alpha and beta are re-derived for "
                f"voltage drive (docs/model.md), or lower v_max below {v_pull:.3g} kV."
            )
        if not self.beta > 0:
            raise VoltageDriveError(
                f"{where}: beta = {self.beta:g} N/kV² is not positive, so the actuator force (alpha·x + beta)·V² "
                "is zero or negative at x = 0 and a robot at rest never moves, whatever the voltage. "
                "Use a positive beta (the 'default' preset derives it from the minimum actuation voltage)."
            )
        if self.beta * self.v_max**2 <= self.zeta:
            raise VoltageDriveError(
                f"{where}: at v_max = {self.v_max:g} kV the force at rest beta·V² = {self.beta * self.v_max**2:.3g} N "
                f"does not exceed the friction zeta = {self.zeta:g} N, so the robot never leaves rest. "
                "Raise v_max or beta, or lower zeta."
            )


def derive_alpha_beta(k: float, zeta: float, v_min: float, v_max: float, x_at_v_max: float) -> tuple[float, float]:
    """Electromechanical coefficients that make a voltage-driven plant consistent.

    Two facts fix them, both stated or implied by the paper:

    1. The robot starts to move from rest at the **minimum actuation voltage**
       ``v_min``: there the force at x = 0, ``beta·v_min²``, just equals the
       Coulomb friction ``zeta``, so ``beta = zeta / v_min²``.
    2. At ``v_max`` the fully crept, slowly rising equilibrium
       ``(alpha·x + beta)·V² − k·x − zeta = 0`` lies at ``x_at_v_max``, so
       ``alpha = (k − (beta·v_max² − zeta)/x_at_v_max) / v_max²``.

    Parameters
    ----------
    k : float
        Static stiffness in N/cm.
    zeta : float
        Coulomb friction in N.
    v_min, v_max : float
        Minimum actuation voltage and maximum voltage in kV.
    x_at_v_max : float
        Displacement at ``v_max`` in cm.

    Returns
    -------
    (alpha, beta) : tuple of float
        In N·cm⁻¹·kV⁻² and N·kV⁻².
    """
    beta = zeta / v_min**2
    alpha = (k - (beta * v_max**2 - zeta) / x_at_v_max) / v_max**2
    return alpha, beta


def plant_mapping(data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The plant's keys of a parsed plant (or robot) file.

    A ``[dynamics]`` table (the simulated robot's dynamics, :mod:`host_ilc.robot.dynamics`) is not the plant's
    and is left out; the plant is then the file's top-level keys, or its ``[plant]`` table, or
    ``plant = "NAME"``: the preset NAME, with any top-level key given beside it in place of the preset's.

    Raises
    ------
    ParameterError
        A robot file with a ``[dynamics]`` table and no plant, or a ``plant`` that names no preset.
    """
    data = dict(data)
    robot_file = isinstance(data.get("dynamics"), dict)
    if robot_file:
        del data["dynamics"]
    if "plant" in data and isinstance(data["plant"], dict) and len(data) == 1:
        return dict(data["plant"])
    if isinstance(data.get("plant"), str):
        name = data.pop("plant")
        if name not in PRESETS:
            raise ParameterError(
                f"{source}: plant = {name!r} names no preset; use one of {', '.join(PRESETS)} "
                '(e.g. plant = "default"), or give the plant\'s keys instead of plant.'
            )
        base = tomllib.loads(preset_text(name))
        if "name" not in data and any(key in data for key in (*REQUIRED_KEYS, "v_min", "v_max")):
            base["name"] = base["description"] = ""  # no longer the preset: labelled by its file
        base.update(data)
        return base
    if robot_file and not data:
        raise ParameterError(
            f'{source}: a robot file with a [dynamics] table but no plant parameters. Add plant = "default" '
            "(a preset) or the plant's keys to use it as a plant, or give it only as the simulated robot "
            "(sim:// robot=, --robot), which then takes its plant from --plant."
        )
    return data


def preset_text(name: str) -> str:
    """The TOML text of a shipped preset."""
    return resources.files("host_ilc.robot.presets").joinpath(f"{name}.toml").read_text(encoding="utf-8")


def _number(raw: Any, key: str, source: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ParameterError(
            f"{source}: key {key!r} must be a number in {UNITS.get(key, '')}, got {raw!r}. "
            "Write it without quotes, e.g. k = 3.456."
        )
    value = float(raw)
    if not math.isfinite(value):
        raise ParameterError(f"{source}: key {key!r} = {raw!r} is not finite; give a finite number in {UNITS[key]}.")
    return value


def _toml_str(text: str) -> str:
    """A TOML basic string: backslash, quote and every control character escaped."""
    out = []
    for ch in text:
        if ch == "\\":
            out.append("\\\\")
        elif ch == '"':
            out.append('\\"')
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'
