"""The simulated robot's 1D dynamics, trial by trial: a plug-in point, and robots outside host-ilc's model.

Every simulated robot (the ``sim://`` device, ``host-ilc sim-device``, ``host-ilc simulate --model voltage``)
plays its trials through an object with the :class:`Dynamics` interface (units: kV, s, cm)::

    initial_state()                          -> state        the robot at rest before its first trial
    trial(volts, dt, rest_s, state)          -> (x, state)   one trial
    rest_displacement(state, rest_s)         -> float        cm, after resting rest_s s at 0 V

``volts`` is the voltage written at each output slot (kV, held over each slot of ``dt`` s) before the
amplifier chain; ``rest_s`` the seconds (device time) since the previous trial's end (``math.inf`` before the
first); ``x`` the displacement (cm) at each slot before that slot's voltage acts, as
:meth:`VoltagePlant.run(...).x <host_ilc.robot.plant.VoltagePlant.run>`; the state is what the robot keeps to
the next trial (anything: host-ilc only hands it back).

Shipped here:

- :class:`ModelDynamics`: host-ilc's own model, :class:`~host_ilc.robot.plant.VoltagePlant` from rest every
  trial (the default robot; bit for bit what the simulated device played before this module);
- :class:`SimRobot`: the same plant with effects outside the model, which combine: Prandtl–Ishlinskii
  hysteresis of the actuation (:class:`Hysteresis`), drift over trials (:class:`Drift`), trial-to-trial random
  variation (:class:`Variation`), creep carried between trials and a fourth creep element (:class:`Creep`), the
  amplifier chain (:class:`AmplifierEffect`); configured from a robot file's ``[dynamics]`` table
  (``examples/robots/``);
- :class:`StickSlipPlant`: the voltage plant's integration generalised to N Maxwell elements, a given initial
  state (returning the final one), a per-slot drive in place of V² and an external force; and its rest at 0 V;
- :func:`load_dynamics`: a robot from ``None``, ``"module:Class"`` or a robot file.

``docs/robots.md`` derives each effect and shows a user's class.
"""

from __future__ import annotations

import difflib
import importlib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy.linalg
import scipy.signal

from host_ilc.errors import HostILCError
from host_ilc.robot.model import DiscreteModel, StateSpace
from host_ilc.robot.params import PRESETS, DEAParams
from host_ilc.robot.plant import MAX_INTERNAL_STEP, VoltagePlant
from host_ilc.robot.playback import Amplifier
from host_ilc.robot.units import mass_kg_to_model
from host_ilc.textfile import parse_toml, read_text


class DynamicsError(HostILCError, ValueError):
    """A simulated robot's dynamics (``robot=``, ``--robot``, a ``[dynamics]`` table) that cannot be used."""


@runtime_checkable
class Dynamics(Protocol):
    """A simulated robot's 1D dynamics, trial by trial (units: kV, s, cm)."""

    def initial_state(self) -> object:
        """The robot at rest before its first trial."""
        ...

    def trial(self, volts: np.ndarray, dt: float, rest_s: float, state: object) -> tuple[np.ndarray, object]:
        """One trial.

        ``volts``: the voltage written at each output slot (kV, held over each slot of ``dt`` s), before the
        amplifier chain. ``rest_s``: seconds (device time) since the previous trial's end (``math.inf`` before
        the first trial). Returns the displacement (cm) at each slot, before that slot's voltage acts (as
        ``VoltagePlant.run(...).x``, the same length as ``volts``), and the state the robot keeps to the next
        trial.
        """
        ...

    def rest_displacement(self, state: object, rest_s: float) -> float:
        """Displacement (cm) after resting ``rest_s`` s at 0 V from ``state``; does not change ``state``."""
        ...


# ====================================================================== the plant with N Maxwell elements
@dataclass(frozen=True)
class Mechanics:
    """The numbers of one trial's plant (Table 1's units: ``m`` kg, ``zeta`` N, ``k`` and ``springs`` N/cm,
    ``dashpots`` N·s/cm, ``alpha`` N·cm⁻¹·kV⁻², ``beta`` N·kV⁻², ``v_max`` kV), unchecked: a drifting or
    varying robot may leave what :class:`DEAParams` accepts (e.g. the creep ordering)."""

    m: float
    zeta: float
    k: float
    alpha: float
    beta: float
    springs: tuple[float, ...]
    dashpots: tuple[float, ...]
    v_max: float = 3.4

    @classmethod
    def of(cls, params: DEAParams, extra: Sequence[tuple[float, float]] = ()) -> Mechanics:
        """The plant of ``params``, with ``extra`` Maxwell elements ``(k_h, c_h)`` after its three."""
        return cls(
            params.m,
            params.zeta,
            params.k,
            params.alpha,
            params.beta,
            (*params.spring_stiffness, *(float(k) for k, _ in extra)),
            (*params.dashpot_damping, *(float(c) for _, c in extra)),
            params.v_max,
        )

    @property
    def mass_model(self) -> float:
        """The mass in N·s²/cm (:mod:`host_ilc.robot.units`)."""
        return mass_kg_to_model(self.m)

    def state_space(self) -> StateSpace:
        """Eq. 10–12 with N Maxwell elements: ``X = [x1..xN, x, ẋ]``, input ``u`` cm/s² (entry for entry
        :meth:`StateSpace.from_params` for three)."""
        n = len(self.springs)
        m = self.mass_model
        a = np.zeros((n + 2, n + 2))
        for h, (kh, ch) in enumerate(zip(self.springs, self.dashpots, strict=True)):
            a[h, h] = -kh / ch
            a[h, n + 1] = 1.0
            a[n + 1, h] = -kh / m
        a[n, n + 1] = 1.0
        a[n + 1, n] = -self.k / m
        b = np.zeros(n + 2)
        b[n + 1] = 1.0
        c = np.zeros(n + 2)
        c[n] = 1.0
        return StateSpace(a, b, c)


@dataclass(frozen=True)
class PlantState:
    """The plant between two slots: creep deformations ``creep`` (cm, one per Maxwell element), displacement
    ``x`` cm, velocity ``v`` cm/s, and whether it stands still (static friction)."""

    creep: tuple[float, ...]
    x: float = 0.0
    v: float = 0.0
    stuck: bool = True

    @classmethod
    def at_rest(cls, n_elements: int, friction: bool = True) -> PlantState:
        """Everything zero: the robot at rest, relaxed (stuck when there is friction)."""
        return cls((0.0,) * n_elements, 0.0, 0.0, friction)


@dataclass(frozen=True)
class StickSlipRun:
    """One run of :class:`StickSlipPlant`: ``x`` cm and ``xdot`` cm/s at each slot (before its drive acts),
    ``stuck`` per slot, and ``state``, the plant after the last slot."""

    x: np.ndarray
    xdot: np.ndarray
    stuck: np.ndarray
    state: PlantState


