"""The simulated robot's dynamics (host_ilc.robot.dynamics): the plug-in protocol, the N-element plant, the
robots outside the model, their loading, and the simulated device and simulate() playing them."""

import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import sim_device_pty
from host_ilc.device.link import Link
from host_ilc.device.simdevice.device import MOCAP_POST_ROLL_S, MOCAP_PRE_ROLL_S, SimConfig, SimDevice
from host_ilc.device.simdevice.protocol_sim import SimURLError, parse_url
from host_ilc.errors import HostILCError, ParameterError
from host_ilc.robot.dynamics import (
    AmplifierEffect,
    Drift,
    Dynamics,
    DynamicsError,
    Hysteresis,
    Mechanics,
    ModelDynamics,
    PlantState,
    RobotState,
    SimRobot,
    StickSlipPlant,
    Variation,
    load_dynamics,
)
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant
from host_ilc.robot.playback import Amplifier, Playback

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "examples" / "robots"
P = DEAParams.preset("default")
DT = 1e-3


def volts_of(seconds: float = 4.0, seed: int = 1) -> np.ndarray:
    """A rough voltage sequence (kV per 1 ms slot): a rise and fall over [0, 3.4] with noise, then 0 V."""
    rng = np.random.default_rng(seed)
    n = int(seconds / DT)
    t = np.arange(n) * DT
    v = 3.3 * np.sin(np.pi * t / (0.8 * seconds)).clip(0) ** 0.5 + 0.1 * rng.standard_normal(n)
    v[t > 0.8 * seconds] = 0.0
    return np.clip(v, 0.0, 3.4)


def slot_volts(dev: SimDevice, codes: np.ndarray) -> np.ndarray:
    """The voltage of every output slot of a trial, its post-roll at 0 V included (the firmware's slots)."""
    c = dev.config
    slots = Playback(c.knot_rate_hz, c.output_rate_hz, c.kv_per_code, c.vmax_code).slots(np.asarray(codes))
    return np.concatenate([slots, np.zeros(int(round(MOCAP_POST_ROLL_S * c.output_rate_hz)))]) * c.kv_per_code


# ---------------------------------------------------------------- the plant with N Maxwell elements
@pytest.mark.parametrize("dt", [1e-3, 0.04])
def test_stick_slip_plant_with_three_elements_is_the_voltage_plant(dt):
    v = volts_of(20.0) if dt == 1e-3 else volts_of(20.0)[::40]
    ref = VoltagePlant(P, dt, require_drivable=False).run(v)
    run = StickSlipPlant(Mechanics.of(P), dt).run(v * v)
    assert np.max(np.abs(run.x - ref.x)) <= 1e-12
    assert np.max(np.abs(run.xdot - ref.xdot)) <= 1e-9
    assert np.array_equal(run.stuck, ref.stuck)
    assert ref.x.max() > 0.05  # it moved


def test_stick_slip_plant_goes_on_from_the_state_it_returns():
    v = volts_of(6.0)
    plant = StickSlipPlant(Mechanics.of(P, [(1.0, 5.0)]), DT)
    whole = plant.run(v * v)
    first = plant.run(v[:2500] ** 2)
    second = plant.run(v[2500:] ** 2, first.state)
    assert np.array_equal(np.concatenate([first.x, second.x]), whole.x)
    assert second.state == whole.state
    assert len(whole.state.creep) == 4


def test_stick_slip_plant_external_force_and_zero_friction():
    mech = Mechanics.of(P.replace(zeta=0.0))
    plant = StickSlipPlant(mech, DT)
    push = plant.run(np.zeros(3000), force=np.full(3000, 0.1))  # 0.1 N, no voltage
    assert push.x[-1] > 0.02  # the force moved it
    # without friction the rest is linear: a long rest relaxes to the equilibrium of the held drive
    rested = plant.rest(push.state, math.inf, drive=0.0)
    assert rested.x == pytest.approx(0.0, abs=1e-12) and rested.v == pytest.approx(0.0, abs=1e-12)
    later = plant.rest(push.state, 2.0)
    assert later.x == pytest.approx(plant.run(np.zeros(2000), push.state).state.x, abs=1e-6)


def test_a_rest_at_0_v_relaxes_the_creep_and_lets_the_robot_slide_back():
    plant = StickSlipPlant(Mechanics.of(P, [(0.5, 30.0)]), DT)
    end = plant.run(volts_of(10.0) ** 2).state
    assert end.x > 0.03 and abs(end.creep[3]) > 0.01
    path = [plant.rest(end, s).x for s in (0.0, 0.5, 2.0, 10.0, 100.0, math.inf)]
    assert path[0] == end.x
    assert all(b <= a + 1e-12 for a, b in zip(path, path[1:], strict=False))  # it creeps back, never out
    assert path[1] < path[0]  # still moving half a second after the trial
    rested = plant.rest(end, math.inf)
    assert rested.stuck and rested.creep == (0.0, 0.0, 0.0, 0.0)
    # a rest in two parts is one rest
    two = plant.rest(plant.rest(end, 3.0), 7.0)
    assert two.x == pytest.approx(plant.rest(end, 10.0).x, abs=1e-6)


