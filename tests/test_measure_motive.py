"""The csv: source on OptiTrack Motive's export as Motive writes it: header rows, markers, units, the analog file.

The takes are the simulated device's (one trial on sim://, with the pre-roll
and the sync pulse that ``host-ilc sim-device --mocap-dir`` writes), turned
into Motive's layout by :func:`motive_export`: a rigid body ``robot``
(quaternion first, then its position, then its mean marker error) and the
markers ``robot:EA1`` and ``robot:EA3``, whose distance grows by the take's
displacement; the quaternion's components differ from the displacement, so
that reading the first ``X`` fails.  The sync TTL goes to the take's separate
analog file (:func:`motive_analog`), as Motive writes NI-DAQ channels.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import sim_device_pty
from host_ilc.device.link import Link
from host_ilc.device.simdevice.pty import PRE_ROLL_S, write_take
from host_ilc.measurement.base import MeasurementError, TrialTiming, align
from host_ilc.measurement.sources import CsvSource

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
MM = {"Millimeters": 1.0, "Centimeters": 0.1, "Meters": 0.001}  # file units per mm
U = np.array([0.8, 0.0, 0.6])  # the robot's axis in Motive's frame (unit vector, not along an axis)
P0 = np.array([120.0, 35.0, -410.0])  # EA1 at t = 0, mm
L0 = 85.0  # EA1..EA3 at rest, mm
META = (
    "Format Version,1.23,Take Name,{take},Take Notes,,Capture Frame Rate,120.000000,Export Frame Rate,120.000000,"
    "Capture Start Time,2026-12-15 01.02.03.456 AM,Capture Start Frame,0,Total Frames in Take,{n},"
    "Total Exported Frames,{n},Rotation Type,Quaternion,Length Units,{units},Coordinate Space,Global"
)


# ---------------------------------------------------------------- a simulated take, in Motive's layout
@pytest.fixture(scope="module")
def take():
    """One trial on the simulated device: frames (take time from 0, s), displacement (cm), sync level, timing."""
    speed = 2.0
    knots = 51
    codes = np.round(600 * np.sin(np.linspace(0, np.pi, knots)) ** 2).astype(int)
    with Link.open(f"sim://?config={ROBOT}&speed={speed}") as dev:
        dev.upload_lut(codes)
        fit = dev.sync(seconds=0.3)
        start_host = dev.clock() + 0.2
        start_us = int(fit.host_to_device_us(start_host))
        dev.arm(start_us)
        dev.wait_event("TRIAL_STARTED", timeout=5)
        dev.wait_event("TRIAL_DONE", timeout=30)
        mocap = dev.port.sim.device.mocap
        while dev.clock() < mocap.end_host:
            time.sleep(0.01)
        _frames, t, x = mocap.frames(dev.clock())
        sync_t = mocap.sync_times[-1]
        rate = dev.info.knot_rate_hz
    # as sim-device writes a take: a pre-roll at rest, and the sync pulse from knot 0 on
    step = float(np.median(np.diff(t)))
    pre = t[0] - step * np.arange(round(PRE_ROLL_S / step), 0, -1)
    times = np.concatenate([pre, t])
    x = np.concatenate([np.zeros(pre.size), x])
    sync = ((times >= sync_t - 1e-9) & (times < sync_t + max(0.010 / speed, step))).astype(float)
    origin = times[0]  # Motive's time runs from the take's start
    knot_host = start_host + np.arange(knots) / rate / fit.rate
    timing = TrialTiming(0, start_us, rate, knot_host, 0.0)
    assert x.max() > 0.01  # it moved
    return SimpleNamespace(t=times - origin, x=x, sync=sync, sync_t=sync_t - origin, timing=timing, step=step)


def positions(t: np.ndarray, x_cm: np.ndarray) -> dict[str, np.ndarray]:
    """EA1, EA3 and the rigid body's pivot (mm): EA1 creeps along the robot's axis, EA3 is L0 + x ahead of it."""
    ea1 = P0 + np.outer(2.0 * t, U)
    ea3 = ea1 + np.outer(L0 + 10.0 * x_cm, U)
    return {"robot": (ea1 + ea3) / 2, "robot:EA1": ea1, "robot:EA3": ea3}


def motive_export(
    path: Path,
    take,
    *,
    units: str = "Millimeters",
    header: bool = True,
    meta: bool = True,
    lost: slice | None = None,
    constraints: bool = False,
    name: str = "trial001",
) -> Path:
    """Write the take as Motive 2.x/3.x exports it (``header``: the type/name/ID/kind/axis rows; ``meta``: line 1)."""
    t, x = take.t, take.x
    k = MM[units]
    pos = {n: p * k for n, p in positions(t, x).items()}
    angle = 0.3 + 0.05 * np.sin(7 * t)  # a rotation about an axis tilted out of Y: every component moves
    axis = np.array([0.2, 0.95, 0.24]) / np.linalg.norm([0.2, 0.95, 0.24])
    quat = np.column_stack([np.outer(np.sin(angle / 2), axis), np.cos(angle / 2)])
    cols: list[tuple[str, str, str, str, np.ndarray]] = []  # type, name, kind, axis, values
    for i, a in enumerate("XYZW"):
        cols.append(("Rigid Body", "robot", "Rotation", a, quat[:, i]))
    for i, a in enumerate("XYZ"):
        cols.append(("Rigid Body", "robot", "Position", a, pos["robot"][:, i]))
    cols.append(("Rigid Body", "robot", "Mean Marker Error", "", np.full(t.size, 0.21 * k)))
    for m in ("robot:EA1", "robot:EA3"):
        if constraints:  # where the rigid body expects its markers (Motive's marker constraints)
            for i, a in enumerate("XYZ"):
                cols.append(("Rigid Body Marker", m, "Position", a, pos[m][:, i] + 0.5 * k))
            cols.append(("Rigid Body Marker", m, "Marker Quality", "", np.ones(t.size)))
        for i, a in enumerate("XYZ"):
            values = pos[m][:, i].copy()
            if lost is not None and m == "robot:EA3":
                values[lost] = np.nan
            cols.append(("Marker", m, "Position", a, values))
    lines = []
    if meta:
        lines += [META.format(take=name, n=t.size, units=units), ""]
    if header:
        lines += [
            ",Type," + ",".join(c[0] for c in cols),
            ",Name," + ",".join(c[1] for c in cols),
            ",ID," + ",".join("1" if c[0] == "Rigid Body" else f"{j}" for j, c in enumerate(cols)),
            ",," + ",".join(c[2] for c in cols),
            "Frame,Time (Seconds)," + ",".join(c[3] for c in cols),
        ]
    for f, tt in enumerate(t):
        cells = ["" if np.isnan(c[4][f]) else f"{c[4][f]:.6f}" for c in cols]
        lines.append(f"{f},{tt:.6f}," + ",".join(cells))
    path.write_text("\r\n".join(lines) + "\r\n", encoding="utf-8")  # Motive writes Windows line ends
    return path


def motive_analog(path: Path, take, *, rate: float | None = 1000.0, name: str = "trial001") -> Path:
    """The take's analog channels (Sync: the device's TTL, 0/5 V; a second, idle channel) in their own file."""
    if rate is None:  # sampled with the frames, as the plain take has it
        t, level = take.t, take.sync * 5.0
    else:
        t = np.arange(0.0, take.t[-1] + 1e-9, 1.0 / rate)
        pulse = float(np.count_nonzero(take.sync)) * take.step
        level = ((t >= take.sync_t) & (t < take.sync_t + pulse)).astype(float) * 5.0
    lines = [META.format(take=name, n=t.size, units="Millimeters"), "", "Sample,Time (Seconds),Sync,AI1"]
    lines += [f"{i},{tt:.6f},{v:.4f},0.0012" for i, (tt, v) in enumerate(zip(t, level, strict=True))]
    path.write_text("\r\n".join(lines) + "\r\n", encoding="utf-8")
    return path


def export_pair(directory: Path, take, name: str = "trial001", **kw) -> Path:
    """A take's Motive export and its analog file (``{name}_analog.csv``, sampled with the frames)."""
    motive_analog(directory / f"{name}_analog.csv", take, rate=kw.pop("analog_rate", None), name=name)
    return motive_export(directory / f"{name}.csv", take, name=name, **kw)


