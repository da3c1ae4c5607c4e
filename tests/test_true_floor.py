"""The floor is the true minimum and is reported on the plant it belongs to (issue 25): a table found by another
method is never below the reported floor; learn's summary, its ITN lines, ``plan --from RUN`` and ``maer.png``
name the identified plant's floor beside the nominal one; on hardware the ratio is the denoised MAER's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from host_ilc.cli.console import floor_summary
from host_ilc.cli.main import main
from host_ilc.lab import learn as learn_mod
from host_ilc.learning import best_input as bi
from host_ilc.learning.metrics import maer
from host_ilc.robot.params import DEAParams
from host_ilc.robot.playback import Playback
from host_ilc.robot.trajectory import y_m, y_s

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
P = DEAParams.preset("default")
PB = Playback()
DT = 1.0 / 25


def knots(func, duration):
    t = np.arange(int(round(duration / DT)) + 1) * DT
    return t, func(t)


def short_m(t):
    """M's first rise and its return to 0 in 8 s: a Vmax stretch and a friction stretch."""
    return np.where(t <= 4, y_m(t * 2.5), y_m(30 + (t - 4) * 2.5))


def exact_descent(plant, y, codes, evaluations, window=12):
    """Another method than best_input's: integer steepest descent on the exact pipeline alone (no Jacobian, no
    model of the plant).  Each round tries every code within ``window`` knots before the knot of the largest
    error one and two steps up and down, played exactly, and keeps the best move that lowers the largest error."""
    codes = np.asarray(codes, dtype=np.int64).copy()
    best = float(np.max(np.abs(y - PB.at_knots(PB.play(plant, codes).x))))
    used = 0
    while used < evaluations:
        worst = int(np.argmax(np.abs(y - PB.at_knots(PB.play(plant, codes).x))))
        move, score = None, best
        for j in range(max(0, worst - window), worst + 1):
            for d in (-2, -1, 1, 2):
                c = codes[j] + d
                if not 0 <= c <= PB.top_code:
                    continue
                cand = codes.copy()
                cand[j] = c
                used += 1
                e = float(np.max(np.abs(y - PB.at_knots(PB.play(plant, cand).x))))
                if e < score:
                    move, score = cand, e
        if move is None:
            break
        codes, best = move, score
    return codes, maer(y, PB.at_knots(PB.play(plant, codes).x))


@pytest.mark.parametrize(
    "case, ratio",
    [(lambda: knots(short_m, 8.0), 1.002), (lambda: knots(y_s, 12.0), 1.05)],
    ids=["short-M", "S-12s"],
)
def test_a_table_found_by_another_method_is_never_below_the_floor(case, ratio):
    """From the solver's own table and from the plant's inverse, rounded, exact integer descent finds no table
    below the floor by more than the issue's ratio; and a table it does find, given to the solver, is never
    reported below its floor (the floor is the best of every table known on the plant)."""
    _t, y = case()
    plant = PB.plant(P)
    floor = bi.best_input(P, y, PB)
    starts = [floor.codes, np.clip(np.round(bi.inverse_codes(P, PB, y)), 0, PB.top_code)]
    for start in starts:
        codes, found = exact_descent(plant, y, start, evaluations=600)
        assert floor.maer <= ratio * found, (floor.maer, found)
        known = bi.best_input(P, y, PB, candidates=[codes])
        assert known.maer <= found and known.maer <= floor.maer
        # the reported table is the one that scores it, as the device plays it
        assert known.maer == pytest.approx(maer(y, PB.at_knots(PB.play(plant, known.codes).x)), abs=1e-12)


def test_a_better_candidate_replaces_the_solve_and_a_worse_one_does_not():
    _t, y = knots(short_m, 8.0)
    full = bi.best_input(P, y, PB)
    rough = bi.best_input(P, y, PB, max_iterations=1, polish_steps=0, refine_evaluations=0)
    assert rough.maer > full.maer  # the short solve stops above the full one's table
    better = bi.best_input(P, y, PB, max_iterations=1, polish_steps=0, refine_evaluations=0, candidates=[full.codes])
    assert better.maer == pytest.approx(full.maer, abs=1e-12) and np.array_equal(better.codes, full.codes)
    zeros = bi.best_input(P, y, PB, candidates=[np.zeros_like(full.codes)])
    assert zeros.maer == full.maer and np.array_equal(zeros.codes, full.codes)
    with pytest.raises(ValueError, match="candidate table holds 3 codes"):
        bi.best_input(P, y, PB, candidates=[np.zeros(3)])


