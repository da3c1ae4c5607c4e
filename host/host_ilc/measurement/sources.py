"""The displacement and pose sources by name: :func:`open_source` (``learn``, ``identify``) and
:func:`open_pose_source` (``crawl``) build one from a ``--mocap`` spec; the simulated device's camera and the
CSV exports live here.

Sources:

``sim``      the in-process simulated device's motion-capture stream (``sim://`` ports)
``emu``      the simulated robot driven by the emulated firmware's output (``emu://`` ports;
             :mod:`~host_ilc.measurement.emulated`, :mod:`~host_ilc.measurement.crawl_emu`)
``csv:...``  a CSV export per trial from a motion-capture system (see :class:`CsvSource`)
``natnet:...`` OptiTrack Motive's live NatNet stream (:mod:`host_ilc.measurement.natnet`; ``docs/natnet.md``)

Another live source implements the same two methods (:class:`~host_ilc.measurement.base.MeasurementSource`); see
``docs/learn.md`` for the interface.
"""

from __future__ import annotations

import difflib
import fnmatch
import glob
import math
import time
import urllib.parse
from pathlib import Path

import numpy as np

from host_ilc.measurement.base import (
    Measurement,
    MeasurementError,
    MeasurementSettingError,
    MeasurementSource,
    TrialTiming,
    align,
    frames_on_trial_time,
    rest_zero,
)
from host_ilc.measurement.emulated import EmulatedRobotSource
from host_ilc.measurement.pose import PoseSource, SimPoseSource


# ---------------------------------------------------------------- simulated device
class SimMocapSource:
    """The motion-capture stream of the in-process simulated device behind a ``sim://`` port."""

    name = "sim"

    def before_trial(self, trial: int) -> None:
        pass

    def live_frames(self, link) -> Measurement | None:
        """The frames of the trial playing taken so far (a live view's; :func:`host_ilc.lab.live.trial_watch`)."""
        sim = getattr(link.port, "sim", None)
        if sim is None or not sim.device.mocap.sync_times:
            return None
        mocap = sim.device.mocap
        sync = mocap.sync_times[-1]
        _frames, t, x = mocap.frames(link.clock())
        return Measurement(t, x, sync, "host", origin="sim mocap")

    def latest(self, link) -> tuple[float, float] | None:
        """``(host time s, x cm)`` of the camera's newest frame, between trials too (for the settle check), in the
        simulated lab's time (:meth:`~host_ilc.device.link.Link.lab_clock`: the clock the settle wait is given)."""
        sim = getattr(link.port, "sim", None)
        got = None if sim is None else sim.device.mocap.latest_x(sim.lab_time())
        return None if got is None else (got[0], got[1])

    def collect(self, timing: TrialTiming, link) -> Measurement:
        sim = getattr(link.port, "sim", None)
        if sim is None:
            raise MeasurementError(
                "--mocap sim reads the simulated device's stream, which only a sim:// port has; give the "
                "measurement source of this port (e.g. --mocap csv:DIR)"
            )
        mocap = sim.device.mocap
        if not mocap.sync_times:
            raise MeasurementError("the simulated motion capture saw no trial")
        until = min(mocap.end_host, link.clock() + 1.0)  # the post-roll after the last knot, as a camera keeps filming
        while link.clock() < until:
            time.sleep(0.002)
        # the trial's frames on the device's timebase from its sync (knot 0 at 0 s): the same samples and the same
        # alignment whatever the host's clock sync made of the trial's timing (a seeded run is the same run)
        rec = mocap.record
        truth = mocap.truth_at_knots
        truth = None if truth is None or truth.size != timing.n_knots else truth.copy()
        return Measurement(rec["t"].copy(), rec["x"].copy(), 0.0, "device", origin="sim mocap", truth_at_knots=truth)