# ---------------------------------------------------------------- host-ilc's model
def test_model_dynamics_is_the_voltage_plant_from_rest_every_trial():
    robot = ModelDynamics(P)
    assert isinstance(robot, Dynamics)
    v = volts_of()
    ref = VoltagePlant(P, DT, require_drivable=False).run(v).x
    state = robot.initial_state()
    x1, state = robot.trial(v, DT, math.inf, state)
    x2, state = robot.trial(v, DT, 0.0, state)
    assert np.array_equal(x1, ref) and np.array_equal(x2, ref)
    assert robot.rest_displacement(state, 1.0) == 0.0
    assert load_dynamics(None, P).__class__ is ModelDynamics


@pytest.mark.parametrize("amp", [None, (16.0, 20.0)])
def test_the_simulated_device_plays_what_it_played_before(amp):
    """SimDevice's truth_at_knots is VoltagePlant (after the amplifier chain) of the slot voltages, post-roll
    included, exactly as before the robot became a plug-in."""
    config = SimConfig() if amp is None else SimConfig(amp_rc_hz=amp[0], amp_lag_ms=amp[1])
    codes = np.random.default_rng(4).integers(300, 695, 26)
    dev = SimDevice(config)
    dev.lut = codes.astype(np.int64)
    dev.feet_events = []
    dev._prepare(0.0)
    steps = config.output_rate_hz // config.knot_rate_hz
    volts = slot_volts(dev, codes)
    if amp is not None:
        volts = Amplifier(amp[0], amp[1] / 1000).apply(volts, 1.0 / config.output_rate_hz)
    x = VoltagePlant(P, 1.0 / config.output_rate_hz, require_drivable=False).run(volts).x
    assert np.array_equal(dev.mocap.truth_at_knots, x[::steps][: codes.size])


# ---------------------------------------------------------------- Prandtl–Ishlinskii hysteresis
def test_play_operator_by_hand():
    h = Hysteresis((1.0,), (1.0,))
    u = np.array([0.0, 0.5, 2.0, 3.0, 2.5, 1.0, 0.0, 0.5, 4.0])
    gamma, state = h.apply(u, (0.0,))
    # p = max(u − 1, min(u + 1, p)) from 0
    assert gamma.tolist() == [0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 1.0, 1.0, 3.0]
    assert state == (3.0,)
    assert h.at_zero((3.0,)) == ((1.0,), 1.0)  # at 0 V the play keeps what the clamp to [−r, r] leaves
    two = Hysteresis((0.0, 1.0), (0.5, 2.0))
    g2, _ = two.apply(u, (0.0, 0.0))
    assert g2.tolist() == pytest.approx(0.5 * u + 2.0 * gamma)  # a play with r = 0 is the identity


def test_default_hysteresis_loop_width_loading_curve_and_scaling():
    top = P.v_max**2
    h = Hysteresis.default(P.v_max)
    assert len(h.thresholds) == 6 and all(w > 0 for w in h.weights)
    assert h.thresholds[0] == 0.0 and h.thresholds[-1] == pytest.approx(0.06 * top)
    assert h.width == pytest.approx(0.06 * top)  # a few % to ~10 % of v_max²
    u = np.linspace(0.0, top, 2001)
    load = h.loading(u)
    assert np.all(np.diff(load) > 0)  # monotone
    assert load[-1] == pytest.approx(top, rel=1e-12)  # through the model's value at the top of the range
    up, state = h.apply(u, h.initial_state())
    assert up == pytest.approx(load, abs=1e-12)  # rising from the virgin state: the loading curve
    down, _ = h.apply(u[::-1], state)
    mid = 1000  # u = v_max²/2: every play is moving on both branches
    vertical = down[::-1][mid] - up[mid]
    assert vertical == pytest.approx(2 * sum(w * r for r, w in zip(h.thresholds, h.weights, strict=True)))
    assert vertical / sum(h.weights) == pytest.approx(h.width)  # the loop's width along u
    assert np.all(down[::-1] >= up - 1e-12)  # the descending branch lies above


def test_hysteresis_robot_carries_the_plays_between_trials():
    robot = SimRobot(P, hysteresis={})
    h = robot.hysteresis
    v = volts_of()
    s0 = robot.initial_state()
    x1, s1 = robot.trial(v, DT, math.inf, s0)
    assert s1.plays == pytest.approx(h.thresholds)  # after a full loop back to 0 V: each play at its r
    x2, s2 = robot.trial(v, DT, 5.0, s1)
    assert s2.plays == s1.plays
    assert np.max(np.abs(x2 - x1)) < 0.05 * x1.max()  # the same loop (the robot stands still at low voltage)
    ref = VoltagePlant(P, DT, require_drivable=False).run(v).x
    assert abs(x1.max() - ref.max()) < 0.15 * ref.max()  # the amplitude stays near the model's
    assert x1.max() != ref.max()
    # a trial that ends at a high voltage, the next starting at once: the plays remember it
    high = np.full(1500, 3.0)
    _, s_high = robot.trial(high, DT, math.inf, s0)
    assert min(s_high.plays) > 2.0  # every play moved up
    ramp = np.linspace(2.4, 2.8, 2000)  # from below where the last trial ended: down from it, for the plays
    after, _ = robot.trial(ramp, DT, 0.0, s_high)
    fresh, _ = robot.trial(ramp, DT, 0.0, RobotState(0, s_high.plant, s0.plays))
    assert np.max(np.abs(after - fresh)) > 1e-3  # the memory holds the force up (a virgin robot loads up)
    assert np.all(after >= fresh - 1e-12)
    # at 0 V the plays keep what the clamp to [−r, r] leaves, and Γ(0) holds a small force, below friction
    plays, gamma0 = h.at_zero(s_high.plays)
    assert plays == pytest.approx(h.thresholds) and P.beta * gamma0 < P.zeta / 5