def test_the_identified_floor_is_never_above_a_table_the_run_played_as_the_model_predicts_it():
    """The law's floor on its identified plant is the best of its solve and of every table it has played, each
    scored by the model it is on (refitted parameters plus correction)."""
    from host_ilc.learning.laws.model_update import ModelUpdateLaw
    from host_ilc.learning.robustness import draw_mismatch

    _t, y_d = knots(short_m, 8.0)
    truth = PB.plant(draw_mismatch(P, 0.2, np.random.default_rng(3)))
    law = ModelUpdateLaw(P, DT, PB)
    rng = np.random.default_rng(0)
    u = law.initial_input(y_d)
    for _ in range(3):
        x = PB.at_knots(PB.play(truth, law._codes(u)).x)
        u = law.update(u, y_d - (x + 0.002 * rng.standard_normal(x.size)))
    floor = law.identified_floor()
    st = law.state
    for rec in st.records:
        played = PB.codes_of(rec.volts)
        assert floor.maer <= maer(y_d, law._predict(st.params, played, st.residual)) + 1e-12
    # and it is the model's MAER of the table it returns
    assert floor.maer == pytest.approx(maer(y_d, law._predict(st.params, floor.codes, st.residual)), abs=1e-9)


def _reference_csv(tmp_path):
    t, y_d = knots(short_m, 8.0)
    ref = tmp_path / "short-m.csv"
    ref.write_text("t,y\n" + "".join(f"{a:.2f},{b:.9f}\n" for a, b in zip(t, y_d, strict=True)))
    return ref, y_d