_LOOPS: dict[int, Any] = {}


def _loop(n: int):
    """The integration loop for ``n`` Maxwell elements, compiled once per ``n``.

    Written out term by term (generated, as VoltagePlant's is by hand) because a scalar Python loop over
    lists of states is several times slower; the arithmetic is VoltagePlant's, operation for operation.
    """
    if n in _LOOPS:
        return _LOOPS[n]
    cs = [f"c{h}" for h in range(n)]
    st = [*cs, "x", "v"]
    size = n + 2
    ind = "    "
    src = ["def loop(drive, force, ad, bd, relax, ks, k, alpha, beta, zeta, mass, sub, state, out_x, out_v, out_s):"]
    for i in range(size):
        src.append(f"{ind}({', '.join(f'a{i}_{j}' for j in range(size))},) = ad[{i}]")
    src.append(f"{ind}({', '.join(f'b{i}' for i in range(size))},) = bd")
    if n:
        src.append(f"{ind}({', '.join(f'r{h}' for h in range(n))},) = relax")
        src.append(f"{ind}({', '.join(f'k{h}' for h in range(n))},) = ks")
        src.append(f"{ind}({', '.join(cs)},) = state[0]")
    src.append(f"{ind}x = state[1]")
    src.append(f"{ind}v = state[2]")
    src.append(f"{ind}stuck = state[3]")
    src.append(f"{ind}friction = zeta > 0")
    spring = "".join(f" - k{h} * c{h}" for h in range(n))
    body = [
        "for j in range(len(drive)):",
        "    d = drive[j]",
        "    fe = force[j]",
        "    out_x[j] = x",
        "    out_v[j] = v",
        "    out_s[j] = stuck",
        "    for _ in range(sub):",
        "        fa = (alpha * x + beta) * d",
        "        if fa < 0.0:",
        "            fa = 0.0",
        "        if stuck:",
        f"            fnet = fa - k * x{spring} + fe",
        "            if -zeta <= fnet <= zeta:",
        *[f"                c{h} *= r{h}" for h in range(n)],
        "                continue",
        "            s = 1.0 if fnet > 0.0 else -1.0",
        "            stuck = False",
        "        elif friction:",
        "            s = 1.0 if v > 0.0 else -1.0",
        "        else:",
        "            s = 0.0",
        "        u = (fa + fe - zeta * s) / mass",
        *[
            f"        n{i} = " + " + ".join(f"a{i}_{j} * {st[j]}" for j in range(size)) + f" + b{i} * u"
            for i in range(size)
        ],
        f"        {', '.join(st)} = {', '.join(f'n{i}' for i in range(size))}",
        "        if friction and v * s < 0.0:",
        "            v = 0.0",
        "            stuck = True",
        f"return (({', '.join(cs)}{',' if n else ''}), x, v, stuck)",
    ]
    src += [ind + line for line in body]
    namespace: dict[str, Any] = {}
    exec(compile("\n".join(src) + "\n", f"<host_ilc.robot.dynamics loop n={n}>", "exec"), namespace)
    _LOOPS[n] = namespace["loop"]
    return _LOOPS[n]


#: Internal step (s) of a rest between trials while the robot slides.
REST_STEP = 1e-3
#: A rest's creep terms below this fraction of the friction are taken as gone.
_NEGLIGIBLE = 1e-9
#: The longest a rest simulates the robot sliding (s of sliding, not of rest) before it gives up.
MAX_REST_SLIDE_S = 600.0


