"""Paths a user draws, walked by the pursuit on the planar robot: progress along the path (crossings, exact
hairpins, closed loops, spirals), the end test, and the bounds on a path.

The robot here is the planar model with its default imperfections (a slipping foot, a heading bias, yaw as it
travels, direction-dependent floor drag) while the pursuit predicts with the ideal step model: the robot is not
the pursuit's model.  No device: one cycle is the planar model integrated over a level's stroke."""

from __future__ import annotations

import math
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from host_ilc.lab.crawl import END_TOLERANCE, LEVEL_FRACTIONS, Level, feet_events, progress, walked_to_end
from host_ilc.lab.paths import FloorPath, PathError, _dense
from host_ilc.lab.paths import load as load_path
from host_ilc.learning.stepping import StepModel, choose
from host_ilc.robot import gait as gaits
from host_ilc.robot.planar import PlanarParams, integrate, masks_at

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "robot.toml"
S = 0.1  # the longest stroke, cm
N = 151  # knots of a level


def levels() -> list[Level]:
    t = np.linspace(0.0, 1.0, N)
    out = []
    for f in LEVEL_FRACTIONS:
        x = f * S * np.sin(np.pi * t) ** 2
        out.append(Level(np.zeros(N, dtype=np.int64), x, N // 2, f * S))
    return out


GAITS = {n: g for n, g in gaits.library().items() if n.startswith("heading-")}
HEADS = {n: g.heading_deg for n, g in GAITS.items()}


def walk(path: FloorPath, params: PlanarParams | None = None, heading0: float = 0.0, max_cycles: int | None = None):
    """Walk ``path`` from its start; returns the true centres (cycles + 1, 2), the progress after each cycle
    and whether the end test passed."""
    params = params or PlanarParams()
    lv = levels()
    strokes = [v.stroke for v in lv]
    pose = (float(path.points[0, 0]), float(path.points[0, 1]), heading0)
    sigma, centres, sigmas = 0.0, [pose[:2]], []
    for _ in range(max_cycles or int(3 * path.length / S) + 20):
        xy = np.array(pose[:2])
        ch = choose(path, xy, pose[2], sigma, HEADS, strokes, StepModel(), np.zeros(0), np.zeros(0))
        level = lv[ch.step.level]
        masks = masks_at(N, feet_events(ch.step, level, GAITS), 1.0)
        pose = integrate(level.x, masks, params, pose).final
        sigma, _e = progress(path, pose[:2], sigma, xy, ch.sigma, S)
        centres.append(pose[:2])
        sigmas.append(sigma)
        if walked_to_end(path, sigma, S):
            return np.array(centres), np.array(sigmas), True
    return np.array(centres), np.array(sigmas), False


def coverage(path: FloorPath, centres: np.ndarray) -> float:
    """The farthest any point of the path is from the robot's walked track (cm), but for its last half stroke
    (where a run ends: :data:`~host_ilc.lab.crawl.END_TOLERANCE`)."""
    track = FloorPath("walked", _dense(centres, 0.005))
    upto = path.points[path.s < path.length - END_TOLERANCE * S]
    return max(abs(track.project(p, 0.0, math.inf)[1]) for p in upto[::5])


def figure8(a: float = 0.6) -> FloorPath:
    """A lemniscate of Gerono: out along +x into the right lobe, through the crossing at the start, round the
    left lobe and back to the start."""
    t = np.linspace(0.0, 2 * math.pi, 801)
    return FloorPath("8", _dense(np.stack([a * np.sin(t), a * np.sin(t) * np.cos(t)], -1)))


def closed_loop(r: float = 0.6) -> FloorPath:
    t = np.linspace(0.0, 2 * math.pi, 601)
    return FloorPath("O", _dense(np.stack([r * np.sin(t), r * (1 - np.cos(t))], -1)))


def spiral() -> FloorPath:
    th = np.linspace(0.0, 3 * math.pi, 901)
    r = 0.4 + 0.06 * th
    pts = np.stack([r * np.cos(th), r * np.sin(th)], -1)
    return FloorPath("spiral", _dense(pts - pts[0]))


def near_hairpin(off: float):
    """Out 0.6 cm, across by ``off`` and back: the two legs closer than the pursuit can aim (the reviewer's case:
    10 µm to 0.1 mm apart used to stall at the tip)."""

    def make() -> FloorPath:
        return FloorPath(f"pin-{off:g}", _dense(np.array([[0.0, 0.0], [0.6, 0.0], [0.6, off], [0.0, off]])))

    make.__name__ = f"near_hairpin_{off:g}"
    return make


def hairpin(tmp_path) -> FloorPath:
    f = tmp_path / "hairpin.csv"
    f.write_text("x,y\n0,0\n0.6,0\n0,0\n")
    return load_path(str(f))


@pytest.mark.parametrize(
    "make",
    [figure8, closed_loop, spiral, "hairpin", *(near_hairpin(o) for o in (1e-5, 1e-3, 1e-2, 0.03))],
    ids=["figure-8", "loop", "spiral", "hairpin", "hairpin-1e-5", "hairpin-1e-3", "hairpin-1e-2", "hairpin-0.03"],
)
def test_a_path_with_crossings_reversals_or_a_closed_end_is_walked_end_to_end(make, tmp_path):
    path = hairpin(tmp_path) if make == "hairpin" else make()
    centres, sigmas, done = walk(path)
    assert done, f"stopped at {sigmas[-1]:.3f} of {path.length:.3f} cm"
    # progress only moves on by what a step can make (no jump across a crossing or a hairpin's other leg)
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], sigmas]))) <= 1.6 * S)
    # every part of the path was walked: none of it is farther than a third of a stroke from the track, but a
    # hairpin's tip, which like the end is walked to within half a stroke (the legs are one place there)
    assert coverage(path, centres) < (END_TOLERANCE * S if "pin" in path.name else S / 3)
    # and it got there without dithering: no more cycles than the length in strokes allows with the shorter
    # levels near the turns (the hairpin dithered for 80 cycles at the turn)
    assert sigmas.size < 2.5 * path.length / S + 10