def src(directory: Path, query: str) -> CsvSource:
    """A CSV source; without zero= in the query, zero=0: these tests read the columns as exported (the
    default, zero=1, is tested on its own)."""
    return CsvSource(f"csv:{directory}?{query}" + ("" if "zero=" in query else "&zero=0"))


def plain_y(tmp_path: Path, take) -> np.ndarray:
    """The take as sim-device writes it (time,x,sync), aligned: what the Motive export must reproduce."""
    write_take(tmp_path / "plain.csv", take.t, take.x, take.sync)
    return align(src(tmp_path, "sync=sync").read(tmp_path / "plain.csv"), take.timing)[0]


# ---------------------------------------------------------------- columns by their header rows
def test_a_plain_X_in_a_motive_export_is_an_error_listing_the_candidates(tmp_path, take):
    path = export_pair(tmp_path, take)
    with pytest.raises(MeasurementError) as err:
        src(tmp_path, "time=Time (Seconds)&x=X&scale=0.1&sync=Sync").read(path)
    msg = str(err.value)
    assert str(path) in msg and "x=X is ambiguous: 4 columns fit" in msg
    assert "robot/Rotation/X, robot/Position/X, robot:EA1/Position/X, robot:EA3/Position/X" in msg
    with pytest.raises(MeasurementError, match=r"x=Position/X is ambiguous: 3 columns fit"):
        src(tmp_path, "x=Position/X&sync=Sync").read(path)