class StickSlipPlant:
    """The voltage plant's integration (:class:`~host_ilc.robot.plant.VoltagePlant`) with N Maxwell elements.

    ``F_active = max((αx + β)·d, 0)`` with a per-slot drive ``d`` (kV²; ``V²`` is VoltagePlant), an optional
    external force per slot (N), from a given :class:`PlantState`. Each internal step (≤ ``max_step``) applies
    the exact zero-order-hold solution of the linear part to the force at the step's start; the stick test
    and the friction are VoltagePlant's. With three elements, from rest and ``d = V²`` it is VoltagePlant.
    """

    def __init__(self, mech: Mechanics, dt: float, max_step: float = MAX_INTERNAL_STEP):
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"sample time dt = {dt!r} s must be positive")
        self.mech = mech
        self.n = len(mech.springs)
        self.dt = float(dt)
        self.substeps = max(1, math.ceil(self.dt / max_step - 1e-9))
        self.h = self.dt / self.substeps
        self._ss = mech.state_space()
        disc = DiscreteModel.zoh(self._ss, self.h)
        self._ad = tuple(tuple(float(v) for v in row) for row in disc.Ad)
        self._bd = tuple(float(v) for v in disc.Bd)
        self._relax = tuple(math.exp(-kh * self.h / ch) for kh, ch in zip(mech.springs, mech.dashpots, strict=True))
        self._rest_plant: StickSlipPlant | None = None

    def run(self, drive: np.ndarray, state: PlantState | None = None, force: np.ndarray | None = None) -> StickSlipRun:
        """Play a drive (kV² per slot; ``V²`` for the model) from ``state`` (rest by default)."""
        p = self.mech
        d = np.nan_to_num(np.asarray(drive, dtype=float), nan=0.0)
        n = d.shape[0]
        f = np.zeros(n) if force is None else np.nan_to_num(np.asarray(force, dtype=float), nan=0.0)
        if f.shape != (n,):
            raise ValueError(f"force has shape {f.shape}; it needs one value per slot ({n})")
        state = state if state is not None else PlantState.at_rest(self.n, p.zeta > 0)
        if len(state.creep) != self.n:
            raise ValueError(f"the state has {len(state.creep)} creep elements, the plant {self.n}")
        out_x = [0.0] * n
        out_v = [0.0] * n
        out_s = [False] * n
        final = _loop(self.n)(
            d.tolist(),
            f.tolist(),
            self._ad,
            self._bd,
            self._relax,
            p.springs,
            p.k,
            p.alpha,
            p.beta,
            p.zeta,
            p.mass_model,
            self.substeps,
            (state.creep, state.x, state.v, state.stuck),
            out_x,
            out_v,
            out_s,
        )
        return StickSlipRun(np.array(out_x), np.array(out_v), np.array(out_s, dtype=bool), PlantState(*final))

    # ------------------------------------------------------------ resting at constant drive
    def rest(self, state: PlantState, seconds: float, drive: float = 0.0) -> PlantState:
        """The plant after ``seconds`` s (``math.inf``: for ever) at a constant drive (kV²; 0 V: 0).

        While the robot stands still its creep relaxes exactly (``x_h·e^(−t·k_h/c_h)``), and the time it breaks
        loose (the stick test fails) is found to 1 µs; while it slides it is integrated in steps of
        :data:`REST_STEP` as in a trial. Without friction the rest is linear and solved exactly.
        """
        if not seconds > 0:
            return state
        if self.mech.zeta <= 0:
            return self._rest_linear(state, seconds, drive)
        left = float(seconds)
        slid = 0.0
        st = state
        while left > 1e-9:
            if st.stuck:
                t_break = self._break_time(st, left, drive)
                if t_break is None:
                    return self._decay(st, left)
                st = self._decay(st, t_break)
                left -= t_break
                if left <= 0:
                    return st
            if slid >= MAX_REST_SLIDE_S:
                return st  # a robot that never comes to rest: it is left where it is
            plant = self._rest_stepper()
            steps = min(1000, int(left / plant.dt + 1e-9)) if math.isfinite(left) else 1000
            if steps == 0:  # less than one step left: one step of exactly that length
                plant = StickSlipPlant(self.mech, left, max_step=left)
                steps = 1
            st = plant.run(np.full(steps, float(drive)), st).state
            left -= steps * plant.dt
            slid += steps * plant.dt
        return st

    def _rest_stepper(self) -> StickSlipPlant:
        if self.substeps == 1 and self.dt == REST_STEP:
            return self
        if self._rest_plant is None:
            self._rest_plant = StickSlipPlant(self.mech, REST_STEP, max_step=REST_STEP)
        return self._rest_plant

    def _decay(self, st: PlantState, seconds: float) -> PlantState:
        """Standing still for ``seconds``: only the creep relaxes."""
        p = self.mech
        creep = tuple(
            c * math.exp(-seconds * kh / ch) if math.isfinite(seconds) else 0.0
            for c, kh, ch in zip(st.creep, p.springs, p.dashpots, strict=True)
        )
        return PlantState(creep, st.x, 0.0, True)

    def _break_time(self, st: PlantState, t_max: float, drive: float) -> float | None:
        """When (s from now, at most ``t_max``) a robot standing still breaks loose; None: it stays."""
        p = self.mech
        fa = (p.alpha * st.x + p.beta) * drive
        base = (fa if fa > 0.0 else 0.0) - p.k * st.x
        terms = [(kh * c, ch / kh) for c, kh, ch in zip(st.creep, p.springs, p.dashpots, strict=True) if c != 0.0]
        zeta = p.zeta

        def fnet(s: float) -> float:
            return base - sum(f * math.exp(-s / tau) for f, tau in terms)

        if abs(fnet(0.0)) > zeta:
            return 0.0
        s = 0.0
        while s < t_max:
            sizes = [(abs(f) * math.exp(-s / tau), tau) for f, tau in terms]
            if abs(base) + sum(a for a, _ in sizes) <= zeta:
                return None  # the creep left cannot push it out of the friction band
            active = [tau for a, tau in sizes if a > _NEGLIGIBLE * zeta]
            if not active:
                return None
            s1 = min(s + max(REST_STEP, 0.05 * min(active)), t_max)
            if abs(fnet(s1)) > zeta:
                lo, hi = s, s1
                while hi - lo > 1e-6:
                    mid = 0.5 * (lo + hi)
                    lo, hi = (lo, mid) if abs(fnet(mid)) > zeta else (mid, hi)
                return hi
            s = s1
        return None

    def _rest_linear(self, st: PlantState, seconds: float, drive: float) -> PlantState:
        """No friction: ``F_active = (αx + β)·d`` is linear in x, so the rest is ``expm`` (or the equilibrium)."""
        p = self.mech
        n = self.n
        m = p.mass_model
        a = self._ss.A.copy()
        a[n + 1, n] += p.alpha * drive / m
        b = np.zeros(n + 2)
        b[n + 1] = p.beta * drive / m
        x0 = np.array([*st.creep, st.x, st.v])
        if math.isfinite(seconds):
            aug = np.zeros((n + 3, n + 3))
            aug[: n + 2, : n + 2] = a
            aug[: n + 2, n + 2] = b
            xt = (scipy.linalg.expm(aug * seconds) @ np.append(x0, 1.0))[: n + 2]
        elif np.all(np.linalg.eigvals(a).real < 0):
            xt = np.linalg.solve(a, -b)
        else:
            xt = np.full(n + 2, np.nan)
        return PlantState(tuple(float(v) for v in xt[:n]), float(xt[n]), float(xt[n + 1]), False)


# ====================================================================== the robots
class ModelDynamics:
    """host-ilc's own model: :class:`~host_ilc.robot.plant.VoltagePlant` of ``params``, from rest every trial.

    The state is the number of trials played; the rest displacement is 0 (every trial starts at rest).
    """

    def __init__(self, params: DEAParams, seed: int = 0):
        self.params = params
        self.seed = seed
        self._plants: dict[float, VoltagePlant] = {}

    def initial_state(self) -> int:
        return 0

    def trial(self, volts: np.ndarray, dt: float, rest_s: float, state: object) -> tuple[np.ndarray, int]:
        plant = self._plants.get(dt)
        if plant is None:
            plant = self._plants[dt] = VoltagePlant(self.params, dt, require_drivable=False)
        return plant.run(volts).x, int(state or 0) + 1

    def rest_displacement(self, state: object, rest_s: float) -> float:
        return 0.0


class WithAmplifier:
    """A robot behind the analogue chain ``amplifier`` (:class:`~host_ilc.robot.playback.Amplifier`), from rest
    at 0 V every trial: what the ``sim://`` options ``amp_rc_hz`` and ``amp_lag_ms`` put before any robot."""

    def __init__(self, inner: Dynamics, amplifier: Amplifier):
        self.inner = inner
        self.amplifier = amplifier

    def initial_state(self) -> object:
        return self.inner.initial_state()

    def trial(self, volts: np.ndarray, dt: float, rest_s: float, state: object) -> tuple[np.ndarray, object]:
        return self.inner.trial(self.amplifier.apply(volts, dt), dt, rest_s, state)

    def rest_displacement(self, state: object, rest_s: float) -> float:
        return self.inner.rest_displacement(state, rest_s)


class StaysWhereLeft:
    """A user's robot without ``rest_displacement``: between trials it stays where its last trial left it."""

    def __init__(self, inner):
        self.inner = inner

    def initial_state(self) -> tuple[object, float]:
        return (self.inner.initial_state(), 0.0)

    def trial(self, volts: np.ndarray, dt: float, rest_s: float, state) -> tuple[np.ndarray, object]:
        x, inner = self.inner.trial(volts, dt, rest_s, state[0])
        x = np.asarray(x, dtype=float)
        return x, (inner, float(x[-1]) if x.size else state[1])

    def rest_displacement(self, state, rest_s: float) -> float:
        return state[1]


# ---------------------------------------------------------------------- the effects, from [dynamics.*] tables
#: Parameters an effect may scale (DEAParams' numbers, and the fourth creep element's).
SCALABLE = ("m", "zeta", "k", "alpha", "beta", "k1", "k2", "k3", "c1", "c2", "c3", "k4", "c4")