# ---------------------------------------------------------------- drift
def test_drift_schedule():
    d = Drift(mullins_k=0.1, mullins_actuation=0.05, mullins_trials=5.0)
    assert d.factors(0) == {"k": 1.0, "alpha": 1.0, "beta": 1.0}
    f5 = d.factors(5)
    assert f5["k"] == pytest.approx(1 - 0.1 * (1 - math.exp(-1)))
    assert f5["alpha"] == f5["beta"] == pytest.approx(1 + 0.05 * (1 - math.exp(-1)))
    assert d.factors(500)["k"] == pytest.approx(0.9)  # saturates
    lin = Drift(rate={"k": -0.015, "alpha": 0.02}, until=10)
    assert lin.factors(4) == pytest.approx({"k": 1 - 0.06, "alpha": 1.08})
    assert lin.factors(30) == lin.factors(10)  # stops after `until`
    assert Drift(rate={"k": -0.5}).factors(10)["k"] == 0.01  # never below 1 %
    cyc = Drift(cycle={"k": 0.04}, cycle_trials=7)
    ks = [cyc.factors(n)["k"] for n in range(15)]
    assert ks[0] == 1.0 and ks[7] == pytest.approx(1.0) and ks[14] == pytest.approx(1.0)  # a period of 7 trials
    assert max(ks) == pytest.approx(1.0 + 0.04 * math.sin(2 * math.pi * 2 / 7)) and min(ks) < 0.962  # ±4 %
    assert all(abs(b - a) < 0.04 for a, b in zip(ks, ks[1:], strict=False))  # smooth: under 4 % a trial


def test_the_cycling_robot_warms_and_cools_trial_by_trial():
    robot = load_dynamics(ROBOTS / "cycling.toml", P)
    assert [robot.mechanics(n).k / P.k for n in (0, 7)] == pytest.approx([1.0, 1.0])
    assert robot.mechanics(2).k == pytest.approx(P.k * (1 + 0.04 * math.sin(2 * math.pi * 2 / 7)))
    assert robot.mechanics(5).k < P.k and robot.mechanics(5).alpha == P.alpha  # only the stiffness moves


def test_drift_robot_plays_each_trial_with_its_parameters():
    robot = load_dynamics(ROBOTS / "drift.toml", P)
    assert robot.mechanics(3).k == pytest.approx(P.k * 0.97) and robot.mechanics(3).alpha == pytest.approx(
        P.alpha * 1.03
    )
    v = volts_of()
    state = robot.initial_state()
    for _ in range(3):
        _, state = robot.trial(v, DT, 1.0, state)
    x, _ = robot.trial(v, DT, 1.0, state)  # trial 3
    drifted = P.replace(k=P.k * 0.97, alpha=P.alpha * 1.03, beta=P.beta * 1.03)
    assert np.max(np.abs(x - VoltagePlant(drifted, DT, require_drivable=False).run(v).x)) < 1e-12


# ---------------------------------------------------------------- random variation
def test_variation_differs_between_trials_and_repeats_with_the_seed():
    def run(seed):
        robot = load_dynamics(ROBOTS / "variation.toml", P, seed=seed)
        state, out = robot.initial_state(), []
        for _ in range(3):
            x, state = robot.trial(volts_of(), DT, 1.0, state)
            out.append(x)
        return out

    a, b, c = run(3), run(3), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))  # the same seed: the same robot
    assert np.max(np.abs(a[1] - a[0])) > 1e-3 and np.max(np.abs(a[2] - a[1])) > 1e-3  # not repeating
    assert np.max(np.abs(c[0] - a[0])) > 1e-3  # another seed: other draws
    v = Variation({"k": 0.02, "alpha": 0.02})
    assert v.factors(3, 7) == v.factors(3, 7) and v.factors(3, 7) != v.factors(3, 8)
    force = Variation(disturbance_n=0.01).disturbance(3, 0, DT, 20000)
    assert np.sqrt(np.mean(force**2)) == pytest.approx(0.01, rel=0.5)


# ---------------------------------------------------------------- carried creep
def test_carried_creep_short_rest_is_not_at_rest_and_a_long_one_is():
    robot = load_dynamics(ROBOTS / "carried-creep.toml", P)
    v = volts_of(10.0)
    _, state = robot.trial(v, DT, math.inf, robot.initial_state())
    assert len(state.plant.creep) == 4  # the extra slow element
    after = {rest: robot.trial(v, DT, rest, state)[0] for rest in (0.5, 10.0, 1e5, 2e5)}
    # the slow element still holds most of its deformation 10 s later; the trial's response shows it
    assert np.max(np.abs(after[10.0] - after[1e5])) > 2e-3
    assert np.max(np.abs(after[1e5] - after[2e5])) < 1e-9  # at rest: the rest no longer matters
    assert after[0.5][0] > after[1e5][0] + 1e-3  # half a second after, it is still sliding back
    for rest, x in after.items():  # rest_displacement is where the next trial starts
        assert robot.rest_displacement(state, rest) == x[0]
    assert robot.rest_displacement(state, math.inf) == pytest.approx(after[1e5][0], abs=1e-12)
    path = robot.rest_path(state, [0.5, 10.0, 1e5])
    assert path == pytest.approx([after[0.5][0], after[10.0][0], after[1e5][0]], abs=1e-6)