def test_a_marker_or_rigid_body_column_by_name_kind_and_axis(tmp_path, take):
    path = export_pair(tmp_path, take)
    pos = positions(take.t, take.x)
    for ref, truth in [("robot:EA3/Position/X", pos["robot:EA3"][:, 0]), ("robot/Position/Z", pos["robot"][:, 2])]:
        m = src(tmp_path, f"time=Time (Seconds)&x={ref}&sync=Sync").read(path)
        assert m.x == pytest.approx(truth / 10, abs=1e-6)  # mm -> cm from the file's Length Units
        assert m.t == pytest.approx(take.t, abs=1e-6)
    with pytest.raises(MeasurementError, match=r"x= names robot/Rotation/X, a rotation component"):
        src(tmp_path, "x=robot/Rotation/X&sync=Sync").read(path)
    with pytest.raises(
        MeasurementError, match=r"no 'robot:EA2/Position/X' \(option x=\); the columns: Frame, .*robot:EA3/Position/Z\."
    ):
        src(tmp_path, "x=robot:EA2/Position/X&sync=Sync").read(path)


def test_distance_between_markers_reproduces_the_displacement(tmp_path, take):
    path = export_pair(tmp_path, take)
    y_plain = plain_y(tmp_path, take)
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&zero=1&sync=Sync").read(path)
    x0 = np.interp(m.sync_t, take.t, take.x)  # what zero=1 subtracts: the displacement at the sync edge
    assert m.sync_t == pytest.approx(take.sync_t - take.step / 2, abs=1e-6)  # the edge between two frames
    assert m.x == pytest.approx(take.x - x0, abs=1e-6)
    y, method = align(m, take.timing)
    assert method == "sync" and y[0] == pytest.approx(0.0, abs=1e-9)
    assert y == pytest.approx(y_plain - y_plain[0], abs=1e-6)
    # without zero=1, the distance itself (rest length and all), in cm
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    assert m.x == pytest.approx(L0 / 10 + take.x, abs=1e-6)
    # along one axis: EA3 minus EA1
    m = src(tmp_path, "x=diff(robot:EA1,robot:EA3,Z)&sync=Sync").read(path)
    assert m.x == pytest.approx(U[2] * (L0 / 10 + take.x), abs=1e-6)
    m = src(tmp_path, "x=diff(robot:EA1/Position/X,robot:EA3/Position/X)&sync=Sync").read(path)
    assert m.x == pytest.approx(U[0] * (L0 / 10 + take.x), abs=1e-6)


