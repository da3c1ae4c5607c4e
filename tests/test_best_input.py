"""The best-input solver: the device's pipeline, the sensitivity Jacobian against the exact plant, the floor and
its causes (host_ilc.learning.best_input, host_ilc.robot.playback, host-ilc plan)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from host_ilc.cli.main import main
from host_ilc.device.simdevice.device import SimConfig, SimDevice
from host_ilc.lab.reach import OutOfReachError, check_reach, playback_for
from host_ilc.learning import best_input as bi
from host_ilc.learning.metrics import maer
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback
from host_ilc.robot.trajectory import y_m, y_s

P = DEAParams.preset("default")
PB = Playback()


def knots(func, duration, rate=25):
    t = np.arange(int(round(duration * rate)) + 1) / rate
    return t, func(t)


def short_m(t):
    """M's first rise and its return to 0, squeezed into 8 s: a Vmax stretch and a friction stretch."""
    return np.where(t <= 4, y_m(t * 2.5), y_m(30 + (t - 4) * 2.5))


def test_playback_is_the_simulated_devices_pipeline():
    """Playback.play gives the robot's displacement at the knots exactly as SimDevice's trial records it."""
    rng = np.random.default_rng(3)
    codes = rng.integers(300, 695, 26)
    dev = SimDevice(SimConfig())
    dev.lut = codes.astype(np.int64)
    dev.feet_events = []
    dev._prepare(0.0)
    x = PB.at_knots(PB.play(PB.plant(P), codes).x)
    assert np.array_equal(x, dev.mocap.truth_at_knots)


def test_playback_never_exceeds_the_top_code():
    pb = Playback(top_code=600)
    slots = pb.slots(np.array([0, 1000, 1023, 50]))
    assert slots.max() == 600
    assert pb.slot_volts(np.array([0.0, 2000.0])).max() == pytest.approx(600 * pb.kv_per_code)
    assert pb.codes_of(np.array([-1.0, 9.0])).tolist() == [0, 600]


@pytest.mark.parametrize("seed", [0, 1])
def test_jacobian_matches_finite_differences_of_the_exact_plant_while_it_slides(seed):
    """With the robot sliding all trial (codes well above the dead zone, no return), the sensitivity equations
    give the exact plant's derivative.  (Knots 0 and 1 also shift the instant the robot breaks free at the
    start, an event the equations do not differentiate: they are left out.)"""
    rng = np.random.default_rng(seed)
    codes = np.cumsum(rng.uniform(0, 5, 40)) + 420.0
    plant = PB.plant(P)
    run = bi.run_codes(plant, PB, codes, integer=False)
    assert not run.stuck[PB.steps :].any()
    jac = bi.jacobian(plant, PB, run)
    for col in (2, 7, 25, 39):
        up, down = codes.copy(), codes.copy()
        up[col] += 0.25
        down[col] -= 0.25
        fd = (
            PB.at_knots(bi.run_codes(plant, PB, up, False).x) - PB.at_knots(bi.run_codes(plant, PB, down, False).x)
        ) / 0.5
        assert np.max(np.abs(fd)) > 0
        np.testing.assert_allclose(jac[:, col], fd, rtol=1e-4, atol=1e-6 * np.max(np.abs(fd)) + 1e-15)


def test_jacobian_is_zero_where_the_robot_stays_stuck():
    """Below the dead zone the robot never moves: the exact plant's and the Jacobian's sensitivity are both zero."""
    codes = np.full(20, 200.0)  # 0.98 kV < v_min
    plant = PB.plant(P)
    run = bi.run_codes(plant, PB, codes, integer=False)
    assert run.stuck.all()
    assert not bi.jacobian(plant, PB, run).any()


def test_s_floor_is_set_by_the_code_step():
    """On S the real-valued optimum is almost exact; the floor comes from rounding to 10-bit codes."""
    t, y = knots(y_s, 20.0)
    res = bi.best_input(P, y, PB)
    assert res.continuous_maer < 0.05
    assert res.maer < 0.3
    assert all(s.cause == "resolution" for s in res.stretches)
    # the table is what the device plays: replaying the integer codes gives the reported displacement
    assert np.array_equal(res.x, PB.at_knots(PB.play(PB.plant(P), res.codes).x))
    assert res.codes.max() <= PB.top_code and res.codes.min() >= 0


def test_the_solver_beats_the_inverse_and_names_friction_and_vmax():
    t, y = knots(short_m, 8.0)
    inverse = bi.inverse_codes(P, PB, y)
    x_inv = PB.at_knots(PB.play(PB.plant(P), np.round(inverse).astype(int)).x)
    res = bi.best_input(P, y, PB)
    assert res.maer < maer(y, x_inv) - 0.5
    causes = {s.cause for s in res.stretches}
    assert "friction" in causes
    assert {s.cause for s in res.stretches} <= {"vmax", "friction", "trade-off", "dead-zone", "resolution"}
    last = max(res.stretches, key=lambda s: s.end_s)
    assert last.cause == "friction" and last.end_s == pytest.approx(t[-1])


