"""The run directory of ``host-ilc learn``: everything a run did, readable without host-ilc.

Layout (CSV has a header line; JSON is plain; units in the column names)::

    run.json            what was run: law, trajectory, settings, versions, hashes (frozen at the start)
    robot.toml          the robot configuration, as given
    plant.toml          the nominal plant the law and eq. 16 use
    trajectory.csv      t_s, y_d_cm: the desired displacement on the knot grid
    trials/0000/        one directory per trial (playback), written whole or not at all
        trial.json      status (ok | failed) and why, ITN, MAER, timing, clock sync, device events
        input.csv       t_s, u (the law's input), v_cmd_kv, code, v_played_kv: the LUT as played
        measured.csv    t_source_s, x_cm: the measurement as the source gave it
        aligned.csv     t_s, y_d_cm, y_cm, e_cm: on the knot grid (ok trials)
        aligned_frames.csv  t_s, x_cm: every frame inside the trial, in trial time (for identification)
    summary.json        per-trial MAER and status, the stop reason (rewritten after every trial)
    summary.csv         trial, itn, status, maer_percent

Every file is written atomically, and a trial's directory is renamed into
place only once all its files are on disk, so a crash or a kill at any
moment leaves either the whole trial or none of it; ``learn --resume``
replays the saved trials through the law (which restores its state exactly)
and goes on with the next one.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_ilc.atomic import write_csv, write_text
from host_ilc.errors import HostILCError

FORMAT = "host-ilc-run/1"
LOSSLESS = "%.17g"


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

    @property
    def iteration(self) -> int:
        return int(self.meta["iteration"])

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
        cls, path, meta: dict, robot_toml: str, plant_toml: str, t: np.ndarray | None, y_d: np.ndarray | None
    ) -> RunDir:
        """A new run directory (``t, y_d``: the desired trajectory, or None for runs without one, e.g. identify)."""
        run = cls(path)
        if run.exists():
            raise RunDirError(f"{run.path} already holds a run; continue it with --resume, or choose another --run-dir")
        if run.path.exists() and any(run.path.iterdir()):
            raise RunDirError(
                f"{run.path} exists, is not empty and holds no run (no run.json: perhaps a run that never started); "
                "choose another --run-dir or remove it"
            )
        run.trials_dir.mkdir(parents=True, exist_ok=True)
        run.lock()
        write_text(run.path / "robot.toml", robot_toml)
        write_text(run.path / "plant.toml", plant_toml)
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
        if meta.get("format") != FORMAT:
            raise RunDirError(f"{run.path}/run.json: format {meta.get('format')!r}, this host-ilc reads {FORMAT!r}")
        return run

    @property
    def meta(self) -> dict:
        try:
            return json.loads((self.path / "run.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirError(f"{self.path}/run.json cannot be read: {exc}") from None

    def lock(self) -> None:
        """Take the run's lock (one learn process per run directory)."""
        fd = os.open(self.path / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunDirError(f"{self.path} is in use by another host-ilc learn; wait for it or stop it") from None
        self._lock_fd = fd

    def unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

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
        for p in self.trials_dir.glob(".*.tmp*"):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p.name)
        return removed

    def trial_numbers(self) -> list[int]:
        if not self.trials_dir.is_dir():
            raise RunDirError(f"{self.trials_dir} is missing; the run directory is damaged")
        names = [p.name for p in self.trials_dir.iterdir() if p.is_dir() and not p.name.startswith(".")]
        odd = [n for n in names if not (n.isdigit() and len(n) == 4)]
        if odd:
            raise RunDirError(
                f"{self.trials_dir}/{odd[0]} is not a trial directory (they are named 0000, 0001, ...); move it away"
            )
        return sorted(int(n) for n in names)

    def load_trial(self, number: int) -> SavedTrial:
        d = self.trials_dir / f"{number:04d}"
        try:
            meta = json.loads((d / "trial.json").read_text(encoding="utf-8"))
            inp = read_csv(d / "input.csv")
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirError(f"{d}: cannot read the trial ({exc}); the run directory is damaged") from None
        missing = [k for k in ("status", "iteration") if k not in meta] + [
            c for c in ("code", "v_played_kv") if c not in inp
        ]
        if missing:
            raise RunDirError(f"{d}: trial.json or input.csv lacks {missing[0]!r}; the run directory is damaged")
        y = e = None
        if (d / "aligned.csv").exists():
            al = read_csv(d / "aligned.csv")
            if "y_cm" not in al or al["y_cm"].shape != inp["v_played_kv"].shape:
                raise RunDirError(f"{d}/aligned.csv is incomplete; the run directory is damaged")
            y, e = al["y_cm"], al.get("e_cm")
        return SavedTrial(
            number, meta, inp.get("u", inp["v_played_kv"]), inp["v_played_kv"], inp["code"].astype(int), y, e
        )

    def trials(self) -> list[SavedTrial]:
        numbers = self.trial_numbers()
        if numbers != list(range(len(numbers))):
            missing = sorted(set(range(max(numbers) + 1)) - set(numbers))
            raise RunDirError(f"{self.trials_dir}: trial {missing[0]:04d} is missing; the run cannot be resumed")
        return [self.load_trial(n) for n in numbers]

    def save_trial(self, number: int, meta: dict, csvs: dict[str, dict[str, np.ndarray]]) -> Path:
        """Write a trial's files into a temporary directory, then rename it into place (all or nothing)."""
        final = self.trials_dir / f"{number:04d}"
        if final.exists():
            raise RunDirError(f"{final} exists already: trial {number} would be duplicated")
        tmp = self.trials_dir / f".{number:04d}.tmp{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for name, cols in csvs.items():
            write_csv(tmp / name, cols, fmt=LOSSLESS)
        write_text(tmp / "trial.json", json.dumps(meta, indent=2, default=_json_default) + "\n")
        _fsync_dir(tmp)
        os.rename(tmp, final)
        _fsync_dir(self.trials_dir)
        return final

    def write_summary(self, summary: dict) -> None:
        write_text(self.path / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
        lines = ["trial,itn,status,maer_percent"]
        for row in summary["trials"]:
            maer = "" if row["maer"] is None else f"{row['maer']:.6g}"
            lines.append(f"{row['trial']},{row['itn']},{row['status']},{maer}")
        write_text(self.path / "summary.csv", "\n".join(lines) + "\n")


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