def test_zero_subtracts_the_rest_just_before_the_sync_edge_not_the_first_frame(tmp_path, take):
    from host_ilc.measurement.base import ZERO_GUARD_S, ZERO_WINDOW_S

    creeping = SimpleNamespace(**{**vars(take), "x": take.x + 0.04 * take.t})  # not at rest before knot 0
    path = export_pair(tmp_path, creeping)
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&zero=1&sync=Sync").read(path)
    edge = take.sync_t - take.step / 2
    # the mean of the frames over the window that ends the guard before the edge (written out here)
    window = (take.t <= edge - ZERO_GUARD_S) & (take.t >= edge - ZERO_GUARD_S - ZERO_WINDOW_S)
    assert window.sum() >= 5 and take.t[0] < edge - ZERO_GUARD_S - ZERO_WINDOW_S  # not the first frame's
    rest = float(np.mean(creeping.x[window]))
    assert m.x == pytest.approx(creeping.x - rest, abs=1e-6)
    # knot 0 then reads how far the creeping robot moved since that rest (at 0.04 cm/s)
    assert align(m, take.timing)[0][0] == pytest.approx(np.interp(edge, take.t, creeping.x) - rest, abs=1e-9)


def test_marker_constraints_beside_the_markers_are_told_apart_by_type(tmp_path, take):
    path = export_pair(tmp_path, take, constraints=True)
    with pytest.raises(MeasurementError) as err:
        src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    assert "Rigid Body Marker/robot:EA1/Position/X, Marker/robot:EA1/Position/X" in str(err.value)
    m = src(tmp_path, "x=distance(Marker/robot:EA1,Marker/robot:EA3)&sync=Sync").read(path)
    assert m.x == pytest.approx(L0 / 10 + take.x, abs=1e-6)


def test_lost_markers_are_dropped_frames_and_a_long_loss_fails_the_trial(tmp_path, take):
    i0 = int(np.searchsorted(take.t, take.sync_t + 0.3))
    path = export_pair(tmp_path, take, lost=slice(i0, i0 + 8))
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&zero=1&sync=Sync").read(path)
    assert np.isnan(m.x[i0 : i0 + 8]).all() and np.isfinite(m.x[:i0]).all() and np.isfinite(m.x[i0 + 8 :]).all()
    keep = np.ones(take.t.size, bool)
    keep[i0 : i0 + 8] = False
    write_take(tmp_path / "plain.csv", take.t[keep], take.x[keep], take.sync[keep])
    y_plain = align(src(tmp_path, "sync=sync").read(tmp_path / "plain.csv"), take.timing)[0]
    assert align(m, take.timing)[0] == pytest.approx(y_plain - y_plain[0], abs=1e-6)
    long = int(round(0.3 / take.step))
    path = export_pair(tmp_path, take, lost=slice(i0, i0 + long))
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    with pytest.raises(MeasurementError, match="the markers were lost"):
        align(m, take.timing)


def test_plain_csvs_keep_working_and_a_duplicated_name_is_an_error(tmp_path):
    (tmp_path / "take.csv").write_text("time,x,sync\n0,0.5,0\n0.1,0.6,1\n0.2,0.7,1\n")
    m = src(tmp_path, "sync=sync").read(tmp_path / "take.csv")
    assert m.x == pytest.approx([0.5, 0.6, 0.7]) and m.sync_t == pytest.approx(0.05)
    (tmp_path / "pre.csv").write_text("Recorded,time,2026\n\ntime,x,sync\n0,0.5,0\n0.1,0.6,1\n")  # a preamble
    assert src(tmp_path, "sync=sync").read(tmp_path / "pre.csv").x == pytest.approx([0.5, 0.6])
    (tmp_path / "dup.csv").write_text("time,x,x,sync\n0,0,1,0\n0.1,0,1,1\n")
    with pytest.raises(MeasurementError, match=r"dup\.csv: x=x is ambiguous: 2 columns fit \(#2, #3\)"):
        src(tmp_path, "sync=sync").read(tmp_path / "dup.csv")


