"""Trial-by-trial learning in simulation (the paper's §5.2).

Two plants:

``linear``
    The paper's simulation model: the learning law drives the linear
    virtual-input system (eq. 13) directly.  Only ``m``, ``k``, ``k_h`` and
    ``c_h`` enter; ``alpha``, ``beta`` and ``zeta`` do not.
``voltage``
    The nonlinear voltage-driven plant (:mod:`host_ilc.robot.plant`), sampled at the knots with
    the voltage held between them; a law that plans through the device's pipeline (``model-update``,
    which has a ``playback``) is played through it instead: 10-bit codes, interpolated to the output rate
    (:class:`~host_ilc.robot.playback.Playback`), as the simulated device plays them.  A law in the
    ``u`` domain learns the virtual input and each trial's voltage comes from
    eq. 16 using the previous trial's measured displacement and velocity,
    clamped to ``[0, v_max]`` -- what ``learn`` does on hardware; a law in
    the ``v2`` or ``v`` domain learns the squared voltage or the voltage
    directly (:func:`host_ilc.learning.laws.make_law`).

With ``robot`` (a :class:`~host_ilc.robot.dynamics.Dynamics`, ``docs/robots.md``), the voltage model's
trials are played through that robot instead of the voltage plant: a law with a ``playback`` through the
playback's slot voltages at the output rate, any other law through its knot voltages held over ``dt``; the
robot's state goes on from trial to trial, each trial starting ``rest_s`` s after the previous one ended.

Iteration numbering follows the paper: iteration 0 plays ``u_0 = 0`` (the
"zeroth iteration"), iteration k plays ``u_k = u_{k−1} + L e_{k−1}``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from host_ilc.learning.constraints import VoltageLimits
from host_ilc.learning.laws.base import LearningLaw
from host_ilc.learning.metrics import maer
from host_ilc.robot.dynamics import Dynamics
from host_ilc.robot.model import StateSpace
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant, measured_velocity
from host_ilc.robot.voltage import virtual_to_voltage

MODELS = ("linear", "voltage")

#: Called after each iteration with (iteration, maer_percent).
Progress = Callable[[int, float], None]


@dataclass
class Iteration:
    """One trial: the input it played and what was measured.

    Units: ``u`` cm/s², ``volts`` kV (voltage model only), ``y`` and ``e`` cm.
    """

    index: int
    u: np.ndarray
    y: np.ndarray
    e: np.ndarray
    maer: float
    volts: np.ndarray | None = None
    maer_measured: float | None = None


@dataclass
class SimulationResult:
    """All iterations of a simulated learning run."""

    t: np.ndarray
    y_d: np.ndarray
    model: str
    iterations: list[Iteration] = field(default_factory=list)
    trials_to_target: int | None = None

    @property
    def maer(self) -> list[float]:
        """MAER (percent) of iterations 1..N, iteration 1 first."""
        return [it.maer for it in self.iterations if it.index >= 1]


def simulate(
    params: DEAParams,
    law: LearningLaw,
    t: np.ndarray,
    y_d: np.ndarray,
    iterations: int,
    model: str = "linear",
    keep: Callable[[int], bool] | None = None,
    progress: Progress | None = None,
    true_params: DEAParams | None = None,
    noise_cm: float = 0.0,
    rng: np.random.Generator | None = None,
    target_maer: float | None = None,
    limits: VoltageLimits | None = None,
    robot: Dynamics | None = None,
    rest_s: float = 0.0,
) -> SimulationResult:
    """Run iterations 0..``iterations`` of ILC on the chosen plant.

    Parameters
    ----------
    params : DEAParams
        The nominal plant: what the host believes (used for eq. 16).
    law : LearningLaw
        Learning law (its ``dt`` must match the grid).  If it has
        ``initial_input(y_d)``, iteration 0 plays that (a model-based
        feedforward); otherwise ``u_0 = 0`` as in the paper.
    t, y_d : ndarray
        Trial grid (s) and desired displacement (cm).
    iterations : int
        Number of learning iterations N after the zeroth.
    model : {"linear", "voltage"}
        Which plant (see the module docstring).
    keep : callable, optional
        ``keep(k)`` says whether to keep iteration k's signals (all by
        default); MAER is always kept.
    progress : callable, optional
        ``progress(k, maer)`` after each iteration.
    true_params : DEAParams, optional
        The robot actually simulated (e.g. a mismatched draw); ``params`` by default.
    noise_cm : float
        Standard deviation of the displacement measurement noise, cm.
    rng : numpy.random.Generator, optional
        Source of the noise.
    target_maer : float, optional
        Stop after the first iteration whose (true) MAER in percent is below this.
    limits : VoltageLimits, optional
        Voltage constraints (dead band, slew rate) every voltage is projected
        onto before it is played; eq. 16's clamp to ``[0, v_max]`` always applies.
    robot : Dynamics, optional
        The simulated robot (voltage model only; :mod:`host_ilc.robot.dynamics`): every trial is played
        through it, its state carried from trial to trial; ``true_params`` then plays no part.
    rest_s : float
        Seconds between one trial's end and the next one's start, for ``robot`` (default 0: back to back;
        the first trial starts after ``math.inf``, from the robot's initial state).

    Notes
    -----
    ``Iteration.maer`` is computed from the robot's true displacement, which
    a simulation knows; ``maer_measured`` from the noisy measurement the law
    sees (with noise, its maximum is dominated by the noise itself).
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    if iterations < 1:
        raise ValueError(f"iterations must be at least 1, got {iterations}")
    if not (noise_cm >= 0 and np.isfinite(noise_cm)):
        raise ValueError(f"noise {noise_cm!r} cm must be ≥ 0")
    if robot is not None and model != "voltage":
        raise ValueError("a simulated robot (robot=) plays voltages: it needs model='voltage'")
    if not rest_s >= 0:
        raise ValueError(f"rest {rest_s!r} s must be ≥ 0")
    rng = rng if rng is not None else np.random.default_rng(0)
    truth = true_params if true_params is not None else params
    dt = float(t[1] - t[0])
    result = SimulationResult(t=t, y_d=y_d, model=model)
    init = getattr(law, "initial_input", None)
    u = init(y_d) if init is not None else np.zeros_like(y_d)
    domain = getattr(law, "domain", "u")
    if model == "linear" and domain != "u":
        raise ValueError(f"the {domain} domain needs the voltage model: the linear model's input is u")
    robot_state = [robot.initial_state() if robot is not None else None, math.inf]  # its state, the rest before

    def robot_trial(volts: np.ndarray, dt_slot: float) -> np.ndarray:
        """One trial of ``robot``: the voltage at each slot of ``dt_slot`` s; its state goes on to the next."""
        x, robot_state[0] = robot.trial(np.asarray(volts, dtype=float), dt_slot, robot_state[1], robot_state[0])
        robot_state[1] = rest_s
        x = np.asarray(x, dtype=float)
        if x.shape != np.shape(volts):
            raise ValueError(f"the robot's trial returned {x.size} displacements for {np.size(volts)} slots")
        return x

    if model == "linear":
        disc = StateSpace.from_params(truth).discretize(dt)
        step = lambda u_k, _state: (disc.simulate(u_k), None, None)  # noqa: E731
    elif getattr(law, "playback", None) is not None:  # a law that plans through the device's pipeline: play it so
        pb = law.playback
        plant_out = pb.plant(truth, require_drivable=true_params is None) if robot is None else None

        def step(u_k, _state):
            raw = np.sqrt(np.clip(u_k, 0.0, pb.v_top**2))
            volts = raw if limits is None else limits.project(raw, dt)
            codes = pb.codes_of(volts)
            if robot is None:
                x = pb.at_knots(pb.play(plant_out, codes).x)
            else:
                x = pb.at_knots(robot_trial(pb.slots(codes) * pb.kv_per_code, pb.dt_out))
            return x, codes * pb.kv_per_code, x

    else:
        plant = VoltagePlant(truth, dt, require_drivable=true_params is None) if robot is None else None

        def step(u_k, state):
            x_prev, xdot_prev = state
            if domain == "u":
                raw = virtual_to_voltage(u_k, x_prev, xdot_prev, params).volts
            elif domain == "v2":
                raw = np.sqrt(np.clip(u_k, 0.0, params.v_max**2))
            else:
                raw = np.clip(u_k, 0.0, params.v_max)
            volts = raw if limits is None else limits.project(raw, dt)
            x = plant.run(volts).x if robot is None else robot_trial(volts, dt)
            return x, volts, x

    # before the first trial the host "measured" nothing: the robot at rest, or the reference for a feedforward
    state = (np.zeros_like(y_d), np.zeros_like(y_d)) if init is None else (y_d, measured_velocity(y_d, dt))
    for k in range(iterations + 1):
        x, volts, _ = step(u, state)
        y = x + noise_cm * rng.standard_normal(x.size) if noise_cm > 0 else x
        if model == "voltage":
            state = (y, measured_velocity(y, dt))
        e = y_d - y
        score = maer(y_d, x)
        measured = maer(y_d, y)
        if keep is None or keep(k):
            result.iterations.append(Iteration(k, u, y, e, score, volts, measured))
        else:
            result.iterations.append(Iteration(k, np.empty(0), np.empty(0), np.empty(0), score, None, measured))
        if progress is not None:
            progress(k, score)
        if not np.isfinite(score):
            break
        if target_maer is not None and score < target_maer:
            result.trials_to_target = k + 1
            break
        if k < iterations:
            u = law.update(u, e)
    return result
