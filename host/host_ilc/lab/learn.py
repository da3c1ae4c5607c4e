"""Trial-by-trial learning on a device: the library behind ``host-ilc learn``.

Each trial: the law's input → the voltage LUT exactly as the firmware plays
it (clamped to Vmax, quantised to output codes) → upload and verify → clock
sync → arm → play while the device's events are recorded → the measurement,
aligned to the knot grid → error and MAER → the law's update → the trial
saved atomically (:mod:`host_ilc.lab.rundir`).  The learning grid is the knot
grid (``dt = 1 / knot_rate_hz``): the LUT is the input.

A failed trial (device reset, corrupted line, host silence, missing
measurement) is saved with ``status = "failed"`` and its reason; the law is
not updated from it and the next trial plays the same input again.
Learning stops after ``max_failures`` failures in a row, or at once when
the port is gone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from host_ilc._version import __version__
from host_ilc.errors import HostILCError
from host_ilc.firmware.robotconfig import FEET_CAPACITY, RobotConfig
from host_ilc.lab.plausible import STILL_STOP, did_not_move, implausible
from host_ilc.lab.quantise import quantise
from host_ilc.lab.reach import predict_floor
from host_ilc.lab.rundir import RunDir, RunDirError, trial_dir_name
from host_ilc.lab.settle import DEFAULT_TIMEOUT_S, DEFAULT_TOL_CM, not_at_rest, preroll_offset, rest, wait_for_rest
from host_ilc.lab.trial import TrialClock, TrialResult, run_trial
from host_ilc.learning.best_input import BestInput
from host_ilc.learning.laws import OWN_FIRST_INPUT, make_law
from host_ilc.learning.metrics import denoised_maer, maer, noise_figures, noise_sigma
from host_ilc.protocol.spec import SPEC_HASH
from host_ilc.robot import gait as gaits
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import measured_velocity
from host_ilc.robot.playback import Playback
from host_ilc.robot.trajectory import load as load_trajectory
from host_ilc.robot.voltage import virtual_to_voltage, voltage_to_virtual


class LearnError(HostILCError, ValueError):
    """A learning run that cannot start (bad settings, a trajectory the device cannot hold)."""


#: How ITN 0's table is chosen: ``optimum``, the best table on the plant file; ``probe``, a probe trial (a
#: :data:`PROBE_S` s sweep, feet off) first, the model-update law fitted to it, ITN 0 the best table on the fit.
FIRST_TRIALS = ("optimum", "probe", "zero")
#: The probe: identify's estimation sweep (0.2 → 1 Hz over PROBE_S around 3.0 kV, ±0.36 kV; scaled down where
#: the robot's Vmax or 90 % of the plant's pull-in voltage is below its 3.36 kV peak), its last PROBE_REST_S at
#: 0 V: the sweep shows the dynamics near the voltages a trial plays, the rest the return (the friction at 0 V
#: and the creep's recovery) that M-like trajectories end with.  bench/first_trial.py chose the rest: 6 s of 20
#: put ITN 0 nearer the floor on S and M than the sweep alone.
PROBE_S = 20.0
PROBE_REST_S = 6.0


@dataclass
class LearnSettings:
    """What a run does; frozen into ``run.json`` (units in the names)."""

    trajectory: str
    law: str = "norm-optimal"
    gain: float | None = 0.7
    q_cutoff_hz: float | None = 1.0
    s_rel: float = 1e-3
    r_rel: float = 0.0
    domain: str = "v2"
    duration_s: float | None = None
    trials: int = 10
    target_maer: float | None = None
    rest_s: float = 0.0
    prompt: bool = False
    accept_measurement: bool = False  # learn from a measurement the plausibility check refuses (the user says so)
    max_failures: int = 3
    lead_s: float = 0.05
    sync_pings: int = 4
    mocap: str = "auto"
    gait: str = "default"
    settle_tol_cm: float = DEFAULT_TOL_CM  # the robot at rest within this of zero before a trial (0: no check)
    settle_timeout_s: float = DEFAULT_TIMEOUT_S  # the longest wait for it, with a live source
    #: ITN 0's table: "probe" (a probe trial identifies the robot first: model-update), "optimum" (the best table
    #: on the plant), "zero" (0 V); "auto": optimum for the laws with a first input of their own
    #: (OWN_FIRST_INPUT), else zero (``learn``'s CLI also probes for model-update on a preset: first_trial_for)
    first_trial: str = "auto"

    def __post_init__(self) -> None:
        if self.first_trial == "auto":
            self.first_trial = "optimum" if self.law in OWN_FIRST_INPUT else "zero"

    def check(self) -> None:
        if self.trials < 1:
            raise LearnError(f"--trials {self.trials}: at least one trial")
        if self.target_maer is not None and not (self.target_maer > 0 and math.isfinite(self.target_maer)):
            raise LearnError(f"--target-maer {self.target_maer}: a positive percentage, e.g. 5")
        if not (self.rest_s >= 0 and math.isfinite(self.rest_s)):
            raise LearnError(f"--rest {self.rest_s}: seconds ≥ 0")
        if self.max_failures < 1:
            raise LearnError(f"--max-failures {self.max_failures}: at least 1")
        if not (self.settle_tol_cm >= 0 and math.isfinite(self.settle_tol_cm)):
            raise LearnError(f"--settle-tol {self.settle_tol_cm}: cm ≥ 0 (0 switches the settle check off)")
        if not (self.settle_timeout_s >= 0 and math.isfinite(self.settle_timeout_s)):
            raise LearnError(f"--settle-timeout {self.settle_timeout_s}: seconds ≥ 0")
        if self.first_trial not in FIRST_TRIALS:
            raise LearnError(f"--first-trial {self.first_trial!r}: one of {', '.join(FIRST_TRIALS)}")
        if self.first_trial == "probe" and self.law != "model-update":
            raise LearnError(
                f"--first-trial probe identifies the robot for the model-update law; law {self.law} does not use a "
                "plant: drop --first-trial, or use --law model-update"
            )
        if self.first_trial == "zero" and self.law in OWN_FIRST_INPUT:
            raise LearnError(
                f"--first-trial zero plays 0 V at ITN 0 for the laws that have no first input of their own; law "
                f"{self.law} starts from the best table on its plant: drop --first-trial, or give optimum"
            )


@dataclass
class Plan:
    """Everything fixed for a run: the grid, the reference, the law, the plant, the gait and its foot sequence."""

    settings: LearnSettings
    config: RobotConfig
    params: DEAParams
    t: np.ndarray
    y_d: np.ndarray
    feet: list[tuple[int, int]]
    law: object = field(repr=False)
    gait: gaits.Gait | None = None
    noise_cm: float | None = None  # the measurement's noise (standard deviation, cm) where known: the noise floor

    @classmethod
    def build(
        cls,
        settings: LearnSettings,
        config: RobotConfig,
        params: DEAParams,
        frozen=None,
        gait: gaits.Gait | None = None,
    ) -> Plan:
        """The plan; ``frozen = (t, y_d)`` takes the reference a run stored (``--resume``) instead of reloading it,
        ``gait`` the gait it stored (else ``settings.gait`` is loaded: a built-in name or a TOML file)."""
        settings.check()
        dt = 1.0 / config.knot_rate_hz
        if frozen is not None:
            t, y_d = (np.asarray(a, dtype=float) for a in frozen)
            if t.size < 2 or abs((t[1] - t[0]) - dt) > 1e-9 * dt or t.shape != y_d.shape:
                raise LearnError(
                    f"the run's trajectory.csv is not on the {config.knot_rate_hz} Hz knot grid of its robot.toml; "
                    "the run directory was edited: start a new run"
                )
            name, duration = settings.trajectory, float(t[-1])
        else:
            traj = load_trajectory(settings.trajectory, duration=settings.duration_s)
            t, y_d = traj.sample(dt)
            name, duration = traj.name, traj.duration
        if t.size > config.lut_capacity:
            raise LearnError(
                f"trajectory {name} ({duration:g} s) needs {t.size} knots at {config.knot_rate_hz} Hz but "
                f"{config.source} holds {config.lut_capacity} ([playback] lut_capacity): shorten the trial or lower "
                "knot_rate_hz"
            )
        gait = gait or gaits.load(settings.gait)
        feet = gait.events(t, y_d, trial=f"the trial of trajectory {name}")
        if len(feet) > FEET_CAPACITY:
            raise LearnError(
                f"{gait.source}: gait {gait.name!r} switches the feet {len(feet)} times in the trial of trajectory {name}; the "
                f"firmware holds {FEET_CAPACITY} foot events: use a gait with fewer switches (a reference that turns "
                "often makes a motion gait switch at every turning point)"
            )
        if settings.domain != "u" or settings.law not in ("d2", "p", "pd"):
            params.check_voltage_drive()
        law = make_law(
            settings.law,
            settings.gain,
            dt,
            params,
            q_cutoff_hz=settings.q_cutoff_hz,
            s_rel=settings.s_rel,
            r_rel=settings.r_rel,
            domain=settings.domain,
            playback=Playback.of(config, params.v_max),
        )
        return cls(settings, config, params, t, y_d, feet, law, gait)

    @property
    def dt(self) -> float:
        return 1.0 / self.config.knot_rate_hz

    @cached_property
    def floor(self) -> BestInput:
        """The best table on the nominal plant, as the device plays it: its MAER is the predicted floor."""
        return predict_floor(self.params, self.y_d, Playback.of(self.config, self.params.v_max))

    def predicted(self, codes: np.ndarray) -> np.ndarray:
        """The nominal plant's displacement (cm) at the knots for a table of output codes, as the device plays
        it (from rest): what a trial's measurement is checked against (:func:`refuse_implausible`)."""
        pb = Playback.of(self.config, self.params.v_max)
        return pb.at_knots(pb.play(pb.plant(self.params), np.asarray(codes)).x)

    @property
    def v_max(self) -> float:
        """The lower of the plant's and the firmware's Vmax, kV."""
        return min(self.params.v_max, self.config.vmax_code * self.config.kv_per_code)

    def initial_input(self) -> np.ndarray:
        """ITN 0's input in the law's domain: the law's own (:data:`OWN_FIRST_INPUT`), else what ``first_trial``
        names: ``optimum``, the best table on the plan's plant (:attr:`floor`, the floor's table); ``zero``, 0 V."""
        init = getattr(self.law, "initial_input", None)
        if init is not None:
            return init(self.y_d)
        if self.settings.first_trial == "optimum":
            volts = np.asarray(self.floor.volts, dtype=float)
            domain = self.settings.domain
            if domain == "v2":
                return volts**2
            if domain == "v":
                return volts
            x, xdot = self.initial_state()  # the u domain: eq. 16's virtual input that plays it from rest
            return voltage_to_virtual(volts, x, xdot, self.params)
        return np.zeros_like(self.y_d)

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """What eq. 16 takes as "last trial's measurement" before the first: rest, or the reference for a feedforward."""
        if getattr(self.law, "initial_input", None) is None:
            return np.zeros_like(self.y_d), np.zeros_like(self.y_d)
        return self.y_d, measured_velocity(self.y_d, self.dt)

    def lut(self, u: np.ndarray, state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(commanded kV, output codes, played kV) for the law's input ``u`` (see :func:`input_to_lut`)."""
        return input_to_lut(u, self.settings.domain, self.params, self.config, self.v_max, state)


def input_to_lut(u, domain: str, params: DEAParams, config: RobotConfig, v_max: float, state):
    """The law's input as the firmware plays it.

    ``u`` domain: eq. 16 with the previous trial's measured displacement and
    velocity ``state = (x, ẋ)``; ``v2``: the squared voltage; ``v``: the
    voltage.  The voltage is clamped to ``[0, v_max]`` kV and quantised to
    the nearest output code, never above the firmware's Vmax code.

    Returns ``(v_cmd_kv, codes, v_played_kv)``.
    """
    u = np.asarray(u, dtype=float)
    if domain == "u":
        volts = virtual_to_voltage(u, state[0], state[1], params).volts
    elif domain == "v2":
        volts = np.sqrt(np.clip(u, 0.0, v_max**2))
    else:
        volts = np.clip(u, 0.0, v_max)
    volts = np.clip(np.nan_to_num(volts, nan=0.0), 0.0, v_max)
    return (volts, *quantise(volts, config, v_max))


@dataclass
class Resumed:
    """A run directory reopened to continue it (:func:`reopen`): its frozen settings and what it was made with."""

    run: RunDir
    settings: LearnSettings
    config: RobotConfig
    params: DEAParams
    gait: gaits.Gait
    frozen: tuple[np.ndarray, np.ndarray]
    noise_cm: float | None
    port: str
    removed: list[str]


def reopen(path) -> Resumed:
    """Open and lock the run in ``path`` to continue it, removing what a crash left half-written.

    A run of another format (host-ilc 0.2 numbered its trials by playback and kept the gait in the robot
    configuration) can be reported but not continued.
    """
    from host_ilc.lab.rundir import FORMAT

    run = RunDir.open(path)
    meta = run.meta
    if run.format != FORMAT:
        raise RunDirError(
            f"{run.path} was made by host-ilc {meta.get('host_ilc', '0.2')} (format {run.format}): this version reads "
            f"it (host-ilc report {run.path}) but cannot continue it, as it numbers trials and keeps the gait "
            "differently; finish it with that version, or start a new run"
        )
    if not meta.get("port"):
        raise RunDirError(f"{run.path}/run.json names no port; give --port")
    run.lock()
    removed = run.clean_partial()
    try:
        settings = LearnSettings(**meta["settings"])
    except (KeyError, TypeError) as exc:
        run.unlock()
        raise RunDirError(
            f"{run.path}/run.json: its settings cannot be read by this host-ilc ({exc}); start a new run"
        ) from None
    if settings.first_trial == "optimum" and settings.law not in OWN_FIRST_INPUT:
        first = next((t for t in run.trials() if t.iteration == 0), None)
        if first is not None and not np.any(first.u):  # made before ITN 0 played the optimum: it played 0 V
            settings.first_trial = "zero"
    try:
        config = RobotConfig.from_toml(run.path / "robot.toml")
        params = DEAParams.from_toml(run.path / "plant.toml")
        gait = gaits.load(run.path / "gait.toml")
        frozen = run.trajectory()
    except HostILCError:
        run.unlock()
        raise
    port = (meta.get("resumes") or [{}])[-1].get("port") or meta["port"]  # the port it was last resumed on
    return Resumed(run, settings, config, params, gait, frozen, meta.get("noise_cm"), port, removed)


@dataclass
class Progress:
    """Where a run stands (for resume and the terminal)."""

    u: np.ndarray
    state: tuple[np.ndarray, np.ndarray]
    iteration: int = 0  # the next ITN to play (the paper's iteration number; ITN 0 plays the initial input)
    attempt: int = 0  # failed attempts at that ITN so far
    failures_in_row: int = 0
    still_in_row: int = 0  # ok trials in a row in which the robot did not move (plausible.did_not_move)
    rows: list[dict] = field(default_factory=list)
    itn_at_target: int | None = None  # the first ITN below the target MAER


def replay(plan: Plan, run: RunDir) -> Progress:
    """Restore the law's state from the saved trials by replaying its updates; checks every saved input.  A run
    with ``first_trial = "probe"`` has its probe applied first (one that crashed before saving its probe has no
    trials either, and plays it again)."""
    saved_trials = run.trials()
    if plan.settings.first_trial == "probe":
        probe = run.load_probe()
        if probe is not None:
            apply_probe(plan, probe)
        elif saved_trials:
            raise RunDirError(
                f"{run.path}: its trials were learned after a probe trial (first_trial probe) but {run.path}/probe is "
                "missing; restore it, or start a new run"
            )
    prog = Progress(plan.initial_input(), plan.initial_state())
    for saved in saved_trials:
        where = f"{run.trials_dir}/{saved.name}"
        if saved.iteration != prog.iteration or saved.number != prog.iteration:
            raise RunDirError(f"{where}: ITN {saved.iteration}, expected {prog.iteration}")
        scale = max(1.0, float(np.max(np.abs(prog.u))))
        if saved.u.shape != prog.u.shape or float(np.max(np.abs(saved.u - prog.u))) > 1e-9 * scale:
            raise RunDirError(
                f"{where}: the saved input differs from the law's replay (another host-ilc version or edited files); "
                "start a new run"
            )
        extra = {k: saved.meta[k] for k in ("noise_sigma_cm", "denoised_maer", "floor_maer") if k in saved.meta}
        _account(prog, saved.meta["status"], saved.maer, saved.meta.get("reason"), saved.meta.get("clamp"),
                 saved.meta.get("true_maer"), extra)  # fmt: skip
        if saved.ok:
            if saved.y is None or saved.e is None or saved.y.shape != prog.u.shape:
                raise RunDirError(
                    f"{where}: an ok trial without a complete aligned.csv; the run directory was edited or damaged: "
                    "restore the file or start a new run"
                )
            prog.u, prog.state = _advance(plan, prog.u, saved.e, saved.y)
            _check_target(plan, prog, saved.maer, saved.iteration)
        _note_best(plan, prog)
    prog.failures_in_row = 0  # a resumed run gets its full allowance of failures again
    prog.still_in_row = 0
    return prog


def first_trial_for(given: str | None, law: str, plant: str | None) -> str:
    """``--first-trial``: ``auto`` (or None) is probe for model-update on a preset plant (the nominal one, not
    the robot's), optimum for it on a plant file and for the adaptive law (:data:`OWN_FIRST_INPUT`), zero (0 V,
    as the paper starts) for the other laws; a given probe, optimum or zero is kept."""
    from host_ilc.robot.params import PRESETS

    if given not in (None, "auto"):
        return given
    if law == "model-update":
        return "probe" if (plant or "default") in PRESETS else "optimum"
    return "optimum" if law in OWN_FIRST_INPUT else "zero"


def probe_signal(dt: float, v_max: float, params: DEAParams):
    """The probe trial's excitation (:data:`PROBE_S`) every ``dt`` s, below ``v_max`` (kV) and 90 % of the
    plant's pull-in voltage (see :data:`PROBE_S`)."""
    from host_ilc.lab.excitation import AMPLITUDE_KV, OFFSET_KV, make

    cap = v_max
    pull_in = params.pull_in_voltage()
    if math.isfinite(pull_in):
        cap = min(cap, 0.9 * pull_in)
    scale = min(1.0, cap / (OFFSET_KV + AMPLITUDE_KV))
    exc = make("sweep", dt, PROBE_S, v_max=v_max, amplitude_kv=AMPLITUDE_KV * scale, offset_kv=OFFSET_KV * scale)
    volts = np.where(exc.t > exc.t[-1] - PROBE_REST_S, 0.0, exc.volts)
    return replace(exc, name=f"sweep, {PROBE_REST_S:g} s at 0 V", volts=volts)


def apply_probe(plan: Plan, probe: dict) -> dict:
    """Fit the law to a probe trial ``{"t", "volts", "y"}`` (see ``ModelUpdateLaw.probe``); returns the fit."""
    return plan.law.probe(probe["t"], probe["volts"], probe["y"])


def play_probe(link, source, plan: Plan, run: RunDir, clock, say, on_playing=None) -> tuple[dict | None, dict]:
    """Play the probe trial (feet off) and save it in ``run/probe``; retried like a trial (``max_failures`` in a
    row).  Returns ``({"t", "volts", "y"}, row)``, or ``(None, row)`` with ``row["stop"]``, the reason the run
    stops, when it failed; ``row`` holds each attempt's status and reason (the summary's ``probe``)."""
    from host_ilc.lab.idrun import codes_for

    exc = probe_signal(plan.dt, plan.v_max, plan.params)
    codes, played = codes_for(exc, plan.config, plan.v_max)
    s = plan.settings
    row: dict = {"signal": exc.name, "seconds": float(exc.t[-1]), "attempts": []}
    for attempt in range(1, s.max_failures + 1):
        settle_first(link, source, s, say)
        res = run_trial(link, 0, codes, [], source, clock, s.lead_s, s.sync_pings, on_playing=on_playing)
        # a fit of a measurement that is not the DEA's is no robot's; of a still robot, that it needs more
        if (still := refuse_implausible(res, plan, codes)) is not None:
            res.notes.append(still)
        refuse_off_rest(res, s, clock.rested_s)  # the fit starts the model at rest
        for note in res.notes:
            say(f"probe trial: {note}")
        if res.status == "ok" and res.y is not None:
            meta, csvs = res.files()
            meta.update(role="probe", signal=exc.name, attempt=attempt)
            csvs["input.csv"] = {"t_s": exc.t, "v_cmd_kv": exc.volts, "code": codes, "v_played_kv": played}
            csvs["aligned.csv"] = {"t_s": exc.t, "y_cm": res.y}
            run.save_probe(meta, csvs)
            row["attempts"].append({"status": "ok", "reason": None})
            row["status"] = "ok"
            say(f"probe trial recorded ({exc.t[-1]:g} s: {exc.name}, feet off; in the run's probe/)")
            return {"t": exc.t, "volts": played, "y": res.y}, row
        row["attempts"].append({"status": "failed", "reason": res.reason})
        say(f"probe trial attempt {attempt}/{s.max_failures} FAILED: {res.reason}")
        if res.port_lost or res.setting_error or res.implausible:
            break
    row["status"] = "failed"
    if res.port_lost:
        row["stop"] = f"the port is gone ({res.reason}); reconnect the device and continue with --resume"
    elif res.implausible:
        row["stop"] = IMPLAUSIBLE_STOP
    elif res.setting_error:
        row["stop"] = (
            f"the measurement source's options do not fit the export: {res.reason}. Fix them and continue "
            "with --resume --mocap '...'"
        )
    else:
        row["stop"] = (
            f"{len(row['attempts'])} probe trials failed in a row; last: {res.reason}. Fix the cause, then "
            "continue with --resume (a new run with --first-trial optimum skips the probe)"
        )
    return None, row


def _advance(plan: Plan, u, e, y):
    return plan.law.update(u, e), (y, measured_velocity(y, plan.dt))


def _attempt(prog: Progress, status: str) -> tuple[int, int]:
    """``(attempt, directory key)`` of a trial just played at ``prog.iteration``: its attempt counts from 1 (a
    retry is the next attempt, in files, ``summary.csv`` and messages); its directory is ``NNNN`` if it
    succeeded (key 0), else ``NNNN-failedJ`` for the J-th failed attempt (key J, which is its attempt)."""
    attempt = prog.attempt + 1
    return attempt, 0 if status == "ok" else attempt


def itn_label(itn: int, last: int) -> str:
    """``ITN  3/10`` (this ITN of the run's last), or ``ITN 0`` for a one-trial run (not "0/0")."""
    return f"ITN {itn:>{len(str(last))}}/{last}" if last > 0 else f"ITN {itn}"


def noise_estimate(plan: Plan, res) -> dict:
    """A successful trial's noise, estimated from its own frames (:func:`~host_ilc.learning.metrics.noise_sigma`;
    the knots where there are no frames), and its MAER with the noise filtered out
    (:func:`~host_ilc.learning.metrics.denoised_maer`)."""
    return {
        "noise_sigma_cm": noise_sigma(_noise_samples(res)),
        "denoised_maer": denoised_maer(plan.y_d, res.y, plan.dt),
    }


def _noise_samples(res) -> np.ndarray:
    """What a trial's noise is estimated from: its frames (at least 5), else its knots."""
    return res.frames[1] if res.frames is not None and len(res.frames[1]) >= 5 else res.y


def _account(prog: Progress, status, score, reason, clamp, true_score=None, extra=None) -> dict:
    """Add the trial just played (or replayed) at ``prog.iteration`` to the rows; returns its row."""
    attempt, key = _attempt(prog, status)
    row = {
        "itn": prog.iteration,
        "attempt": attempt,
        "dir": trial_dir_name(prog.iteration, key),
        "status": status,
        "maer": score,
        "true_maer": true_score,
        "reason": reason,
        "clamp": clamp,
        **(extra or {}),
    }
    prog.rows.append(row)
    if status == "ok":
        prog.iteration += 1
        prog.attempt = 0
        prog.failures_in_row = 0
    else:
        prog.attempt = key
        prog.failures_in_row += 1
    return row


def _check_target(plan: Plan, prog: Progress, score, itn) -> None:
    target = plan.settings.target_maer
    if target is not None and prog.itn_at_target is None and score is not None and score < target:
        prog.itn_at_target = itn


def clamping(plan: Plan, lut, u=None) -> dict:
    """How much of the LUT the limits cut: knots held at Vmax, knots the law asked below 0 V (played at 0: the
    DEA only expands; ``v2`` and ``v`` domains, given the law's input ``u``), knots in the dead zone
    (0 < V < v_min), and the limits in kV."""
    v_cmd, _codes, v_played = lut
    below_zero = 0
    if u is not None and plan.settings.domain in ("v2", "v"):
        below_zero = int(np.count_nonzero(np.asarray(u, dtype=float) < 0))
    return {
        "knots": int(v_cmd.size),
        "at_vmax": int(np.count_nonzero(v_cmd >= plan.v_max - 1e-12)),
        "below_zero": below_zero,
        "below_vmin": int(np.count_nonzero((v_played > 0) & (v_played < plan.config.v_min))),
        "v_max_kv": plan.v_max,
        "v_min_kv": plan.config.v_min,
    }


def run_meta(plan: Plan, port: str, source_name: str, command: list[str] | None) -> dict:
    return {
        "host_ilc": __version__,
        "created_unix": time.time(),
        "command": command,
        "port": port,
        "mocap": source_name,
        "settings": asdict(plan.settings),
        "spec_hash": f"{SPEC_HASH:08x}",
        "config_hash": f"{plan.config.config_hash:08x}",
        "plant": plan.params.label,
        "knot_rate_hz": plan.config.knot_rate_hz,
        "knots": int(plan.t.size),
        "dt_s": plan.dt,
        "noise_cm": plan.noise_cm,
        "gait": {**plan.gait.to_dict(), "events": [list(e) for e in plan.feet]} if plan.gait else None,
        "numbering": "ITN: the paper's iteration number; ITN 0 plays the initial input; trials/NNNN is ITN NNNN",
    }


def save(
    run: RunDir, plan: Plan, res: TrialResult, prog: Progress, u, lut, score, clamp, true_score=None, extra=None
) -> str:
    """Save the trial just played at ``prog.iteration``; returns its directory's name."""
    v_cmd, codes, v_played = lut
    meta, csvs = res.files()
    attempt, key = _attempt(prog, res.status)
    meta.pop("trial", None)
    meta = {"itn": prog.iteration, "attempt": attempt, **meta}
    meta.update(
        maer=score,
        true_maer=true_score,
        clamp=clamp,
        **(extra or {}),
        lut={
            "knots": int(codes.size),
            "max_code": int(codes.max()),
            "vmax_code": plan.config.vmax_code,
            "kv_per_code": plan.config.kv_per_code,
        },
    )
    csvs["input.csv"] = {"t_s": plan.t, "u": u, "v_cmd_kv": v_cmd, "code": codes, "v_played_kv": v_played}
    if res.y is not None:
        csvs["aligned.csv"] = {"t_s": plan.t, "y_d_cm": plan.y_d, "y_cm": res.y, "e_cm": plan.y_d - res.y}
        if res.y_true is not None:
            csvs["aligned.csv"]["y_true_cm"] = res.y_true
    run.save_trial(prog.iteration, meta, csvs, key)
    return trial_dir_name(prog.iteration, key)


def summary(plan: Plan, prog: Progress, stop: str, identified: BestInput | None = None) -> dict:
    """The run's summary (``summary.json``).  Its floor is the identified plant's where the law identifies one
    (model-update): ``identified``, the full solve at the end of the run, else the last ITN's ``floor_maer``
    (its update's shorter solve, while the run goes on); else the nominal plant's.  The nominal floor is kept
    beside it (``floor_nominal_maer``)."""
    ok = [r for r in prog.rows if r["status"] == "ok"]
    best, basis = best_row(plan, ok)
    floor = _floor(plan, ok, identified)
    return {
        "trajectory": plan.settings.trajectory,
        "law": plan.settings.law,
        "domain": plan.settings.domain,
        "gait": plan.gait.name if plan.gait else None,
        "numbering": "ITN (ITN 0 plays the initial input)",
        "trials": prog.rows,
        "trials_played": len(prog.rows),
        "trials_failed": len(prog.rows) - len(ok),
        "maer": [r["maer"] for r in ok],
        "final_itn": ok[-1]["itn"] if ok else None,
        "final_maer": ok[-1]["maer"] if ok else None,
        "final_true_maer": ok[-1].get("true_maer") if ok else None,
        "best_itn": best["itn"] if best else None,
        "best_basis": basis,
        "best_maer": best["maer"] if best else None,
        "best_true_maer": best.get("true_maer") if best else None,
        "final_clamp": ok[-1]["clamp"] if ok else None,
        "final_denoised_maer": ok[-1].get("denoised_maer") if ok else None,
        "best_denoised_maer": best.get("denoised_maer") if best else None,
        "noise_sigma_estimated_cm": float(np.median([r["noise_sigma_cm"] for r in ok]))
        if ok and all("noise_sigma_cm" in r for r in ok)
        else None,
        **floor,
        **_over_floor(floor["floor_maer"], ok[-1] if ok else None),
        **noise_figures(plan.noise_cm, plan.y_d),
        "target_maer": plan.settings.target_maer,
        "itn_at_target": prog.itn_at_target,
        "first_trial": plan.settings.first_trial,
        "stop": stop,
    }


#: How a run's best ITN is chosen (the summary's ``best_basis``): never by one trial's measured MAER, which on a
#: robot whose error is below the camera's noise is the noise's choice.
BEST_BASES = {
    "estimate": "the lowest MAER on the law's estimate of the robot (every trial's evidence, the noise averaged out)",
    "denoised": "the lowest denoised MAER (each trial's error below 1 Hz: its camera noise filtered out)",
    "measured": "the lowest measured MAER (the trials carry no noise estimate)",
}


def best_row(plan: Plan, ok: list[dict]) -> tuple[dict | None, str | None]:
    """The best of the ok rows and how it was chosen (:data:`BEST_BASES`): the table a law that estimates the
    robot (model-update) rates best on its estimate, else the lowest denoised MAER, else the lowest measured."""
    if not ok:
        return None, None
    itn = getattr(getattr(plan.law, "state", None), "best_itn", None)
    by_itn = {r["itn"]: r for r in ok}
    if itn in by_itn:
        return by_itn[itn], "estimate"
    if all(r.get("denoised_maer") is not None for r in ok):
        return min(ok, key=lambda r: r["denoised_maer"]), "denoised"
    return min(ok, key=lambda r: r["maer"]), "measured"


def _note_best(plan: Plan, prog: Progress) -> None:
    """The run's best ITN so far (:func:`best_row`) on the latest row, for the live view."""
    best, basis = best_row(plan, [r for r in prog.rows if r["status"] == "ok"])
    prog.rows[-1]["best_itn"] = None if best is None else best["itn"]
    prog.rows[-1]["best_basis"] = basis


def _floor(plan: Plan, ok: list[dict], identified: BestInput | None) -> dict:
    """The summary's floor fields: the floor and the plant it is on, the nominal floor beside it."""
    nominal = {"floor_nominal_maer": plan.floor.maer, "floor_nominal_plant": plan.params.label}
    last = next((r for r in reversed(ok) if r.get("floor_maer") is not None), None)
    if identified is None and last is None:
        return {"floor_maer": plan.floor.maer, "floor_plant": f"nominal {plan.params.label}",
                "floor_source": "nominal", **nominal}  # fmt: skip
    value, solve = (identified.maer, "full") if identified is not None else (last["floor_maer"], "warm")
    itn = ok[-1]["itn"]
    return {
        "floor_maer": value,
        "floor_plant": f"identified by {plan.settings.law} after ITN {itn}",
        "floor_source": "identified",
        "floor_solve": solve,  # full: best_input's whole solve; warm: the last update's shorter one (an upper bound)
        "floor_identified_after_itn": itn,
        **nominal,
    }


def _over_floor(floor_maer: float, row: dict | None) -> dict:
    """The final ITN's MAER over the floor, and which MAER: the true one where the source knows it (a
    simulation), else the denoised one (hardware: the measured MAER carries the camera's noise, the floor none)."""
    if row is None:
        return {"final_over_floor": None, "over_floor_of": None}
    if row.get("true_maer") is not None:
        value, which = row["true_maer"], "true"
    else:
        value, which = row.get("denoised_maer"), "denoised"
    if value is None or not floor_maer > 0:
        return {"final_over_floor": None, "over_floor_of": None}
    return {"final_over_floor": value / floor_maer, "over_floor_of": which}


@dataclass
class Status:
    """Where a running trial stands, for a progress display (times in s)."""

    itn: int
    last_itn: int
    attempt: int
    phase: str  # "playing" | "resting" | "settling" | "preparing" | "probing"
    elapsed_s: float = 0.0
    duration_s: float = 0.0
    eta_s: float | None = None  # estimated time left in the run


Reporter = Callable[[str], None]


def learn(
    link,
    source,
    plan: Plan,
    run: RunDir,
    prog: Progress | None = None,
    say: Reporter = print,
    status: Callable[[Status], None] | None = None,
    ask: Callable[[str], str] = input,
    live=None,
) -> dict:
    """Run trials until the target MAER or the trial count; returns the summary (also in the run directory).

    ``prog`` continues a resumed run (:func:`replay`).  ``say`` gets one line per trial; ``status(Status)`` is
    called while a trial plays and each second of a rest (a progress display).  ``live``, a
    :class:`~host_ilc.lab.live.LiveHub`, is fed the run as it goes (the live view); its Abort raises
    :class:`~host_ilc.lab.live.LiveAbort`, a :class:`KeyboardInterrupt`, here, as Ctrl-C would.
    """
    probing = plan.settings.first_trial == "probe" and not getattr(plan.law, "file_plant", None)
    probing = probing and not (prog and prog.rows)
    prog = prog or Progress(plan.initial_input(), plan.initial_state())
    if live is not None:
        live.run_started(live_header(plan, run, prog, link))
    try:
        if probing:
            out = _probe_first(link, source, plan, run, say, status, live)
            if out is not None:  # the probe failed: the run stops before ITN 0 (--resume plays it again)
                if live is not None:
                    live.stopped(f"stopped: {out['stop']}", {k: v for k, v in out.items() if k != "trials"})
                return out
            prog = Progress(plan.initial_input(), plan.initial_state())  # ITN 0: the best table on the probed plant
        out = _trials(link, source, plan, run, prog, say, status, ask, live)
    except KeyboardInterrupt as exc:
        if live is not None:
            from host_ilc.lab.live import LiveAbort

            how = "Abort on the live view" if isinstance(exc, LiveAbort) else str(exc) or "Ctrl-C"  # or "signal 15"
            live.stopped(
                f"interrupted ({how}): the device aborts the trial (output 0, feet off); the saved trials are in "
                f"{run.path}; continue with host-ilc learn --resume --run-dir {run.path}",
                interrupted=True,
            )
        raise
    if live is not None:
        live.stopped(f"stopped: {out['stop']}", {k: v for k, v in out.items() if k != "trials"})
    return out


def _probe_first(link, source, plan: Plan, run: RunDir, say, status, live) -> dict | None:
    """The probe before ITN 0: played (unless the run has it saved) and fitted; None, or the summary of a run
    that stops because the probe failed."""
    probe = run.load_probe()
    if probe is None:
        say(f"a {PROBE_S:g} s probe trial identifies the robot before ITN 0 (--first-trial probe)")
        clock = TrialClock()
        clock.resets_seen = link.resets

        def playing(elapsed, duration):
            st = Status(0, plan.settings.trials - 1, 0, "probing", elapsed, duration, None)
            if status is not None:
                status(st)
            if live is not None:
                live.status(**asdict(st))
                live.check_abort()  # Abort pressed: stop here as Ctrl-C would

        probe, row = play_probe(link, source, plan, run, clock, say, playing)
        if probe is None:
            prog = Progress(plan.initial_input(), plan.initial_state())
            out = {**summary(plan, prog, row["stop"]), "probe": row}
            run.write_summary(out)
            return out
    fitted = apply_probe(plan, probe)
    verdict = "not the plant file" if fitted["p_changed"] >= 0.5 else "the plant file"
    say(f"probe fitted: the robot is {verdict} (P = {max(fitted['p_changed'], 1 - fitted['p_changed']):.2f});")
    say("  ITN 0 plays the best table on the estimate:")
    say("  " + " ".join(f"{k} {v:.3g}" for k, v in fitted["params"].items()))
    return None


def live_header(plan: Plan, run: RunDir, prog: Progress, link) -> dict:
    """What the live view shows of a learning run before its first trial (see :mod:`host_ilc.lab.live`)."""
    from host_ilc.lab.live import numbers

    s = plan.settings
    info = getattr(link, "info", None)
    return {
        "kind": "learn",
        "title": f"learn {Path(str(s.trajectory)).name}",
        "trajectory": Path(str(s.trajectory)).name,
        "t": numbers(plan.t, 5),
        "y_d": numbers(plan.y_d, 6),
        "floor_maer": plan.floor.maer,
        "floor_plant": plan.params.label,
        "target_maer": s.target_maer,
        **noise_figures(plan.noise_cm, plan.y_d),
        "v_min_kv": plan.config.v_min,
        "v_max_kv": plan.v_max,
        "trials": s.trials,
        "law": s.law,
        "domain": s.domain,
        "gait": plan.gait.name if plan.gait else None,
        "knot_rate_hz": plan.config.knot_rate_hz,
        "run_dir": str(run.path),
        "port": run.meta.get("port"),
        "firmware": getattr(info, "firmware", None),
        "rows": list(prog.rows),
    }


def _trials(link, source, plan: Plan, run: RunDir, prog: Progress, say, status, ask, live) -> dict:
    s = plan.settings
    last = s.trials - 1
    clock = TrialClock()
    clock.resets_seen = link.resets
    trial_times: list[float] = []
    stop = None
    if prog.itn_at_target is not None:
        stop = f"the target MAER {s.target_maer:g} % was reached at ITN {prog.itn_at_target}"
    elif prog.iteration > last:
        stop = f"ITN {last} done ({s.trials} trials)"

    cycle_start = [time.monotonic()]

    def eta() -> float | None:
        """Wall seconds left: the last trials' mean cycle (rest, upload, play, save) for each ITN to come, less
        the wall time the current cycle has run (the playing time is the device's, which speed= may scale)."""
        if not trial_times:
            return None
        per = float(np.mean(trial_times[-5:]))
        return max(0.0, (last - prog.iteration + 1) * per - (time.monotonic() - cycle_start[0]))

    def show(phase, elapsed=0.0, duration=0.0):
        if status is not None or live is not None:
            st = Status(prog.iteration, last, prog.attempt, phase, elapsed, duration, eta())
            if status is not None:
                status(st)
            if live is not None:
                live.status(**asdict(st))
                live.check_abort()  # Abort pressed: stop here as Ctrl-C would

    first = True
    while stop is None:
        t0 = cycle_start[0] = time.monotonic()
        if not first and s.rest_s > 0:
            say(f"resting {s.rest_s:g} s (creep recovery)")
            rest(link, s.rest_s, 1.0 if live is None else 0.2, lambda done: show("resting", done, s.rest_s))
        first = False
        if s.prompt:
            ask(f"ITN {prog.iteration}: reset the robot to its start, then press Enter ")
        settle_first(link, source, s, say, lambda waited: show("settling", waited, s.settle_timeout_s))
        t_play = time.monotonic()
        show("preparing")
        lut = plan.lut(prog.u, prog.state)
        clamp = clamping(plan, lut, prog.u)
        watch = None
        if live is not None:
            from host_ilc.lab.live import TrialWatch

            live.trial_started(prog.iteration, prog.attempt, plan.t, lut[2], plan.feet)
            watch = TrialWatch(live, source, link)
        res = run_trial(
            link,
            prog.iteration,
            lut[1],
            plan.feet,
            source,
            clock,
            s.lead_s,
            s.sync_pings,
            on_playing=lambda el, du: show("playing", el, du),
            watch=watch,
            on_phase=None if watch is None else watch.phase,
        )
        # refused: nothing is learned from it, and learning stops (fix the source); still: kept and learned from,
        # and learning stops when it repeats
        still = refuse_implausible(res, plan, lut[1])
        if still is not None:
            res.notes.append(f"{still} ({STILL_STOP} such trials in a row stop the run)")
        if res.status == "ok":
            prog.still_in_row = prog.still_in_row + 1 if still is not None else 0
        refuse_off_rest(res, s, clock.rested_s)  # nothing is learned from a refused trial; the same input plays again
        for note in res.notes:  # what went wrong and was recovered, e.g. ARM armed again with a longer lead
            say(f"ITN {prog.iteration}: {note}")
        score = true_score = extra = None
        t_update = time.monotonic()
        if res.status == "ok":
            extra = noise_estimate(plan, res)
            score = maer(plan.y_d, res.y)
            true_score = None if res.y_true is None else maer(plan.y_d, res.y_true)
            u_next, state_next = _advance(plan, prog.u, plan.y_d - res.y, res.y)
            if (check := prediction_check(plan.law)) is not None:  # infinite (noise-free) is saved as null
                extra["prediction"] = {k: (None if isinstance(v, float) and math.isinf(v) else v)
                                       for k, v in check.items()}  # fmt: skip
            if (floor_now := warm_floor(plan.law)) is not None:  # the floor on the plant identified from this ITN on
                extra["floor_maer"] = floor_now
        res.durations["update_s"] = time.monotonic() - t_update
        name = save(run, plan, res, prog, prog.u, lut, score, clamp, true_score, extra)
        itn = prog.iteration
        row = _account(prog, res.status, score, res.reason, clamp, true_score, extra)
        _note_best(plan, prog)
        if res.status == "ok":
            prog.u, prog.state = u_next, state_next
            _check_target(plan, prog, score, itn)
        run.write_summary(summary(plan, prog, "running"))
        if watch is not None:
            watch.trial_ended(res, row)
        trial_times.append(time.monotonic() - t0)
        if res.status == "ok":
            res.durations["overhead_s"] = time.monotonic() - t_play - res.durations.get("play_s", 0.0)
            # beside the measured MAER: the true one where the source knows it (a simulation), else the denoised
            beside = (
                f"(true {true_score:6.3f} %)"
                if true_score is not None
                else f"(denoised {extra['denoised_maer']:6.2f} %)"
            )
            say(f"{itn_label(itn, last)}  MAER {score:7.3f} % {beside}  {clamp_text(clamp)}")
            if (check := prediction_text(plan.law)) is not None:  # under the ITN line, 80 columns
                for line in check.splitlines():
                    say(" " * (len(str(last)) * 2 + 6) + line)
            if extra.get("floor_maer") is not None:
                say(" " * (len(str(last)) * 2 + 6) + floor_text(plan, extra["floor_maer"]))
        elif res.implausible:
            say(f"{itn_label(itn, last)}  REFUSED (attempt {row['attempt']}, saved as trials/{name}; nothing learned "
                f"from it): {res.reason}")  # fmt: skip
        else:
            say(f"{itn_label(itn, last)}  FAILED (attempt {row['attempt']}, saved as trials/{name}; the same input "
                f"plays again): {res.reason}")  # fmt: skip
        if res.port_lost:
            stop = f"the port is gone ({res.reason}); reconnect the device and continue with --resume"
        elif res.implausible:
            stop = IMPLAUSIBLE_STOP
        elif res.setting_error:
            stop = (
                f"the measurement source's options do not fit the export: {res.reason}. Fix them and continue "
                "with --resume --mocap '...'"
            )
        elif prog.still_in_row >= STILL_STOP:
            stop = (
                f"the robot did not move in {prog.still_in_row} trials in a row (see above): check the high voltage, "
                "the amplifier and its enable, and that the source measures the DEA; then continue with --resume"
            )
        elif prog.failures_in_row >= s.max_failures:
            stop = (
                f"{prog.failures_in_row} trials failed in a row; last: {res.reason}. Fix the cause, then continue "
                "with --resume"
            )
        elif prog.itn_at_target is not None:
            stop = f"the target MAER {s.target_maer:g} % was reached at ITN {prog.itn_at_target}"
        elif prog.iteration > last:
            stop = f"ITN {last} done ({s.trials} trials)"
        if stop is None and live is not None:
            live.check_abort()
    identified = None
    if prog.iteration > 0 and getattr(plan.law, "identified_floor", None) is not None:
        say("solving for the floor on the identified plant …")
        identified = plan.law.identified_floor()
    out = summary(plan, prog, stop, identified)
    run.write_summary(out)
    return out


def warm_floor(law) -> float | None:
    """The floor (MAER %) on the plant a model-identifying law (model-update) has identified so far, as far as
    its last update's solve went; None for a law that identifies no plant."""
    history = getattr(getattr(law, "state", None), "history", None)
    return history[-1].get("floor_maer") if history else None


def floor_text(plan: Plan, floor_now: float) -> str:
    """``identified floor ≤ 15.281 % (this update's solve; nominal 15.692 %)``: the MAER of the best table the
    last update found on the plant identified so far (the floor there is at most that; the summary solves it in
    full), and the nominal plant's floor."""
    return f"identified floor ≤ {floor_now:.3f} % (this update's solve; nominal {plan.floor.maer:.3f} %)"


def settle_first(link, source, s: LearnSettings, say, show=None) -> None:
    """Wait for the robot to come to rest before a trial, where the source reads it live (``--settle-tol``)."""
    latest = getattr(source, "latest", None)
    if latest is None or s.settle_tol_cm <= 0:
        return
    clock, sleep = link.lab_clock()  # a simulated device rests its robot only while the host waits on purpose
    settle = wait_for_rest(
        lambda read=latest: read(link), clock, sleep, s.settle_tol_cm, s.settle_timeout_s,
        show=None if show is None else (lambda waited, _x: show(waited)),
    )  # fmt: skip
    where = "?" if settle["x_cm"] is None else f"{settle['x_cm']:+.4f}"
    if not settle["settled"]:
        say(f"the robot did not settle within {s.settle_timeout_s:g} s (at {where} cm, tolerance "
            f"{s.settle_tol_cm:g} cm): playing; a trial that starts off rest is refused")  # fmt: skip
    elif settle["waited_s"] > 1.0:  # a window of frames is always taken: say only a real wait
        say(f"waited {settle['waited_s']:.1f} s for the robot to settle (at {where} cm)")


#: Why learning stops at a refused measurement (the refusal's reason is on the line before).
IMPLAUSIBLE_STOP = (
    "the measurement is not the DEA's displacement (see the refusal above); fix the source's options and continue "
    "with --resume --mocap '...', or, if it is the DEA's after all, --resume --accept-measurement"
)


def refuse_implausible(res: TrialResult, plan: Plan, codes: np.ndarray) -> str | None:
    """Mark a trial whose measurement cannot be the DEA's displacement (:func:`host_ilc.lab.plausible.implausible`:
    not finite, not zeroed, beyond the trajectories' limit, or a motion off the model's prediction by more than
    5×) failed and implausible, with the reason; with ``--accept-measurement``, keep it and note why.

    Returns why a trial it keeps shows a robot that did not move where the model predicts motion
    (:func:`host_ilc.lab.plausible.did_not_move`), or None: the prediction and the noise are worked out once."""
    if res.status != "ok" or res.y is None:
        return None
    pre = None
    if res.measurement is not None and res.timing is not None:
        pre = preroll_offset(res.measurement, res.timing, res.alignment or "")
    predicted = plan.predicted(codes)
    noise = plan.noise_cm if plan.noise_cm is not None else noise_sigma(_noise_samples(res))  # known, else seen
    why = implausible(res.y, plan.dt, predicted, pre, noise_cm=noise)
    if why is None:
        return did_not_move(res.y, predicted, noise)
    if plan.settings.accept_measurement and np.all(np.isfinite(res.y)):  # a number it can learn from, at least
        res.notes.append(f"accepted (--accept-measurement), although {why}")
        return did_not_move(res.y, predicted, noise)
    res.status, res.reason, res.implausible = "failed", why, True
    return None


def refuse_off_rest(res: TrialResult, s: LearnSettings, rested_s: float | None = None) -> None:
    """Mark a trial that did not start at rest (its pre-roll frames off zero by more than ``--settle-tol``)
    failed, with the reason."""
    if res.status == "ok" and res.measurement is not None and res.timing is not None:
        offset = preroll_offset(res.measurement, res.timing, res.alignment or "")
        if (why := not_at_rest(offset, s.settle_tol_cm, rested_s)) is not None:
            res.status, res.reason = "failed", why


def prediction_check(law) -> dict | None:
    """What a law that estimates the robot (model-update) made of the trial it just learned from: the MAER its
    estimate predicted for the table and how far off the trial was (the prediction ratio: the low-passed
    difference over the noise's, about 1 when the estimate predicted the trial), the table's MAER on the estimate
    now (``estimated_maer``: every trial's evidence, not this one's noise), the best table so far by that, the
    drift the trials show and the newest trial's weight, the trials averaged, and the probabilities that the
    robot is not the plant file and that the model misses something; None for other laws."""
    history = getattr(getattr(law, "state", None), "history", None)
    if not history or "prediction_ratio" not in history[-1]:
        return None
    h = history[-1]
    keys = ("predicted_maer", "prediction_ratio", "estimated_maer", "best_itn", "best_estimated_maer", "drift",
            "gain", "trials_averaged", "p_changed", "p_correction")  # fmt: skip
    return {k: h[k] for k in keys}


def prediction_text(law) -> str | None:
    """Two lines, ``model predicted 0.034 %; the trial is off by 1.0× the noise`` and ``estimate 0.034 % (plant
    file; 8 trials averaged)``: the table's MAER on the estimate now, and what the estimate is (the plant file
    or the fit, with a correction or not; trials averaged, or, where the trials show a drift, the newest's weight), or None
    (see :func:`prediction_check`)."""
    check = prediction_check(law)
    if check is None:
        return None
    ratio = check["prediction_ratio"]
    off = "∞" if math.isinf(ratio) else f"{ratio:.1f}"
    model = "fit" if check["p_changed"] >= 0.5 else "plant file"
    if check["p_correction"] > 0.5:
        model += " + correction"
    n = check["trials_averaged"]
    how = (
        f"{n:.0f} trial{'' if round(n) == 1 else 's'} averaged"
        if abs(n - round(n)) < 0.05
        else f"{n:.1f} trials averaged"
    )
    if check["drift"] > 0 and check["gain"] > 1.0 / max(n, 1.0) + 1e-9:
        how = f"drift seen: newest weighs {check['gain']:.2f}"
    return (
        f"model predicted {check['predicted_maer']:.3f} %; the trial is off by {off}× the noise\n"
        f"estimate {check['estimated_maer']:.3f} % ({model}; {how})"
    )


def clamp_text(clamp: dict | None) -> str:
    """``Vmax  12  0 V   3  <Vmin  29/501``: the LUT's knots held at Vmax, asked below 0 V, and in the dead zone
    (0 < V < v_min), of its knots (see :func:`clamping`)."""
    if not clamp:
        return ""
    return (
        f"Vmax {clamp['at_vmax']:>3}  0 V {clamp.get('below_zero', 0):>3}  <Vmin {clamp['below_vmin']:>3}/"
        f"{clamp['knots']}"
    )