class _Table:
    """One ``[dynamics.NAME]`` table being read: every error names the file, the table and the key."""

    def __init__(self, data: Any, source: str, name: str, keys: Sequence[str]):
        self.where = f"{source}: [dynamics.{name}]" if name else f"{source}: [dynamics]"
        if not isinstance(data, Mapping):
            raise DynamicsError(
                f"{self.where} must be a table (e.g. [dynamics.{name}] with its keys below), got {data!r}"
            )
        self.data = dict(data)
        for key in self.data:
            if key not in keys:
                near = difflib.get_close_matches(key, keys, n=1, cutoff=0.6)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise DynamicsError(
                    f"{self.where}: unknown key {key!r}{hint} (keys: {', '.join(keys)}; docs/robots.md)"
                )

    def number(
        self, key: str, default: float, lo: float = -math.inf, hi: float = math.inf, unit: str = "", low_open=False
    ) -> float:
        raw = self.data.get(key, default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise DynamicsError(
                f"{self.where}: {key} = {raw!r} must be a finite number{' in ' + unit if unit else ''}, "
                f"written without quotes, e.g. {key} = {default!r}"
            )
        value = float(raw)
        if value < lo or value > hi or (low_open and value == lo):
            span = f"{'above' if low_open else 'from'} {lo:g}" + (f" to {hi:g}" if math.isfinite(hi) else "")
            raise DynamicsError(
                f"{self.where}: {key} = {raw!r}{' ' + unit if unit else ''} must be {span}; e.g. {key} = {default!r}"
            )
        return value

    def integer(self, key: str, default: int | None, lo: int = 0) -> int | None:
        raw = self.data.get(key, default)
        if raw is None:
            return None
        if isinstance(raw, bool) or not isinstance(raw, int) or raw < lo:
            raise DynamicsError(f"{self.where}: {key} = {raw!r} must be a whole number from {lo}, e.g. {key} = 5")
        return int(raw)

    def boolean(self, key: str, default: bool) -> bool:
        raw = self.data.get(key, default)
        if not isinstance(raw, bool):
            raise DynamicsError(f"{self.where}: {key} = {raw!r} must be true or false (no quotes)")
        return raw

    def numbers(self, key: str, lo: float = 0.0, unit: str = "") -> tuple[float, ...] | None:
        raw = self.data.get(key)
        if raw is None:
            return None
        ok = (
            isinstance(raw, list)
            and raw
            and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= lo for v in raw
            )
        )
        if not ok:
            raise DynamicsError(
                f"{self.where}: {key} = {raw!r} must be a non-empty list of numbers of at least {lo:g}"
                f"{' ' + unit if unit else ''}, e.g. {key} = [0.0, 0.2, 0.4]"
            )
        return tuple(float(v) for v in raw)

    def per_parameter(self, key: str, allowed: Sequence[str], lo: float = -math.inf) -> dict[str, float]:
        raw = self.data.get(key, {})
        if not isinstance(raw, Mapping):
            raise DynamicsError(
                f"{self.where}: {key} must be a table of parameter = number, e.g. {key} = {{ k = -0.01, alpha = 0.01 }}"
            )
        out = {}
        for name, value in raw.items():
            if name not in allowed:
                near = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise DynamicsError(
                    f"{self.where}: {key}.{name}: unknown parameter{hint} (parameters: {', '.join(allowed)})"
                )
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < lo:
                raise DynamicsError(
                    f"{self.where}: {key}.{name} = {value!r} must be a finite number"
                    f"{f' of at least {lo:g}' if math.isfinite(lo) else ''}, e.g. {key} = {{ {name} = 0.01 }}"
                )
            out[name] = float(value)
        return out


@dataclass(frozen=True)
class Hysteresis:
    """Prandtl–Ishlinskii hysteresis of the actuation: ``F_active = (αx + β)·Γ[V²]``.

    ``Γ[u] = Σ wᵢ·pᵢ``, each ``pᵢ`` a play operator (backlash) of threshold ``rᵢ`` (kV²) on ``u = V²``:
    ``pᵢ ← max(u − rᵢ, min(u + rᵢ, pᵢ))`` once per slot, from ``pᵢ = 0`` (virgin), its state carried through
    the trial and between trials (at 0 V the plays keep what the clamp to ``[−rᵢ, rᵢ]`` leaves).
    """

    thresholds: tuple[float, ...]  # kV², increasing
    weights: tuple[float, ...]  # dimensionless, positive

    KEYS = ("plays", "width", "thresholds", "weights", "normalize")

    @classmethod
    def default(cls, v_max: float, plays: int = 6, width: float = 0.06, normalize: bool = True) -> Hysteresis:
        """``plays`` plays, thresholds evenly from 0 to ``width·v_max²`` (so the loop's width, ``2·Σwᵢrᵢ/Σwᵢ``,
        is ``width·v_max²``), equal weights scaled so that the initial loading curve passes through the model's
        value at the top of the range, ``Γ(v_max²) = v_max²``."""
        top = v_max**2
        if plays == 1:
            thresholds = (0.5 * width * top,)
        else:
            thresholds = tuple(i / (plays - 1) * width * top for i in range(plays))
        return cls.scaled(thresholds, (1.0,) * plays, v_max) if normalize else cls(thresholds, (1.0,) * plays)

    @classmethod
    def scaled(cls, thresholds: Sequence[float], weights: Sequence[float], v_max: float) -> Hysteresis:
        """The weights scaled so that ``Γ`` on its initial loading curve is ``v_max²`` at ``v_max²``."""
        top = v_max**2
        reach = sum(w * max(top - r, 0.0) for r, w in zip(thresholds, weights, strict=True))
        if not reach > 0:
            raise ValueError("every threshold is at or above v_max²: no play ever moves")
        return cls(tuple(thresholds), tuple(w * top / reach for w in weights))

    @classmethod
    def from_table(cls, data: Any, source: str, v_max: float) -> Hysteresis:
        t = _Table(data, source, "hysteresis", cls.KEYS)
        normalize = t.boolean("normalize", True)
        thresholds = t.numbers("thresholds", 0.0, "kV²")
        weights = t.numbers("weights", 0.0)
        if thresholds is None:
            if weights is not None:
                raise DynamicsError(f"{t.where}: weights needs thresholds (kV², one per weight) beside it")
            plays = t.integer("plays", 6, lo=1)
            width = t.number("width", 0.06, 0.0, 1.0, "(fraction of v_max²)", low_open=True)
            return cls.default(v_max, plays, width, normalize)
        for key in ("plays", "width"):
            if key in t.data:
                raise DynamicsError(f"{t.where}: give thresholds (and weights) or {key}, not both")
        if any(b <= a for a, b in zip(thresholds, thresholds[1:], strict=False)):
            raise DynamicsError(f"{t.where}: thresholds = {list(thresholds)} must increase (kV², e.g. [0, 0.2, 0.4])")
        weights = weights if weights is not None else (1.0,) * len(thresholds)
        if len(weights) != len(thresholds) or not all(w > 0 for w in weights):
            raise DynamicsError(
                f"{t.where}: weights = {list(weights)} must be {len(thresholds)} positive numbers, one per threshold"
            )
        if thresholds[0] >= v_max**2:
            raise DynamicsError(
                f"{t.where}: thresholds start at {thresholds[0]:g} kV², at or above v_max² = {v_max**2:g} kV²: "
                "no play would ever move; give thresholds below v_max²"
            )
        return cls.scaled(thresholds, weights, v_max) if normalize else cls(thresholds, weights)

    @property
    def width(self) -> float:
        """The loop's width (kV²) where every play is moving: ``2·Σwᵢrᵢ / Σwᵢ``."""
        return 2.0 * sum(w * r for r, w in zip(self.thresholds, self.weights, strict=True)) / sum(self.weights)

    def initial_state(self) -> tuple[float, ...]:
        return (0.0,) * len(self.thresholds)

    def apply(self, u: np.ndarray, state: Sequence[float]) -> tuple[np.ndarray, tuple[float, ...]]:
        """``Γ`` at each slot of the input ``u`` (kV², held per slot) from the plays' ``state``; and their state
        after the last slot."""
        u_list = np.asarray(u, dtype=float).tolist()
        out = np.zeros(len(u_list))
        final = []
        for r, w, p0 in zip(self.thresholds, self.weights, state, strict=True):
            p = p0
            ps = [0.0] * len(u_list)
            for j, uj in enumerate(u_list):
                lo = uj - r
                hi = uj + r
                p = lo if p < lo else (hi if p > hi else p)
                ps[j] = p
            out += w * np.asarray(ps)
            final.append(p)
        return out, tuple(final)

    def at_zero(self, state: Sequence[float]) -> tuple[tuple[float, ...], float]:
        """The plays after ``u = 0`` (0 V), and ``Γ`` then (kV²): what the robot keeps at rest."""
        plays = tuple(min(max(p, -r), r) for p, r in zip(state, self.thresholds, strict=True))
        return plays, sum(w * p for w, p in zip(self.weights, plays, strict=True))

    def loading(self, u: np.ndarray) -> np.ndarray:
        """The initial loading curve ``Γ(u)`` from the virgin state (u rising from 0), kV²."""
        u = np.asarray(u, dtype=float)
        return sum(w * np.maximum(u - r, 0.0) for r, w in zip(self.thresholds, self.weights, strict=True))