def test_fourth_creep_element_from_rest_every_trial():
    robot = load_dynamics(ROBOTS / "fourth-creep.toml", P)
    v = volts_of(10.0)
    x1, s = robot.trial(v, DT, math.inf, robot.initial_state())
    x2, _ = robot.trial(v, DT, 0.0, s)
    assert np.array_equal(x1, x2)  # from rest every trial
    four = StickSlipPlant(Mechanics.of(P, [(1.0, 5.0)]), DT).run(v * v).x
    assert np.array_equal(x1, four)
    model = VoltagePlant(P, DT, require_drivable=False).run(v).x
    assert x1.max() < 0.9 * model.max()  # stiffer within the trial than the model
    assert robot.rest_displacement(s, 1.0) == 0.0


# ---------------------------------------------------------------- the amplifier
def test_amplifier_effect_is_amplifier_apply():
    v = volts_of()
    eff = AmplifierEffect(16.0, 20.0)
    out, state = eff.apply(v, DT, (0.0, 0.0))
    assert np.array_equal(out, Amplifier(16.0, 0.02).apply(v, DT))
    robot = load_dynamics(ROBOTS / "amplifier.toml", P)
    x, s = robot.trial(v, DT, math.inf, robot.initial_state())
    ref = VoltagePlant(P, DT, require_drivable=False).run(Amplifier(16.0, 0.02).apply(v, DT)).x
    assert np.array_equal(x, ref)
    # its stages carry over, decaying during the rest: back to back, the chain goes on as one
    halves = eff.apply(v[2000:], DT, eff.apply(v[:2000], DT, (0.0, 0.0))[1])[0]
    assert np.max(np.abs(np.concatenate([eff.apply(v[:2000], DT, (0.0, 0.0))[0], halves]) - out)) < 1e-12
    assert eff.rested(state, math.inf) == (0.0, 0.0)


# ---------------------------------------------------------------- loading a robot, and its errors
def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    assert isinstance(exc.value, HostILCError) and isinstance(exc.value, ValueError)
    return msg


def test_every_example_robot_loads_and_plays():
    names = {p.stem for p in ROBOTS.glob("*.toml")}
    assert names == {
        "hysteresis",
        "softening",
        "drift",
        "variation",
        "carried-creep",
        "fourth-creep",
        "amplifier",
        "cycling",
    }
    for path in sorted(ROBOTS.glob("*.toml")):
        robot = load_dynamics(path, P.replace(k=1.0), seed=2)
        assert isinstance(robot, SimRobot) and robot.params.k == P.k  # its own plant ("default"), not the given
        x, _ = robot.trial(volts_of(2.0), DT, math.inf, robot.initial_state())
        assert x.shape == (2000,) and np.all(np.isfinite(x)) and x.max() > 0.01, path.name
        assert DEAParams.from_toml(path).to_dict() == P.to_dict()  # as a plant file: the plant, [dynamics] left out


def test_load_dynamics_class_errors_name_the_item():
    with pytest.raises(DynamicsError) as exc:
        load_dynamics("no_such_module_xyz:Robot", P)
    assert "no_such_module_xyz" in one_line(exc) and "PYTHONPATH" in str(exc.value)
    with pytest.raises(DynamicsError) as exc:
        load_dynamics("host_ilc.robot.dynamics:SimRobott", P)
    assert "'SimRobott'" in one_line(exc) and "did you mean 'SimRobot'" in str(exc.value)
    with pytest.raises(DynamicsError) as exc:
        load_dynamics("host_ilc.robot.params:DEAParams", P)  # a class, not a robot
    msg = one_line(exc)
    assert "DEAParams" in msg and "initial_state" in msg and "trial" in msg
    with pytest.raises(DynamicsError) as exc:
        load_dynamics("not-a-spec", P)
    assert "not-a-spec" in one_line(exc) and "module:Class" in str(exc.value)


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ('plant = "default"\n[dynamics.hysteresis]\nwidht = 0.05\n', ["widht", "did you mean 'width'", "hysteresis"]),
        ("[dynamics.hysterisis]\nplays = 4\n", ["hysterisis", "did you mean 'hysteresis'"]),
        ('[dynamics.hysteresis]\nwidth = "a lot"\n', ["width", "'a lot'", "number"]),
        ("[dynamics.hysteresis]\nwidth = 1.5\n", ["width", "1.5"]),
        ("[dynamics.creep]\nk4 = 1.0\n", ["k4", "c4"]),
        ("[dynamics.creep]\ncarry = 1\n", ["carry", "true or false"]),
        ("[dynamics.drift]\nrate = { kk = 0.01 }\n", ["rate.kk", "did you mean 'k'"]),
        ("[dynamics.drift]\nrate = { k4 = 0.01 }\n", ["k4", "unknown parameter"]),
        ('[dynamics.variation]\nparams = ["k", "alpah"]\n', ["alpah", "did you mean 'alpha'"]),
        ("[dynamics.hysteresis]\nthresholds = [0.0, 0.5, 0.2]\n", ["thresholds", "increase"]),
        ('[dynamics]\nclass = "no_such_module_xyz:Robot"\n', ["no_such_module_xyz", "class"]),
        ("[dynamics]\nhysteresis = 3\n", ["hysteresis", "table"]),
        ("k = 3.0\n", ["no [dynamics] table"]),
    ],
)
def test_robot_file_errors_name_the_file_the_key_and_the_fix(tmp_path, text, expect):
    path = write(tmp_path, text)
    with pytest.raises(DynamicsError) as exc:
        load_dynamics(path, P)
    msg = one_line(exc)
    assert str(path) in msg
    for part in expect:
        assert part in msg, (part, msg)