def test_the_end_test_is_progress_not_distance_to_the_end_point():
    path = figure8()
    half = path.length / 2  # the crossing: the end point is right here
    assert np.hypot(*(path.at(half) - path.points[-1])) < 1e-9
    assert not walked_to_end(path, half, S)
    assert walked_to_end(path, path.length - 0.4 * S, S)
    # progress from the crossing stays on the stretch the robot came along, not the path's end or start
    before = path.at(half - 0.5 * S)
    s, _e = progress(path, path.at(half), half - 0.5 * S, before, half, S)
    assert s == pytest.approx(half, abs=1e-6)


def test_an_exact_reversal_is_decided_by_the_progress_expected():
    line = FloorPath("pin", _dense(np.array([[0.0, 0.0], [0.6, 0.0], [0.0, 0.0]])))
    tip = 0.6
    # from the tip, a step back lands where both legs are: the progress aimed for (the return leg) decides
    s, _ = progress(line, [0.5, 0.0], tip, [0.6, 0.0], tip + S, S)
    assert s == pytest.approx(0.7, abs=1e-9)
    s, _ = progress(line, [0.5, 0.0], tip, [0.6, 0.0], tip - S, S)
    assert s == pytest.approx(0.5, abs=1e-9)
    # but before the tip it cannot claim the other leg: 0.05 cm of motion cannot make 0.15 cm of progress
    s, _ = progress(line, [0.5, 0.0], 0.55, [0.55, 0.0], 0.7, S)
    assert s == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("heading0_deg", [0.0, 20.0, -35.0])
def test_the_pursuit_walks_a_path_from_any_start_heading(heading0_deg, tmp_path):
    """The robot cannot turn in place (no gait yaws it; its yaw is a drift, always the same way), so a run
    starts with the heading the last one left it with; the pursuit steers in the measured heading."""
    path = load_path("C", 8 * S)
    centres, _s, done = walk(path, heading0=math.radians(heading0_deg))
    assert done
    assert coverage(path, centres) < S / 3


# ------------------------------------------------------------------------------------------------- bounds
def test_a_path_too_long_or_with_too_many_points_is_refused_with_the_way_to_raise_the_limit(tmp_path):
    f = tmp_path / "far.csv"
    f.write_text("x,y\n0,0\n1000000,0\n")
    tracemalloc.start()
    try:
        with pytest.raises(PathError, match=r"far.csv is 1e\+06 cm long.*--max-length CM"):
            load_path(str(f))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10e6  # refused before it is densified (it would be 5e7 points, 0.8 GB)
    f.write_text("x,y\n0,0\n1500,0\n")
    with pytest.raises(PathError, match=r"is 1500 cm long; crawl walks at most 1000 cm"):
        load_path(str(f))
    assert load_path(str(f), max_length_cm=2000).length == pytest.approx(1500)  # raised: walked as asked
    with pytest.raises(PathError, match=r"--path C at --size 500 is 2356.19 cm long"):
        load_path("C", 500.0)
    many = tmp_path / "many.csv"
    many.write_text("x,y\n" + "".join(f"{i * 1e-4},0\n" for i in range(200)))
    with pytest.raises(PathError, match=r"many.csv: 200 points; crawl reads at most 100 .*--max-points N"):
        load_path(str(many), max_points=100)
    assert load_path(str(many), max_points=200).points.shape[0] >= 2


def test_progress_on_a_long_path_looks_only_at_the_window_around_it():
    """The work per cycle does not grow with the path: a 100 m path and a 1 m one give the same answers and touch
    the same number of segments near the robot."""
    short = FloorPath("1m", _dense(np.array([[0.0, 0.0], [100.0, 0.0]])))
    long = FloorPath("100m", _dense(np.array([[0.0, 0.0], [10000.0, 0.0]])))
    for sigma in (0.0, 37.3, 99.9):
        xy = short.at(sigma) + [0.03, 0.004]
        a = short.follow(xy, sigma, 0.03, sigma + S, 0.0, 0.25 * S, 1e-6)
        b = long.follow(xy, sigma, 0.03, sigma + S, 0.0, 0.25 * S, 1e-6)
        assert a[0] == pytest.approx(b[0], abs=1e-9) and a[1] == pytest.approx(b[1], abs=1e-9)
    window = long._segments(5000.0 - 0.5, 5000.0 + 0.5)
    assert window.stop - window.start <= 1.0 / 0.02 + 2