# ---------------------------------------------------------------- CSV exports
CSV_OPTIONS = ("time", "x", "scale", "sync", "threshold", "clock", "offset", "wait", "zero", "analog")
#: Where a Motive take's analog (NI-DAQ) channels are, next to its export: ``{stem}`` is the export's name
#: without ``.csv``, ``{take}`` its metadata's take name; glob patterns allowed.
ANALOG_DEFAULT = "{stem}_*.csv"


class CsvSource:
    """One CSV export per trial from a motion-capture system (a plain table, or OptiTrack Motive's layout).

    Spec ``csv:WHERE?option=value&...``.  ``WHERE`` is a directory (the
    newest ``*.csv`` that appears there after the trial is taken) or a file
    name template with ``{trial}`` (e.g. ``takes/trial{trial:03d}.csv``).
    Options (the column mapping; columns are addressed as in :mod:`~host_ilc.measurement.motive`:
    a name, Motive's ``NAME/KIND/AXIS`` such as ``robot:EA3/Position/X``, or ``#N``):

    ``time``       time column, s (default ``time``, else Motive's ``Time (Seconds)``)
    ``x``          displacement: a column (default ``x``), ``diff(A,B)``, ``diff(A,B,AXIS)`` or ``distance(A,B)``
    ``scale``      multiply the displacement by this to get cm (default: from the file's ``Length Units``, else 1;
                   0.1 for mm, -0.1 for mm along −axis); one that contradicts ``Length Units`` is an error
    ``sync``       column recording the device's sync output (TTL or analog); its first rising edge is knot 0.
                   Not in the export: read from the take's analog file (``analog``)
    ``analog``     the analog (NI-DAQ) file beside the export, ``{stem}``/``{take}`` and globs allowed
                   (default ``{stem}_*.csv``); given, the sync column is read there only
    ``threshold``  level of the rising edge (default: halfway between the column's min and max)
    ``clock``      ``sync`` (default with a sync column) or ``unix`` (time is Unix time, s: aligned by the
                   host's clock, to the accuracy of its wall clock against the motion-capture PC's)
    ``offset``     seconds added to every time value (default 0)
    ``zero``       1 (the default, as on every source): subtract the displacement at knot 0 (interpolated at
                   the sync edge; clock=unix: at knot 0's time) from every frame, so that a distance between
                   markers or a position becomes the displacement from the trial's start; 0: the values as
                   exported (a column that is already the displacement from rest)
    ``wait``       seconds to wait for the export after the trial ends (default 120)

    Lines before the header (metadata rows of some exporters) are skipped;
    empty cells (lost markers) are dropped.
    """

    name = "csv"

    def __init__(self, spec: str):
        from host_ilc.measurement.motive import MOTIVE_TIME, XSpec

        parts = urllib.parse.urlsplit(spec, allow_fragments=False)  # '#N' addresses a column by number
        if parts.scheme != "csv" or not (parts.netloc or parts.path):
            raise MeasurementError(f"--mocap {spec!r}: a CSV source is csv:DIR or csv:FILE{{trial}}.csv[?options]")
        self.where = (parts.netloc + parts.path) if parts.netloc else parts.path
        opts = {k: v[-1] for k, v in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items()}
        unknown = sorted(set(opts) - set(CSV_OPTIONS))
        if unknown:
            near = difflib.get_close_matches(unknown[0], CSV_OPTIONS, n=1, cutoff=0.6)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise MeasurementError(
                f"--mocap {spec!r}: unknown option {unknown[0]!r}{hint} (options: {', '.join(CSV_OPTIONS)})"
            )
        self.time_refs = (opts["time"],) if "time" in opts else ("time", MOTIVE_TIME)
        self.time_col = self.time_refs[0]
        try:
            self.x = XSpec.parse(opts.get("x", "x"))
        except ValueError as exc:
            raise MeasurementError(f"--mocap {spec!r}: {exc}") from None
        self.sync_col = opts.get("sync") or None
        self.analog = opts.get("analog") or None
        self.scale = _opt_float(opts, "scale", None, spec)
        self.threshold = _opt_float(opts, "threshold", None, spec)
        self.offset = _opt_float(opts, "offset", 0.0, spec)
        self.wait_s = _opt_float(opts, "wait", 120.0, spec)
        self.clock = opts.get("clock", "sync" if self.sync_col else "")
        if opts.get("zero", "0") not in ("0", "1"):
            raise MeasurementError(f"--mocap {spec!r}: zero is 1 (subtract the displacement at knot 0) or 0")
        self.zero = opts.get("zero", "1") == "1"
        if self.clock not in ("sync", "unix"):
            raise MeasurementError(
                f"--mocap {spec!r}: say how to place knot 0: a sync column (sync=COLUMN) or clock=unix"
            )
        if self.clock == "sync" and not self.sync_col:
            raise MeasurementError(f"--mocap {spec!r}: clock=sync needs the sync column (sync=COLUMN)")
        if self.analog and self.clock != "sync":
            raise MeasurementError(f"--mocap {spec!r}: analog= is where the sync column is: it needs sync=COLUMN")
        if self.scale is not None and self.scale == 0:
            raise MeasurementError(f"--mocap {spec!r}: scale must be a finite non-zero factor to cm")
        if self.wait_s < 0:
            raise MeasurementError(f"--mocap {spec!r}: wait must be ≥ 0 s")
        self.is_template = "{trial" in self.where
        if self.is_template:
            try:
                self.where.format(trial=0)
            except (ValueError, KeyError, IndexError) as exc:
                raise MeasurementError(
                    f"--mocap {spec!r}: the file template {self.where!r} is not valid ({exc}); use {{trial}} or "
                    "{trial:03d} for the trial number"
                ) from None
        elif not Path(self.where).is_dir():
            raise MeasurementError(
                f"--mocap {spec!r}: {self.where!r} is neither a directory nor a file template with {{trial}}"
            )
        try:
            self._analog_pattern(Path("take.csv"), "take")
        except (ValueError, KeyError, IndexError) as exc:
            raise MeasurementError(
                f"--mocap {spec!r}: the analog template {self.analog!r} is not valid ({exc}); use {{stem}} (the "
                "export's name without .csv) or {take} (its take name)"
            ) from None
        self._seen: dict[str, float] = {}
        self._used: set[tuple[str, float]] = set()
        self._armed_unix = 0.0

    #: An export counts for a trial only if written after the trial was armed (less this slack, s, for the
    #: clock of a motion-capture PC that writes to a shared folder).
    MTIME_SLACK_S = 2.0

    def before_trial(self, trial: int) -> None:
        self._armed_unix = time.time()
        if not self.is_template:
            self._seen = {p.name: p.stat().st_mtime for p in Path(self.where).glob("*.csv")}

    def _analog_pattern(self, path: Path, take: str | None) -> str:
        """The glob of a take's analog files (an absolute pattern, or one relative to the export's directory)."""
        stem, take = glob.escape(path.stem), glob.escape(take or path.stem)
        pattern = (self.analog or ANALOG_DEFAULT).format(stem=stem, take=take)
        return pattern if Path(pattern).is_absolute() else str(Path(glob.escape(str(path.parent))) / pattern)

    def _is_analog_file(self, p: Path, others: list[Path]) -> bool:
        """Whether ``p`` is the analog file of another export in the same directory (never a take of its own)."""
        if self.clock != "sync":
            return False
        for q in others:
            pattern = (self.analog or ANALOG_DEFAULT).format(stem=glob.escape(q.stem), take=glob.escape(q.stem))
            if q != p and "/" not in pattern and fnmatch.fnmatchcase(p.name, pattern):
                return True
        return False

    def _next_file(self, trial: int) -> Path:
        deadline = time.monotonic() + self.wait_s
        while True:
            if self.is_template:
                path = Path(self.where.format(trial=trial))
                candidates = [path] if path.exists() else []
            else:
                every = list(Path(self.where).glob("*.csv"))
                candidates = [p for p in every if p.name not in self._seen or p.stat().st_mtime > self._seen[p.name]]
                candidates = [p for p in candidates if not self._is_analog_file(p, every)]
            # only exports written since this trial was armed, and each at most once: a stale file from an
            # earlier playback (or a late export of a failed trial) must never pass for this trial's
            fresh = self._armed_unix - self.MTIME_SLACK_S
            candidates = [
                p for p in candidates if p.stat().st_mtime >= fresh and (str(p), p.stat().st_mtime) not in self._used
            ]
            if candidates:
                path = max(candidates, key=lambda p: p.stat().st_mtime)
                if _settled(path):
                    self._used.add((str(path), path.stat().st_mtime))
                    return path
            if time.monotonic() >= deadline:
                what = self.where.format(trial=trial) if self.is_template else f"a new *.csv in {self.where}"
                raise MeasurementError(
                    f"no motion-capture export for trial {trial}: waited {self.wait_s:g} s for {what}, written "
                    "after the trial was armed. Export the take there (or raise wait=)"
                )
            time.sleep(0.05)

    def collect(self, timing: TrialTiming, link) -> Measurement:
        path = self._next_file(timing.trial)
        return self.read(
            path,
            timing.unix_minus_monotonic_s,
            knot0_host=float(timing.knot_host[0]),
            wait_until=time.monotonic() + self.wait_s,
        )

    def read(
        self,
        path: Path,
        unix_minus_monotonic_s: float = 0.0,
        knot0_host: float | None = None,
        wait_until: float | None = None,
    ) -> Measurement:
        """Parse one export (errors name the file, line and column).

        ``knot0_host`` (host time of knot 0) is needed for ``zero=1`` with
        ``clock=unix``; ``wait_until`` (``time.monotonic()``) is how long to
        wait for a separate analog file written after the trial was armed.
        """
        from host_ilc.measurement.motive import Table

        path = Path(path)
        table = Table.read(path, self.time_refs, [self.time_col, *self.x.columns])
        t = table.values(self._time_column(table)) + self.offset
        x = self.x.evaluate(table) * self._scale(table)
        if t.size < 2:
            raise MeasurementError(f"{path}: fewer than two data lines")
        sync_t = None
        host_offset = None
        if self.clock == "sync":
            if not self.analog and table.has(self.sync_col):
                level, t_sync, where = table.values(table.resolve(self.sync_col, "sync")), t, path
            else:
                where = self._analog_file(path, table, wait_until)
                analog = Table.read(where, self._analog_time_refs(), [self.time_col, self.sync_col], "sync")
                take, other = table.meta.get("Take Name"), analog.meta.get("Take Name")
                if take and other and take != other:
                    raise MeasurementError(
                        f"{where}: the analog file is of take {other!r}, but {path.name} is of take {take!r}; "
                        "export the take's own analog data (or name it with analog=)"
                    )
                level = analog.values(analog.resolve(self.sync_col, "sync"))
                t_sync = analog.values(self._time_column(analog, self._analog_time_refs())) + self.offset
            sync_t = _rising_edge(t_sync, level, self.threshold, f"{where}, column {self.sync_col!r}")
            knot0 = sync_t
        else:
            host_offset = unix_minus_monotonic_s
            knot0 = None if knot0_host is None else knot0_host + host_offset
        if self.zero:
            x = x - _value_at(t, x, knot0, path)
        return Measurement(t, x, sync_t, "host", host_offset, origin=str(path))

    def _time_column(self, table, refs: tuple[str, ...] | None = None) -> int:
        refs = refs or self.time_refs
        return table.resolve(next((r for r in refs if table.has(r)), refs[0]), "time")

    def _analog_time_refs(self) -> tuple[str, ...]:
        from host_ilc.measurement.motive import MOTIVE_TIME

        return tuple(dict.fromkeys((*self.time_refs, MOTIVE_TIME, "Time", "time")))

    def _scale(self, table) -> float:
        """cm per unit of the displacement: the file's ``Length Units``, checked against ``scale=``."""
        declared = table.length_unit_cm()
        if declared is None or declared[1] is None:
            if declared is not None and self.scale is None:
                raise MeasurementError(
                    f"{table.path}: the file declares Length Units {declared[0]!r}, a unit not known here "
                    f"({', '.join(_known_units())}): give its factor to cm with scale="
                )
            return 1.0 if self.scale is None else self.scale
        unit, cm = declared
        if self.scale is None:
            return cm
        if not math.isclose(abs(self.scale), cm, rel_tol=1e-9):
            raise MeasurementSettingError(
                f"{table.path}: scale={self.scale:g} contradicts the file, which declares Length Units {unit} "
                f"({cm:g} cm each): drop scale= (the units are read from the file), or give scale=-{cm:g} to "
                "flip the axis"
            )
        return self.scale

    def _analog_file(self, path: Path, table, wait_until: float | None) -> Path:
        """The take's analog file (sync column), waiting for it up to ``wait_until``."""
        pattern = self._analog_pattern(path, table.meta.get("Take Name"))
        fresh = self._armed_unix - self.MTIME_SLACK_S if wait_until is not None else -math.inf
        while True:
            found = sorted(p for p in map(Path, glob.glob(pattern)) if p != path and p.stat().st_mtime >= fresh)
            if len(found) > 1:
                raise MeasurementError(
                    f"{path}: {len(found)} analog files fit {pattern!r} ({', '.join(p.name for p in found)}): "
                    "name the one with the sync column with analog="
                )
            if found and (wait_until is None or _settled(found[0])):
                return found[0]
            if wait_until is None or time.monotonic() >= wait_until:
                inside = f"no column {self.sync_col!r} (option sync=) in the export, and " if not self.analog else ""
                raise MeasurementError(
                    f"{path}: {inside}no analog file {pattern!r} written for it (Motive writes the NI-DAQ "
                    "channels, where the sync is recorded, to a separate file of the take): export the take's "
                    "analog data beside it, or say where it is with analog= (e.g. analog={stem}_analog.csv)"
                )
            time.sleep(0.05)