def test_missing_robot_file_and_plant_keys(tmp_path):
    with pytest.raises(DynamicsError) as exc:
        load_dynamics(tmp_path / "nope.toml", P)
    assert "nope.toml" in one_line(exc) and "no such file" in str(exc.value)
    with pytest.raises(ParameterError) as exc:  # a plant key of the robot file that is wrong
        load_dynamics(write(tmp_path, 'plant = "default"\nk = -1.0\n[dynamics.creep]\ncarry = true\n'), P)
    assert "'k'" in str(exc.value) or "k = -1.0" in str(exc.value)


def test_a_robot_file_as_a_plant_file(tmp_path):
    own = write(tmp_path, "".join(f"{k} = {getattr(P, k)!r}\n" for k in ("m", "zeta", "alpha", "beta", "k1", "k2", "k3",
                "c1", "c2", "c3")) + "k = 3.0\n[dynamics.hysteresis]\nplays = 3\n", "own.toml")  # fmt: skip
    assert DEAParams.from_toml(own).k == 3.0  # the table is not the plant's
    assert load_dynamics(own, P).params.k == 3.0  # and the robot plays the file's plant
    over = write(tmp_path, 'plant = "default"\nk = 3.2\n[dynamics.drift]\nmullins_k = 0.1\n', "over.toml")
    q = DEAParams.from_toml(over)
    assert q.k == 3.2 and q.alpha == P.alpha and q.name == ""  # the preset, overridden, labelled by its file
    bare = write(tmp_path, "[dynamics.creep]\ncarry = true\n", "bare.toml")
    assert load_dynamics(bare, P.replace(k=3.1)).params.k == 3.1  # no plant: the one given
    with pytest.raises(ParameterError, match=r"bare\.toml.*no plant parameters.*plant = \"default\""):
        DEAParams.from_toml(bare)
    with pytest.raises(ParameterError, match=r"'nosuch'.*names no preset"):
        DEAParams.from_toml(write(tmp_path, 'plant = "nosuch"\n[dynamics.creep]\ncarry = true\n', "bad.toml"))
    with pytest.raises(ParameterError, match="unknown key"):  # without [dynamics], an unknown table is refused
        DEAParams.from_toml(write(tmp_path, 'plant = "default"\n[other]\nx = 1\n', "other.toml"))


# ---------------------------------------------------------------- a user's robot: docs/robots.md's example
def docs_example() -> str:
    text = (ROOT / "docs" / "robots.md").read_text(encoding="utf-8")
    block = re.search(r'```python\n("""fem_robot\.py.*?)```', text, re.S)
    assert block, "docs/robots.md lost its FemRobot example"
    return block.group(1)


def test_the_docs_user_robot_loads_by_class_and_from_a_robot_file(tmp_path, monkeypatch):
    (tmp_path / "fem_robot.py").write_text(docs_example(), encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "fem_robot", raising=False)
    robot = load_dynamics("fem_robot:FemRobot", P)
    v = volts_of(3.0)
    x, state = robot.trial(v, DT, math.inf, robot.initial_state())
    assert x[0] == 0.0 and x.max() > 0.05 and state == pytest.approx(x[-1], abs=0.01)
    assert robot.rest_displacement(state, 0.0) == state and robot.rest_displacement(state, 10.0) < 1e-6
    path = write(tmp_path, '[dynamics]\nclass = "fem_robot:FemRobot"\ntau_s = 0.2\n')
    assert load_dynamics(path, P).tau_s == 0.2  # a robot file's options go to the constructor
    bad = write(tmp_path, '[dynamics]\nclass = "fem_robot:FemRobot"\ntau = 0.2\n', "bad.toml")
    with pytest.raises(DynamicsError) as exc:
        load_dynamics(bad, P)
    assert "FemRobot" in one_line(exc) and "tau" in str(exc.value)


class NoRestRobot:
    """A robot without rest_displacement: it stays where its last trial left it."""

    def __init__(self, params, seed=0):
        pass

    def initial_state(self):
        return None

    def trial(self, volts, dt, rest_s, state):
        return np.cumsum(volts) * 1e-4, None


def test_a_robot_without_rest_displacement_stays_where_it_was_left(monkeypatch):
    monkeypatch.setitem(sys.modules, "no_rest_robot_mod", sys.modules[__name__])
    robot = load_dynamics("no_rest_robot_mod:NoRestRobot", P)
    x, state = robot.trial(np.ones(10), DT, math.inf, robot.initial_state())
    assert robot.rest_displacement(state, 100.0) == x[-1]


# ---------------------------------------------------------------- the simulated device
def device_with(robot: str | None, **options) -> SimDevice:
    url = "sim://?" + "&".join([*(f"robot={robot}" for _ in [0] if robot), *(f"{k}={v}" for k, v in options.items())])
    config, _ = parse_url(url)
    return SimDevice(config)


