"""Reference trajectories: the paper's ``S`` (eq. 28) and ``M`` (eq. 29), and user CSV files.

A trajectory is a desired displacement ``y_d(t)`` in cm over a trial of
duration ``T`` in s, starting at rest at 0.  User files are CSV with the
header ``t,y`` (s, cm)::

    t,y
    0.0,0.0
    0.1,0.0005
    ...

They are validated (the message gives the file, line and time of the first
problem) and resampled onto the trial grid with a shape-preserving C¹ cubic
(PCHIP), which reproduces the file's values exactly at its own sample times
and never overshoots them.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator

from host_ilc.errors import TrajectoryError
from host_ilc.textfile import read_text

#: Largest displacement a reference may ask for, cm (the paper's 2 cm).
DEFAULT_LIMIT_CM = 2.0
#: Fastest reference speed accepted, cm/s (20× the paper's fastest).
DEFAULT_MAX_SPEED = 1.0
#: Largest reference acceleration accepted, cm/s² (100× the paper's largest);
#: a kink (jump in slope) shows up as an acceleration spike at the file's resolution.
DEFAULT_MAX_ACCEL = 1.0
#: Highest start displacement accepted, cm: trials start with the robot at rest at 0.
START_TOLERANCE_CM = 1e-4


def y_s(t: np.ndarray) -> np.ndarray:
    """Eq. 28, the ``S`` trajectory (cm) at times ``t`` (s)."""
    t = np.asarray(t, dtype=float)
    return np.select(
        [t <= 4.0, t <= 20.0],
        [3.0 * t**2 / 2000.0, -3.0 * (t - 20.0) ** 2 / 8000.0 + 0.12],
        default=0.12,
    )


def y_m(t: np.ndarray) -> np.ndarray:
    """Eq. 29, the ``M`` trajectory (cm) at times ``t`` (s)."""
    t = np.asarray(t, dtype=float)
    return np.select(
        [t <= 5, t <= 10, t <= 15, t <= 25, t <= 30, t <= 35, t <= 40],
        [
            t**2 / 200.0,
            -((t - 10.0) ** 2) / 200.0 + 0.25,
            -3.0 * (t - 10.0) ** 2 / 1000.0 + 0.25,
            3.0 * (t - 20.0) ** 2 / 1000.0 + 0.1,
            -3.0 * (t - 30.0) ** 2 / 1000.0 + 0.25,
            -((t - 30.0) ** 2) / 200.0 + 0.25,
            (t - 40.0) ** 2 / 200.0,
        ],
        default=0.0,
    )


BUILTIN = {"S": (y_s, 20.0), "M": (y_m, 40.0)}


@dataclass(frozen=True)
class Trajectory:
    """A desired displacement over one trial.

    Attributes
    ----------
    name : str
        ``S``, ``M`` or the CSV path.
    duration : float
        Trial length in s.
    """

    name: str
    duration: float
    _func: object = None
    _knots_t: np.ndarray | None = None
    _knots_y: np.ndarray | None = None

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Desired displacement (cm) at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        if self._func is not None:
            return self._func(t)
        assert self._knots_t is not None and self._knots_y is not None
        tc = np.clip(t, 0.0, self.duration)
        out = PchipInterpolator(self._knots_t, self._knots_y, extrapolate=False)(tc)
        # at the file's own sample times return its values exactly (the cubic rounds at interval ends)
        idx = np.searchsorted(self._knots_t, tc)
        idx = np.minimum(idx, self._knots_t.size - 1)
        hit = self._knots_t[idx] == tc
        out[hit] = self._knots_y[idx[hit]]
        return out

    def grid(self, dt: float) -> np.ndarray:
        """Trial sample times ``0, dt, …, T`` (s); ``T/dt`` must be (close to) an integer."""
        return trial_grid(self.duration, dt)

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(t, y_d)`` on the trial grid."""
        t = self.grid(dt)
        return t, self(t)


def trial_grid(duration: float, dt: float) -> np.ndarray:
    """Sample times ``j·dt``, ``j = 0..N`` with ``N = round(duration/dt)``."""
    if not (dt > 0 and math.isfinite(dt)):
        raise TrajectoryError(f"sample time dt = {dt!r} s must be a positive number, e.g. --dt 0.01")
    steps = duration / dt
    n = round(steps)
    if n < 2:
        raise TrajectoryError(f"dt = {dt} s is too coarse for a {duration} s trial; use dt ≤ {duration / 2} s")
    if abs(steps - n) > 1e-6 * max(1.0, steps):
        raise TrajectoryError(
            f"the trial duration {duration} s is not a whole number of samples of dt = {dt} s; "
            f"choose dt so that duration/dt is an integer (e.g. {duration / max(n, 1):.6g} s)."
        )
    return np.arange(n + 1) * dt


def builtin(name: str, duration: float | None = None) -> Trajectory:
    """The paper's ``S`` (20 s) or ``M`` (40 s) trajectory."""
    func, default_duration = BUILTIN[name]
    value = default_duration if duration is None else duration
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise TrajectoryError(f"trial duration {duration!r} s must be a positive number, e.g. --duration 40")
    return Trajectory(name=name, duration=float(value), _func=func)


def load(spec: str, duration: float | None = None, **limits: float) -> Trajectory:
    """``S``, ``M`` or a CSV path; the result is validated (see :func:`validate`)."""
    if spec in BUILTIN:
        traj = builtin(spec, duration)
    else:
        traj = from_csv(spec, **limits)
        if duration is not None and duration != traj.duration:
            raise TrajectoryError(
                f"{spec}: the file ends at t = {traj.duration} s; --duration {duration} does not match. "
                "Leave --duration out for CSV trajectories."
            )
    return traj


