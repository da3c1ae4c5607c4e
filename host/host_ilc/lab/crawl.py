"""``crawl``: walk a path on the floor, cycle after cycle, and learn it from run to run.

One *cycle* plays one step's LUT (a stroke level, :class:`Level`) with a foot sequence that blends two gaits
of the library (:mod:`host_ilc.learning.stepping`); the pose source measures the robot between cycles, the
pursuit chooses the next step, and the device is re-armed at once: the LUT is uploaded only when the level
changes (the device keeps its verified table; a new foot sequence and ARM naming that table are enough).
The same path is walked ``runs`` times from the same start pose (put back by hand before each run, heading
included, :mod:`host_ilc.lab.crawl_start`; or, with ``--start walk``, walked back to its position), and after
each run the step model and the lateral offsets are learned from the run's measured path.

Run directory (every file written atomically; ``--resume`` continues after the last saved cycle)::

    crawl.json                  settings, the start, the gaits, the levels' strokes (format host-ilc-crawl/1)
    path.csv                    the desired path in the floor's frame (cm)
    levels/level-NN.csv         the step LUTs (knot, code, x_cm: the stroke the level is expected to make)
    runs/RR/cycles/CCCC.json    one cycle: phase (path or return), pose before/after (and true ones), the
                                step (gaits, blend, level), the foot events, the device's events, timing
    runs/RR/start.json          how the run started: the pose measured, the placements asked (``--start hand``)
    runs/RR/run.json            the run's result once it is complete (cross-track error, cycles, gaps)
    learning.json               the step model and the offsets learned after the latest complete run
    summary.json                every run's figures
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.atomic import write_csv, write_text
from host_ilc.device.link import DeviceTimeout, LinkError
from host_ilc.errors import HostILCError
from host_ilc.lab.crawl_start import StartError, heading_offset_deg, put_back
from host_ilc.lab.paths import FloorPath
from host_ilc.lab.rundir import lock_dir, read_csv, unlock_dir
from host_ilc.lab.trial import TrialClock, abort_quietly, arm_ahead
from host_ilc.learning.stepping import FOLLOW_SLACK, FOLLOW_TIE, Step, StepModel, choose, update_offsets
from host_ilc.measurement.pose import Pose
from host_ilc.protocol.spec import DoneReason
from host_ilc.robot.gait import Gait, turning_points

FORMAT = "host-ilc-crawl/1"
#: The stroke levels, as fractions of the learned step's reference (the learned LUT is level 0).
LEVEL_FRACTIONS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2)
#: Host seconds between arming and knot 0 (the ARM round trip, with margin).
LEAD_S = 0.03
#: The oldest ping a cycle is armed on without pinging again (host s): a crystal's 100 ppm moves the fit by
#: 50 µs in that time, a thousandth of a 40 ms knot.
PING_MAX_AGE_S = 0.5
#: What a crawl directory may hold before it is created: the step learned for it (``crawl`` without
#: ``--from-run``).
LEARNED_HERE = ("step-learn", "step.csv")
#: A run ends when the robot's progress along the path is within this fraction of the longest stroke of the
#: path's end (:func:`walked_to_end`).
END_TOLERANCE = 0.5


class CrawlError(HostILCError, ValueError):
    """A crawl that cannot go on: a run directory, a learn run or settings that do not fit."""


class CrawlInterrupted(HostILCError):
    """Ctrl-C: the device was told to abort (outputs zero, feet off); the run directory is resumable."""


@dataclass(frozen=True)
class Level:
    """One step LUT: its codes, the stroke it is expected to make (cm) and its knot-wise displacement."""

    codes: np.ndarray
    x: np.ndarray  # expected displacement at the knots, cm
    turn: int  # the knot where the reference turns from expanding to contracting
    stroke: float  # x(turn) - (x(0) + x(end)) / 2: the travel of one ideal axis step, cm

    def switch_knots(self, lam: float) -> tuple[int, int]:
        """The knots where a blend ``lam`` hands over from gait a to b: in the expansion, when ``lam`` of its
        rise is made; in the contraction, when ``lam`` of its fall is made."""
        x, k = self.x, self.turn
        rise = np.flatnonzero(x[: k + 1] - x[0] >= lam * (x[k] - x[0]) - 1e-12)
        fall = np.flatnonzero(x[k] - x[k:] >= lam * (x[k] - x[-1]) - 1e-12)
        return int(rise[0]) if rise.size else k, k + (int(fall[0]) if fall.size else x.size - 1 - k)


def stroke_of(x: np.ndarray, turn: int) -> float:
    return float(x[turn] - 0.5 * (x[0] + x[-1]))


def make_levels(codes, y_meas, y_d, params, playback, fractions=LEVEL_FRACTIONS) -> list[Level]:
    """The step levels: the learned LUT (``codes``, with its measured displacement ``y_meas`` at the knots) and
    shorter ones by the model's inverse (the best table for ``fraction·y_d`` on the plant ``params``), their
    strokes scaled by the learned LUT's measured over predicted stroke."""
    from host_ilc.learning.best_input import best_input

    y_d = np.asarray(y_d, dtype=float)
    turns = [k for k, d in turning_points(y_d) if d < 0]
    if not turns:
        raise CrawlError("the step's reference never turns back: a step expands and then contracts")
    turn = turns[0]
    plant = playback.plant(params)
    nominal = playback.at_knots(playback.play(plant, np.asarray(codes, dtype=np.int64)).x)
    scale = stroke_of(y_meas, turn) / stroke_of(nominal, turn) if stroke_of(nominal, turn) > 0 else 1.0
    out = [Level(np.asarray(codes, dtype=np.int64), np.asarray(y_meas, dtype=float), turn, stroke_of(y_meas, turn))]
    for f in fractions[1:]:
        sol = best_input(params, f * y_d, playback)
        x = sol.x * scale
        out.append(Level(sol.codes.astype(np.int64), x, turn, stroke_of(x, turn)))
    return out


