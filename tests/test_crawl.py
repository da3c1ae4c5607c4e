"""Crawling: the planar model's geometry, the simulated device's pose, the pursuit, and ``host-ilc crawl``."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import sim_device_pty
from host_ilc.lab.paths import FloorPath, PathError
from host_ilc.lab.paths import load as load_path
from host_ilc.learning.stepping import Step, StepModel, choose, ideal_step, update_offsets
from host_ilc.robot import gait as gaits
from host_ilc.robot.planar import PlanarParams, heading_gait, integrate, masks_at, step_vector

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "robot.toml"
S = 0.1  # stroke, cm


def cycle(n: int = 601, stroke: float = S):
    t = np.linspace(0.0, 6.0, n)
    return t, stroke * np.sin(np.pi * t / 6.0) ** 2


def walk(g: gaits.Gait, params: PlanarParams, pose0=(0.0, 0.0, 0.0)):
    """One cycle of gait ``g``: its knot events turned into per-sample masks, integrated."""
    t, x = cycle()
    events = g.events(t, x)
    return integrate(x, masks_at(t.size, events, 1.0), params, pose0)


# --------------------------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("name", [n for n in gaits.library() if n.startswith("heading-")])
def test_one_cycle_of_each_library_gait_moves_the_expected_vector_on_an_ideal_floor(name):
    g = gaits.library()[name]
    track = walk(g, PlanarParams.ideal())
    h = math.radians(g.heading_deg)
    # axis: the foot behind holds while the radius grows by S/2, the foot ahead while it shrinks by S/2: S in all;
    # diagonal: two adjacent feet hold, the centre moves along their bisector by (S/2)/sqrt(2) in each phase
    length = S if g.heading_deg % 90 == 0 else S / math.sqrt(2)
    assert track.final[0] == pytest.approx(length * math.cos(h), abs=1e-9)
    assert track.final[1] == pytest.approx(length * math.sin(h), abs=1e-9)
    assert track.final[2] == 0.0
    # the feet that hold through the contraction never moved in it; the free ones end on the body's circle
    t, x = cycle()
    turn = int(np.argmax(x))
    r = 5.0 + 0.5 * x
    for f in range(4):
        if g.contract & (1 << f):
            assert np.ptp(track.feet[turn:, f], axis=0) == pytest.approx([0.0, 0.0], abs=1e-12)
        else:
            d = np.hypot(track.feet[-1, f, 0] - track.final[0], track.feet[-1, f, 1] - track.final[1])
            assert d == pytest.approx(r[-1], abs=1e-9)


def test_the_papers_periodic_movement_is_the_step_towards_foot_1():
    lib = gaits.library()
    assert (lib["periodic"].expand, lib["periodic"].contract) == (lib["heading-0"].expand, lib["heading-0"].contract)
    assert walk(lib["periodic"], PlanarParams.ideal()).final[:2] == pytest.approx((S, 0.0), abs=1e-12)


def test_opposite_feet_holding_block_the_stroke_and_no_foot_holding_does_not_move():
    p = PlanarParams.ideal()
    for mask in (0b0101, 0b1010, 0b1111, 0):
        track = integrate(cycle()[1], np.full(601, mask), p)
        assert np.hypot(track.final[0], track.final[1]) < 1e-12


def test_rotating_the_feet_by_one_rotates_the_step_by_90_degrees_and_mirroring_mirrors_it():
    rng = np.random.default_rng(3)
    p = PlanarParams.ideal()

    def turn(mask):  # foot i -> foot i+1: the same gait turned by 90°
        return ((mask << 1) | (mask >> 3)) & 0xF

    def mirror(mask):  # feet 2 <-> 4: mirrored about the body's x axis
        return (mask & 0b0101) | ((mask & 0b0010) << 2) | ((mask & 0b1000) >> 2)

    for _ in range(60):
        e, c = (int(v) for v in rng.integers(0, 16, 2))
        v = step_vector(e, c, S, p)
        assert step_vector(turn(e), turn(c), S, p) == pytest.approx([-v[1], v[0]], abs=1e-12)
        assert step_vector(mirror(e), mirror(c), S, p) == pytest.approx([v[0], -v[1]], abs=1e-12)
        assert step_vector(c, e, S, p) == pytest.approx(-v, abs=1e-12)  # swapped phases walk back


def test_each_imperfection_acts_as_documented_and_switches_off():
    g = gaits.library()["heading-0"]  # foot 3 holds while expanding, foot 1 while contracting
    ideal = PlanarParams.ideal()
    slip = walk(g, ideal.with_(slip=(0.0, 0.0, 0.4, 0.0))).final
    assert slip[0] == pytest.approx(S / 2 * (1 - 0.4) + S / 2, abs=1e-9)  # the expansion loses 40 %
    bias = walk(g, ideal.with_(heading_bias_deg=10.0)).final
    assert math.degrees(math.atan2(bias[1], bias[0])) == pytest.approx(10.0, abs=1e-9)
    yaw = walk(g, ideal.with_(yaw_deg_per_cm=20.0)).final
    assert math.degrees(yaw[2]) == pytest.approx(20.0 * S, rel=1e-9)
    drag = walk(gaits.library()["heading-90"], ideal.with_(floor_drag=(0.0, 0.25))).final
    assert drag[1] == pytest.approx(0.75 * S, abs=1e-9)
    with pytest.raises(ValueError, match="slip"):
        PlanarParams(slip=(0.1, 0.2))


def test_heading_gait_rejects_a_heading_between_the_eight():
    with pytest.raises(ValueError, match="multiples of 45"):
        heading_gait(30)


def test_gait_library_errors_name_the_file_and_table(tmp_path):
    bad = tmp_path / "lib.toml"
    bad.write_text("[gait.left]\nexpand = [5]\ncontract = [1]\nheading_deg = 90\n")
    with pytest.raises(gaits.GaitError, match=r"lib.toml \[gait.left\]: expand"):
        gaits.load_library(bad)
    bad.write_text('name = "x"\n')
    with pytest.raises(gaits.GaitError, match="holds \\[gait.NAME\\] tables only"):
        gaits.load_library(bad)


# --------------------------------------------------------------------------------------------- paths, pursuit
def test_path_projection_and_csv_errors(tmp_path):
    line = FloorPath("l", np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert line.project([0.5, 0.2]) == pytest.approx((0.5, 0.2))
    assert line.project([0.5, -0.2]) == pytest.approx((0.5, -0.2))
    c = load_path("C", 1.0)
    assert c.length == pytest.approx(1.5 * math.pi, rel=1e-3)
    f = tmp_path / "p.csv"
    f.write_text("x,y\n0,0\n1,oops\n")
    with pytest.raises(PathError, match=r"p.csv: line 3"):
        load_path(str(f))
    with pytest.raises(PathError, match="neither a built-in path"):
        load_path("Z")


def test_the_pursuit_lands_on_the_path_and_the_blend_reaches_between_the_library_headings():
    heads = {n: g.heading_deg for n, g in gaits.library().items() if n.startswith("heading-")}
    path = FloorPath("d", np.array([[0.0, 0.0], [1.0, math.tan(math.radians(20))]]))  # 20°: between 0 and 45
    ch = choose(path, np.zeros(2), 0.0, 0.0, heads, [S, S / 2], StepModel(), np.zeros(0), np.zeros(0))
    assert {ch.step.a, ch.step.b} == {"heading-0", "heading-45"}
    assert 0.0 < ch.step.lam < 1.0
    assert abs(ch.cross_track) < 0.05 * S
    assert ch.sigma > 0.5 * S


def test_step_model_refit_recovers_a_gait_factor_and_offsets_move_against_the_error():
    heads = {"a": 0.0, "b": 45.0, "c": 90.0}
    true = {"a": 0.8 * complex(math.cos(0.1), math.sin(0.1)), "b": 0.9, "c": 1.1}
    rng = np.random.default_rng(1)
    cycles = []
    for _ in range(40):
        a, b = ["a", "b", "c"][rng.integers(3)], ["a", "b", "c"][rng.integers(3)]
        lam, th = float(rng.random()), float(rng.random())
        z = S * (lam * true[a] * ideal_step(heads[a]) + (1 - lam) * true[b] * ideal_step(heads[b]))
        z *= complex(math.cos(th), math.sin(th))
        cycles.append({"step": Step(a, b, lam, 0).to_dict(), "stroke_cm": S, "heading_before": th,
                       "moved": [z.real, z.imag]})  # fmt: skip
    model = StepModel.refit(cycles, heads)
    for g, z in true.items():
        assert abs(model.factor(g) - z) < 1e-3
    grid = np.linspace(0, 1, 5)
    new = update_offsets(grid, np.zeros(5), [0.0, 1.0], [0.02, 0.02], gain=0.5)
    assert new == pytest.approx(np.full(5, -0.01))


# --------------------------------------------------------------------------------------------- the device
def test_the_simulated_device_walks_as_the_model_says_it_should():
    """One cycle on sim://: the device's true pose against the planar model run on the plant's own output."""
    from host_ilc.device.link import Link
    from host_ilc.lab.crawl import _crc, play_cycle
    from host_ilc.lab.trial import TrialClock
    from host_ilc.measurement.pose import SimPoseSource
    from host_ilc.robot.params import DEAParams
    from host_ilc.robot.playback import Playback

    codes = np.round(np.sin(np.linspace(0, np.pi, 76)) ** 2 * 690).astype(int)
    events = [(0, 0b0100), (38, 0b0001)]
    url = f"sim://?config={CONFIG}&speed=50&slip=0,0,0.3,0&heading_bias_deg=5&yaw_deg_per_cm=0&floor_drag=0,0"
    with Link.open(url) as link:
        before = SimPoseSource().pose(link)
        timing = play_cycle(link, TrialClock(), (codes.size, _crc(codes)), codes, events)
        after = SimPoseSource().pose(link, after_host=timing["end_host_s"])
        params = link.port.sim.device.config.planar
    pb = Playback.default(3.4)
    slots = pb.slots(codes)
    # the device plays the table, then films 0.1 s more at 0 V with the feet off (they switch off at the end)
    volts = np.concatenate([slots, np.zeros(100)]) * pb.kv_per_code
    run = pb.plant(DEAParams.load("default")).run(volts)
    masks = masks_at(run.x.size, events, pb.steps)
    masks[slots.size :] = 0
    model = integrate(run.x, masks, params, (before.x, before.y, before.heading))
    # the pose after a cycle is the camera's first frame at or after its last knot (the same frame however late
    # the host asks): here the last knot's own (3 s, a frame of the 120 Hz grid)
    last_knot = slots.size - 1
    assert after.truth is not None
    assert after.truth.x == pytest.approx(model.x[last_knot], abs=1e-12)
    assert after.truth.y == pytest.approx(model.y[last_knot], abs=1e-12)
    assert np.hypot(after.x - before.x, after.y - before.y) > 0.01  # it did walk


