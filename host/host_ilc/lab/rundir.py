"""The run directory of ``host-ilc learn``: everything a run did, readable without host-ilc.

Layout (CSV has a header line; JSON is plain; units in the column names)::

    run.json            what was run: law, trajectory, gait, settings, versions, hashes (frozen at the start)
    robot.toml          the robot configuration, as given
    plant.toml          the nominal plant the law and eq. 16 use
    gait.toml           the gait the feet follow (learn runs; host_ilc.robot.gait)
    trajectory.csv      t_s, y_d_cm: the desired displacement on the knot grid
    trials/0000/        one directory per trial, named by its ITN (the paper's iteration number: ITN 0 plays the
                        initial input), written whole or not at all; a failed attempt at ITN 3 is
                        trials/0003-failed1/ (then -failed2, ...), and the attempt that succeeds is trials/0003/
        trial.json      itn, attempt (from 1: a retry is the next attempt), status (ok | failed) and why, MAER,
                        clamping, timing, clock sync, device events
        input.csv       t_s, u (the law's input), v_cmd_kv, code, v_played_kv: the LUT as played
        measured.csv    t_source_s, x_cm: the measurement as the source gave it
        aligned.csv     t_s, y_d_cm, y_cm, e_cm: on the knot grid (ok trials)
        aligned_frames.csv  t_s, x_cm: every frame inside the trial, in trial time (for identification)
    probe/              learn --first-trial probe: the probe trial played before ITN 0 (trial.json, input.csv,
                        aligned.csv with y_cm, measured.csv), written whole or not at all; not an ITN
    summary.json        per-trial MAER and status, the floor and its plant, the stop reason (rewritten after
                        every trial)
    summary.csv         itn, attempt, status, maer_percent, clamped_knots, below_vmin_knots, dir

Every file is written atomically, and a trial's directory is renamed into
place only once all its files are on disk, so a crash or a kill at any
moment leaves either the whole trial or none of it; ``learn --resume``
replays the saved trials through the law (which restores its state exactly)
and goes on with the next one.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.atomic import write_csv, write_text
from host_ilc.errors import HostILCError
from host_ilc.portable import lock_file, unlock_file

FORMAT = "host-ilc-run/2"
#: Formats :meth:`RunDir.open` reads (a host-ilc 0.2 run, ``/1``, numbers its trials by playback: report reads it).
READABLE = ("host-ilc-run/1", FORMAT)
LOSSLESS = "%.17g"
#: The fields of a run's JSON files (``learn`` and ``crawl``) that carry the host's clock: times and durations on
#: it, the device's clock readings, the clock sync's fit, the command line.  A seeded simulation (``sim://``,
#: ``emu://``) repeats every other field and every CSV to the last digit, whatever the machine's load
#: (:func:`clock_free`; ``tests/test_reproducible.py``).
CLOCK_FIELDS = frozenset({"clock", "durations", "created_unix", "command", "device_us", "start_us", "choose_s",
                          "prepare_s", "gap_s", "gap_max_s", "gap_median_s", "waited_s"})  # fmt: skip


def clock_free(value):
    """``value`` (a run's parsed JSON) without its :data:`CLOCK_FIELDS` and the keys ending ``_host_s`` (host
    clock times): what a seeded simulation repeats exactly."""
    if isinstance(value, dict):
        return {k: clock_free(v) for k, v in value.items() if k not in CLOCK_FIELDS and not k.endswith("_host_s")}
    if isinstance(value, list):
        return [clock_free(v) for v in value]
    return value


def lock_dir(path: Path, command: str, error: type[Exception]) -> int:
    """Take ``path/.lock`` (exclusive, :func:`host_ilc.portable.lock_file`: the operating system frees it when
    the process dies, so a killed run never leaves a stale lock) and return its descriptor; release it with
    :func:`unlock_dir`.

    Raises ``error``, naming the directory and the ``command`` that uses it (``learn``, ``crawl``), when
    another process holds the lock.
    """
    fd = lock_file(Path(path) / ".lock")
    if fd is None:
        raise error(f"{path} is in use by another host-ilc {command}; wait for it or stop it")
    return fd


def unlock_dir(path: Path, fd: int, remove: bool = False) -> None:
    """Release the lock :func:`lock_dir` took; ``remove`` also deletes the ``.lock`` file (after a clean finish)."""
    unlock_file(fd, Path(path) / ".lock", remove=remove)


class RunDirError(HostILCError, ValueError):
    """A run directory that cannot be created, read or resumed."""


@dataclass
class SavedTrial:
    """A trial read back from its directory."""

    number: int
    meta: dict
    u: np.ndarray
    volts: np.ndarray
    codes: np.ndarray
    y: np.ndarray | None
    e: np.ndarray | None

    @property
    def ok(self) -> bool:
        return self.meta["status"] == "ok"

    attempt: int = 0  # 0: the directory NNNN; j: NNNN-failedj

    @property
    def name(self) -> str:
        return trial_dir_name(self.number, self.attempt)

    @property
    def iteration(self) -> int:
        """The trial's ITN (``itn`` in trial.json; ``iteration`` in format 1)."""
        return int(self.meta.get("itn", self.meta.get("iteration")))

    @property
    def maer(self) -> float | None:
        return self.meta.get("maer")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV written by this module (numbers with a header)."""
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise RunDirError(f"{path}: empty file")
    names = rows[0]
    try:
        data = np.array([[float(v) for v in row] for row in rows[1:] if row], dtype=float).reshape(-1, len(names))
    except ValueError as exc:
        raise RunDirError(f"{path}: not a numeric CSV ({exc})") from None
    return {name: data[:, i] for i, name in enumerate(names)}


class RunDir:
    """A run directory (see the module docstring).  Hold :meth:`lock` while writing to it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock_fd: int | None = None

    @property
    def trials_dir(self) -> Path:
        return self.path / "trials"

    def exists(self) -> bool:
        return (self.path / "run.json").exists()

    # ---------------------------------------------------------------- creation
    @classmethod
    def create(
        cls,
        path,
        meta: dict,
        robot_toml: str,
        plant_toml: str,
        t: np.ndarray | None,
        y_d: np.ndarray | None,
        files: dict[str, str] | None = None,
    ) -> RunDir:
        """A new run directory (``t, y_d``: the desired trajectory, or None for runs without one, e.g. identify;
        ``files``: more text files by name, e.g. ``gait.toml``)."""
        run = cls(path)
        if run.exists():
            raise RunDirError(f"{run.path} already holds a run; continue it with --resume, or choose another --run-dir")
        if run.path.exists() and any(run.path.iterdir()):
            raise RunDirError(
                f"{run.path} exists, is not empty and holds no run (no run.json: perhaps a run that never started); "
                "choose another --run-dir or remove it"
            )
        run.trials_dir.mkdir(parents=True, exist_ok=True)
        run.lock(str(meta.get("kind", "learn")))
        write_text(run.path / "robot.toml", robot_toml)
        write_text(run.path / "plant.toml", plant_toml)
        for name, text in (files or {}).items():
            write_text(run.path / name, text)
        if t is not None:
            write_csv(run.path / "trajectory.csv", {"t_s": t, "y_d_cm": y_d}, fmt=LOSSLESS)
        write_text(run.path / "run.json", json.dumps({"format": FORMAT, **meta}, indent=2) + "\n")  # last: marks a run
        return run

    @classmethod
    def open(cls, path) -> RunDir:
        run = cls(path)
        if not run.exists():
            raise RunDirError(f"{run.path} is not a host-ilc run directory (no run.json); check the path")
        meta = run.meta
        if meta.get("format") not in READABLE:
            raise RunDirError(
                f"{run.path}/run.json: format {meta.get('format')!r}; this host-ilc reads {', '.join(READABLE)}"
            )
        return run

    @property
    def meta(self) -> dict:
        try:
            return json.loads((self.path / "run.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirError(f"{self.path}/run.json cannot be read: {exc}") from None

    def lock(self, command: str | None = None) -> None:
        """Take the run's lock (one process per run directory); ``command`` names the run's kind in the message
        a second process gets (default: ``run.json``'s ``kind``, else ``learn``)."""
        if command is None:
            try:
                command = str(self.meta.get("kind", "learn"))
            except RunDirError:
                command = "learn"
        self._lock_fd = lock_dir(self.path, command, RunDirError)

    def unlock(self, remove: bool = False) -> None:
        """Release the lock; ``remove`` also deletes the ``.lock`` file (after a clean finish)."""
        if self._lock_fd is not None:
            unlock_dir(self.path, self._lock_fd, remove=remove)
            self._lock_fd = None

    def note_resume(self, port: str, mocap: str, command: list[str] | None) -> None:
        """Record in run.json that the run was resumed, on which port and with which measurement source (the
        run's frozen settings stay as they were)."""
        import time

        meta = self.meta
        meta.setdefault("resumes", []).append({"unix": time.time(), "port": port, "mocap": mocap, "command": command})
        write_text(self.path / "run.json", json.dumps(meta, indent=2) + "\n")

    @property
    def format(self) -> str:
        return self.meta.get("format", "")

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        path = self.path / "trajectory.csv"
        if not path.exists():
            raise RunDirError(f"{path} is missing: this run has no reference trajectory (an identify run?)")
        cols = read_csv(path)
        if not {"t_s", "y_d_cm"} <= set(cols):
            raise RunDirError(f"{path}: columns t_s,y_d_cm expected, found {','.join(cols)}")
        return cols["t_s"], cols["y_d_cm"]

    # ---------------------------------------------------------------- trials
    def clean_partial(self) -> list[str]:
        """Remove half-written trial directories a crash left behind; returns their names."""
        removed = []
        for p in [*self.trials_dir.glob(".*.tmp*"), *self.path.glob(".probe.tmp*")]:
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p.name)
        return removed

    def trial_names(self) -> list[tuple[int, int]]:
        """``(number, attempt)`` of every trial directory, in the order they were played."""
        if not self.trials_dir.is_dir():
            raise RunDirError(f"{self.trials_dir} is missing; the run directory is damaged")
        found = []
        for p in self.trials_dir.iterdir():
            if not p.is_dir() or p.name.startswith("."):
                continue
            parsed = parse_trial_dir_name(p.name)
            if parsed is None:
                raise RunDirError(
                    f"{self.trials_dir}/{p.name} is not a trial directory (they are named 0000, 0001, ... and "
                    "0003-failed1 for a failed attempt); move it away"
                )
            found.append(parsed)
        # a number's failed attempts were played before the attempt that succeeded
        return sorted(found, key=lambda na: (na[0], na[1] == 0, na[1]))

    def trial_numbers(self) -> list[int]:
        """The numbers (ITNs) of the trials that succeeded or were saved without an attempt suffix."""
        return [n for n, a in self.trial_names() if a == 0]

    def load_trial(self, number: int, attempt: int = 0) -> SavedTrial:
        d = self.trials_dir / trial_dir_name(number, attempt)
        try:
            meta = json.loads((d / "trial.json").read_text(encoding="utf-8"))
            inp = read_csv(d / "input.csv")
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirError(f"{d}: cannot read the trial ({exc}); the run directory is damaged") from None
        missing = [k for k in ("status",) if k not in meta] + [c for c in ("code", "v_played_kv") if c not in inp]
        if "itn" not in meta and "iteration" not in meta:
            missing.append("itn")
        if missing:
            raise RunDirError(f"{d}: trial.json or input.csv lacks {missing[0]!r}; the run directory is damaged")
        y = e = None
        if (d / "aligned.csv").exists():
            al = read_csv(d / "aligned.csv")
            if "y_cm" not in al or al["y_cm"].shape != inp["v_played_kv"].shape:
                raise RunDirError(f"{d}/aligned.csv is incomplete; the run directory is damaged")
            y, e = al["y_cm"], al.get("e_cm")
        return SavedTrial(
            number, meta, inp.get("u", inp["v_played_kv"]), inp["v_played_kv"], inp["code"].astype(int), y, e, attempt
        )

    def trials(self) -> list[SavedTrial]:
        """Every saved trial, in playing order; a gap in the numbers is an error (the run cannot be resumed)."""
        names = self.trial_names()
        numbers = sorted({n for n, _ in names})
        if numbers != list(range(len(numbers))):
            missing = sorted(set(range(max(numbers) + 1)) - set(numbers))
            raise RunDirError(f"{self.trials_dir}: trial {missing[0]:04d} is missing; the run cannot be resumed")
        for n in numbers:
            attempts = sorted(a for m, a in names if m == n and a)
            if attempts != list(range(1, len(attempts) + 1)):
                gap = sorted(set(range(1, max(attempts) + 1)) - set(attempts))[0]
                raise RunDirError(f"{self.trials_dir}: {trial_dir_name(n, gap)} is missing; the run cannot be resumed")
        return [self.load_trial(n, a) for n, a in names]

    def best_trial(self, ok: list[SavedTrial]) -> SavedTrial:
        """The run's best of its successful trials ``ok``: the one its summary names (``best_itn`` with its
        ``best_basis``: chosen on the law's estimate or the denoised MAER, never one trial's noisy measured MAER),
        else (a run made before the summary said how) the lowest measured MAER."""
        try:
            summary = json.loads((self.path / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            summary = {}
        if isinstance(summary, dict) and summary.get("best_basis"):
            named = [t for t in ok if t.number == summary.get("best_itn")]
            if named:
                return named[0]
        return min(ok, key=lambda t: t.maer if t.maer is not None else math.inf)

    def save_trial(self, number: int, meta: dict, csvs: dict[str, dict[str, np.ndarray]], attempt: int = 0) -> Path:
        """Write a trial's files into a temporary directory, then rename it into place (all or nothing)."""
        name = trial_dir_name(number, attempt)
        return _write_whole(self.trials_dir / name, meta, csvs, f"trial {name} would be duplicated")

    def save_probe(self, meta: dict, csvs: dict[str, dict[str, np.ndarray]]) -> Path:
        """Write ``learn``'s probe trial (played before ITN 0) into ``probe/``, all or nothing."""
        return _write_whole(self.path / "probe", meta, csvs, "the probe trial would be played twice")

    def load_probe(self) -> dict | None:
        """The saved probe trial, ``{"t", "volts", "y"}`` (s, kV played, cm at the knots), or None."""
        d = self.path / "probe"
        if not d.is_dir():
            return None
        try:
            inp, al = read_csv(d / "input.csv"), read_csv(d / "aligned.csv")
            out = {"t": inp["t_s"], "volts": inp["v_played_kv"], "y": al["y_cm"]}
        except (OSError, KeyError, ValueError) as exc:
            raise RunDirError(f"{d}: cannot read the probe trial ({exc}); the run directory is damaged") from None
        if not (out["t"].shape == out["volts"].shape == out["y"].shape) or out["t"].size < 2:
            raise RunDirError(f"{d}: the probe's input.csv and aligned.csv differ in length; the run is damaged")
        return out

    def write_summary(self, summary: dict) -> None:
        write_text(self.path / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
        lines = ["itn,attempt,status,maer_percent,clamped_knots,below_vmin_knots,dir"]
        for row in summary["trials"]:
            maer = "" if row["maer"] is None else f"{row['maer']:.6g}"
            clamp = row.get("clamp") or {}
            lines.append(
                f"{row['itn']},{row.get('attempt', 0)},{row['status']},{maer},{clamp.get('at_vmax', '')},"
                f"{clamp.get('below_vmin', '')},{row.get('dir', '')}"
            )
        write_text(self.path / "summary.csv", "\n".join(lines) + "\n")


def _write_whole(final: Path, meta: dict, csvs: dict[str, dict[str, np.ndarray]], twice: str) -> Path:
    """A trial's files (``csvs`` and ``trial.json``) written into ``.NAME.tmpPID`` beside ``final``, synced, and
    renamed to ``final``: all or nothing.  ``twice`` says why an existing ``final`` is an error."""
    if final.exists():
        raise RunDirError(f"{final} exists already: {twice}")
    tmp = final.parent / f".{final.name}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for file, cols in csvs.items():
        write_csv(tmp / file, cols, fmt=LOSSLESS)
    write_text(tmp / "trial.json", json.dumps(meta, indent=2, default=_json_default) + "\n")
    _fsync_dir(tmp)
    os.rename(tmp, final)
    _fsync_dir(final.parent)
    return final


def trial_dir_name(number: int, attempt: int = 0) -> str:
    """``0003`` for trial (ITN) 3; ``0003-failed2`` for its second failed attempt."""
    return f"{number:04d}" if attempt == 0 else f"{number:04d}-failed{attempt}"


def parse_trial_dir_name(name: str) -> tuple[int, int] | None:
    """``(number, attempt)`` of a trial directory's name, or None if it is not one."""
    head, sep, tail = name.partition("-failed")
    if not (head.isdigit() and len(head) == 4):
        return None
    if not sep:
        return int(head), 0
    if not tail.isdigit() or int(tail) < 1 or tail != str(int(tail)):
        return None
    return int(head), int(tail)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")