# ---------------------------------------------------------------- the export's options: header off, units
def test_header_rows_off_columns_by_number(tmp_path, take):
    """Motive with its header option off writes frame, time and the data columns only."""
    motive_analog(tmp_path / "trial001_analog.csv", take, rate=None)
    path = motive_export(tmp_path / "trial001.csv", take, header=False, meta=False)
    # columns: 1 frame, 2 time, 3-6 quaternion, 7-9 position, 10 error, 11-13 EA1, 14-16 EA3
    with pytest.raises(MeasurementError, match=r"no column names \(Motive exported with its header off\?\).*time=#2"):
        src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    m = src(tmp_path, "time=#2&x=distance(#11,#14)&scale=0.1&zero=1&sync=Sync").read(path)
    assert m.x == pytest.approx(take.x - np.interp(m.sync_t, take.t, take.x), abs=1e-6)
    m = src(tmp_path, "time=#2&x=#14&scale=0.1&sync=Sync").read(path)
    assert m.x == pytest.approx(positions(take.t, take.x)["robot:EA3"][:, 0] / 10, abs=1e-6)
    with pytest.raises(MeasurementError, match=r"no column 'robot:EA3/Position/X' \(option x=\); the file has no"):
        src(tmp_path, "time=#2&x=robot:EA3/Position/X&sync=Sync").read(path)
    with pytest.raises(MeasurementError, match=r"x=#17 is beyond the 16 columns"):
        src(tmp_path, "time=#2&x=#17&sync=Sync").read(path)
    # the metadata line without the header rows: the units still come from it
    path = motive_export(tmp_path / "trial001.csv", take, header=False, units="Meters")
    m = src(tmp_path, "time=#2&x=distance(#11,#14)&sync=Sync").read(path)
    assert m.x == pytest.approx(L0 / 10 + take.x, abs=2e-4)  # 6 decimals of a metre


@pytest.mark.parametrize("units", ["Millimeters", "Centimeters", "Meters"])
def test_units_come_from_the_files_metadata(tmp_path, take, units):
    path = export_pair(tmp_path, take, units=units)
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    assert m.x == pytest.approx(L0 / 10 + take.x, abs=2e-4)
    cm = {"Millimeters": 0.1, "Centimeters": 1.0, "Meters": 100.0}[units]
    m = src(tmp_path, f"x=distance(robot:EA1,robot:EA3)&scale=-{cm:g}&sync=Sync").read(path)  # flipped
    assert m.x == pytest.approx(-(L0 / 10 + take.x), abs=2e-4)


def test_a_scale_that_contradicts_the_files_units_is_an_error(tmp_path, take):
    path = export_pair(tmp_path, take)
    with pytest.raises(MeasurementError) as err:
        src(tmp_path, "x=robot:EA3/Position/X&scale=1&sync=Sync").read(path)
    msg = str(err.value)
    assert str(path) in msg and "scale=1 contradicts the file" in msg
    assert "Length Units Millimeters (0.1 cm each): drop scale=" in msg
    m = src(tmp_path, "x=robot:EA3/Position/X&scale=0.1&sync=Sync").read(path)  # consistent: accepted
    assert m.x == pytest.approx(positions(take.t, take.x)["robot:EA3"][:, 0] / 10, abs=1e-6)
    (tmp_path / "inches.csv").write_text(
        path.read_text().replace("Length Units,Millimeters", "Length Units,Furlongs"), encoding="utf-8"
    )
    with pytest.raises(MeasurementError, match=r"declares Length Units 'Furlongs', a unit not known here"):
        src(tmp_path, "x=robot:EA3/Position/X&sync=Sync&analog=trial001_analog.csv").read(tmp_path / "inches.csv")