def test_no_random_table_near_the_solution_does_better():
    """Local optimality on the exact plant: 40 random integer perturbations of the solution are no better."""
    t, y = knots(short_m, 8.0)
    res = bi.best_input(P, y, PB)
    plant = PB.plant(P)
    rng = np.random.default_rng(7)
    for _ in range(40):
        cand = np.clip(res.codes + rng.integers(-3, 4, res.codes.size), 0, PB.top_code)
        assert maer(y, PB.at_knots(PB.play(plant, cand).x)) >= res.maer - 1e-9


def test_an_out_of_reach_trajectory_is_refused_unless_forced():
    t, y = knots(lambda t: 1.0 * np.sin(np.pi * t / 8.0) ** 2, 8.0)  # 1 cm: the robot reaches 0.3 cm at Vmax
    res = bi.best_input(P, y, PB)
    assert res.maer > bi.OUT_OF_REACH_PERCENT
    assert max(res.stretches, key=lambda s: s.max_error_cm).cause == "vmax"
    with pytest.raises(OutOfReachError, match=r"out of reach.*--force"):
        check_reach(res, "big.csv", "default", force=False)
    check_reach(res, "big.csv", "default", force=True)


def test_playback_for_caps_at_the_plants_vmax():
    pb = playback_for(None, P.replace(v_max=3.0))
    assert pb.v_top <= 3.0 < pb.v_top + pb.kv_per_code


def test_plan_command_prints_the_floor_and_writes_the_table(tmp_path, capsys):
    csv = tmp_path / "ref.csv"
    t, y = knots(short_m, 8.0)
    csv.write_text("t,y\n" + "".join(f"{a},{b}\n" for a, b in zip(t, y, strict=True)))
    out = tmp_path / "lut.csv"
    assert main(["plan", "--trajectory", str(csv), "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    table = np.genfromtxt(out, delimiter=",", names=True)
    assert table.size == t.size
    assert maer(table["y_d_cm"], table["x_cm"]) == pytest.approx(data["floor_maer_percent"], rel=1e-6)
    assert main(["plan", "--trajectory", str(csv)]) == 0
    text = capsys.readouterr().out
    assert "predicted floor" in text and "friction on the way back" in text and "only as true as the plant" in text


def test_a_programme_cut_short_by_its_iteration_cap_is_dropped_not_waited_for(monkeypatch):
    """A degenerate step's programme can keep the dual simplex busy for minutes (seen in a model-update solve on
    a robot outside the model); past its cap (iterations, not seconds: the same on a loaded machine) it counts as
    failed: the step shrinks, the polish is skipped, and the solve still returns a valid table."""
    from host_ilc.robot.trajectory import builtin

    pb = Playback.default(P.v_max)
    _t, y_d = builtin("S").sample(1.0 / pb.knot_rate_hz)
    calls = []
    real = bi.scipy.optimize.linprog

    def counted(*args, **kwargs):
        res = real(*args, **kwargs)
        calls.append((kwargs["options"]["maxiter"], res.status))
        return res

    monkeypatch.setattr(bi.scipy.optimize, "linprog", counted)
    monkeypatch.setattr(bi, "LP_ITERATIONS_PER_KNOT", 0)  # every programme is cut at once
    capped = bi.best_input(P.replace(zeta=P.zeta * 1.01), y_d, pb)
    assert calls and all(cap == 0 and status != 0 for cap, status in calls)
    assert capped.codes.min() >= 0 and capped.codes.max() <= pb.top_code and np.isfinite(capped.maer)


def test_the_adjoint_gradient_is_the_jacobians_transpose_times_the_weight():
    """``gradient`` chains the interval sensitivities backwards; it must equal ``Jᵀ w`` formed explicitly."""
    t, y = knots(short_m, 8.0)
    plant = PB.plant(P)
    codes = bi.inverse_codes(P, PB, y)
    run = bi.run_codes(plant, PB, codes, False)
    w = np.random.default_rng(3).standard_normal(y.size)
    g = bi.gradient(plant, PB, run, w)
    ref = bi.jacobian(plant, PB, run).T @ w
    assert np.max(np.abs(g - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_the_pnorm_refinement_never_returns_a_worse_table_than_its_start():
    t, y = knots(short_m, 8.0)
    plant = PB.plant(P)
    start = bi.inverse_codes(P, PB, y)
    e0 = float(np.max(np.abs(y - PB.at_knots(bi.run_codes(plant, PB, start, False).x))))
    codes, run, e = bi.pnorm_refine(plant, PB, y, start, float(PB.top_code), evaluations=30)
    assert e <= e0
    assert e == pytest.approx(float(np.max(np.abs(y - PB.at_knots(run.x)))))  # the error it reports is its run's
    assert np.all((codes >= 0) & (codes <= PB.top_code))
    assert e < e0  # and it does descend from the model's inverse


@pytest.mark.slow
def test_on_m_the_refinement_goes_past_where_the_linearised_steps_stop():
    """The issue's case: the linearised minimax steps stop at 15.69 % on M (default robot) where an independent
    p-norm method reached 15.27 %; with the refinement the solver goes below both."""
    from host_ilc.robot.trajectory import builtin

    pb = Playback.default(P.v_max)
    _t, y_d = builtin("M").sample(1.0 / pb.knot_rate_hz)
    slp = bi.best_input(P, y_d, pb, refine_evaluations=0)
    refined = bi.best_input(P, y_d, pb)
    assert refined.maer < slp.maer - 0.3
    assert refined.maer < 15.268  # the independent optimiser
