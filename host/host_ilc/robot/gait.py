"""Gaits: which electroadhesion feet hold while a trial plays, chosen per run (not built into the firmware).

The feet are numbered 1–4 as in the paper's Figure 6A; a foot that *holds* has its electroadhesion on. The
firmware plays whatever foot sequence the host uploads with each trial (``FEET_BEGIN``/``FEET_CHUNK``, a list
of ``(knot index, feet bitmask)`` events, bit ``i`` = foot ``i + 1``), so a gait is a host-side choice, given in
trial time and turned into knot events for each trial's length and knot rate by :meth:`Gait.events`.

A gait is one of two kinds (TOML; ``host-ilc learn --gait FILE.toml`` or a built-in name)::

    # by the body's motion: switched at the desired trajectory's turning points
    name = "default"
    expand = [1, 3]      # feet that hold while the body expands (the desired displacement rises)
    contract = [2, 4]    # feet that hold while it contracts (falls)

    # by time: each switch at a time (s from the trial start) or a fraction of the trial
    name = "half-and-half"
    [[switch]]
    at_s = 0
    feet = [1, 3]
    [[switch]]
    fraction = 0.5
    feet = [2, 4]

Before a timed gait's first switch the feet are off; the firmware turns them all off when the trial ends.
A turning point is the knot where the desired displacement reaches an extremum and then moves back by more
than :data:`TURN_HYSTERESIS` of its range (so a noisy reference does not chatter the feet); a trajectory that
never moves holds the ``expand`` feet throughout.

Built-in gaits (:data:`BUILTIN`): ``default`` (feet 1 and 3 hold while expanding, 2 and 4 while contracting:
the masks ``5`` and ``10`` of host-ilc 0.2's example configuration, now keyed to the motion instead of knot
numbers), ``none`` (all feet off: a robot clamped on the bench, as in the paper's identification set-up) and
``all`` (all four hold throughout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.errors import HostILCError
from host_ilc.textfile import parse_toml, read_text

#: Fraction of the desired trajectory's range it must move back from an extremum for that to be a turning point.
TURN_HYSTERESIS = 0.01
FEET = (1, 2, 3, 4)


class GaitError(HostILCError, ValueError):
    """A gait file or choice that is malformed, or does not fit the trial it is asked to play in."""


@dataclass(frozen=True)
class Switch:
    """One timed switch: the feet (bitmask) that hold from ``at_s`` seconds or ``fraction`` of the trial on."""

    feet: int
    at_s: float | None = None
    fraction: float | None = None

    def describe(self) -> str:
        return f"at_s = {self.at_s:g}" if self.at_s is not None else f"fraction = {self.fraction:g}"


@dataclass(frozen=True)
class Gait:
    """A gait (see the module docstring): motion-keyed (``expand``/``contract`` bitmasks) or timed (``switches``)."""

    name: str
    description: str = ""
    expand: int | None = None
    contract: int | None = None
    switches: tuple[Switch, ...] = ()
    source: str = "<gait>"
    #: The direction one cycle moves the body centre, body frame, degrees (0: towards foot 1); None when the
    #: gait is not a step (``docs/crawling.md``).
    heading_deg: float | None = None

    @property
    def timed(self) -> bool:
        return bool(self.switches)

    # ------------------------------------------------------------ knot events
    def events(self, t: np.ndarray, y_d: np.ndarray, trial: str = "the trial") -> list[tuple[int, int]]:
        """The ``(knot index, feet bitmask)`` events for a trial on the knot grid ``t`` (s) with reference ``y_d`` (cm).

        Consecutive events with the same feet are merged. ``trial`` names the trial in errors.
        """
        t = np.asarray(t, dtype=float)
        n = t.size
        if n < 2:
            raise GaitError(f"gait {self.name!r}: {trial} has {n} knot(s); a gait needs at least two")
        dt = float(t[1] - t[0])
        duration = float(t[-1] - t[0])
        if self.timed:
            raw = []
            for i, sw in enumerate(self.switches, 1):
                if sw.at_s is not None:
                    if sw.at_s > duration + 1e-9:
                        raise GaitError(
                            f"{self.source}: switch {i} ({sw.describe()} s) falls outside {trial}, which lasts "
                            f"{duration:g} s ({n} knots at {1 / dt:g} Hz); give at_s below {duration:g}, or a "
                            "fraction of the trial (0 to 1) so that the switch moves with the trial's length"
                        )
                    knot = int(round(sw.at_s / dt))
                else:
                    knot = int(round(sw.fraction * (n - 1)))
                raw.append((knot, sw.feet, i))
            for (k0, _, i0), (k1, _, i1) in zip(raw, raw[1:], strict=False):
                if k1 <= k0:
                    a, b = self.switches[i0 - 1].describe(), self.switches[i1 - 1].describe()
                    raise GaitError(
                        f"{self.source}: switches {i0} ({a}) and {i1} ({b}) fall on knots {k0} and {k1} of {trial} "
                        f"(one knot is {dt:g} s at {1 / dt:g} Hz); switches must be at least one knot apart and in "
                        "increasing time"
                    )
            events = [(k, m) for k, m, _ in raw]
        else:
            events = [(k, self.expand if d > 0 else self.contract) for k, d in turning_points(y_d)]
        merged: list[tuple[int, int]] = []
        for k, m in events:
            if not merged or merged[-1][1] != m:
                merged.append((k, m))
        return merged

    # ------------------------------------------------------------ files
    def to_toml(self) -> str:
        """The gait as a TOML file :func:`load` reads back (what a run directory stores as ``gait.toml``)."""
        lines = [
            "# host-ilc gait: feet numbered 1-4 as in the paper's Figure 6A; listed feet hold (electroadhesion on)"
        ]
        lines.append(f"name = {_quote(self.name)}")
        if self.description:
            lines.append(f"description = {_quote(self.description)}")
        if self.heading_deg is not None:
            lines.append(f"heading_deg = {self.heading_deg!r}")
        if self.timed:
            for sw in self.switches:
                lines += ["", "[[switch]]"]
                lines.append(f"at_s = {sw.at_s!r}" if sw.at_s is not None else f"fraction = {sw.fraction!r}")
                lines.append(f"feet = {feet_list(sw.feet)}")
        else:
            lines.append(f"expand = {feet_list(self.expand)}      # hold while the body expands (y_d rises)")
            lines.append(f"contract = {feet_list(self.contract)}    # hold while it contracts (y_d falls)")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        out: dict = {"name": self.name, "kind": "timed" if self.timed else "motion"}
        if self.timed:
            out["switches"] = [
                {"at_s": s.at_s, "fraction": s.fraction, "feet": feet_list(s.feet)} for s in self.switches
            ]
        else:
            out.update(expand=feet_list(self.expand), contract=feet_list(self.contract))
        if self.heading_deg is not None:
            out["heading_deg"] = self.heading_deg
        return out


def turning_points(y_d: np.ndarray, hysteresis: float = TURN_HYSTERESIS) -> list[tuple[int, int]]:
    """``(knot, direction)`` at the start and at every turning point of ``y_d``: +1 rising, -1 falling.

    A turning point is an extremum the reference then leaves by more than ``hysteresis`` of its range; the
    phase starts at the extremum's knot. A reference that never moves that far is one rising phase.
    """
    y = np.asarray(y_d, dtype=float)
    span = float(np.max(y) - np.min(y)) if y.size else 0.0
    h = hysteresis * span
    if span == 0.0:
        return [(0, 1)]
    direction, ext = 0, 0
    out: list[tuple[int, int]] = []
    for i in range(1, y.size):
        if direction == 0:
            if abs(y[i] - y[0]) > h:
                direction = 1 if y[i] > y[0] else -1
                out.append((0, direction))
                ext = i
            continue
        if (y[i] - y[ext]) * direction >= 0:
            ext = i
        elif abs(y[ext] - y[i]) > h:
            direction = -direction
            out.append((ext, direction))
            ext = i
    return out or [(0, 1)]


def feet_mask(feet, where: str) -> int:
    """The bitmask of a list of foot numbers 1–4 (bit ``i`` = foot ``i + 1``)."""
    if (
        not isinstance(feet, list)
        or any(isinstance(f, bool) or f not in FEET for f in feet)
        or len(set(feet)) != len(feet)
    ):
        raise GaitError(f"{where} = {feet!r} must list distinct feet numbered 1-4, e.g. [1, 3] (or [] for none)")
    return sum(1 << (f - 1) for f in feet)


def feet_list(mask: int) -> list[int]:
    return [f for f in FEET if mask & (1 << (f - 1))]


def from_mapping(data: dict, source: str = "<gait>") -> Gait:
    """A gait from a parsed TOML table (see the module docstring); every key is checked."""
    known = {"name", "description", "expand", "contract", "switch", "heading_deg"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise GaitError(f"{source}: unknown key {unknown[0]!r}; a gait has {', '.join(sorted(known))}")
    name = data.get("name", Path(source).stem)
    description = data.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise GaitError(f"{source}: name and description must be strings")
    heading = data.get("heading_deg")
    if heading is not None and (
        isinstance(heading, bool) or not isinstance(heading, (int, float)) or not math.isfinite(heading)
    ):
        raise GaitError(f"{source}: heading_deg = {heading!r} must be a number of degrees (0: towards foot 1)")
    heading = None if heading is None else float(heading)
    has_motion = "expand" in data or "contract" in data
    if has_motion and "switch" in data:
        raise GaitError(
            f"{source}: give either expand/contract (feet keyed to the body's motion) or [[switch]] tables (feet at "
            "given times), not both"
        )
    if has_motion:
        if "expand" not in data or "contract" not in data:
            raise GaitError(f"{source}: a motion gait needs both expand = [...] and contract = [...] (feet 1-4)")
        return Gait(
            name,
            description,
            expand=feet_mask(data["expand"], f"{source}: expand"),
            contract=feet_mask(data["contract"], f"{source}: contract"),
            source=source,
            heading_deg=heading,
        )
    switches = data.get("switch")
    if not isinstance(switches, list) or not switches:
        raise GaitError(
            f"{source}: no feet given; a gait has expand = [...] and contract = [...], or [[switch]] tables with "
            "at_s (s from the trial start) or fraction (0 to 1 of the trial) and feet = [...]"
        )
    out = []
    for i, sw in enumerate(switches, 1):
        where = f"{source}: switch {i}"
        if not isinstance(sw, dict):
            raise GaitError(f"{where} must be a [[switch]] table")
        extra = sorted(set(sw) - {"at_s", "fraction", "feet"})
        if extra:
            raise GaitError(f"{where}: unknown key {extra[0]!r}; a switch has at_s or fraction, and feet")
        if ("at_s" in sw) == ("fraction" in sw):
            raise GaitError(f"{where}: give exactly one of at_s (s from the trial start) or fraction (0 to 1)")
        if "feet" not in sw:
            raise GaitError(f"{where}: feet = [...] is missing (feet 1-4 that hold from this switch on)")
        key = "at_s" if "at_s" in sw else "fraction"
        value = sw[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise GaitError(f"{where}: {key} = {value!r} must be a number")
        if key == "at_s" and value < 0:
            raise GaitError(f"{where}: at_s = {value} must be ≥ 0 s")
        if key == "fraction" and not 0 <= value <= 1:
            raise GaitError(f"{where}: fraction = {value} must lie in 0 to 1 (of the trial's length)")
        mask = feet_mask(sw["feet"], f"{where}: feet")
        out.append(Switch(mask, at_s=float(value)) if key == "at_s" else Switch(mask, fraction=float(value)))
    return Gait(name, description, switches=tuple(out), source=source, heading_deg=heading)


BUILTIN: dict[str, Gait] = {
    "default": Gait(
        "default",
        "feet 1 and 3 hold while the body expands, 2 and 4 while it contracts (switched at the turning points)",
        expand=0b0101,
        contract=0b1010,
        source="built-in gait 'default'",
    ),
    "none": Gait(
        "none", "all feet off (a robot clamped on the bench)", expand=0, contract=0, source="built-in gait 'none'"
    ),  # fmt: skip
    "all": Gait("all", "all four feet hold throughout", expand=0b1111, contract=0b1111, source="built-in gait 'all'"),
}


#: The gait library that ships with host-ilc: the paper's periodic movement and one gait per step heading.
LIBRARY_PATH = Path(__file__).with_name("gaits.toml")


def load_library(path: str | Path = LIBRARY_PATH) -> dict[str, Gait]:
    """The gaits of a library file (``[gait.NAME]`` tables, the format of :data:`LIBRARY_PATH`), by name."""
    path = Path(path)
    text = read_text(path, GaitError, "gait library")
    data = parse_toml(text, path, GaitError, "gait library")
    extra = sorted(set(data) - {"gait"})
    if extra or not isinstance(data.get("gait"), dict) or not data["gait"]:
        raise GaitError(
            f"{path}: a gait library holds [gait.NAME] tables only (found {extra[0] if extra else 'no [gait.NAME]'}); "
            f"see {LIBRARY_PATH.name} in host-ilc for the format"
        )
    out = {}
    for name, table in data["gait"].items():
        if not isinstance(table, dict):
            raise GaitError(f"{path}: gait.{name} must be a table ([gait.{name}])")
        if "name" in table:
            raise GaitError(f"{path}: [gait.{name}] names itself by its table; drop its name = key")
        out[name] = from_mapping({"name": name, **table}, f"{path} [gait.{name}]")
    return out


def library() -> dict[str, Gait]:
    """The shipped library (:data:`LIBRARY_PATH`)."""
    return load_library(LIBRARY_PATH)


def load(spec: str | Path) -> Gait:
    """A built-in gait by name (:data:`BUILTIN`), one of the shipped library's (:func:`library`), or a gait
    TOML file."""
    if isinstance(spec, str) and spec in BUILTIN:
        return BUILTIN[spec]
    lib = library()
    if isinstance(spec, str) and spec in lib:
        return lib[spec]
    path = Path(spec)
    if not path.exists():
        raise GaitError(
            f"gait {str(spec)!r} is neither a built-in gait ({', '.join(BUILTIN)}), one of the library's "
            f"({', '.join(lib)}) nor an existing TOML file; give one of those names or a path (the format is in "
            "docs/learn.md, section 'Gaits')"
        )
    text = read_text(path, GaitError, "gait")
    return from_mapping(parse_toml(text, path, GaitError, "gait"), str(path))


def from_knot_events(events, knot_rate_hz: float, name: str, source: str) -> Gait:
    """A timed gait from ``(knot, bitmask)`` events at ``knot_rate_hz`` (host-ilc 0.2's ``[gait] default``)."""
    switches = tuple(Switch(int(m), at_s=int(k) / knot_rate_hz) for k, m in events)
    return Gait(name, "converted from a robot configuration's [gait] default", switches=switches, source=source)


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