# ---------------------------------------------------------------- the sync in the take's analog file
def test_the_sync_comes_from_the_takes_analog_file(tmp_path, take):
    path = motive_export(tmp_path / "trial001.csv", take)
    with pytest.raises(MeasurementError) as err:
        src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    msg = str(err.value)
    assert "no column 'Sync' (option sync=) in the export" in msg and "trial001_*.csv" in msg and "analog=" in msg
    motive_analog(tmp_path / "trial001_NI-DAQ.csv", take, rate=1000.0)  # a TTL sampled at 1 kHz
    m = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    assert m.sync_t == pytest.approx(take.sync_t, abs=1e-3)  # to the analog sample, not the frame
    assert m.t == pytest.approx(take.t, abs=1e-6)  # the mocap's own time axis
    # named by a template with the take's name; another take's analog file is refused
    (tmp_path / "trial001_NI-DAQ.csv").rename(tmp_path / "trial001 daq.csv")
    m2 = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync&analog={take} daq.csv").read(path)
    assert m2.sync_t == m.sync_t
    motive_analog(tmp_path / "trial001_analog.csv", take, name="trial007")
    with pytest.raises(MeasurementError, match=r"the analog file is of take 'trial007', but trial001\.csv is of take"):
        src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)
    motive_analog(tmp_path / "trial001_analog2.csv", take)
    with pytest.raises(MeasurementError, match=r"2 analog files fit .*trial001_analog\.csv, trial001_analog2\.csv"):
        src(tmp_path, "x=distance(robot:EA1,robot:EA3)&sync=Sync").read(path)


def test_a_take_directory_yields_the_export_not_its_analog_file(tmp_path, take):
    s = src(tmp_path, "x=distance(robot:EA1,robot:EA3)&zero=1&sync=Sync&wait=5")
    s.before_trial(0)
    motive_export(tmp_path / "trial001.csv", take)
    threading.Timer(0.3, motive_analog, (tmp_path / "trial001_analog.csv", take)).start()  # written after it
    m = s.collect(take.timing, None)
    assert Path(m.origin).name == "trial001.csv" and m.sync_t == pytest.approx(take.sync_t, abs=1e-3)
    y, _ = align(m, take.timing)
    assert y[0] == pytest.approx(0.0, abs=1e-9) and np.abs(y).max() > 0.01


def test_new_options_are_checked_up_front(tmp_path):
    for query, match in [
        ("x=distance(a)&sync=s", r"distance\(A,B\) takes two points"),
        ("x=diff(a,b,W)&sync=s", "axis of diff"),
        ("x=diff(a,,X)&sync=s", "empty argument"),
        ("zero=yes&sync=s", "zero is 1"),
        ("analog=x.csv&clock=unix", "analog= is where the sync column is"),
        ("analog={stem&sync=s", "analog template"),
    ]:
        with pytest.raises(MeasurementError, match=match):
            src(tmp_path, query)


# ---------------------------------------------------------------- end to end
def _motive_takes(plain: Path, motive: Path, stop: threading.Event) -> None:
    """What a Motive PC would export for each of sim-device's takes: the tracking file, then the analog file."""
    done: set[str] = set()
    while not stop.is_set():
        for p in sorted(plain.glob("take-*.csv")):
            if p.name in done:
                continue
            data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
            t, x, sync = data[:, 0] - data[0, 0], data[:, 1], data[:, 2]
            step = float(np.median(np.diff(t)))
            tk = SimpleNamespace(t=t, x=x, sync=sync, sync_t=float(t[np.argmax(sync > 0.5)]), step=step)
            name = f"trial{int(p.stem[5:]):03d}"
            for target, write in [(f"{name}.csv", motive_export), (f"{name}_analog.csv", motive_analog)]:
                tmp = motive / f".{target}.part"
                write(tmp, tk, name=name) if write is motive_export else write(tmp, tk, rate=None, name=name)
                os.replace(tmp, motive / target)
            done.add(p.name)
        stop.wait(0.05)