def _settled(path: Path) -> bool:
    """Whether a file is complete: not empty, and the same size 50 ms later (still being written?)."""
    size = path.stat().st_size
    time.sleep(0.05)
    return size > 0 and path.stat().st_size == size


def _known_units() -> list[str]:
    from host_ilc.measurement.motive import UNITS_CM

    return list(UNITS_CM)


def _value_at(t: np.ndarray, x: np.ndarray, t0: float | None, path: Path) -> float:
    """The robot's rest just before source time ``t0`` (knot 0) for zero=1 (:func:`~host_ilc.measurement.base.rest_zero`)."""
    if t0 is None:
        raise MeasurementError(f"{path}: zero=1 with clock=unix needs the trial's timing (read it through collect)")
    zero = rest_zero(t, x, t0)
    if zero is None:
        raise MeasurementError(
            f"{path}: zero=1: no usable frames around knot 0 (t = {t0:.3f} s) to take the displacement there; "
            "start the recording before the trial and keep the markers in view"
        )
    return zero


def _rising_edge(t: np.ndarray, level: np.ndarray, threshold: float | None, where: str) -> float:
    ok = np.isfinite(level) & np.isfinite(t)
    t, level = t[ok], level[ok]
    if level.size < 2:
        raise MeasurementError(f"{where}: no sync samples")
    lo, hi = float(level.min()), float(level.max())
    th = (lo + hi) / 2 if threshold is None else threshold
    if hi - lo <= 0 or not (lo < th <= hi):
        raise MeasurementError(
            f"{where}: no sync pulse (the column stays within {lo:g}..{hi:g}); connect the device's sync output "
            "to the motion-capture sync input and record it"
        )
    high = level >= th
    if high[0]:
        raise MeasurementError(
            f"{where}: the sync signal is already high at the first frame (t = {t[0]:.3f} s); start the recording "
            "before the trial"
        )
    i = int(np.flatnonzero(high)[0])
    # the edge lies between frames i-1 and i: take the crossing of the straight line between them
    frac = (th - level[i - 1]) / (level[i] - level[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def _opt_float(opts: dict, key: str, default, spec: str):
    if key not in opts:
        return default
    try:
        value = float(opts[key])
    except ValueError:
        raise MeasurementError(f"--mocap {spec!r}: option {key}={opts[key]!r} is not a number") from None
    if not math.isfinite(value):
        raise MeasurementError(f"--mocap {spec!r}: option {key}={opts[key]!r} must be a finite number")
    return value


def serves_its_camera(port: str) -> bool:
    """Whether the port is a simulated device that streams its own camera (``sim://?natnet=``): a source can reach
    that stream only once the port is open, so it is opened after it."""
    url = urllib.parse.urlsplit(port)
    return url.scheme == "sim" and "natnet" in urllib.parse.parse_qs(url.query)


def open_source(spec: str, port: str, **emu_options) -> MeasurementSource:
    """The source for a ``--mocap`` spec; ``auto`` picks ``sim`` for sim:// and ``emu`` for emu:// ports."""
    if spec == "auto":
        scheme = urllib.parse.urlsplit(port).scheme
        if scheme == "sim":
            spec = "sim"
        elif scheme == "emu":
            spec = "emu"
        else:
            raise MeasurementError(
                f"--port {port}: say where the displacement comes from, e.g. --mocap csv:DIR?sync=sync for the "
                "motion-capture system's CSV exports (see 'host-ilc learn --help')"
            )
    if spec == "sim":
        return SimMocapSource()
    if spec == "emu":
        return EmulatedRobotSource(**emu_options)
    if spec.startswith("csv:"):
        return CsvSource(spec)
    if spec.startswith("natnet:"):
        from host_ilc.measurement.natnet import NatNetSource

        return NatNetSource(spec)
    raise MeasurementError(
        f"--mocap {spec!r}: unknown source; use auto, sim, emu, csv:DIR[?options] or natnet:HOST[:PORT][?options]"
    )


def open_pose_source(spec: str, port: str, **options) -> PoseSource:
    """The pose source for a ``--mocap`` spec; ``auto`` picks ``sim`` for sim:// and ``emu`` for emu:// ports."""
    if spec == "auto":
        scheme = urllib.parse.urlsplit(port).scheme
        if scheme in ("sim", "emu"):
            spec = scheme
        else:
            raise MeasurementError(
                f"--port {port}: say where the robot's pose comes from, e.g. --mocap natnet:127.0.0.1 for "
                "OptiTrack Motive's NatNet stream (see 'host-ilc crawl --help')"
            )
    if spec == "sim":
        return SimPoseSource()
    if spec == "emu":
        from host_ilc.measurement.crawl_emu import EmulatedPoseSource

        return EmulatedPoseSource(**options)
    if spec.startswith("natnet:"):
        from host_ilc.measurement.natnet import NatNetPoseSource

        return NatNetPoseSource(spec)
    raise MeasurementError(f"--mocap {spec!r}: unknown pose source; use auto, sim, emu or natnet:HOST[?options]")


__all__ = [  # the interface's names too (host-ilc 0.1's host_ilc.measure forwards here)
    "CSV_OPTIONS",
    "CsvSource",
    "EmulatedRobotSource",
    "Measurement",
    "MeasurementError",
    "MeasurementSettingError",
    "MeasurementSource",
    "SimMocapSource",
    "TrialTiming",
    "align",
    "frames_on_trial_time",
    "open_pose_source",
    "open_source",
]