@dataclass(frozen=True)
class Drift:
    """Parameters that change from trial to trial, ``n`` = trials played so far (0 in the first):

    - Mullins-like softening, saturating: ``k ← k·(1 − a_k·(1 − e^(−n/n0)))``,
      ``α, β ← ·(1 + a_a·(1 − e^(−n/n0)))``;
    - slow linear drift of any parameter: ``p ← p·(1 + rate_p·min(n, until))``, never below 1 % of ``p``;
    - a smooth cycle (a lab that warms and cools): ``p ← p·(1 + cycle_p·sin(2π·n / cycle_trials))``.
    """

    mullins_k: float = 0.0
    mullins_actuation: float = 0.0
    mullins_trials: float = 5.0
    rate: Mapping[str, float] = field(default_factory=dict)
    until: int | None = None
    cycle: Mapping[str, float] = field(default_factory=dict)
    cycle_trials: float = 7.0

    KEYS = ("mullins_k", "mullins_actuation", "mullins_trials", "rate", "until", "cycle", "cycle_trials")

    @classmethod
    def from_table(cls, data: Any, source: str, names: Sequence[str]) -> Drift:
        t = _Table(data, source, "drift", cls.KEYS)
        return cls(
            t.number("mullins_k", 0.0, 0.0, 0.99, "(fraction of k lost)"),
            t.number("mullins_actuation", 0.0, 0.0, 10.0, "(fraction α and β gain)"),
            t.number("mullins_trials", 5.0, 0.0, 1e6, "trials", low_open=True),
            t.per_parameter("rate", names),
            t.integer("until", None, lo=0),
            t.per_parameter("cycle", names),
            t.number("cycle_trials", 7.0, 0.0, 1e6, "trials", low_open=True),
        )

    def factors(self, n: int) -> dict[str, float]:
        """Each changed parameter's factor in trial ``n`` (0-based)."""
        out: dict[str, float] = {}
        saturation = 1.0 - math.exp(-n / self.mullins_trials)
        if self.mullins_k:
            out["k"] = 1.0 - self.mullins_k * saturation
        if self.mullins_actuation:
            out["alpha"] = out["beta"] = 1.0 + self.mullins_actuation * saturation
        steps = n if self.until is None else min(n, self.until)
        for name, rate in self.rate.items():
            out[name] = out.get(name, 1.0) * max(1.0 + rate * steps, 0.01)
        for name, amplitude in self.cycle.items():
            out[name] = out.get(name, 1.0) * max(
                1.0 + amplitude * math.sin(2.0 * math.pi * n / self.cycle_trials), 0.01
            )
        return out