def arm(dev: SimDevice, codes: np.ndarray, start: float, armed: float):
    """What ARM does (without the protocol): the trial prepared at host time ``armed`` to start at ``start``."""
    dev.lut = np.asarray(codes, dtype=np.int64)
    dev.feet_events = []
    dev.trial = dev._prepare(start, armed=armed)
    return dev.trial


def test_sim_url_robot_plays_the_dynamics_and_keeps_its_state():
    spec = str(ROBOTS / "carried-creep.toml")
    codes = np.round(600 * np.sin(np.linspace(0, np.pi, 51)) ** 2).astype(int)
    own = load_dynamics(spec, P)
    truths = []
    for late in (0.0, 30.0):  # the host arms the second trial when it is ready: its load must not matter
        dev = device_with(spec)
        steps = dev.config.output_rate_hz // dev.config.knot_rate_hz
        first = arm(dev, codes, 10.0, 10.0)
        x1, s1 = own.trial(slot_volts(dev, codes), 1e-3, math.inf, own.initial_state())
        assert np.array_equal(dev.mocap.truth_at_knots, x1[::steps][: codes.size])
        first.started_sent = True
        dev._finish(first.end_host, 0)  # played to its end
        dev.boot(12.0 + late, 1)  # a reset of the UNO does not reset the robot
        dev.lab_rest(2.5)  # the host rests 2.5 s on purpose (--rest): the robot rests the gap and that, in lab time
        arm(dev, codes, 15.0 + late, 14.5 + late)
        x2, _ = own.trial(slot_volts(dev, codes), 1e-3, dev.config.gap_s + 2.5, s1)
        assert np.allclose(dev.mocap.truth_at_knots, x2[::steps][: codes.size], atol=1e-12, rtol=0)
        assert x2[0] > 0.005  # the second trial starts where the creep left it, not at rest
        truths.append(dev.mocap.truth_at_knots)
    assert np.array_equal(*truths)


def test_the_camera_films_a_pre_roll_from_arm_and_the_robot_at_rest_between_trials():
    spec = str(ROBOTS / "carried-creep.toml")
    dev = device_with(spec, mocap_noise_cm="0.001", seed="5")
    codes = np.full(126, 650)  # 5 s at 3.2 kV; the post-roll drops to 0 V, and the robot slides back resting
    arm(dev, codes, 10.0, 10.0)
    dev.trial = None  # played (what _finish leaves)
    end_run = dev._robot.free_host
    gap = dev.config.gap_s
    # between trials: the camera films on its grid in lab time, the trial's end plus the gap and the waits
    assert dev.lab_time(end_run + 99.0) == pytest.approx(end_run + gap)  # the host's clock does not matter
    dev.lab_rest(0.5)  # a settle poll, or --rest
    now = dev.lab_time(end_run + 99.0)
    assert now == pytest.approx(end_run + gap + 0.5)
    t_frame, measured, true = dev.mocap.latest_x(now)
    assert now - 1 / 120 < t_frame <= now and true == dev.rest_displacement(t_frame)
    assert measured != true and abs(measured - true) < 0.01  # the camera's noise
    assert dev.mocap.latest_x(now) == (t_frame, measured, true)  # the same frame: the same noise
    assert dev.rest_displacement(end_run) > dev.rest_displacement(end_run + 1.0) + 0.005  # it settles
    assert dev.rest_displacement(end_run - 1.0) == pytest.approx(dev._robot.x[-1000 - 1], abs=1e-4)  # in the run
    # the next trial is armed 0.4 s ahead: the stream's frames from ARM on, before the sync, show the robot resting
    rest_s = gap + 0.5
    arm(dev, codes, 14.0, 13.6)
    _n, t, x = dev.mocap.frames(20.0)
    sync = dev.mocap.sync_times[-1]
    pre = t < sync - 1e-9
    assert pre.sum() == 48  # 0.4 s at 120 Hz, on the trial's frame grid
    assert t[0] >= 13.6 and np.allclose(np.diff(t[: pre.sum() + 1]), 1 / 120)
    true_pre = dev.mocap._true[pre]
    own = load_dynamics(spec, P)
    expect = [own.rest_displacement(dev._robot.before.state, rest_s + r) for r in (t[pre] - sync)]
    assert true_pre == pytest.approx(expect, abs=1e-9)
    assert np.abs(x[pre] - true_pre).max() < 0.005 and np.any(x[pre] != true_pre)  # with the camera's noise
    assert true_pre[-1] > 0.005  # not at 0: where the creep left it
    assert dev.mocap.truth_at_knots[0] == pytest.approx(true_pre[-1], abs=1e-3)  # knot 0 goes on from there
    # the record the in-process source reads: MOCAP_PRE_ROLL_S before knot 0 on the device's timebase, the same
    # frames as the stream's where both have them
    rec = dev.mocap.record
    rec_pre = rec["t"] < 0
    assert rec_pre.sum() == round(MOCAP_PRE_ROLL_S * 120) and rec["t"][0] == pytest.approx(-MOCAP_PRE_ROLL_S)
    assert np.array_equal(rec["x"][rec_pre][-48:], x[pre]) and np.array_equal(rec["x"][rec_pre.sum() :], x[~pre])
    # a robot at rest from the start: the pre-roll shows 0, and the sync is where the trial's frames begin
    dev0 = device_with(None)
    arm(dev0, codes, 5.0, 4.75)
    _n, t0, x0 = dev0.mocap.frames(10.0)
    assert (t0 < dev0.mocap.sync_times[-1] - 1e-9).sum() == 30 and np.all(x0[:30] == 0.0)