def test_learns_summary_names_the_plant_its_floor_is_on_and_plan_from_the_run_agrees(tmp_path, capsys):
    ref, y_d = _reference_csv(tmp_path)
    run_dir = tmp_path / "run"
    port = f"sim://?config={ROBOT}&speed=40&mocap_noise_cm=0.002"
    assert main(["learn", "--port", port, "--config", str(ROBOT), "--trajectory", str(ref), "--law", "model-update",
                 "--run-dir", str(run_dir), "--trials", "2", "--first-trial", "optimum"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    s = json.loads((run_dir / "summary.json").read_text())
    nominal = bi.best_input(P, y_d, PB).maer
    assert s["floor_source"] == "identified" and s["floor_plant"] == "identified by model-update after ITN 1"
    assert s["floor_solve"] == "full" and s["floor_identified_after_itn"] == 1
    assert s["floor_nominal_maer"] == pytest.approx(nominal) and s["floor_nominal_plant"] == "default"
    assert s["over_floor_of"] == "true"
    assert s["final_over_floor"] == pytest.approx(s["final_true_maer"] / s["floor_maer"])
    assert "over the floor on the plant identified by model-update after ITN 1" in " ".join(text.split())
    assert "the nominal plant default's floor" in " ".join(text.split())
    # each ITN line names the floor on the plant identified so far, and the trial saves it
    assert text.count("identified floor ≤ ") == 2
    assert text.count(f"(this update's solve; nominal {nominal:.3f} %)") == 2
    rows = [r for r in s["trials"] if r["status"] == "ok"]
    assert all(r.get("floor_maer") is not None for r in rows)
    # each ITN's is an upper bound of the full solve's on the plant identified after it (here the last)
    assert rows[-1]["floor_maer"] >= s["floor_maer"] - 1e-12
    # plan --from the run rebuilds the same identified plant and solves the same floor
    assert main(["plan", "--from", str(run_dir), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["floor_maer_percent"] == pytest.approx(s["floor_maer"], rel=1e-9)
    assert out["plant"] == s["floor_plant"] and out["nominal_floor_maer_percent"] == pytest.approx(nominal)
    # maer.png draws both floors, named
    from host_ilc.lab.report import RunReport

    rep = RunReport.load(run_dir)
    labels = rep.maer_figure().axes[0].get_legend_handles_labels()[1]
    assert any(lb.startswith("floor on the plant identified by model-update after ITN 1:") for lb in labels)
    assert any(lb.startswith("floor on the nominal plant default:") for lb in labels)
    assert "floor on the nominal plant default:" in rep.text()


def test_a_law_that_identifies_nothing_reports_the_nominal_floor_and_plan_from_says_what_to_do(tmp_path, capsys):
    ref, _y_d = _reference_csv(tmp_path)
    run_dir = tmp_path / "run"
    port = f"sim://?config={ROBOT}&speed=40"
    assert main(["learn", "--port", port, "--config", str(ROBOT), "--trajectory", str(ref), "--law", "norm-optimal",
                 "--run-dir", str(run_dir), "--trials", "1"]) == 0  # fmt: skip
    text = " ".join(capsys.readouterr().out.split())
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["floor_source"] == "nominal" and s["floor_plant"] == "nominal default"
    assert "over the predicted floor on the nominal default plant" in text
    assert main(["plan", "--from", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "law norm-optimal, which identifies no plant" in err and f"identify --from {run_dir}" in err


def test_on_hardware_the_ratio_is_the_denoised_maers_and_says_so():
    row = {"itn": 4, "true_maer": None, "denoised_maer": 2.0, "maer": 6.0}
    assert learn_mod._over_floor(1.6, row) == {"final_over_floor": pytest.approx(1.25), "over_floor_of": "denoised"}
    assert learn_mod._over_floor(1.6, {**row, "denoised_maer": None}) == {"final_over_floor": None,
                                                                         "over_floor_of": None}  # fmt: skip
    out = {"floor_maer": 1.6, "floor_source": "identified", "floor_plant": "identified by model-update after ITN 4",
           "floor_nominal_maer": 2.5, "floor_nominal_plant": "default", "final_over_floor": 1.25,
           "over_floor_of": "denoised"}  # fmt: skip
    (line,) = floor_summary(out)
    assert line.startswith("final / floor: 1.25× (the final denoised MAER (the error below 1 Hz) over the floor")
    assert "identified by model-update after ITN 4: 1.600 %" in line and "default's floor: 2.500 %" in line


def _draw_toml(tmp_path, seed=1):
    from host_ilc.learning.robustness import draw_mismatch

    path = tmp_path / f"draw{seed}.toml"
    path.write_text(draw_mismatch(P, 0.2, np.random.default_rng(seed)).to_toml())
    return path


def test_the_probe_trial_identifies_an_unseen_robot_before_itn_0_and_resumes(tmp_path, capsys):
    """On a ±20 % robot the plant file does not describe, ITN 0 after the probe is far closer to the robot's
    floor than the plant file's best table played as it is; the probe is saved and a resumed run replays it."""
    truth = _draw_toml(tmp_path)
    port = f"sim://?config={ROBOT}&speed=100&mocap_noise_cm=0.002&plant={truth}"
    base = ["learn", "--port", port, "--config", str(ROBOT), "--trajectory", "S"]
    y_d = knots(y_s, 20.0)[1]
    true0 = {}
    for choice in ("optimum", "probe"):
        run_dir = tmp_path / choice
        assert main([*base, "--run-dir", str(run_dir), "--trials", "1", "--first-trial", choice]) == 0
        s = json.loads((run_dir / "summary.json").read_text())
        true0[choice] = s["trials"][0]["true_maer"]
        assert (run_dir / "probe").is_dir() == (choice == "probe")
    text = capsys.readouterr().out
    assert "probe trial recorded (20 s: sweep, 6 s at 0 V, feet off; in the run's probe/)" in text
    assert "ITN 0 plays the best table on the estimate" in text and "the robot is not the plant file" in text
    # on S the floor is a code step (0.04 %); the plant file's table misses this robot by tens of percent
    floor = bi.best_input(DEAParams.from_toml(truth), y_d, PB).maer
    assert true0["optimum"] > 10 and true0["probe"] < 0.1 * true0["optimum"], (true0, floor)
    # resumed: the probe is applied again before the replay (the saved ITN 0 input must match), then ITN 1 plays
    run_dir = tmp_path / "probe"
    assert main(["learn", "--resume", "--run-dir", str(run_dir), "--trials", "2"]) == 0
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["final_itn"] == 1 and s["first_trial"] == "probe"
    capsys.readouterr()
    assert main(["plan", "--from", str(run_dir), "--json"]) == 0  # the replay applies the probe too
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["floor_maer_percent"] == pytest.approx(
        s["floor_maer"], rel=1e-9
    )
    # a run whose probe went missing cannot be replayed, and says which file
    import shutil

    shutil.rmtree(run_dir / "probe")
    assert main(["learn", "--resume", "--run-dir", str(run_dir), "--trials", "3"]) == 2
    assert f"{run_dir}/probe is missing" in capsys.readouterr().err


def test_first_trial_auto_probes_only_for_model_update_on_a_preset(tmp_path, capsys):
    from host_ilc.lab.learn import first_trial_for as first_trial

    assert first_trial(None, "model-update", None) == "probe"
    assert first_trial("auto", "model-update", "paper-table1") == "probe"
    assert first_trial(None, "model-update", "identified.toml") == "optimum"
    assert first_trial(None, "norm-optimal", None) == "zero"  # no first input of its own: 0 V, as the paper starts
    assert first_trial(None, "adaptive", None) == "optimum"
    assert first_trial("optimum", "model-update", None) == "optimum"
    ref, _y_d = _reference_csv(tmp_path)
    args = ["learn", "--port", f"sim://?config={ROBOT}&speed=40", "--config", str(ROBOT), "--trajectory", str(ref),
            "--run-dir", str(tmp_path / "r"), "--law", "norm-optimal", "--first-trial", "probe"]  # fmt: skip
    assert main(args) == 2
    assert "--first-trial probe identifies the robot for the model-update law" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