def feet_events(step: Step, level: Level, gaits: dict[str, Gait]) -> list[tuple[int, int]]:
    """The ``(knot, mask)`` foot events of one cycle (merged: one mask per knot, increasing knots)."""
    ga, gb = gaits[step.a], gaits[step.b]
    k_e, k_c = level.switch_knots(step.lam)
    raw = [(0, ga.expand), (k_e, gb.expand), (level.turn, ga.contract), (k_c, gb.contract)]
    if k_c <= level.turn:
        raw[2] = (level.turn, gb.contract)
    by_knot: dict[int, int] = {}
    for k, m in raw:
        by_knot[k] = m  # a later phase at the same knot wins
    out: list[tuple[int, int]] = []
    for k in sorted(by_knot):
        if not out or out[-1][1] != by_knot[k]:
            out.append((k, by_knot[k]))
    return out


# ------------------------------------------------------------------------------------------------- one cycle
def play_cycle(link, clock: TrialClock, level_table, codes, events, lead_s: float = LEAD_S, beat=None,
               on_phase=None) -> dict:  # fmt: skip
    """Play one cycle: upload the LUT only if the device does not hold it, upload the feet, arm, wait for the
    end.  Returns the cycle's timing (host s), the device's events and TRIAL_DONE's fields; raises
    :class:`LinkError` (or a subclass) when the device does not complete it.  ``beat()`` is called at least every
    0.25 s while the cycle plays (the live view's Abort raises from it, as Ctrl-C would); ``on_phase(name)`` once
    ARM is acknowledged (``"armed"``) and once TRIAL_STARTED came (``"playing"``), as in
    :func:`~host_ilc.lab.trial.run_trial`."""
    info = link.info
    t_begin = time.monotonic()
    if link.table != level_table:
        link.upload_lut(codes)
    link.upload_feet(events)
    clock.keep_fresh(link, PING_MAX_AGE_S)
    fit = clock.sync.fit()
    link.events.clear()
    notes: list[str] = []
    start_host, _start_us = arm_ahead(link, fit, lead_s, notes=notes)  # a lost ARM or a stall: armed again
    t_armed = time.monotonic()
    if on_phase is not None:
        on_phase("armed")
    started = link.wait_event("TRIAL_STARTED", timeout=lead_s + 2.0, beat=lambda: clock.ping(link))
    if on_phase is not None:
        on_phase("playing")
    knot0 = float(fit.device_us_to_host(int(started["start_us"]), near_host_s=start_host))
    end_host = knot0 + (len(codes) - 1) / info.knot_rate_hz / fit.rate
    while True:
        left = end_host + 2.0 - time.monotonic()
        if left <= 0:
            raise DeviceTimeout("no TRIAL_DONE within 2 s of the end of the cycle")
        if beat is not None:
            beat()
        try:
            done = link.wait_event("TRIAL_DONE", timeout=min(0.25, left), heartbeat_s=None)
            t_done = time.monotonic()
            break
        except DeviceTimeout:
            clock.ping(link)
    events_seen = [{"name": f.name, "device_us": f.device_time_us, **dict(f.fields)} for f in link.events]
    link.events.clear()
    if done["reason"] != DoneReason.COMPLETE:
        code = done["reason"]
        why = DoneReason(code).name if code in DoneReason._value2member_map_ else f"reason {code}"
        raise LinkError(f"the device ended the cycle early: {why} after {done['samples']} knots")
    return {
        "prepare_s": t_armed - t_begin,
        "armed_host_s": t_armed,
        "knot0_host_s": knot0,
        "done_host_s": t_done,
        "end_host_s": end_host,
        "done": dict(done.fields),
        "events": events_seen,
        "notes": notes,
    }