@contextlib.contextmanager
def motive_sim_device(tmp_path: Path):
    """sim-device on a pseudo-terminal writing takes, converted as a Motive PC would export them; yields
    ``(port, motive export directory)`` and stops both at the end."""
    plain, motive = tmp_path / "takes", tmp_path / "motive"
    motive.mkdir()
    stop = threading.Event()
    converter = threading.Thread(target=_motive_takes, args=(plain, motive, stop), daemon=True)
    converter.start()
    try:
        with sim_device_pty(f"config={ROBOT}&speed=20", "--mocap-dir", str(plain), "--duration", "60") as (port, _):
            yield port, motive
    finally:
        stop.set()
        converter.join(timeout=5)


def test_learn_on_a_sim_device_measured_through_motive_exports(tmp_path):
    """Mirrors the plain-CSV end-to-end test: the takes in Motive's layout, the sync in their analog files."""
    with motive_sim_device(tmp_path) as (port, motive):
        run_dir = tmp_path / "run"
        mocap = f"csv:{motive}?x=distance(robot:EA1,robot:EA3)&zero=1&sync=Sync&wait=10"
        done = subprocess.run(
            [sys.executable, "-m", "host_ilc.cli", "learn", "--law", "norm-optimal", "--port", port, "--config",
             str(ROBOT), "--trajectory", "S", "--trials", "3", "--mocap", mocap, "--run-dir", str(run_dir), "--json"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert [r["status"] for r in out["trials"]] == ["ok"] * 3, out["trials"]
    assert out["maer"][-1] < 0.6 * out["maer"][0]
    trial = json.loads((run_dir / "trials" / "0002" / "trial.json").read_text())
    assert trial["alignment"] == "sync" and trial["measurement"]["origin"].endswith("trial003.csv")


def test_a_mocap_setting_that_does_not_fit_the_export_stops_learn_after_one_trial(tmp_path):
    """An ambiguous column is no passing fault: retrying cannot help, so learn stops at once (the robot does not
    play two more trials for nothing) and says to fix --mocap and resume."""
    with motive_sim_device(tmp_path) as (port, motive):
        mocap = f"csv:{motive}?time=Time (Seconds)&x=X&sync=Sync&wait=10"
        done = subprocess.run(
            [sys.executable, "-m", "host_ilc.cli", "learn", "--port", port, "--config", str(ROBOT), "--trajectory",
             "S", "--trials", "3", "--mocap", mocap, "--run-dir", str(tmp_path / "run"), "--json"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    assert done.returncode == 1, done.stderr
    out = json.loads(done.stdout)
    # learn's first trial on a preset plant is the probe: it fails once, and the run stops before ITN 0
    assert out["trials"] == [] and [a["status"] for a in out["probe"]["attempts"]] == ["failed"]
    assert "x=X is ambiguous" in out["stop"] and "--resume --mocap" in out["stop"]


def test_a_mocap_setting_that_does_not_fit_the_export_stops_learn_after_one_itn(tmp_path):
    """The same without the probe: ITN 0 fails once and learn stops."""
    with motive_sim_device(tmp_path) as (port, motive):
        mocap = f"csv:{motive}?time=Time (Seconds)&x=X&sync=Sync&wait=10"
        done = subprocess.run(
            [sys.executable, "-m", "host_ilc.cli", "learn", "--port", port, "--config", str(ROBOT), "--trajectory",
             "S", "--trials", "3", "--mocap", mocap, "--run-dir", str(tmp_path / "run"), "--json",
             "--first-trial", "optimum"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    assert done.returncode == 1, done.stderr
    out = json.loads(done.stdout)
    assert [r["status"] for r in out["trials"]] == ["failed"]
    assert "x=X is ambiguous" in out["stop"] and "--resume --mocap" in out["stop"]