@dataclass(frozen=True)
class Variation:
    """Trial-to-trial random variation, never repeating: in trial ``n`` each parameter ``p`` is multiplied by
    ``exp(σ_p·N(0, 1))``, drawn from a generator seeded by ``(seed, n)``; and optionally a slow random force
    (rms ``disturbance_n`` N, a sum of four sinusoids between ``disturbance_hz``/10 and ``disturbance_hz``)."""

    sigma: Mapping[str, float] = field(default_factory=dict)
    disturbance_n: float = 0.0
    disturbance_hz: float = 0.5

    KEYS = ("sigma", "params", "disturbance_n", "disturbance_hz")
    DEFAULT_PARAMS = ("k", "alpha", "beta", "zeta")

    @classmethod
    def from_table(cls, data: Any, source: str, names: Sequence[str]) -> Variation:
        t = _Table(data, source, "variation", cls.KEYS)
        raw = t.data.get("sigma", 0.02)
        if isinstance(raw, Mapping):
            if "params" in t.data:
                raise DynamicsError(f"{t.where}: give params only with one sigma for them all (sigma = 0.02)")
            sigma = t.per_parameter("sigma", names, lo=0.0)
        else:
            value = t.number("sigma", 0.02, 0.0, 1.0, "(log-normal spread)")
            params = t.data.get("params", list(cls.DEFAULT_PARAMS))
            if not isinstance(params, list) or not all(isinstance(p, str) for p in params):
                raise DynamicsError(f'{t.where}: params = {params!r} must be a list of names, e.g. ["k", "alpha"]')
            for p in params:
                if p not in names:
                    near = difflib.get_close_matches(p, names, n=1, cutoff=0.6)
                    hint = f"; did you mean {near[0]!r}?" if near else ""
                    raise DynamicsError(f"{t.where}: params: unknown parameter {p!r}{hint} ({', '.join(names)})")
            sigma = {p: value for p in params}
        return cls(
            sigma,
            t.number("disturbance_n", 0.0, 0.0, 100.0, "N"),
            t.number("disturbance_hz", 0.5, 0.0, 1e4, "Hz", low_open=True),
        )

    def _rng(self, seed: int, n: int) -> np.random.Generator:
        return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(n), 0x7A41])

    def factors(self, seed: int, n: int) -> dict[str, float]:
        """Each parameter's factor in trial ``n``: the same for the same ``(seed, n)``, independent otherwise."""
        rng = self._rng(seed, n)
        draws = rng.standard_normal(len(self.sigma))
        return {p: math.exp(s * float(z)) for (p, s), z in zip(sorted(self.sigma.items()), draws, strict=True)}

    def disturbance(self, seed: int, n: int, dt: float, slots: int) -> np.ndarray | None:
        """The random force (N) at each slot of trial ``n``, or None without one."""
        if not self.disturbance_n > 0:
            return None
        rng = self._rng(seed, n)
        rng.standard_normal(len(self.sigma))  # the parameters' draws come first
        count = 4
        freq = rng.uniform(0.1 * self.disturbance_hz, self.disturbance_hz, count)
        phase = rng.uniform(0.0, 2.0 * math.pi, count)
        t = np.arange(slots) * dt
        amp = self.disturbance_n * math.sqrt(2.0 / count)
        return amp * np.sin(2.0 * math.pi * freq[None, :] * t[:, None] + phase[None, :]).sum(axis=1)


#: The extra slow creep element a carried creep adds when none is given: τ = c4/k4 = 60 s.
CARRY_K4 = 0.5  # N/cm
CARRY_TAU_S = 60.0


@dataclass(frozen=True)
class Creep:
    """Creep beyond the model: a fourth Maxwell element ``(k4, c4)`` and/or the creep carried between trials.

    ``carry = false``: every trial starts from rest (the creep reset), as the model assumes. ``carry = true``:
    the plant's state (the creep deformations, the displacement, friction) goes on from one trial to the next,
    relaxing during the rest between them at 0 V; without ``k4``/``c4`` it adds a slow element,
    ``k4 = CARRY_K4`` N/cm, ``c4/k4 = 60`` s, strong enough that 10 s of rest leave the robot visibly not at rest.
    """

    carry: bool = False
    k4: float = 0.0  # N/cm; 0: no fourth element
    c4: float = 0.0  # N·s/cm

    KEYS = ("carry", "k4", "c4")

    @classmethod
    def from_table(cls, data: Any, source: str) -> Creep:
        t = _Table(data, source, "creep", cls.KEYS)
        carry = t.boolean("carry", False)
        given = [key for key in ("k4", "c4") if key in t.data]
        if len(given) == 1:
            raise DynamicsError(
                f"{t.where}: {given[0]} needs {'c4' if given[0] == 'k4' else 'k4'} beside it (a Maxwell element is "
                "a spring k4 N/cm in series with a dashpot c4 N·s/cm; τ = c4/k4), e.g. k4 = 2.0, c4 = 10.0"
            )
        if not given:
            return cls(carry, CARRY_K4, CARRY_K4 * CARRY_TAU_S) if carry else cls(carry)
        k4 = t.number("k4", 1.0, 0.0, 1e6, "N/cm")
        c4 = t.number("c4", 10.0, 0.0, 1e9, "N·s/cm", low_open=True)
        return cls(carry, k4, c4)

    @property
    def extra(self) -> tuple[tuple[float, float], ...]:
        return ((self.k4, self.c4),) if self.k4 > 0 else ()


@dataclass(frozen=True)
class AmplifierEffect:
    """The analogue chain between the output and the DEA (:class:`~host_ilc.robot.playback.Amplifier`: the
    PWM's RC low-pass, corner ``rc_hz`` Hz, and the HV amplifier's lag ``lag_ms`` ms), its two stages' outputs
    carried from trial to trial (decaying with their time constants during the rest)."""

    rc_hz: float = 0.0
    lag_ms: float = 0.0

    KEYS = ("rc_hz", "lag_ms")

    @classmethod
    def from_table(cls, data: Any, source: str) -> AmplifierEffect:
        t = _Table(data, source, "amplifier", cls.KEYS)
        return cls(t.number("rc_hz", 16.0, 0.0, 1e6, "Hz"), t.number("lag_ms", 0.0, 0.0, 1e5, "ms"))

    @property
    def taus(self) -> tuple[float, float]:
        """The two stages' time constants, s (0: stage off)."""
        return (1.0 / (2.0 * math.pi * self.rc_hz) if self.rc_hz > 0 else 0.0, self.lag_ms / 1000.0)

    def apply(self, volts: np.ndarray, dt: float, state: tuple[float, float]) -> tuple[np.ndarray, tuple]:
        """The DEA's voltage for the output's ``volts``, from the stages' outputs ``state`` (kV) at the first slot;
        from ``(0, 0)`` it is ``Amplifier(rc_hz, lag_ms/1000).apply``."""
        out = np.asarray(volts, dtype=float)
        final = []
        for tau, y0 in zip(self.taus, state, strict=True):
            if tau > 0:
                a = math.exp(-dt / tau)
                if y0 == 0.0:  # from rest: Amplifier.apply's own call
                    y = scipy.signal.lfilter([0.0, 1.0 - a], [1.0, -a], out)
                else:
                    y = scipy.signal.lfilter([0.0, 1.0 - a], [1.0, -a], out, zi=[y0])[0]
                # the stage's output at the slot after the last: y[n] = a·y[n−1] + (1 − a)·u[n−1]
                final.append(float(a * y[-1] + (1.0 - a) * out[-1]) if out.size else y0)
                out = y
            else:
                final.append(0.0)
        return out, tuple(final)

    def rested(self, state: tuple[float, float], seconds: float) -> tuple[float, float]:
        return tuple(
            y * math.exp(-seconds / tau) if tau > 0 and math.isfinite(seconds) else 0.0
            for y, tau in zip(state, self.taus, strict=True)
        )


@dataclass(frozen=True)
class RobotState:
    """What a :class:`SimRobot` keeps between trials: trials played, its plant, its plays and amplifier."""

    trials: int
    plant: PlantState
    plays: tuple[float, ...] = ()
    amp: tuple[float, float] = (0.0, 0.0)