def test_the_camera_noise_and_the_rest_do_not_depend_on_when_the_host_arms():
    """A seeded device films the same frames whatever the host's timing: the noise is drawn from (seed, trial,
    frame), the rest is lab time."""
    spec = str(ROBOTS / "carried-creep.toml")
    codes = np.full(76, 640)
    records = []
    for armed_ahead, late in ((0.05, 0.0), (0.6, 7.3)):
        dev = device_with(spec, mocap_noise_cm="0.002", seed="3")
        for n in range(2):
            start = 10.0 + 20.0 * n + late * n
            trial = arm(dev, codes, start, start - armed_ahead)
            trial.started_sent = True
            dev._finish(trial.end_host, 0)
        records.append(dev.mocap.record)
    assert all(np.array_equal(records[0][k], records[1][k]) for k in ("t", "x", "true"))
    other = device_with(spec, mocap_noise_cm="0.002", seed="4")
    arm(other, codes, 10.0, 9.9)
    assert not np.array_equal(other.mocap.record["x"], records[0]["x"])  # another seed, other noise


def test_a_trial_cut_short_leaves_the_robot_where_the_voltage_dropped():
    spec = str(ROBOTS / "carried-creep.toml")
    dev = device_with(spec)
    codes = np.full(51, 600)
    trial = arm(dev, codes, 10.0, 10.0)
    trial.started_sent = True
    dev._finish(10.5, 3)  # aborted half a second in
    own = load_dynamics(spec, P)
    v = slot_volts(dev, codes)
    v[501:] = 0.0  # the slots begun by then keep their voltage
    x, state = own.trial(v, 1e-3, math.inf, own.initial_state())
    assert dev._robot.state == state
    assert dev.rest_displacement(dev._robot.free_host + 1.0) == own.rest_displacement(state, 1.0)
    # one that never started leaves the robot as it was
    armed = arm(dev, codes, 20.0, 19.0)
    dev._finish(19.5, 3)
    assert not armed.started_sent and dev._robot.state == state


def test_sim_url_robot_option_errors():
    with pytest.raises(SimURLError, match=r"option robot='nosuch\.toml'.*no such file"):
        parse_url("sim://?robot=nosuch.toml")
    with pytest.raises(SimURLError, match=r"option robot=.*no_such_module_xyz"):
        parse_url("sim://?robot=no_such_module_xyz:Robot")
    with pytest.raises(SimURLError, match="option robot= is empty"):
        parse_url("sim://?robot=")
    with pytest.raises(SimURLError, match="did you mean 'robot'"):
        parse_url("sim://?robto=x")
    config, _ = parse_url(f"sim://?plant={ROBOTS / 'drift.toml'}")  # a robot file as the plant plays its dynamics
    assert isinstance(SimDevice(config).dynamics, SimRobot)