def _crawl_args(port, learned_step, run_dir):
    """What ``host-ilc crawl --path line --runs 1 --from-run STEP`` parses to (for the library-level tests)."""
    import argparse

    return argparse.Namespace(port=port, config=CONFIG, path="line", size=None, from_run=learned_step, runs=1,
                              steps=None, max_length=None, max_points=None, gaits=None, mocap="auto", gain=None,
                              run_dir=run_dir, report=False, start=None)  # fmt: skip


def _crawl(args, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "host_ilc", "crawl", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, **kw)  # fmt: skip


@pytest.fixture(scope="module")
def learned_step(tmp_path_factory):
    """A learned step (host-ilc learn on the built-in step reference, 2 trials)."""
    from host_ilc.lab.crawl_step import write_step_reference

    d = tmp_path_factory.mktemp("step")
    ref = write_step_reference(d / "step.csv")
    out = subprocess.run(
        [sys.executable, "-m", "host_ilc", "learn", "--port", f"sim://?config={CONFIG}&speed=200", "--config",
         str(CONFIG), "--trajectory", str(ref), "--trials", "2", "--law", "norm-optimal", "--run-dir",
         str(d / "learn"), "--gait", "periodic"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    return d / "learn"


def test_crawl_walks_a_line_and_learns_it_from_run_to_run(tmp_path, learned_step):
    port = f"sim://?config={CONFIG}&speed=200"
    out = _crawl(["--port", port, "--config", str(CONFIG), "--path", "line", "--from-run", str(learned_step),
                  "--runs", "3", "--run-dir", str(tmp_path / "c"), "--json"], tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    runs = summary["runs"]
    assert [r["run"] for r in runs] == [1, 2, 3]
    assert all(r["reached_end"] for r in runs)
    assert runs[-1]["mean_cross_track_cm"] < runs[0]["mean_cross_track_cm"]
    assert runs[-1]["mean_over_step"] < 0.2
    cyc = json.loads((tmp_path / "c" / "runs" / "01" / "cycles" / "0002.json").read_text())
    assert {"before", "after", "step", "feet", "events", "gap_s"} <= set(cyc)
    # the device confirmed the feet it was given, as FOOT events with the uploaded masks
    foot = [(e["sample"], e["state"]) for e in cyc["events"] if e["name"] == "FOOT"]
    assert foot == [tuple(f) for f in cyc["feet"]]


@pytest.mark.slow
def test_crawl_c_path_with_slip_and_heading_bias_meets_the_goal(tmp_path, learned_step):
    """The issue's goal: the C path's mean cross-track error falls >= 5x from run 1 to run 5, below 20 % of a step,
    on the simulated device's default imperfections (slip on foot 3, heading bias, yaw, floor drag)."""
    port = f"sim://?config={CONFIG}&speed=100"
    out = _crawl(["--port", port, "--config", str(CONFIG), "--path", "C", "--from-run", str(learned_step),
                  "--runs", "5", "--run-dir", str(tmp_path / "c"), "--json", "--report"], tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    first, last = s["runs"][0], s["runs"][-1]
    assert first["mean_cross_track_cm"] >= 5 * last["mean_cross_track_cm"]
    assert last["true_mean_over_step"] < 0.2
    assert Path(s["figure"]).stat().st_size > 10_000


def test_crawl_walks_a_figure_8_through_its_crossing_and_an_exact_hairpin_on_the_device(tmp_path, learned_step):
    """The issue's cases on sim:// (default imperfections): a figure-8 whose crossing is its start and end (the
    robot used to stop there after one lobe, reached_end true), and 0,0 / L,0 / 0,0 (it used to dither at the
    turn up to the step limit)."""
    t = np.linspace(0.0, 2 * math.pi, 801)
    eight = tmp_path / "eight.csv"
    eight.write_text("x,y\n" + "".join(f"{0.5 * math.sin(u):.6f},{0.5 * math.sin(u) * math.cos(u):.6f}\n" for u in t))
    pin = tmp_path / "pin.csv"
    pin.write_text("x,y\n0,0\n0.5,0\n0,0\n")
    port = f"sim://?config={CONFIG}&speed=200"
    for csv in (eight, pin):
        run_dir = tmp_path / csv.stem
        out = _crawl(["--port", port, "--config", str(CONFIG), "--path", str(csv), "--from-run", str(learned_step),
                      "--runs", "1", "--run-dir", str(run_dir), "--json"], tmp_path)  # fmt: skip
        assert out.returncode == 0, out.stderr
        run = json.loads(out.stdout)["runs"][0]
        assert run["reached_end"], (csv.stem, run)
        path = FloorPath("p", np.loadtxt(run_dir / "path.csv", delimiter=",", skiprows=1))
        cyc = [json.loads(f.read_text()) for f in sorted((run_dir / "runs" / "01" / "cycles").glob("*.json"))]
        walked = np.array([[c["after"]["truth"]["x_cm"], c["after"]["truth"]["y_cm"]] for c in cyc])
        # the whole path was walked: each of its points (but the last half step) lies near the walked track
        step = run["step_cm"]
        far = max(np.min(np.hypot(*(walked - q).T)) for q in path.points[path.s < path.length - 0.5 * step][::5])
        assert far < step, (csv.stem, far)
        assert run["cycles"] < 3 * path.length / step + 10, (csv.stem, run["cycles"])
        if csv is pin:
            _check_figure(run_dir, step)


def _check_figure(run_dir: Path, step: float) -> None:
    """The crawl figure's rules (host_ilc.lab.crawl_report) on a straight hairpin, the case that squashed it."""
    from host_ilc.lab.crawl_report import MIN_SPAN_STEPS, figure

    fig = figure(run_dir)
    fig.canvas.draw()
    plan, robot, err = fig.axes[:3]
    for ax in (plan, robot):
        desired = [ln for ln in ax.get_lines() if ln.get_label() == "desired path"]
        assert desired and desired[0].get_zorder() > max(ln.get_zorder() for ln in ax.get_lines() if ln not in desired
                                                          and ln.get_label() != "start")  # fmt: skip
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x1 - x0 == pytest.approx(y1 - y0) and x1 - x0 >= MIN_SPAN_STEPS * step  # square, not squashed
        assert ax.get_aspect() == 1.0
        box = ax.get_window_extent()
        assert ax.get_legend().get_window_extent().y1 <= box.y0 + 1  # the legend sits below the axes, not on the data
    assert len(robot.patches) >= 2  # the body drawn at scale
    labels = [t.get_text() for t in err.get_yticklabels() + err.get_yticklabels(minor=True) if t.get_text()]
    assert labels and not any("times" in s or "^" in s or "×" in s for s in labels), labels


def test_crawl_resumes_after_a_kill_without_losing_or_repeating_a_cycle(tmp_path, learned_step):
    port = f"sim://?config={CONFIG}&speed=100"
    run_dir = tmp_path / "c"
    args = ["--port", port, "--config", str(CONFIG), "--path", "line", "--from-run", str(learned_step), "--runs",
            "2", "--run-dir", str(run_dir)]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "host_ilc", "crawl", *args], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    cycles = run_dir / "runs" / "01" / "cycles"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(cycles.glob("*.json"))) < 5:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # a crash, not a Ctrl-C
    proc.wait()
    saved = len(list(cycles.glob("*.json")))
    assert saved >= 5
    assert not (run_dir / "summary.json").exists()
    out = _crawl(["--resume", "--run-dir", str(run_dir), "--json"], tmp_path)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert [r["run"] for r in s["runs"]] == [1, 2] and all(r["reached_end"] for r in s["runs"])
    names = sorted(p.name for p in cycles.glob("*.json"))
    assert names == [f"{i:04d}.json" for i in range(1, len(names) + 1)]
    assert len(names) > saved


def test_ctrl_c_during_a_crawl_aborts_the_device_and_leaves_it_resumable(tmp_path, learned_step):
    from host_ilc.cli.crawl import _create
    from host_ilc.device.link import Link
    from host_ilc.lab.crawl import CrawlDir, CrawlInterrupted, crawl
    from host_ilc.measurement.pose import SimPoseSource

    port = f"sim://?config={CONFIG}&speed=100"

    a = _crawl_args(port, learned_step, tmp_path / "c")
    walking = {n: g for n, g in gaits.library().items() if n.startswith("heading-")}
    from host_ilc.firmware.robotconfig import RobotConfig

    cdir = _create(a, RobotConfig.from_toml(CONFIG), walking, lambda line: None, SimPoseSource())

    class Interrupting(SimPoseSource):
        calls = 0

        def pose(self, link, after_host=None):
            self.calls += 1
            if self.calls == 4:
                # Ctrl-C while the next cycle plays: arm one, then interrupt
                raise KeyboardInterrupt
            return super().pose(link, after_host)

    with Link.open(port) as link:
        with pytest.raises(CrawlInterrupted):
            crawl(link, Interrupting(), CrawlDir(cdir.path), walking)
        assert link.port.sim.device.outputs() == (0, 0)
    assert len(list((cdir.path / "runs" / "01" / "cycles").glob("*.json"))) == 2


@pytest.mark.emulator
def test_crawl_walks_a_short_path_on_the_emulated_firmware(tmp_path, learned_step):
    """The generated firmware's ELF in simavr plays the cycles; the pose comes from its own output and feet pins."""
    from conftest import require_emulator

    require_emulator()
    out = _crawl(["--port", f"emu://?config={CONFIG}", "--config", str(CONFIG), "--path", "line", "--size", "0.02",
                  "--from-run", str(learned_step), "--runs", "1", "--steps", "4", "--run-dir", str(tmp_path / "c"),
                  "--json"], tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    run = json.loads(out.stdout)["runs"][0]
    assert run["reached_end"] and run["cycles"] >= 1
    cyc = json.loads((tmp_path / "c" / "runs" / "01" / "cycles" / "0001.json").read_text())
    # the firmware switched the feet the crawl asked for, and the robot moved by the step it predicted (the pose
    # comes from the pins alone: the output codes into the plant, the foot pins into the planar model)
    assert [(e["sample"], e["state"]) for e in cyc["events"] if e["name"] == "FOOT"] == [tuple(f) for f in cyc["feet"]]
    moved = np.hypot(*cyc["moved"])
    predicted = np.hypot(cyc["predicted_cm"][0] - cyc["before"]["x_cm"], cyc["predicted_cm"][1] - cyc["before"]["y_cm"])
    assert moved == pytest.approx(predicted, rel=0.35)


def test_crawl_on_a_sim_device_pty_over_natnet_with_pose_lines_and_takes(tmp_path, learned_step):
    """The simulated device on a pseudo-terminal: crawl reads the pose from its NatNet stream (bytes on the loopback);
    the same frames go out as UDP pose lines and as CSV takes with the pose columns."""
    import socket

    def free_port() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    natnet, lines = free_port(), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lines.bind(("127.0.0.1", 0))
    lines.settimeout(0.2)
    takes = tmp_path / "takes"
    import threading

    got: list[str] = []
    stop = threading.Event()

    def read_lines() -> None:  # as they come: a crawl's frames would overflow the socket's buffer
        while not stop.is_set():
            try:
                got.extend(lines.recv(65536).decode().split())
            except TimeoutError:
                pass

    reader = threading.Thread(target=read_lines, daemon=True)
    reader.start()
    try:
        with sim_device_pty(f"config={CONFIG}&speed=50", "--natnet", f"127.0.0.1:{natnet}", "--pose-udp",
                            f"127.0.0.1:{lines.getsockname()[1]}", "--mocap-dir", str(takes), "--duration", "120",
                            module="host_ilc") as (port, _server):  # fmt: skip
            out = _crawl(["--port", port, "--config", str(CONFIG), "--mocap", f"natnet:127.0.0.1:{natnet}", "--path",
                          "line", "--size", "0.03", "--from-run", str(learned_step), "--runs", "1", "--steps", "10",
                          "--run-dir", str(tmp_path / "c"), "--json"], tmp_path)  # fmt: skip
            time.sleep(0.5)
    finally:
        stop.set()
        reader.join(timeout=5)
        lines.close()
    assert out.returncode == 0, out.stderr
    run = json.loads(out.stdout)["runs"][0]
    assert run["cycles"] >= 1 and run["reached_end"]
    last = json.loads(sorted((tmp_path / "c" / "runs" / "01" / "cycles").glob("*.json"))[-1].read_text())
    fields = [float(v) for v in got[-1].split(",")]
    assert len(fields) == 13  # frame, t, x, y, heading, 4 feet x 2
    # the last pose line is the robot where it stopped; NatNet's pose (float32 metres) agrees with it
    assert fields[2] == pytest.approx(last["after"]["x_cm"], abs=1e-4)
    assert fields[3] == pytest.approx(last["after"]["y_cm"], abs=1e-4)
    take = (takes / "take-0001.csv").read_text().splitlines()
    assert take[0].split(",")[:4] == ["time", "x", "sync", "body_x"] and "foot4_y" in take[0]


@pytest.mark.slow
def test_crawl_without_a_learn_run_learns_the_step_first(tmp_path):
    port = f"sim://?config={CONFIG}&speed=200"
    out = _crawl(["--port", port, "--config", str(CONFIG), "--path", "line", "--size", "0.03", "--runs", "1",
                  "--run-dir", str(tmp_path / "c"), "--json"], tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    meta = json.loads((tmp_path / "c" / "crawl.json").read_text())
    learned = json.loads((tmp_path / "c" / "step-learn" / "summary.json").read_text())
    assert meta["step_from"]["run"].endswith("step-learn") and meta["step_from"]["trial"] == learned["best_itn"]
    assert json.loads(out.stdout)["runs"][0]["reached_end"]


def test_a_crawl_directory_in_use_is_refused_with_its_name(tmp_path):
    import fcntl

    from host_ilc.lab.crawl import CrawlDir, CrawlError

    (tmp_path / "c").mkdir()
    fd = os.open(tmp_path / "c" / ".lock", os.O_CREAT | os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        with pytest.raises(CrawlError, match=r"c is in use by another host-ilc crawl"):
            with CrawlDir(tmp_path / "c").locked():
                pass
    finally:
        os.close(fd)
    with CrawlDir(tmp_path / "c").locked():  # free again
        pass


def test_the_live_view_shows_each_cycle_and_its_abort_stops_the_crawl_as_ctrl_c(tmp_path, learned_step):
    import threading

    from host_ilc.cli.crawl import _create
    from host_ilc.device.link import Link
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.crawl import CrawlDir, CrawlInterrupted, crawl
    from host_ilc.lab.live import LiveHub
    from host_ilc.measurement.pose import SimPoseSource

    port = f"sim://?config={CONFIG}&speed=20"

    a = _crawl_args(port, learned_step, tmp_path / "c")
    walking = {n: g for n, g in gaits.library().items() if n.startswith("heading-")}
    cdir = _create(a, RobotConfig.from_toml(CONFIG), walking, lambda line: None, SimPoseSource())
    hub = LiveHub(client_queue=100_000)
    client, _snapshot = hub.subscribe()

    def press_abort():  # once two cycles are in the table, while the third plays
        while len(hub.state["rows"]) < 2:
            time.sleep(0.01)
        hub.request_abort()

    presser = threading.Thread(target=press_abort, daemon=True)
    presser.start()
    with Link.open(port) as link:
        with pytest.raises(CrawlInterrupted):
            crawl(link, SimPoseSource(), CrawlDir(cdir.path), walking, live=hub)
        assert link.port.sim.device.outputs() == (0, 0)
    presser.join(timeout=5)
    rows = hub.state["rows"]
    assert [r["itn"] for r in rows[:2]] == [1, 2] and "cross-track" in rows[0]["note"]
    assert hub.state["header"]["kind"] == "crawl" and hub.state["stop"]["interrupted"]
    saved = sorted(p.name for p in (cdir.path / "runs" / "01" / "cycles").glob("*.json"))
    assert saved[:2] == ["0001.json", "0002.json"]
    # each cycle reads uploading, armed, playing on the page, each after the device's reply; the cycle Abort
    # came in (if it came while one was under way, not between two) reads aborted
    states, started, ended = [], 0, 0
    while not client.queue.empty():
        m = json.loads(client.queue.get_nowait())
        states += ["uploading"] if m["kind"] == "trial" else [m["phase"]] if m["kind"] == "phase" else []
        started += m["kind"] == "trial"
        ended += m["kind"] == "trial_end"
    assert states[: 3 * ended] == ["uploading", "armed", "playing"] * ended and ended >= 2
    last = hub.state["trial"]["status"]
    assert last == ("aborted" if started > ended else rows[-1]["status"]), (started, ended, last)


@pytest.mark.slow
def test_every_run_starts_at_the_start_heading_when_put_back_by_hand_and_drifts_when_walked_back(
    tmp_path, learned_step
):
    """Runs 1-5 of a line: with --start hand (the default; sim:// simulates the hand, σ 0.5 mm and 0.7°) each
    run's path begins within HAND_HEADING_TOL_DEG of the start heading; walked back, the yaw (1.5°/cm, always
    counter-clockwise) carries over from run to run and the later runs begin outside it."""
    from host_ilc.lab.crawl_start import HAND_HEADING_TOL_DEG

    port = f"sim://?config={CONFIG}&speed=200"
    offsets = {}
    for how in ("hand", "walk"):
        out = _crawl(["--port", port, "--config", str(CONFIG), "--path", "line", "--from-run", str(learned_step),
                      "--runs", "5", "--start", how, "--run-dir", str(tmp_path / how), "--json"], tmp_path)  # fmt: skip
        assert out.returncode == 0, out.stderr
        runs = json.loads(out.stdout)["runs"]
        assert len(runs) == 5 and all(r["reached_end"] for r in runs)
        offsets[how] = [r["start_heading_offset_deg"] for r in runs]
        starts = [json.loads((tmp_path / how / "runs" / f"{r:02d}" / "start.json").read_text()) for r in range(1, 6)]
        assert [s["how"] for s in starts] == [how] * 5
        placed = [s["placements"] for s in starts]
        if how == "hand":  # the line's end is beyond the hand's 0.3 cm: each run after the first was put back
            assert placed[0] == 0 and all(p >= 1 for p in placed[1:]), placed
            assert all(r["return_cycles"] <= 8 for r in runs), [r["return_cycles"] for r in runs]
        else:
            assert placed == [0] * 5 and all(r["return_cycles"] > 8 for r in runs[1:])
        assert f"began {offsets[how][-1]:+.1f} deg from the start heading" not in out.stdout  # JSON mode: stderr
        assert "from the start heading" in out.stderr
    assert max(abs(o) for o in offsets["hand"]) <= HAND_HEADING_TOL_DEG, offsets
    assert abs(offsets["walk"][0]) <= HAND_HEADING_TOL_DEG and abs(offsets["walk"][-1]) > 2 * HAND_HEADING_TOL_DEG
    assert offsets["walk"][-1] > offsets["walk"][2] > offsets["walk"][1]  # turning on, one way, run after run


@pytest.mark.slow
def test_resume_keeps_the_start_pose_old_crawls_walk_and_resume_start_changes_the_runs_to_come(tmp_path, learned_step):
    from host_ilc.cli.crawl import _create
    from host_ilc.device.link import Link
    from host_ilc.firmware.robotconfig import RobotConfig
    from host_ilc.lab.crawl import CrawlDir, CrawlInterrupted, crawl
    from host_ilc.lab.crawl_start import HAND_HEADING_TOL_DEG
    from host_ilc.measurement.pose import SimPoseSource

    port = f"sim://?config={CONFIG}&speed=200"
    a = _crawl_args(port, learned_step, tmp_path / "c")
    a.runs, a.size = 4, 0.2  # a line of 0.6 cm: its end is beyond the hand's 0.3 cm
    walking = {n: g for n, g in gaits.library().items() if n.startswith("heading-")}
    cdir = CrawlDir(_create(a, RobotConfig.from_toml(CONFIG), walking, lambda line: None, SimPoseSource()).path)
    meta = json.loads((cdir.path / "crawl.json").read_text())
    assert meta["settings"]["start"] == "hand"
    del meta["settings"]["start"]  # a crawl saved before --start: it walks back
    (cdir.path / "crawl.json").write_text(json.dumps(meta))

    def stop_after(n):
        def on_run(run, _figures):
            if run == n:
                raise KeyboardInterrupt

        return on_run

    with Link.open(port) as link:
        with pytest.raises(CrawlInterrupted):
            crawl(link, SimPoseSource(), cdir, walking, on_run=stop_after(2))
    start2 = cdir.run_start(2)
    assert start2["how"] == "walk" and start2["placements"] == 0 and cdir.run_result(2)["return_cycles"] > 0

    class StopsInTheFirstCycle(SimPoseSource):
        """Ctrl-C while run 3's first cycle plays: its start is saved, no cycle is."""

        def pose(self, link, after_host=None):
            if after_host is not None and not cdir.cycles(3):
                raise KeyboardInterrupt
            return super().pose(link, after_host)

    with Link.open(port) as link:  # a new sim:// device: the robot stands at the start again
        link.port.sim.place(0.5, 0.2, math.radians(25.0))  # where run 2 might have left it
        with pytest.raises(CrawlInterrupted):
            crawl(link, StopsInTheFirstCycle(), cdir, walking, start="hand")
    assert json.loads((cdir.path / "crawl.json").read_text())["settings"]["start"] == "hand"
    assert cdir.run_start(3)["how"] == "hand" and cdir.run_start(3)["placements"] >= 1 and not cdir.cycles(3)
    placed = cdir.run_start(3)["placements"]
    with Link.open(port) as link:
        link.port.sim.place(0.4, -0.1, math.radians(-30.0))  # moved while the crawl was stopped
        crawl(link, SimPoseSource(), cdir, walking)
    assert cdir.run_start(3)["placements"] > placed  # seen and put back again on resume
    for run in (3, 4):
        assert abs(cdir.run_result(run)["start_heading_offset_deg"]) <= HAND_HEADING_TOL_DEG
        assert cdir.run_start(run)["how"] == "hand"