class SimRobot:
    """host-ilc's plant with effects outside its model, each optional, all combining (``docs/robots.md``).

    Parameters
    ----------
    params : DEAParams
        The plant the effects start from.
    seed : int
        Seeds the random variation (the device's seed).
    hysteresis, drift, variation, creep, amplifier : mapping, optional
        The ``[dynamics.NAME]`` tables of a robot file (keys in each class: :class:`Hysteresis`,
        :class:`Drift`, :class:`Variation`, :class:`Creep`, :class:`AmplifierEffect`), or the objects.
    source : str
        Where the tables come from (named in errors).
    """

    TABLES = ("hysteresis", "drift", "variation", "creep", "amplifier")

    def __init__(
        self,
        params: DEAParams,
        seed: int = 0,
        *,
        hysteresis: Mapping | Hysteresis | None = None,
        drift: Mapping | Drift | None = None,
        variation: Mapping | Variation | None = None,
        creep: Mapping | Creep | None = None,
        amplifier: Mapping | AmplifierEffect | None = None,
        source: str = "<dynamics>",
    ):
        self.params = params
        self.seed = int(seed)
        self.creep = creep if isinstance(creep, Creep) else Creep.from_table(creep or {}, source)
        names = SCALABLE if self.creep.extra else SCALABLE[:-2]
        self.hysteresis = (
            hysteresis
            if isinstance(hysteresis, Hysteresis) or hysteresis is None
            else Hysteresis.from_table(hysteresis, source, params.v_max)
        )
        self.drift = drift if isinstance(drift, Drift) or drift is None else Drift.from_table(drift, source, names)
        self.variation = (
            variation
            if isinstance(variation, Variation) or variation is None
            else Variation.from_table(variation, source, names)
        )
        self.amplifier = (
            amplifier
            if isinstance(amplifier, AmplifierEffect) or amplifier is None
            else AmplifierEffect.from_table(amplifier, source)
        )
        self._base = Mechanics.of(params, self.creep.extra)
        self._plants: dict[tuple, StickSlipPlant] = {}

    # ------------------------------------------------------------ the plant of each trial
    def mechanics(self, n: int) -> Mechanics:
        """The plant of trial ``n`` (0-based): the base, drifted, varied."""
        factors: dict[str, float] = {}
        for part in (
            self.drift.factors(n) if self.drift else {},
            self.variation.factors(self.seed, n) if self.variation else {},
        ):
            for name, f in part.items():
                factors[name] = factors.get(name, 1.0) * f
        if not factors:
            return self._base
        b = self._base
        springs = list(b.springs)
        dashpots = list(b.dashpots)
        values = {"m": b.m, "zeta": b.zeta, "k": b.k, "alpha": b.alpha, "beta": b.beta}
        for name, f in factors.items():
            if name in values:
                values[name] *= f
            else:
                h = int(name[1]) - 1
                (springs if name[0] == "k" else dashpots)[h] *= f
        return Mechanics(springs=tuple(springs), dashpots=tuple(dashpots), v_max=b.v_max, **values)

    def params_at(self, n: int) -> DEAParams | None:
        """The plant of trial ``n`` as host-ilc's model, where it is one (three creep elements, no hysteresis,
        no amplifier): what a solver can take to find that trial's floor; None otherwise."""
        if self.creep.extra or self.hysteresis is not None or self.amplifier is not None:
            return None
        m = self.mechanics(n)
        (k1, k2, k3), (c1, c2, c3) = m.springs, m.dashpots
        return self.params.replace(
            m=m.m,
            zeta=m.zeta,
            k=m.k,
            alpha=m.alpha,
            beta=m.beta,
            k1=k1,
            k2=k2,
            k3=k3,
            c1=c1,
            c2=c2,
            c3=c3,
            name=f"{self.params.label} trial {n}",
        )

    def _plant(self, mech: Mechanics, dt: float) -> StickSlipPlant:
        key = (mech, dt)
        plant = self._plants.get(key)
        if plant is None:
            if len(self._plants) > 8:
                self._plants.clear()  # a drifting or varying robot has a new plant every trial
            plant = self._plants[key] = StickSlipPlant(mech, dt)
        return plant

    # ------------------------------------------------------------ Dynamics
    def initial_state(self) -> RobotState:
        plays = self.hysteresis.initial_state() if self.hysteresis else ()
        return RobotState(0, PlantState.at_rest(len(self._base.springs), self._base.zeta > 0), plays)

    def _rested(self, state: RobotState, rest_s: float, mech: Mechanics) -> tuple[PlantState, tuple, float]:
        """The plant and the plays after the rest (at 0 V), and the drive they hold then (kV²)."""
        plays, drive = state.plays, 0.0
        if self.hysteresis is not None and rest_s > 0:
            plays, drive = self.hysteresis.at_zero(plays)
        if not self.creep.carry:
            return PlantState.at_rest(len(mech.springs), mech.zeta > 0), plays, drive
        plant = self._plant(mech, REST_STEP)
        return plant.rest(state.plant, rest_s, drive), plays, drive

    def trial(self, volts: np.ndarray, dt: float, rest_s: float, state: RobotState) -> tuple[np.ndarray, RobotState]:
        rest_s = float(rest_s) if rest_s > 0 else 0.0  # (and NaN: no rest)
        n = state.trials
        mech = self.mechanics(n)
        plant0, plays, _drive = self._rested(state, rest_s, mech)
        v = np.clip(np.nan_to_num(np.asarray(volts, dtype=float), nan=0.0), 0.0, mech.v_max)
        amp = state.amp
        if self.amplifier is not None:
            v, amp = self.amplifier.apply(v, dt, self.amplifier.rested(amp, rest_s))
        drive = v * v
        if self.hysteresis is not None:
            drive, plays = self.hysteresis.apply(drive, plays)
        force = self.variation.disturbance(self.seed, n, dt, v.size) if self.variation else None
        run = self._plant(mech, dt).run(drive, plant0, force)
        return run.x, RobotState(n + 1, run.state, plays, amp)

    def rest_displacement(self, state: RobotState, rest_s: float) -> float:
        if not self.creep.carry:
            return 0.0
        return self._rested(state, float(rest_s) if rest_s > 0 else 0.0, self.mechanics(state.trials))[0].x

    def rest_path(self, state: RobotState, rest_s: Sequence[float]) -> np.ndarray:
        """:meth:`rest_displacement` at increasing rest times (one pass: each rest goes on from the one before)."""
        times = np.asarray(rest_s, dtype=float)
        if not self.creep.carry:
            return np.zeros(times.size)
        mech = self.mechanics(state.trials)
        plant, _plays, drive = self._rested(state, 0.0, mech)
        rest = self._plant(mech, REST_STEP)
        out = np.empty(times.size)
        done = 0.0
        for i, t in enumerate(times):
            if t > done:
                plant = rest.rest(plant, t - done, drive)
                done = t
            out[i] = plant.x
        return out