def from_csv(
    path: str | Path,
    limit: float = DEFAULT_LIMIT_CM,
    max_speed: float = DEFAULT_MAX_SPEED,
    max_accel: float = DEFAULT_MAX_ACCEL,
) -> Trajectory:
    """Read and validate a ``t,y`` CSV file (s, cm).

    Raises
    ------
    TrajectoryError
        Naming the file, line and time of the first problem and the fix.
    """
    path = Path(path)
    try:
        text = read_text(path, TrajectoryError, "trajectory")  # a spreadsheet's BOM is dropped
    except FileNotFoundError:
        raise TrajectoryError(
            f"trajectory {str(path)!r} is neither S, M nor an existing CSV file; give S, M or a path to a 't,y' CSV."
        ) from None
    except OSError as exc:
        raise TrajectoryError(f"trajectory {str(path)!r} cannot be read: {exc.strerror}.") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    rows = []
    try:
        for row in reader:
            rows.append((reader.line_num, row))
    except csv.Error as exc:
        raise TrajectoryError(
            f"{path}:{reader.line_num}: not a 't,y' CSV line ({exc}); every line holds two numbers."
        ) from None
    rows = [(line, row) for line, row in rows if row and any(cell.strip() for cell in row)]
    if not rows:
        raise TrajectoryError(f"{path}: the file is empty; it needs a header 't,y' and at least two rows.")
    header_line, header = rows[0]
    if [cell.strip().lower() for cell in header] != ["t", "y"]:
        raise TrajectoryError(
            f"{path}:{header_line}: the header is {','.join(header)!r}; it must be exactly 't,y' "
            "(time in s, displacement in cm)."
        )
    t_vals: list[float] = []
    y_vals: list[float] = []
    lines: list[int] = []
    for line, row in rows[1:]:
        if len(row) != 2:
            raise TrajectoryError(f"{path}:{line}: expected 2 columns (t,y), found {len(row)}: {','.join(row)!r}.")
        try:
            tv, yv = float(row[0]), float(row[1])
        except ValueError:
            raise TrajectoryError(f"{path}:{line}: {','.join(row)!r} is not two numbers (t in s, y in cm).") from None
        t_vals.append(tv)
        y_vals.append(yv)
        lines.append(line)
    t = np.array(t_vals)
    y = np.array(y_vals)
    validate(t, y, source=str(path), lines=lines, limit=limit, max_speed=max_speed, max_accel=max_accel)
    return Trajectory(name=str(path), duration=float(t[-1]), _knots_t=t, _knots_y=y)


def validate(
    t: np.ndarray,
    y: np.ndarray,
    source: str = "trajectory",
    lines: list[int] | None = None,
    limit: float = DEFAULT_LIMIT_CM,
    max_speed: float = DEFAULT_MAX_SPEED,
    max_accel: float = DEFAULT_MAX_ACCEL,
) -> None:
    """Check a sampled reference; raise :class:`TrajectoryError` at the first problem.

    Checks, in order: at least two samples; finite values; time starting at 0
    and strictly increasing; start at rest at 0 cm; ``|y| ≤ limit`` (cm); no
    jump in value (speed above ``max_speed`` cm/s between two samples); no
    jump in slope (acceleration above ``max_accel`` cm/s² at a sample).
    """

    def at(i: int) -> str:
        where = f"{source}:{lines[i]}" if lines else source
        return f"{where}: at t = {t[i]:.6g} s"

    if len(t) < 2:
        raise TrajectoryError(f"{source}: needs at least two samples, found {len(t)}.")
    for i in range(len(t)):
        if not (math.isfinite(t[i]) and math.isfinite(y[i])):
            where = f"{source}:{lines[i]}" if lines else source
            raise TrajectoryError(
                f"{where}: non-finite value at t = {float(t[i]):.6g} s (y = {float(y[i]):.6g}); every t and y must be a finite number."
            )
    if t[0] != 0.0:
        raise TrajectoryError(f"{at(0)}: the first time must be 0 s (trials start at t = 0); shift the times.")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise TrajectoryError(
            f"{at(i)}: time is not increasing (previous sample at t = {t[i - 1]:.6g} s); sort the rows and remove duplicates."
        )
    if abs(y[0]) > START_TOLERANCE_CM:
        raise TrajectoryError(
            f"{at(0)}: y = {y[0]:.6g} cm, but each trial starts with the robot at rest at 0 cm; "
            "subtract the offset so the reference starts at 0."
        )
    over = np.flatnonzero(np.abs(y) > limit)
    if over.size:
        i = int(over[0])
        raise TrajectoryError(
            f"{at(i)}: y = {y[i]:.6g} cm exceeds the displacement limit of {limit} cm "
            "(high-voltage breakdown risk); scale the trajectory down."
        )
    slope = np.diff(y) / steps
    fast = np.flatnonzero(np.abs(slope) > max_speed)
    if fast.size:
        i = int(fast[0])
        raise TrajectoryError(
            f"{at(i + 1)}: jump in value: y changes by {y[i + 1] - y[i]:.6g} cm in {steps[i]:.6g} s "
            f"({abs(slope[i]):.3g} cm/s, limit {max_speed} cm/s); make the reference smooth (no steps)."
        )
    if len(t) >= 3:
        accel = np.diff(slope) / (0.5 * (steps[1:] + steps[:-1]))
        kink = np.flatnonzero(np.abs(accel) > max_accel)
        if kink.size:
            i = int(kink[0]) + 1
            raise TrajectoryError(
                f"{at(i)}: jump in slope from {slope[i - 1]:.6g} to {slope[i]:.6g} cm/s "
                f"({abs(accel[i - 1]):.3g} cm/s², limit {max_accel} cm/s²); round off the corner "
                "(a kink asks the D² law for an impulse of voltage)."
            )