# ------------------------------------------------------------------------------------------------- the run dir
class CrawlDir:
    """A crawl run directory (module docstring)."""

    def __init__(self, path):
        self.path = Path(path)

    def exists(self) -> bool:
        return (self.path / "crawl.json").exists()

    @contextlib.contextmanager
    def locked(self):
        """Hold the crawl's lock (one crawl process per directory) while the body runs."""
        fd = lock_dir(self.path, "crawl", CrawlError)
        try:
            yield self
        finally:
            unlock_dir(self.path, fd)

    @property
    def meta(self) -> dict:
        try:
            return json.loads((self.path / "crawl.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise CrawlError(f"{self.path}/crawl.json cannot be read ({exc}); is this a crawl run directory?") from None

    def create(self, meta: dict, path: FloorPath, levels: list[Level]) -> None:
        if self.exists():
            raise CrawlError(
                f"{self.path} already holds a crawl; continue it with --resume, or choose another --run-dir"
            )
        if self.path.exists() and any(p.name not in LEARNED_HERE for p in self.path.iterdir()):
            raise CrawlError(f"{self.path} exists and is not empty; choose another --run-dir or remove it")
        (self.path / "levels").mkdir(parents=True, exist_ok=True)
        write_csv(self.path / "path.csv", path.to_columns(), fmt="%.17g")
        for i, lv in enumerate(levels):
            write_csv(
                self.path / "levels" / f"level-{i:02d}.csv",
                {"knot": np.arange(lv.codes.size), "code": lv.codes, "x_cm": lv.x},
                fmt="%.17g",
            )
        write_text(self.path / "crawl.json", json.dumps({"format": FORMAT, **meta}, indent=2) + "\n")  # last

    def open(self) -> dict:
        if not self.exists():
            raise CrawlError(f"{self.path} holds no crawl (no crawl.json); check --run-dir")
        meta = self.meta
        if meta.get("format") != FORMAT:
            raise CrawlError(f"{self.path}/crawl.json: format {meta.get('format')!r}; this host-ilc reads {FORMAT}")
        return meta

    def path_points(self) -> FloorPath:
        """The desired path (read with numpy's own parser: a 100 m path is 500 000 rows)."""
        p = self.path / "path.csv"
        try:
            with open(p, encoding="utf-8") as f:
                head = f.readline().strip().split(",")
                pts = np.loadtxt(f, delimiter=",", ndmin=2)
            cols = [head.index("x_cm"), head.index("y_cm")]
        except (OSError, ValueError) as exc:
            raise CrawlError(f"{p} cannot be read ({exc}); the crawl directory is damaged") from None
        return FloorPath(self.meta["path"]["name"], pts[:, cols])

    def levels(self) -> list[Level]:
        meta = self.meta
        out = []
        for i, turn in enumerate(meta["levels"]["turns"]):
            cols = read_csv(self.path / "levels" / f"level-{i:02d}.csv")
            x = cols["x_cm"]
            out.append(Level(cols["code"].astype(np.int64), x, int(turn), stroke_of(x, int(turn))))
        return out

    def cycle_path(self, run: int, cycle: int) -> Path:
        return self.path / "runs" / f"{run:02d}" / "cycles" / f"{cycle:04d}.json"

    def save_cycle(self, run: int, cycle: int, record: dict) -> None:
        p = self.cycle_path(run, cycle)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_text(p, json.dumps(record, indent=1) + "\n")

    def cycles(self, run: int) -> list[dict]:
        d = self.path / "runs" / f"{run:02d}" / "cycles"
        if not d.is_dir():
            return []
        out = []
        for p in sorted(d.glob("[0-9][0-9][0-9][0-9].json")):
            out.append(json.loads(p.read_text(encoding="utf-8")))
        for i, c in enumerate(out, 1):
            if c["cycle"] != i:
                raise CrawlError(f"{d}: cycle {i} is missing (found {c['cycle']}); the run directory was edited")
        return out

    def run_result(self, run: int) -> dict | None:
        p = self.path / "runs" / f"{run:02d}" / "run.json"
        return json.loads(p.read_text(encoding="utf-8")) if p.exists() else None

    def run_start(self, run: int) -> dict | None:
        p = self.path / "runs" / f"{run:02d}" / "start.json"
        return json.loads(p.read_text(encoding="utf-8")) if p.exists() else None

    def save_run_start(self, run: int, start: dict) -> None:
        write_text(self.path / "runs" / f"{run:02d}" / "start.json", json.dumps(start, indent=1) + "\n")

    def set_start(self, how: str) -> None:
        """Change how the next runs start (``--resume --start``): crawl.json's ``settings.start``."""
        meta = self.open()
        meta["settings"]["start"] = how
        write_text(self.path / "crawl.json", json.dumps(meta, indent=2) + "\n")

    def save_run(self, run: int, result: dict) -> None:
        write_text(self.path / "runs" / f"{run:02d}" / "run.json", json.dumps(result, indent=1) + "\n")


def run_figures(cycles: list[dict], step_cm: float) -> dict:
    """A run's cross-track error (mean and max of |e| over its path cycles' end poses; measured and true),
    its gaps between cycles and its cycle count."""
    path = [c for c in cycles if c["phase"] == "path"]
    e = np.array([c["after"]["cross_track_cm"] for c in path])
    true = [c["after"].get("true_cross_track_cm") for c in path]
    gaps = np.array([c["gap_s"] for c in cycles if c.get("gap_s") is not None])
    out = {
        "cycles": len(path),
        "return_cycles": len(cycles) - len(path),
        "mean_cross_track_cm": float(np.mean(np.abs(e))) if e.size else None,
        "max_cross_track_cm": float(np.max(np.abs(e))) if e.size else None,
        "step_cm": step_cm,
        "gap_median_s": float(np.median(gaps)) if gaps.size else None,
        "gap_max_s": float(np.max(gaps)) if gaps.size else None,
        "reached_end": bool(path and path[-1].get("at_end")),
    }
    out["mean_over_step"] = out["mean_cross_track_cm"] / step_cm if e.size else None
    if path and all(t is not None for t in true):
        out["true_mean_cross_track_cm"] = float(np.mean(np.abs(true)))
        out["true_mean_over_step"] = out["true_mean_cross_track_cm"] / step_cm
    return out


# ------------------------------------------------------------------------------------------------- learning
def learned_state(meta: dict, crawl: CrawlDir, upto_run: int, grid: np.ndarray):
    """The step model and lateral offsets after runs ``1..upto_run`` (recomputed from the saved cycles, so a
    resumed crawl continues exactly)."""
    headings = meta["headings"]
    offsets = np.zeros_like(grid)
    allc: list[dict] = []
    model = StepModel()
    for r in range(1, upto_run + 1):
        cycles = crawl.cycles(r)
        allc += [c for c in cycles if c.get("moved") is not None]
        path = [c for c in cycles if c["phase"] == "path"]
        offsets = update_offsets(
            grid,
            offsets,
            [c["after"]["sigma_cm"] for c in path],
            [c["after"]["cross_track_cm"] for c in path],
            meta["settings"]["gain"],
        )
        model = StepModel.refit(allc, headings)
    return model, offsets


# ------------------------------------------------------------------------------------------------- the loop
def crawl(
    link,
    source,
    crawl_dir: CrawlDir,
    gaits: dict[str, Gait],
    on_run=None,
    on_cycle=None,
    live=None,
    place=None,
    start: str | None = None,
) -> dict:
    """Walk the crawl's runs (continuing after its last saved cycle); returns the summary.

    ``on_run(run, figures)`` after each run, ``on_cycle(run, cycle, record)`` after each cycle (display);
    ``live``, a :class:`~host_ilc.lab.live.LiveHub`, is shown every cycle (its LUT and feet, then its row with
    the cross-track error) and its Abort stops the crawl as Ctrl-C does.  ``place(placement)``, where the
    crawl's ``settings.start`` is ``hand``: puts the robot back at its start before each run after the first
    (a :class:`~host_ilc.lab.crawl_start.Placement`; :func:`~host_ilc.lab.crawl_start.put_back`); without
    one, a pose source that can place the robot (``sim``, ``emu``: ``source.place``) does.  ``start``
    (``hand``, ``walk``): how the runs to come start from now on, saved in crawl.json under the crawl's lock
    (``--resume --start``; None: as the crawl says, ``walk`` for a crawl.json without it).
    Raises :class:`CrawlInterrupted` on Ctrl-C (after the device aborted) and :class:`LinkError` when the
    device cannot go on (the run directory stays resumable).
    """
    if place is None and hasattr(source, "place"):
        place = lambda p: source.place(link, p.xy, p.heading)  # noqa: E731 (the simulated hand)
    with crawl_dir.locked():
        if start is not None and start != crawl_dir.open()["settings"].get("start", "walk"):
            crawl_dir.set_start(start)
        if live is None:
            return _crawl(link, source, crawl_dir, gaits, on_run, on_cycle, None, place)
        live.run_started(_live_header(crawl_dir, link))
        try:
            summary = _crawl(link, source, crawl_dir, gaits, on_run, on_cycle, live, place)
        except CrawlInterrupted as exc:
            live.stopped(f"interrupted: {exc}; the saved cycles are in {crawl_dir.path}", interrupted=True)
            raise
        except (CrawlError, StartError, LinkError) as exc:
            live.stopped(f"stopped: {exc}")
            raise
        live.stopped(f"done: {len(summary['runs'])} runs in {crawl_dir.path}", summary=None)
        return summary


def _live_header(crawl_dir: CrawlDir, link) -> dict:
    """What the live view shows of a crawl (see :mod:`host_ilc.lab.live`): the step's expected stroke as the
    reference, no MAER, a row per cycle with its cross-track error."""
    meta = crawl_dir.meta
    level = crawl_dir.levels()[0]
    info = link.info
    return {
        "kind": "crawl",
        "title": f"crawl {meta['path']['name']} ({meta['settings']['runs']} runs)",
        "t": (np.arange(level.codes.size) / info.knot_rate_hz).tolist(),
        "y_d": level.x.tolist(),
        "v_max_kv": info.vmax_kv,
        "knot_rate_hz": info.knot_rate_hz,
        "run_dir": str(crawl_dir.path),
        "port": meta.get("port"),
        "firmware": getattr(info, "firmware", None),
    }


def _crawl(link, source, crawl_dir: CrawlDir, gaits, on_run, on_cycle, live, place=None) -> dict:
    meta = crawl_dir.open()
    settings = meta["settings"]
    floor_path = crawl_dir.path_points()
    levels = crawl_dir.levels()
    strokes = [lv.stroke for lv in levels]
    step_cm = max(strokes)
    headings = meta["headings"]
    grid = np.arange(0.0, floor_path.length + 1e-9, step_cm / 2)
    start = np.array(meta["start"]["xy_cm"])
    start_heading = float(meta["start"].get("heading_rad", 0.0))
    clock = TrialClock()
    tables = [(int(lv.codes.size), _crc(lv.codes)) for lv in levels]
    last_end = None
    earlier = 0  # cycles of the earlier runs: the live view numbers the cycles of the whole crawl
    try:
        for run in range(1, settings["runs"] + 1):
            if crawl_dir.run_result(run) is not None:
                earlier += len(crawl_dir.cycles(run)) if live is not None else 0
                continue
            model, offsets = learned_state(meta, crawl_dir, run - 1, grid)
            cycles = crawl_dir.cycles(run)
            last_end = None  # the time between runs (the learning, the hand) is not a gap between cycles
            where = f"--mocap {getattr(source, 'name', '?')}, before run {run}"
            pose = source.pose(link).finite(where)
            if not any(c["phase"] == "path" for c in cycles):
                # the run has not begun its path: the start pose first (again after a resume: it asks nothing
                # of a robot already there, and sees one that was moved meanwhile)
                how, saved = settings.get("start", "walk"), crawl_dir.run_start(run)
                placed = 0
                if run > 1 and how == "hand":
                    pose, placed = put_back(lambda where=where: source.pose(link).finite(where), place, run, start,
                                            start_heading, pose)  # fmt: skip
                if saved is None or placed or saved.get("how") != how:
                    crawl_dir.save_run_start(run, {"how": how, "placements": placed + (saved or {}).get("placements", 0),
                                                   "pose": pose.to_dict()})  # fmt: skip
            if not any(c["phase"] == "path" for c in cycles):
                # back to the start first (not part of the run's figures)
                back = FloorPath("return", np.array([pose.xy, start])) if run > 1 else None
                while back is not None and np.hypot(*(pose.xy - start)) > END_TOLERANCE * step_cm:
                    if sum(c["phase"] == "return" for c in cycles) >= settings["max_cycles"]:
                        raise CrawlError(
                            f"run {run}: the robot did not get back to the start in {settings['max_cycles']} cycles"
                        )
                    back = FloorPath("return", np.array([pose.xy, start]))
                    pose, last_end, rec = _cycle(link, clock, source, crawl_dir, run, cycles, "return", back, 0.0,
                                                 pose, model, np.zeros(0), np.zeros(0), levels, tables, gaits,
                                                 headings, strokes, last_end, live, earlier)  # fmt: skip
                    cycles.append(rec)
                    if on_cycle:
                        on_cycle(run, len(cycles), rec)
            sigma = 0.0
            path_cycles = [c for c in cycles if c["phase"] == "path"]
            if path_cycles:
                sigma = path_cycles[-1]["after"]["sigma_cm"]
            while not (path_cycles and path_cycles[-1].get("at_end")):
                if len(path_cycles) >= settings["max_cycles"]:
                    break
                pose, last_end, rec = _cycle(link, clock, source, crawl_dir, run, cycles, "path", floor_path, sigma,
                                             pose, model, grid, offsets, levels, tables, gaits, headings, strokes,
                                             last_end, live, earlier)  # fmt: skip
                sigma = rec["after"]["sigma_cm"]
                cycles.append(rec)
                path_cycles.append(rec)
                if on_cycle:
                    on_cycle(run, len(cycles), rec)
            figures = run_figures(cycles, step_cm)
            figures["run"] = run
            first = next((c for c in cycles if c["phase"] == "path"), None)
            if first is not None:  # the heading the run's path began at, and how far from the start's
                figures["start_heading_deg"] = float(np.degrees(first["heading_before"]))
                figures["start_heading_offset_deg"] = heading_offset_deg(first["heading_before"], start_heading)
            figures["placements"] = (crawl_dir.run_start(run) or {}).get("placements", 0)
            figures["model"] = model.to_dict()
            crawl_dir.save_run(run, figures)
            earlier += len(cycles)
            model, offsets = learned_state(meta, crawl_dir, run, grid)
            write_text(
                crawl_dir.path / "learning.json",
                json.dumps({"after_run": run, "model": model.to_dict(), "grid_cm": grid.tolist(),
                            "offsets_cm": offsets.tolist()}, indent=1) + "\n",
            )  # fmt: skip
            if on_run:
                on_run(run, figures)
    except KeyboardInterrupt:
        abort_quietly(link)
        raise CrawlInterrupted("stopped by Ctrl-C: the device aborted (output zero, feet off)") from None
    return write_summary(crawl_dir)


def write_summary(crawl_dir: CrawlDir) -> dict:
    meta = crawl_dir.meta
    runs = [crawl_dir.run_result(r) for r in range(1, meta["settings"]["runs"] + 1)]
    runs = [r for r in runs if r is not None]
    first, last = (runs[0], runs[-1]) if runs else (None, None)
    summary = {
        "runs": runs,
        "step_cm": runs[0]["step_cm"] if runs else None,
        "first_over_last": (first["mean_cross_track_cm"] / last["mean_cross_track_cm"])
        if runs and last["mean_cross_track_cm"]
        else None,
    }
    write_text(crawl_dir.path / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


def _crc(codes) -> int:
    import zlib

    return zlib.crc32(np.asarray(codes).astype("<u2").tobytes())


def _cycle(link, clock, source, crawl_dir, run, cycles, phase, path, sigma, pose: Pose, model, grid, offsets,
           levels, tables, gaits, headings, strokes, last_end, live=None, earlier=0):  # fmt: skip
    """Choose, play, measure and save one cycle; returns (pose after, end host time, record).  ``earlier``: the
    cycles of the earlier runs (the live view numbers the cycles of the whole crawl)."""
    t0 = time.monotonic()
    reach = max(strokes)
    choice = choose(path, pose.xy, pose.heading, sigma, headings, strokes, model, grid, offsets)
    step = choice.step
    level = levels[step.level]
    events = feet_events(step, level, gaits)
    t_chosen = time.monotonic()
    number = len(cycles) + 1
    beat = None
    if live is not None:
        live.check_abort()
        itn = earlier + number
        t_knots = np.arange(level.codes.size) / link.info.knot_rate_hz
        label = f"run {run} cycle {number} ({phase}): {step.a}/{step.b} {step.lam:.2f}, level {step.level}"
        live.trial_started(itn, 0, t_knots, level.codes * link.info.kv_per_code, events, label=label)
        beat = live.check_abort
    timing = play_cycle(link, clock, tables[step.level], level.codes, events, beat=beat,
                        on_phase=None if live is None else live.trial_phase)  # fmt: skip
    after = source.pose(link, after_host=timing["end_host_s"]).finite(
        f"--mocap {getattr(source, 'name', '?')}, after cycle {number}"
    )
    t_pose = time.monotonic()
    s, e = progress(path, after.xy, sigma, pose.xy, choice.sigma, reach)
    rec = {
        "run": run,
        "cycle": len(cycles) + 1,
        "phase": phase,
        "step": step.to_dict(),
        "gaits": [step.a, step.b],
        "stroke_cm": level.stroke,
        "feet": [list(ev) for ev in events],
        "predicted_cm": list(choice.predicted),
        "before": _pose_dict(pose, path, sigma, reach),
        "after": {**_pose_dict(after, path, s, reach), "sigma_cm": s, "cross_track_cm": e},
        "heading_before": pose.heading,
        "moved": (after.xy - pose.xy).tolist(),
        "choose_s": t_chosen - t0,
        "t0_host_s": t0,
        "pose_host_s": t_pose,
        "gap_s": (timing["knot0_host_s"] - last_end) if last_end is not None else None,
        **timing,
    }
    rec["at_end"] = walked_to_end(path, s, reach)
    crawl_dir.save_cycle(run, rec["cycle"], rec)
    if live is not None:
        for ev in rec["events"]:
            live.device_event(ev["name"], **{k: v for k, v in ev.items() if k != "name"})
        reach_pct = 100 * abs(e) / reach
        row = {"itn": itn, "attempt": 0, "status": "ok", "maer": None, "true_maer": None, "reason": None,
               "note": f"run {run} {phase}: cross-track {abs(e) * 1e4:.1f} µm ({reach_pct:.1f} % of a step)"}  # fmt: skip
        live.trial_ended(row)
    return after, timing["end_host_s"], rec


def progress(path: FloorPath, xy, sigma: float, came_from, expected: float, reach: float) -> tuple[float, float]:
    """``(arc length, signed cross-track)`` (cm) of a robot at ``xy`` that moved there from ``came_from`` at arc
    length ``sigma``, expected at arc length ``expected``: progress along the path
    (:meth:`~host_ilc.lab.paths.FloorPath.follow`), for a robot whose longest stroke is ``reach`` cm."""
    xy, came_from = np.asarray(xy, dtype=float), np.asarray(came_from, dtype=float)
    off0 = float(np.hypot(*(came_from - path.at(sigma))))
    s, e = path.follow(xy, sigma, float(np.hypot(*(xy - came_from))), expected, off0, FOLLOW_SLACK * reach,
                       FOLLOW_TIE * reach)  # fmt: skip
    return float(s[0]), float(e[0])


def walked_to_end(path: FloorPath, sigma: float, reach: float) -> bool:
    """Whether progress ``sigma`` (cm) has walked the whole path, to within :data:`END_TOLERANCE` strokes of its
    end (progress, not distance: a figure-8 passes its end point half-way)."""
    return bool(sigma >= path.length - END_TOLERANCE * reach)


def _pose_dict(pose: Pose, path, sigma, reach) -> dict:
    d = pose.to_dict()
    if pose.truth is not None:
        _s, e = progress(path, pose.truth.xy, sigma, pose.xy, sigma, reach)
        d["true_cross_track_cm"] = e
    return d


__all__ = [
    "FORMAT",
    "LEVEL_FRACTIONS",
    "CrawlDir",
    "CrawlError",
    "CrawlInterrupted",
    "Level",
    "crawl",
    "feet_events",
    "make_levels",
    "play_cycle",
    "progress",
    "run_figures",
    "walked_to_end",
]