# ====================================================================== loading a robot
#: The robot a ``[dynamics]`` table describes when it names no class.
DEFAULT_CLASS = "host_ilc.robot.dynamics:SimRobot"
_CLASS_SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


def load_dynamics(spec: str | Path | None, params: DEAParams, seed: int = 0) -> Dynamics:
    """The simulated robot of ``spec``.

    ``None``
        host-ilc's model, :class:`ModelDynamics` of ``params``.
    ``"module:Class"``
        ``Class`` from the importable ``module``, called as ``Class(params=params, seed=seed)``.
    a TOML path
        A robot file: its ``[dynamics]`` table (``class = "module:Class"`` and that class's options, or
        :class:`SimRobot`'s tables), its plant the file's own plant keys (or ``plant = "default"``), else
        ``params``.

    Raises
    ------
    DynamicsError, ParameterError
        Naming the spec or the file and key, and what to do.
    """
    if spec is None:
        return ModelDynamics(params, seed=seed)
    text = str(spec).strip()
    if not text:
        raise DynamicsError(
            "robot '': give module:Class (e.g. mypkg.fem:FemRobot) or a robot file (e.g. examples/robots/drift.toml)"
        )
    if _CLASS_SPEC.match(text) and not text.endswith(".toml") and not Path(text).exists():
        return _from_class(text, params, seed, {}, f"robot {text!r}")
    return _from_toml(Path(text), params, seed)


def has_dynamics(spec: str | Path) -> bool:
    """Whether the plant ``spec`` (a preset name or a TOML path) is a robot file: one with a ``[dynamics]`` table."""
    if isinstance(spec, str) and spec in PRESETS:
        return False
    path = Path(spec)
    try:
        data = parse_toml(read_text(path, DynamicsError, "plant file"), path, DynamicsError, "plant file")
    except OSError:
        return False
    return isinstance(data.get("dynamics"), dict)


def simulated_robot(plant: str | Path, robot: str | Path | None = None, seed: int = 0) -> tuple[DEAParams, Dynamics]:
    """The plant parameters of ``plant`` and the robot that plays: ``robot`` (:func:`load_dynamics`), else the
    ``[dynamics]`` table of ``plant`` when it is a robot file, else host-ilc's model."""
    params = DEAParams.load(plant)
    if robot is None and has_dynamics(plant):
        robot = plant
    return params, load_dynamics(robot, params, seed)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _from_toml(path: Path, params: DEAParams, seed: int) -> Dynamics:
    try:
        text = read_text(path, DynamicsError, "robot file")
    except FileNotFoundError:
        raise DynamicsError(
            f"robot {str(path)!r}: no such file. Give a robot file with a [dynamics] table (examples/robots/, "
            "e.g. examples/robots/hysteresis.toml) or module:Class (e.g. mypkg.fem:FemRobot)"
        ) from None
    except OSError as exc:
        raise DynamicsError(f"robot file {str(path)!r} cannot be read: {exc.strerror}") from None
    data = parse_toml(text, path, DynamicsError, "robot file")
    table = data.get("dynamics")
    if not isinstance(table, dict):
        raise DynamicsError(
            f"{path}: no [dynamics] table. A robot file describes its dynamics there (docs/robots.md, "
            "examples/robots/); a plain plant file is given as plant= or --plant"
        )
    if any(key != "dynamics" for key in data):
        params = DEAParams.from_toml(path)
    options = dict(table)
    cls_spec = options.pop("class", DEFAULT_CLASS)
    if not isinstance(cls_spec, str) or not _CLASS_SPEC.match(cls_spec):
        raise DynamicsError(
            f'{path}: [dynamics] class = {cls_spec!r} must be a string module:Class, e.g. class = "mypkg.fem:FemRobot"'
        )
    if cls_spec == DEFAULT_CLASS:
        for key in options:
            if key not in SimRobot.TABLES:
                near = difflib.get_close_matches(key, SimRobot.TABLES, n=1, cutoff=0.6)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise DynamicsError(
                    f"{path}: [dynamics] unknown key {key!r}{hint} (the effects: {', '.join(SimRobot.TABLES)}, "
                    'each a table [dynamics.NAME]; or class = "module:Class" with its own options; docs/robots.md)'
                )
        return SimRobot(params=params, seed=seed, source=str(path), **options)
    return _from_class(cls_spec, params, seed, options, f"{path}: [dynamics] class = {cls_spec!r}")


def _from_class(spec: str, params: DEAParams, seed: int, options: dict, where: str) -> Dynamics:
    module_name, _, class_name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DynamicsError(
            f"{where}: cannot import module {module_name!r} ({_one_line(exc)}); check the name and that its folder "
            "is on PYTHONPATH"
        ) from None
    except Exception as exc:  # noqa: BLE001 - the user's module failed while importing: say so in one line
        raise DynamicsError(
            f"{where}: importing {module_name!r} failed: {type(exc).__name__}: {_one_line(exc)}"
        ) from None
    cls = getattr(module, class_name, None)
    if cls is None:
        names = [n for n in dir(module) if not n.startswith("_") and isinstance(getattr(module, n), type)]
        near = difflib.get_close_matches(class_name, names, n=1, cutoff=0.6)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise DynamicsError(f"{where}: module {module_name!r} has no {class_name!r}{hint}")
    missing = [name for name in ("initial_state", "trial") if not callable(getattr(cls, name, None))]
    if missing:
        raise DynamicsError(
            f"{where}: {class_name} is not a robot's dynamics: it has no {' and no '.join(missing)} method (a "
            "robot has initial_state(), trial(volts, dt, rest_s, state) and rest_displacement(state, rest_s); "
            "docs/robots.md)"
        )
    try:
        robot = cls(params=params, seed=seed, **options)
    except HostILCError:
        raise
    except TypeError as exc:
        raise DynamicsError(
            f"{where}: {class_name}(params=..., seed=...{''.join(f', {k}=...' for k in options)}) failed: "
            f"{_one_line(exc)}; its constructor takes params and seed as keywords, and the [dynamics] options"
        ) from None
    except Exception as exc:  # noqa: BLE001 - the user's constructor failed: say so in one line
        raise DynamicsError(f"{where}: {class_name}(...) raised {type(exc).__name__}: {_one_line(exc)}") from None
    if not callable(getattr(robot, "rest_displacement", None)):
        robot = StaysWhereLeft(robot)
    return robot


__all__ = [
    "AmplifierEffect",
    "Creep",
    "Drift",
    "Dynamics",
    "DynamicsError",
    "Hysteresis",
    "Mechanics",
    "ModelDynamics",
    "PlantState",
    "SimRobot",
    "StaysWhereLeft",
    "StickSlipPlant",
    "StickSlipRun",
    "Variation",
    "WithAmplifier",
    "has_dynamics",
    "load_dynamics",
    "simulated_robot",
]