def test_a_trial_over_a_sim_url_with_a_robot():
    """End to end over a link: truth_at_knots is the robot's own output, and frames exist before the sync."""
    spec = ROBOTS / "hysteresis.toml"
    codes = np.round(600 * np.sin(np.linspace(0, np.pi, 26)) ** 2).astype(int)
    with Link.open(f"sim://?speed=8&robot={spec}") as dev:
        dev.upload_lut(codes)
        fit = dev.sync(seconds=0.3)
        start = dev.clock() + 0.3
        dev.arm(int(fit.host_to_device_us(start)))
        dev.wait_event("TRIAL_DONE", timeout=30)
        device = dev.port.sim.device
        _n, t, _x = device.mocap.frames(dev.clock() + 10)
        truth = device.mocap.truth_at_knots
    own = load_dynamics(spec, P)
    x, _ = own.trial(slot_volts(device, codes), 1e-3, math.inf, own.initial_state())
    assert np.array_equal(truth, x[:: device.config.output_rate_hz // device.config.knot_rate_hz][: codes.size])
    assert (t < device.mocap.sync_times[-1]).sum() >= 10


def test_robot_state_is_a_plant_state_of_the_right_size():
    robot = SimRobot(P, creep={"carry": True})
    s = robot.initial_state()
    assert s.plant == PlantState.at_rest(4) and s.trials == 0


# ---------------------------------------------------------------- simulate()
def test_simulate_with_the_model_robot_is_simulate_without_one():
    from host_ilc.learning.laws import D2Law
    from host_ilc.learning.simulate import simulate
    from host_ilc.robot.trajectory import builtin

    t, y_d = builtin("S").sample(0.02)
    law = D2Law(1e5, 0.02)
    plain = simulate(P, law, t, y_d, 4, model="voltage")
    robot = simulate(P, law, t, y_d, 4, model="voltage", robot=ModelDynamics(P), rest_s=3.0)
    assert plain.maer == robot.maer
    assert all(np.array_equal(a.y, b.y) for a, b in zip(plain.iterations, robot.iterations, strict=True))
    assert plain.iterations[2].y.max() > 0.01  # it moved
    with pytest.raises(ValueError, match="model='voltage'"):
        simulate(P, law, t, y_d, 2, robot=ModelDynamics(P))


def test_simulate_carries_the_robot_state_and_the_rest_matters():
    from host_ilc.learning.laws import D2Law
    from host_ilc.learning.simulate import simulate
    from host_ilc.robot.trajectory import builtin

    t, y_d = builtin("S").sample(0.02)
    law = D2Law(1e5, 0.02)
    robot = load_dynamics(ROBOTS / "carried-creep.toml", P)
    back_to_back = simulate(P, law, t, y_d, 3, model="voltage", robot=robot, rest_s=0.0)
    rested = simulate(P, law, t, y_d, 3, model="voltage", robot=robot, rest_s=1e4)
    for k in (0, 1):  # the same until the robot has moved (iteration 0 plays 0 V)
        assert np.array_equal(back_to_back.iterations[k].y, rested.iterations[k].y)
    assert back_to_back.iterations[1].y.max() > 0.01
    # iteration 2 goes on from where the rest after iteration 1 left the robot's creep
    assert np.max(np.abs(back_to_back.iterations[2].y - rested.iterations[2].y)) > 1e-3


def test_simulate_cli_robot_and_rest(capsys):
    from host_ilc.cli import main

    args = ["simulate", "--trajectory", "S", "--iterations", "2", "--model", "voltage", "--json"]
    assert main([*args, "--robot", str(ROBOTS / "carried-creep.toml"), "--rest", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["robot"].endswith("carried-creep.toml") and out["rest_s"] == 5.0
    assert out["floor_maer_true"] is None and len(out["maer"]) == 2
    assert main([*args, "--rest", "5"]) != 0
    assert "--rest" in capsys.readouterr().err
    assert main(["simulate", "--trajectory", "S", "--iterations", "2", "--robot", "x.toml"]) != 0
    assert "--model voltage" in capsys.readouterr().err
    assert main([*args, "--robot", "nosuch.toml"]) != 0
    assert "nosuch.toml" in capsys.readouterr().err


def test_sim_device_cli_robot_option(capsys):
    from host_ilc.cli import main

    assert main(["sim-device", "--robot", "nosuch.toml", "--duration", "0.1"]) != 0
    assert "robot='nosuch.toml'" in capsys.readouterr().err
    assert main(["sim-device", "--robot", "a.toml", "--options", "robot=b.toml", "--duration", "0.1"]) != 0
    assert "once" in capsys.readouterr().err


def test_sim_device_on_a_pty_plays_its_robot(tmp_path):
    """host-ilc sim-device --robot: the second trial's take starts where the carried creep left the robot."""
    codes = np.full(26, 650)  # 1 s at 3.2 kV
    takes = tmp_path / "takes"
    spec = str(ROBOTS / "carried-creep.toml")
    with sim_device_pty("speed=4", "--robot", spec, "--mocap-dir", str(takes), "--duration", "60") as (port, _):
        with Link.open(port) as dev:
            dev.upload_lut(codes)
            for _trial in range(2):
                fit = dev.sync(seconds=0.2)
                dev.arm(int(fit.host_to_device_us(dev.clock() + 0.3)))
                dev.wait_event("TRIAL_DONE", timeout=30)
                for _ in range(200):  # the take is written once the post-roll has been filmed
                    if (takes / f"take-{_trial + 1:04d}.csv").exists():
                        break
                    time.sleep(0.02)
    rows = [np.loadtxt(takes / f"take-{k:04d}.csv", delimiter=",", skiprows=1) for k in (1, 2)]
    for k, take in enumerate(rows):
        before = take[: int(np.argmax(take[:, 2] > 0)), 1]  # x before the sync pulse: the robot resting
        assert before.size >= 25  # the pre-roll, 0.25 s at 120 Hz at least
        if k == 0:
            assert np.all(before == 0.0)  # at rest before its first trial
        else:
            assert before.min() > 0.005  # not at 0: the first trial's creep, relaxing


@pytest.mark.parametrize("knots, reason", [(26, "COMPLETE"), (76, "HOST_SILENT")])
def test_a_late_poll_ends_the_trial_by_whichever_came_first_the_end_or_the_host_silence(knots, reason):
    """The device thread of sim:// can run late on a loaded machine.  Polled only after both the trial's end and
    the silence limit, it must report what came first: a 1 s trial (26 knots) that ended before the 2 s limit is
    COMPLETE with every knot (it used to be HOST_SILENT 'after 26 knots'); a 3 s one is HOST_SILENT at 2 s."""
    from host_ilc.device.simdevice.device import DeviceState
    from host_ilc.protocol.codec import decode
    from host_ilc.protocol.framing import FrameDecoder
    from host_ilc.protocol.spec import DoneReason

    dev = SimDevice(SimConfig(host_silence_s=2.0))
    dev.poll(0.0)
    dev.take_output()
    dev.last_host_frame = 0.0  # the ARM: the host's last frame
    trial = arm(dev, np.full(knots, 400), start=0.1, armed=0.0)
    dev.state = DeviceState.ARMED
    dev.poll(0.1)  # started
    dev.poll(5.0)  # the next poll comes late: after the end and after the silence limit
    frames = [decode(f, direction="device") for f in FrameDecoder().feed(dev.take_output())]
    done = [f for f in frames if f.name == "TRIAL_DONE"][-1]
    assert DoneReason(done["reason"]).name == reason
    if reason == "COMPLETE":
        assert done["samples"] == knots and done.device_time_us == dev.device_us(trial.end_host)
    else:
        assert done["samples"] == int(np.searchsorted(trial.knot_host, 2.0, side="right")) < knots
    assert dev.output_code == 0 and dev.feet == 0