def test_crawl_refuses_a_path_beyond_its_bound_before_it_learns_or_creates_anything(tmp_path):
    f = tmp_path / "far.csv"
    f.write_text("x,y\n0,0\n1000000,0\n")
    port = f"sim://?config={CONFIG}&speed=50"
    args = ["--port", port, "--config", str(CONFIG), "--path", str(f), "--run-dir", str(tmp_path / "c")]
    out = subprocess.run([sys.executable, "-m", "host_ilc", "crawl", *args], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert f"{f} is 1e+06 cm long; crawl walks at most 1000 cm" in out.stderr
    assert "--max-length CM" in out.stderr
    assert not (tmp_path / "c").exists()
    # and --resume does not take it (the path is the crawl's own)
    out = subprocess.run([sys.executable, "-m", "host_ilc", "crawl", "--resume", "--run-dir", str(tmp_path / "c"),
                          "--max-length", "5"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode != 0 and "drop --max-length" in out.stderr


def test_a_cycle_is_armed_on_the_pings_it_has_unless_they_are_stale_or_the_device_rebooted():
    """Between cycles the clock is pinged only when its latest ping is older than PING_MAX_AGE_S (the ping's round
    trip and pacing were 10 ms of every gap), after a reboot, or with fewer than 3 points."""
    import time

    from host_ilc.device.link import PingSample
    from host_ilc.lab.crawl import PING_MAX_AGE_S
    from host_ilc.lab.trial import TrialClock

    class Link:
        resets = 0
        pings = 0

        def ping(self):
            self.pings += 1
            now = time.monotonic()
            return PingSample(now - 1e-4, int(now * 1e6) % (1 << 32), now)

    link, clock = Link(), TrialClock()
    clock.keep_fresh(link, PING_MAX_AGE_S)
    assert link.pings == 3  # a new clock needs 3 points
    clock.keep_fresh(link, PING_MAX_AGE_S)
    assert link.pings == 3  # fresh: armed on what it has
    clock.last_ping_s -= 2 * PING_MAX_AGE_S
    clock.keep_fresh(link, PING_MAX_AGE_S)
    assert link.pings == 4  # stale: one more
    link.resets = 1
    clock.keep_fresh(link, PING_MAX_AGE_S)
    assert link.pings == 7 and clock.resets_seen == 1  # rebooted: the sync starts again


def test_the_step_model_learns_a_floor_that_drags_along_one_axis_and_predicts_it_at_a_new_heading():
    """Body-frame factors alone cannot hold a drag along the floor's y once the body has turned (the crawl's
    runs start at different headings); the floor map can.  Checked on cycles at headings 0-90 deg, predicted at
    150-200 deg."""
    from host_ilc.learning.stepping import Step, ideal_step

    heads = {"a": 0.0, "b": 90.0, "c": 180.0, "d": 270.0}
    true_f = {"a": 0.8, "b": 0.95 * complex(math.cos(0.05), math.sin(0.05)), "c": 1.0, "d": 0.9}
    drag = (0.0, 0.25)  # the floor keeps 75 % of every step's y

    def moved(step, theta):
        z = S * (step.lam * true_f[step.a] * ideal_step(heads[step.a])
                 + (1 - step.lam) * true_f[step.b] * ideal_step(heads[step.b]))  # fmt: skip
        z *= complex(math.cos(theta), math.sin(theta))
        return [z.real * (1 - drag[0]), z.imag * (1 - drag[1])]

    rng = np.random.default_rng(3)
    names = list(heads)

    def cycles(lo_deg, hi_deg, n):
        out = []
        for _ in range(n):
            a = names[rng.integers(4)]
            b = names[(names.index(a) + 1) % 4]
            st = Step(a, b, float(rng.random()), 0)
            th = math.radians(rng.uniform(lo_deg, hi_deg))
            out.append({"step": st.to_dict(), "stroke_cm": S, "heading_before": th, "moved": moved(st, th)})
        return out

    train, test = cycles(0, 90, 120), cycles(150, 200, 40)

    def error(model):
        e = []
        for c in test:
            st = Step(**c["step"])
            z = model.body_step(st, heads, S) * complex(math.cos(c["heading_before"]), math.sin(c["heading_before"]))
            z = complex(model.on_floor(z))
            e.append(abs(z - complex(*c["moved"])))
        return float(np.mean(e))

    with_floor = StepModel.refit(train, heads)
    without = StepModel.refit(train, heads, rounds=0)
    assert with_floor.floor[3] / with_floor.floor[0] == pytest.approx(0.75, rel=0.02)
    assert error(with_floor) < 0.02 * S
    assert error(without) > 3 * error(with_floor)
    assert StepModel.from_dict(with_floor.to_dict()) == with_floor
