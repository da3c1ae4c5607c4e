"""System identification: excitation, the fit, its uncertainty and errors, and host-ilc identify end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from host_ilc.cli import main
from host_ilc.lab import excitation
from host_ilc.lab.excitation import ExcitationError
from host_ilc.learning.identify import (
    DEFAULT_FREE,
    IdentificationError,
    Record,
    fit,
    fit_percent,
    model_output,
    parse_free,
)
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
TRUTH = DEAParams.preset("default")


def recorded(spec: str, params=TRUTH, noise=0.0, seed=0, duration=None, amplitude=0.36, frames_hz=120.0):
    """What a device would record: the knots linearly interpolated at 1 kHz into the plant, filmed at 120 Hz."""
    exc = excitation.make(spec, 0.04, duration, amplitude_kv=amplitude)
    t_out = np.arange(0, exc.t[-1] + 1e-9, 0.001)
    x = VoltagePlant(params, 0.001, require_drivable=False).run(np.interp(t_out, exc.t, exc.volts)).x
    t_frames = np.arange(0, exc.t[-1] + 1e-9, 1 / frames_hz)
    y = np.interp(t_frames, t_out, x) + noise * np.random.default_rng(seed).standard_normal(t_frames.size)
    return Record(t_frames, exc.volts, y, spec, t_volts=exc.t)


# ---------------------------------------------------------------- fit %
def test_fit_percent_is_matlabs_compare():
    y = np.array([0.0, 1.0, 2.0])
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full(3, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, np.array([0.0, 1.0, 1.0])) == pytest.approx(100 * (1 - 1 / math.sqrt(2)))
    with pytest.raises(IdentificationError, match="constant"):
        fit_percent(np.ones(4), np.ones(4))


# ---------------------------------------------------------------- excitation
def test_sweep_is_the_papers():
    exc = excitation.make("sweep", 0.001, 30.0)
    assert exc.volts.max() == pytest.approx(3.36, abs=1e-4) and exc.volts.min() == pytest.approx(2.64, abs=1e-4)
    up = np.flatnonzero((exc.volts[:-1] < 3.0) & (exc.volts[1:] >= 3.0))  # upward crossings: one per period
    periods = np.diff(exc.t[up])
    mid = (exc.t[up][1:] + exc.t[up][:-1]) / 2
    assert 1 / periods == pytest.approx(0.2 + (1.0 - 0.2) * mid / 30.0, rel=0.03)  # linear from 0.2 to 1 Hz
    assert np.all(np.diff(periods) < 0) and 1 / periods[-1] > 0.9


def test_triangle_and_sine_and_vmax():
    tri = excitation.make("triangle", 0.01, 4.0)
    slopes = np.unique(np.round(np.diff(tri.volts) / 0.01, 6))
    assert set(np.abs(slopes[np.abs(slopes) > 0.1]).round(2)) == {round(4 * 0.36 * 0.5, 2)}  # ±4·A·f kV/s
    with pytest.raises(ExcitationError, match=r"above Vmax = 3.4 kV"):
        excitation.make("sine", 0.04, 5.0, v_max=3.4, offset_kv=3.2)


@pytest.mark.parametrize(
    "text, match",
    [("time,volts\n0,1\n", "header must be 't,v'"), ("t,v\n0,1\n1,abc\n", r"line 3: '1,abc' is not two numbers"),
     ("t,v\n0,1\n1,2\n1,3\n", "line 4: time 1 s does not increase"), ("t,v\n0,1\n", "at least two lines")],
)  # fmt: skip
def test_excitation_csv_errors_name_the_line(tmp_path, text, match):
    path = tmp_path / "signal.csv"
    path.write_text(text)
    with pytest.raises(ExcitationError, match=match):
        excitation.make(str(path), 0.04)


def test_excitation_csv_is_interpolated_onto_the_grid(tmp_path):
    path = tmp_path / "signal.csv"
    path.write_text("t,v\n0,2.0\n2,3.0\n4,2.0\n")
    exc = excitation.make(str(path), 0.5)
    assert exc.volts == pytest.approx([2.0, 2.25, 2.5, 2.75, 3.0, 2.75, 2.5, 2.25, 2.0])


# ---------------------------------------------------------------- bad data
@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda r: Record(r.t[:30], r.volts[:2], r.y[:30], "short", r.t_volts[:2]), "too short"),
        (lambda r: Record(r.t, r.volts, np.where(np.arange(r.y.size) == 500, np.nan, r.y), "nan", r.t_volts),
         r"displacement is not finite at t = 4.167 s"),
        (lambda r: Record(r.t, np.minimum(r.volts + 1.0, 3.4), r.y, "sat", r.t_volts), "saturated at Vmax"),
        (lambda r: Record(r.t, r.volts, np.zeros_like(r.y), "flat", r.t_volts), "never changes"),
        (lambda r: Record(r.t, r.volts, r.y[:-1], "len", r.t_volts), "differ in length"),
    ],
)  # fmt: skip
def test_bad_records_are_refused_with_a_reason(edit, match):
    rec = edit(recorded("sine", duration=10.0))
    with pytest.raises(IdentificationError, match=match):
        fit([rec], TRUTH, starts=1)


def test_free_parameters_are_checked():
    assert parse_free(None) == DEFAULT_FREE
    with pytest.raises(IdentificationError, match="named twice"):
        parse_free("alpha,alpha")
    with pytest.raises(IdentificationError, match="unknown parameter 'kappa'"):
        parse_free("k,kappa")
    with pytest.raises(IdentificationError, match="common scale cannot be identified"):
        parse_free("m,zeta,k,alpha,beta,k1,c1,k2,c2,k3,c3")


def test_saturation_is_judged_at_the_devices_own_ceiling():
    rec = recorded("sine", duration=10.0)
    top = 695 * 5.0 / 1023  # the example's Vmax code: 3.397 kV, below the plant's 3.4
    pinned = Record(rec.t, np.full_like(rec.volts, top), rec.y, "pinned", rec.t_volts)
    fit([pinned], TRUTH, ("alpha",), starts=1)  # against the plant's 3.4 kV alone it looks unsaturated
    with pytest.raises(IdentificationError, match="saturated at Vmax = 3.39687 kV"):
        fit([pinned], TRUTH, ("alpha",), starts=1, v_max=top)


def test_empty_and_too_short_signals_are_refused():
    with pytest.raises(IdentificationError, match="too short"):
        fit([Record(np.empty(0), np.array([3.0, 3.0]), np.empty(0), "empty", np.array([0.0, 1.0]))], TRUTH)
    with pytest.raises(ExcitationError, match="too short"):
        excitation.make("sine", 0.04, 0.01)


def test_a_weak_excitation_is_reported_as_such():
    weak = recorded("sine", amplitude=0.02, noise=0.005, duration=10.0)
    with pytest.raises(IdentificationError, match=r"too weak to identify .*k2.*leave .* out of --free"):
        fit([weak], TRUTH, ("zeta", "alpha", "beta", "k2", "c2"), starts=1)


# ---------------------------------------------------------------- the fit
def test_fit_recovers_the_parameters_from_a_perturbed_start():
    est = [recorded("sweep")]
    val = [recorded("sine"), recorded("triangle")]
    start = TRUTH.replace(zeta=TRUTH.zeta * 1.25, alpha=TRUTH.alpha * 0.8, beta=TRUTH.beta * 1.2, k2=TRUTH.k2 * 0.75,
                          c2=TRUTH.c2 * 1.3)  # fmt: skip
    res = fit(est, start, DEFAULT_FREE, validation=val, starts=2)
    for k in DEFAULT_FREE:
        assert getattr(res.params, k) == pytest.approx(getattr(TRUTH, k), rel=0.02), k
        assert res.rel_std[k] < 0.01  # noise-free: tightly determined
    assert min(res.fit_validation.values()) > 99.0 and min(res.fit_estimation.values()) > 99.0
    assert res.params.time_constants()[0] < res.params.time_constants()[1] < res.params.time_constants()[2]
    assert res.params.k == TRUTH.k and res.params.m == TRUTH.m  # fixed ones stay


def test_a_free_creep_element_that_crosses_a_fixed_one_is_reported_under_its_new_label():
    # element 1 starts at τ = 0.32 s, just below element 2's fixed 0.333 s; the data's element 1 is faster (12 ms)
    # or, if the fit moves it past element 2, the relabelling must carry its name and its 1σ along
    start = TRUTH.replace(k1=6.0, c1=1.9)
    res = fit([recorded("sweep", noise=0.002)], start, ("k1", "c1"), starts=1)
    tau = res.params.time_constants()
    assert tau[0] < tau[1] < tau[2]
    fixed = (start.k2, start.c2)
    pairs = {h: (getattr(res.params, f"k{h}"), getattr(res.params, f"c{h}")) for h in (1, 2, 3)}
    where_fixed = [h for h, pair in pairs.items() if pair == pytest.approx(fixed, rel=1e-6)]
    assert len(where_fixed) == 1  # the fixed element survived intact under one label
    assert set(res.free) == {"k1", "c1", "k2", "c2"} - {f"k{where_fixed[0]}", f"c{where_fixed[0]}"}
    assert set(res.rel_std) == set(res.free)


def test_uncertainty_shrinks_with_more_data():
    one = fit([recorded("sweep", noise=0.005, seed=1)], TRUTH, DEFAULT_FREE, starts=1)
    three = fit([recorded("sweep", noise=0.005, seed=s) for s in (1, 2, 3)], TRUTH, DEFAULT_FREE, starts=1)
    for k in DEFAULT_FREE:
        assert three.rel_std[k] < 0.75 * one.rel_std[k]  # ~1/√3


def test_model_output_matches_the_plant_it_simulates():
    rec = recorded("sine", duration=6.0)
    assert model_output(TRUTH, rec, sim_dt=0.001) == pytest.approx(rec.y, abs=2e-5)


# ---------------------------------------------------------------- host-ilc identify
@pytest.mark.slow
def test_identify_on_the_simulated_device_writes_a_plant_every_command_accepts(tmp_path, capsys):
    run = tmp_path / "id"
    out = tmp_path / "mine.toml"
    url = f"sim://?config={ROBOT}&speed=40&mocap_noise_cm=0.002&seed=2"
    rc = main(["identify", "--port", url, "--config", str(ROBOT), "--run-dir", str(run), "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert min(summary["fit_validation_percent"].values()) > 90
    for k in DEFAULT_FREE:
        assert summary["params"][k] == pytest.approx(getattr(TRUTH, k), rel=0.1), k
    meta = json.loads((run / "run.json").read_text())
    assert (
        meta["kind"] == "identify" and [s["role"] for s in meta["signals"]] == ["estimation"] * 3 + ["validation"] * 2
    )
    assert Path(summary["figure"]).read_bytes()[:4] == b"\x89PNG"
    mine = DEAParams.from_toml(out)
    mine.check_voltage_drive()
    assert main(["simulate", "--trajectory", "S", "--iterations", "2", "--plant", str(out), "--model", "voltage"]) == 0
    assert main(["analyze", "--trajectory", "S", "--plant", str(out)]) == 0
    capsys.readouterr()
    # offline, from the recorded run: the same data gives the same plant
    again = tmp_path / "again.toml"
    assert main(["identify", "--from", str(run), "--out", str(again), "--no-plot", "--json"]) == 0
    offline = json.loads(capsys.readouterr().out)
    for k in DEFAULT_FREE:
        assert offline["params"][k] == pytest.approx(summary["params"][k], rel=1e-6)
    # --from starts from the run's own plant.toml (its fixed k and m), not the default
    (run / "plant.toml").write_text(TRUTH.replace(k=3.8, m=0.13).to_toml())
    assert main(["identify", "--from", str(run), "--out", str(again), "--no-plot", "--json"]) == 0
    own = json.loads(capsys.readouterr().out)
    assert own["params"]["k"] == 3.8 and own["params"]["m"] == 0.13


def test_identify_from_a_learn_run_and_errors(tmp_path, capsys):
    run = tmp_path / "learn"
    url = f"sim://?config={ROBOT}&speed=40"
    assert main(["learn", "--law", "norm-optimal", "--port", url, "--config", str(ROBOT), "--trajectory", "S", "--trials", "4",
                 "--run-dir", str(run)]) == 0  # fmt: skip
    capsys.readouterr()
    rc = main(["identify", "--from", str(run), "--free", "alpha,beta", "--no-plot", "--json"])
    err = capsys.readouterr()
    assert rc == 0, err.err
    assert "trials 1, 2 for estimation, 3 for validation (trial 0 played no voltage)" in err.err
    assert main(["identify", "--from", str(tmp_path)]) == 2
    assert "not a host-ilc run directory" in capsys.readouterr().err
    assert main(["identify", "--port", url]) == 2
    assert "--config" in capsys.readouterr().err
    # a validation signal longer than the table is refused before anything plays or is stored
    rc = main(["identify", "--port", url, "--config", str(ROBOT), "--validation-duration", "60",
               "--run-dir", str(tmp_path / "never")])  # fmt: skip
    assert rc == 2 and "--validation-duration 40.9 at most" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
    # damaged frames name the file
    frames = next((run / "trials").glob("0003")) / "aligned_frames.csv"
    frames.write_text("t_s,y\n0,0\n")
    assert main(["identify", "--from", str(run), "--free", "alpha,beta", "--no-plot"]) == 2
    assert "aligned_frames.csv: columns t_s,x_cm expected" in capsys.readouterr().err


def test_a_free_element_whose_truth_lies_past_a_fixed_one_is_relabelled_to_reach_it():
    """The fit must carry a free creep element across a fixed one: the data's slow element (τ 0.33 s) is
    reached only from a start below the fixed element (τ 0.03 s), so the result is correct only if the
    elements are relabelled by time constant (the mutant without the relabelling cannot get there)."""
    truth = TRUTH.replace(k1=34.64, c1=1.04)  # elements at 0.03 s, 0.33 s, 300 s
    start = truth.replace(k1=15.2, c1=0.38, k2=34.64, c2=1.04)  # free element 1 at 0.025 s, fixed one at 0.03 s
    res = fit([recorded("sweep", params=truth)], start, ("k1", "c1"), starts=1)
    assert res.free == ("k2", "c2")  # the free element now carries label 2, with its 1σ
    assert (res.params.k1, res.params.c1) == pytest.approx((truth.k1, truth.c1), rel=1e-6)  # the fixed one
    assert (res.params.k2, res.params.c2) == pytest.approx((truth.k2, truth.c2), rel=0.02)
    tau = res.params.time_constants()
    assert tau[0] < tau[1] < tau[2]
    assert res.fit_estimation["sweep"] > 99.5
