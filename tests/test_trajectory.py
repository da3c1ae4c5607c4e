"""Tests for host_ilc.robot.trajectory: the paper's S (eq. 28) and M (eq. 29) references, the trial grid, CSV files.

The reference formulas are written out again here, piece by piece, as plain
scalar Python; hand-computed knot values are checked too.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host_ilc.errors import TrajectoryError
from host_ilc.robot import trajectory as traj


# ------------------------------------------------------------ eq. 28 and 29
def ys_paper(t: float) -> float:
    """Eq. 28 (cm), written out independently."""
    if 0 <= t <= 4:
        return 3 * t**2 / 2000
    if 4 < t <= 20:
        return -3 * (t - 20) ** 2 / 8000 + 0.12
    return 0.12


def ym_paper(t: float) -> float:
    """Eq. 29 (cm), written out independently."""
    if 0 <= t <= 5:
        return t**2 / 200
    if 5 < t <= 10:
        return -((t - 10) ** 2) / 200 + 0.25
    if 10 < t <= 15:
        return -3 * (t - 10) ** 2 / 1000 + 0.25
    if 15 < t <= 25:
        return 3 * (t - 20) ** 2 / 1000 + 0.1
    if 25 < t <= 30:
        return -3 * (t - 30) ** 2 / 1000 + 0.25
    if 30 < t <= 35:
        return -((t - 30) ** 2) / 200 + 0.25
    if 35 < t <= 40:
        return (t - 40) ** 2 / 200
    return 0.0


S_KNOTS = [0.0, 4.0, 20.0]
M_KNOTS = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0]
S_POINTS = S_KNOTS + [0.5, 1.0, 2.5, 3.999, 4.001, 7.0, 13.0, 19.5, 20.5, 25.0]
M_POINTS = M_KNOTS + [1.0, 2.5, 4.999, 5.001, 7.5, 12.0, 14.5, 17.0, 22.5, 27.0, 32.0, 33.3, 37.0, 39.9, 45.0]


@pytest.mark.parametrize(
    "func, ref, points", [(traj.y_s, ys_paper, S_POINTS), (traj.y_m, ym_paper, M_POINTS)], ids=["S", "M"]
)
def test_matches_paper_formula(func, ref, points):
    got = func(np.array(points))
    expected = np.array([ref(t) for t in points])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)
    for t in points:  # scalars too
        assert float(func(t)) == pytest.approx(ref(t), abs=1e-15)


@pytest.mark.parametrize(
    "func, t, value",
    [
        # by hand: S(4) = 3·16/2000 = 0.024; S(20) = 0.12; S(12) = −3·64/8000 + 0.12 = 0.096
        (traj.y_s, 0.0, 0.0),
        (traj.y_s, 4.0, 0.024),
        (traj.y_s, 12.0, 0.096),
        (traj.y_s, 20.0, 0.12),
        (traj.y_s, 30.0, 0.12),
        # M(5) = 25/200; M(15) = 0.25 − 0.075; M(20) = 0.1; M(25) = 0.1 + 0.075; M(35) = 25/200
        (traj.y_m, 5.0, 0.125),
        (traj.y_m, 10.0, 0.25),
        (traj.y_m, 15.0, 0.175),
        (traj.y_m, 20.0, 0.1),
        (traj.y_m, 25.0, 0.175),
        (traj.y_m, 30.0, 0.25),
        (traj.y_m, 35.0, 0.125),
        (traj.y_m, 40.0, 0.0),
        (traj.y_m, 50.0, 0.0),
    ],
)
def test_hand_computed_values(func, t, value):
    assert float(func(t)) == pytest.approx(value, abs=1e-14)


@pytest.mark.parametrize("func, knots", [(traj.y_s, S_KNOTS[1:]), (traj.y_m, M_KNOTS[1:])], ids=["S", "M"])
def test_value_and_slope_continuous_at_knots(func, knots):
    h = 1e-6
    for k in knots:
        left, mid, right = (float(v) for v in func(np.array([k - h, k, k + h])))
        assert abs(left - mid) < 1e-6 and abs(right - mid) < 1e-6, k
        slope_left = (mid - left) / h
        slope_right = (right - mid) / h
        # second derivatives are at most 0.01 cm/s², so a C¹ junction differs by ~1e-8
        assert slope_left == pytest.approx(slope_right, abs=1e-6), k


def test_starts_and_ends_at_rest():
    h = 1e-6
    for func, end in ((traj.y_s, 20.0), (traj.y_m, 40.0)):
        assert float(func(0.0)) == 0.0
        assert (float(func(h)) - float(func(0.0))) / h == pytest.approx(0.0, abs=1e-6)
        assert (float(func(end)) - float(func(end - h))) / h == pytest.approx(0.0, abs=1e-6)


def test_peaks():
    t = np.linspace(0, 20, 20001)
    s = traj.y_s(t)
    assert s.max() == pytest.approx(0.12, abs=1e-15)
    assert t[np.argmax(s)] == pytest.approx(20.0)
    assert np.all(np.diff(s) >= 0)  # S rises monotonically to its plateau

    t = np.linspace(0, 40, 40001)
    m = traj.y_m(t)
    assert m.max() == pytest.approx(0.25, abs=1e-15)
    first, second = t[: len(t) // 2], t[len(t) // 2 :]
    assert first[np.argmax(m[: len(t) // 2])] == pytest.approx(10.0)
    assert second[np.argmax(m[len(t) // 2 :])] == pytest.approx(30.0)
    assert float(traj.y_m(20.0)) == pytest.approx(0.1)  # the dip between the humps
    assert m[(t > 10) & (t < 30)].min() == pytest.approx(0.1, abs=1e-15)
    assert m.min() == pytest.approx(0.0, abs=1e-15)


# --------------------------------------------------------------- built-ins, grid


def test_builtin_durations():
    assert traj.load("S").duration == 20.0
    assert traj.load("M").duration == 40.0
    assert traj.builtin("S").name == "S"
    assert traj.builtin("M", duration=50.0).duration == 50.0


def test_builtin_is_callable_and_samples():
    s = traj.load("S")
    t, y = s.sample(0.5)
    assert len(t) == 41
    np.testing.assert_allclose(y, [ys_paper(x) for x in t], atol=1e-15)
    m = traj.load("M")
    t, y = m.sample(1.0)
    assert len(t) == 41
    np.testing.assert_allclose(y, [ym_paper(x) for x in t], atol=1e-15)


@pytest.mark.parametrize("duration, dt, n", [(20.0, 0.01, 2000), (40.0, 0.5, 80), (20.0, 10.0, 2), (40.0, 0.025, 1600)])
def test_trial_grid(duration, dt, n):
    t = traj.trial_grid(duration, dt)
    assert len(t) == n + 1
    assert t[0] == 0.0
    assert t[-1] == pytest.approx(duration, rel=1e-12)
    np.testing.assert_allclose(np.diff(t), dt, rtol=1e-9)
    np.testing.assert_allclose(traj.builtin("M", duration).grid(dt), t)


@pytest.mark.parametrize("dt", [0.03, 0.3, 0.7, 3.0, 8.0])
def test_grid_dt_not_dividing_duration(dt):
    with pytest.raises(TrajectoryError) as exc:
        traj.trial_grid(20.0, dt)
    assert str(dt) in str(exc.value)
    with pytest.raises(TrajectoryError):
        traj.load("S").grid(dt)


@pytest.mark.parametrize("dt", [15.0, 20.0, 40.0, 1e6])
def test_grid_too_coarse(dt):
    with pytest.raises(TrajectoryError, match="too coarse"):
        traj.trial_grid(20.0, dt)


@pytest.mark.parametrize("dt", [0.0, -0.01, -20.0, math.nan, math.inf])
def test_grid_non_positive_dt(dt):
    with pytest.raises(TrajectoryError) as exc:
        traj.trial_grid(20.0, dt)
    assert "dt" in str(exc.value)
    with pytest.raises(ValueError):
        traj.trial_grid(20.0, dt)


@pytest.mark.parametrize("duration", [0.0, -5.0])
def test_builtin_rejects_non_positive_duration(duration):
    with pytest.raises(TrajectoryError):
        traj.load("S", duration=duration)


# ------------------------------------------------------------------ CSV files


def write_csv(tmp_path: Path, lines: list[str], name: str = "ref.csv") -> Path:
    path = tmp_path / name
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    return path


def rows(ts, ys) -> list[str]:
    return [f"{t!r},{y!r}" for t, y in zip(ts, ys, strict=True)]


def ramp_rows(n: int = 40) -> list[str]:
    """A smooth valid reference: y = t²/200 at t = 0, 0.1, ..., n/10 (times written exactly)."""
    return [f"{j / 10!r},{(j / 10) ** 2 / 200!r}" for j in range(n + 1)]


def error_of(path: Path, **kwargs) -> str:
    with pytest.raises(TrajectoryError) as exc:
        traj.from_csv(path, **kwargs)
    assert isinstance(exc.value, ValueError)
    msg = str(exc.value)
    assert str(path) in msg, msg
    return msg


def assert_line(msg: str, path: Path, line: int) -> None:
    assert f"{path}:{line}:" in msg, msg


def assert_time(msg: str, t: str) -> None:
    """``msg`` names the time ``t`` (s) as 't = <t>' (3 and 3.0 both accepted, 30 is not 3)."""
    assert re.search(rf"t = {re.escape(t)}(?:\.0+)?(?![0-9.])", msg), msg


def test_valid_csv_loads_and_reproduces_its_samples(tmp_path):
    t = np.round(np.arange(0, 20.001, 0.5), 10)
    y = np.array([ys_paper(x) for x in t])
    path = write_csv(tmp_path, ["t,y", *rows(t.tolist(), y.tolist())])
    ref = traj.from_csv(path)
    assert ref.duration == 20.0
    assert ref.name == str(path)
    assert np.array_equal(ref(t), y)  # exactly, at its own sample times
    for ti, yi in zip(t, y, strict=True):
        assert float(ref(ti)) == yi


def test_csv_reproduces_its_last_sample_exactly(tmp_path):
    path = write_csv(tmp_path, ["t,y", "0.0,0.0", "0.1,0.0", "0.2,0.0", "0.3,0.003125"])
    ref = traj.from_csv(path)
    assert float(ref(0.3)) == 0.003125


def test_csv_of_s_resamples_close_to_eq28(tmp_path):
    t = [j / 10 for j in range(201)]
    path = write_csv(tmp_path, ["t,y", *rows(t, [ys_paper(x) for x in t])])
    fine = np.linspace(0, 20, 4001)
    got = traj.from_csv(path)(fine)
    # the linear-interpolation error bound h²·max|y''|/8 = 0.01·0.003/8 ≈ 4e-6 cm
    np.testing.assert_allclose(got, [ys_paper(x) for x in fine], atol=1e-5)


def test_resampling_does_not_overshoot(tmp_path):
    # a rise, a plateau, a fall and a plateau, sampled coarsely
    t = [j / 2 for j in range(41)]
    y = [ym_paper(2 * x) / 2 for x in t]  # M squeezed into 20 s, at most 0.125 cm
    path = write_csv(tmp_path, ["t,y", *rows(t, y)])
    ref = traj.from_csv(path)
    fine = np.linspace(0, 20, 8001)
    got = ref(fine)
    assert got.max() <= max(y) + 1e-15
    assert got.min() >= min(y) - 1e-15
    for i in range(len(t) - 1):  # between two samples, the interpolant stays between them
        inside = (fine >= t[i]) & (fine <= t[i + 1])
        lo, hi = min(y[i], y[i + 1]), max(y[i], y[i + 1])
        assert np.all(got[inside] >= lo - 1e-15) and np.all(got[inside] <= hi + 1e-15), t[i]
    t_grid, y_grid = ref.sample(0.01)
    assert len(t_grid) == 2001
    assert np.all(np.isfinite(y_grid))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(increments=st.lists(st.floats(min_value=-0.05, max_value=0.05), min_size=2, max_size=40))
def test_monotone_data_resamples_monotone(tmp_path, increments):
    dt = 0.1
    slopes = np.clip(np.cumsum([0.0, *increments]), 0.0, 0.5)  # |Δslope| ≤ 0.05 → accel ≤ 0.5 cm/s²
    y = np.concatenate([[0.0], np.cumsum(slopes * dt)])
    t = [j / 10 for j in range(len(y))]
    path = write_csv(tmp_path, ["t,y", *rows(t, y.tolist())])
    ref = traj.from_csv(path)
    fine = np.linspace(0, t[-1], 10 * (len(t) - 1) + 1)
    got = ref(fine)
    assert np.all(np.diff(got) >= -1e-12)
    assert got[0] == 0.0 and got[-1] == pytest.approx(y[-1], rel=1e-12)  # exact at its own last sample
    assert np.all(got <= y[-1] + 1e-12)


@pytest.mark.parametrize("header", ["t,y", "T,Y", "t,Y", " t , y ", "t ,y", "\tt,\ty"])
def test_header_variants_accepted(tmp_path, header):
    path = write_csv(tmp_path, [header, *ramp_rows(10)])
    assert traj.from_csv(path).duration == 1.0


def test_crlf_and_blank_lines_accepted(tmp_path):
    path = tmp_path / "crlf.csv"
    path.write_bytes(("t,y\r\n\r\n" + "\r\n".join(ramp_rows(10)) + "\r\n\r\n").encode())
    ref = traj.from_csv(path)
    assert ref.duration == 1.0
    assert float(ref(1.0)) == 1.0 / 200


@pytest.mark.parametrize("header", ["time,y", "y,t", "t,y,z", "t", "t;y", "x,y", "t,y(cm)", "0,0"])
def test_wrong_header(tmp_path, header):
    path = write_csv(tmp_path, [header, *ramp_rows(10)])
    msg = error_of(path)
    assert_line(msg, path, 1)
    assert "header" in msg and "'t,y'" in msg


def test_wrong_header_after_blank_line_reports_its_line(tmp_path):
    path = write_csv(tmp_path, ["", "time,y", *ramp_rows(10)])
    assert_line(error_of(path), path, 2)


@pytest.mark.parametrize("bad", ["0.3,0.1,5", "0.3", "0.3,0.1,", "0.3;0.1"])
def test_wrong_column_count(tmp_path, bad):
    path = write_csv(tmp_path, ["t,y", "0,0", "0.1,0", "0.2,0", bad, "0.4,0"])
    msg = error_of(path)
    assert_line(msg, path, 5)
    assert "2 columns" in msg


@pytest.mark.parametrize("bad", ["0.3,abc", "abc,0", "0.3,", ",0", "0.3,1.0e", "0.3,0x1", "0.3,1 cm"])
def test_non_numeric_cell(tmp_path, bad):
    path = write_csv(tmp_path, ["t,y", "0,0", "0.1,0", "0.2,0", bad, "0.4,0"])
    msg = error_of(path)
    assert_line(msg, path, 5)
    assert "number" in msg


@pytest.mark.parametrize("bad", ["3,nan", "3,inf", "3,-inf", "inf,0", "nan,0", "3,NaN"])
def test_non_finite(tmp_path, bad):
    lines = ["t,y", *(f"{j},0" for j in range(3)), bad, "4,0"]
    path = write_csv(tmp_path, lines)
    msg = error_of(path)
    assert_line(msg, path, 5)
    assert "non-finite" in msg


def test_non_finite_message_names_the_time(tmp_path):
    path = write_csv(tmp_path, ["t,y", "0,0", "1,0", "2,0", "3,nan", "4,0"])
    assert_time(error_of(path), "3")


def test_first_time_not_zero(tmp_path):
    path = write_csv(tmp_path, ["t,y", "0.5,0", "0.6,0", "0.7,0"])
    msg = error_of(path)
    assert_line(msg, path, 2)
    assert_time(msg, "0.5")


@pytest.mark.parametrize(
    "times, line, t_bad, t_prev",
    [
        (["0", "0.1", "0.2", "0.2", "0.3"], 5, "0.2", "0.2"),  # duplicate
        (["0", "0.1", "0.3", "0.2", "0.4"], 5, "0.2", "0.3"),  # decreasing
        (["0", "0", "0.1"], 3, "0", "0"),  # duplicate of the start
    ],
    ids=["duplicate", "decreasing", "duplicate-start"],
)
def test_time_not_increasing(tmp_path, times, line, t_bad, t_prev):
    path = write_csv(tmp_path, ["t,y", *(f"{t},0" for t in times)])
    msg = error_of(path)
    assert_line(msg, path, line)
    assert_time(msg, t_bad)
    assert "increasing" in msg
    assert_time(msg.split("previous")[1], t_prev)


def test_line_numbers_count_blank_lines(tmp_path):
    path = write_csv(tmp_path, ["t,y", "0,0", "", "0.1,0", "", "", "0.1,0"])
    msg = error_of(path)
    assert_line(msg, path, 7)
    assert_time(msg, "0.1")


@pytest.mark.parametrize("y0", ["0.01", "-0.01", "0.0002"])
def test_start_not_at_zero(tmp_path, y0):
    path = write_csv(tmp_path, ["t,y", f"0,{y0}", f"0.1,{y0}", f"0.2,{y0}"])
    msg = error_of(path)
    assert_line(msg, path, 2)
    assert_time(msg, "0")
    assert "0 cm" in msg


def test_start_within_tolerance_is_accepted(tmp_path):
    path = write_csv(tmp_path, ["t,y", "0,5e-05", "0.1,5e-05", "0.2,5e-05"])
    assert traj.from_csv(path).duration == 0.2


def quadratic_rows(sign: float = 1.0) -> list[str]:
    """y = ±t²/200 cm at t = 0, 0.5, ..., 25 s: speed ≤ 0.25 cm/s, accel 0.01 cm/s².

    |y| = 2 cm exactly at t = 20 s (400/200, exact in floating point) and 2.10125 cm at 20.5 s;
    |y| = 0.5 cm exactly at t = 10 s and 0.55125 cm at 10.5 s.
    """
    return [f"{j / 2!r},{sign * (j / 2) * (j / 2) / 200!r}" for j in range(51)]


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["positive", "negative"])
def test_over_the_2cm_limit(tmp_path, sign):
    path = write_csv(tmp_path, ["t,y", *quadratic_rows(sign)])
    msg = error_of(path)
    # t = 20.5 s is sample j = 41, on line 41 + 2 (header on line 1, t = 0 on line 2)
    assert_line(msg, path, 43)
    assert_time(msg, "20.5")
    assert "limit" in msg and "2.0 cm" in msg


def test_custom_limit(tmp_path):
    path = write_csv(tmp_path, ["t,y", *quadratic_rows()])
    msg = error_of(path, limit=0.5)
    assert_line(msg, path, 23)  # t = 10.5 s is sample 21
    assert_time(msg, "10.5")
    assert "0.5 cm" in msg
    assert traj.from_csv(path, limit=3.2).duration == 25.0  # max |y| = 625/200 = 3.125 cm
    with pytest.raises(TrajectoryError, match="10.5"):
        traj.load(str(path), limit=0.5)


def test_jump_in_value(tmp_path):
    # 0 cm up to t = 2.9 s, then 0.5 cm from t = 3 s: 5 cm/s across one 0.1 s step
    lines = [f"{j / 10!r},{0.0 if j < 30 else 0.5!r}" for j in range(51)]
    path = write_csv(tmp_path, ["t,y", *lines])
    msg = error_of(path)
    assert_line(msg, path, 32)  # t = 3 s is sample 30
    assert_time(msg, "3")
    assert "jump in value" in msg


def test_jump_in_value_custom_speed(tmp_path):
    # y = 0.05·t: 0.05 cm/s, fine by default, too fast for max_speed = 0.01
    path = write_csv(tmp_path, ["t,y", *(f"{j / 10!r},{0.005 * j!r}" for j in range(11))])
    assert traj.from_csv(path).duration == 1.0
    msg = error_of(path, max_speed=0.01)
    assert_line(msg, path, 3)
    assert_time(msg, "0.1")


def test_jump_in_slope(tmp_path):
    # 0 cm up to t = 3 s, then y = 0.5·(t − 3): slope jumps 0 → 0.5 cm/s, i.e. 5 cm/s² over 0.1 s
    lines = [f"{j / 10!r},{0.0 if j <= 30 else (j - 30) / 20!r}" for j in range(51)]
    path = write_csv(tmp_path, ["t,y", *lines])
    msg = error_of(path)
    assert_line(msg, path, 32)
    assert_time(msg, "3")
    assert "jump in slope" in msg


def test_gentle_bend_is_accepted_unless_max_accel_is_lower(tmp_path):
    # slope 0 → 0.05 cm/s at t = 3 s: 0.5 cm/s² < 1 cm/s² by default
    lines = [f"{j / 10!r},{0.0 if j <= 30 else (j - 30) / 200!r}" for j in range(51)]
    path = write_csv(tmp_path, ["t,y", *lines])
    assert traj.from_csv(path).duration == 5.0
    msg = error_of(path, max_accel=0.1)
    assert_line(msg, path, 32)
    assert_time(msg, "3")


def test_validate_without_lines_names_source_and_time():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 0.0, 0.0, 1.5])
    with pytest.raises(TrajectoryError) as exc:
        traj.validate(t, y, source="my-ref")
    msg = str(exc.value)
    assert msg.startswith("my-ref: ")
    assert_time(msg, "3")


@pytest.mark.parametrize("content", ["", "\n\n", " , \n"])
def test_empty_file(tmp_path, content):
    path = tmp_path / "empty.csv"
    path.write_text(content, encoding="utf-8")
    assert "empty" in error_of(path)


@pytest.mark.parametrize("data, found", [([], 0), (["0,0"], 1)])
def test_too_few_samples(tmp_path, data, found):
    path = write_csv(tmp_path, ["t,y", *data])
    msg = error_of(path)
    assert "two samples" in msg and f"found {found}" in msg


def test_missing_file(tmp_path):
    path = tmp_path / "nope.csv"
    msg = error_of(path)
    assert "S, M" in msg  # points to the built-ins
    with pytest.raises(TrajectoryError, match="nope.csv"):
        traj.load(str(path))


# ----------------------------------------------------------------------- load


def test_load_builtins_and_paths(tmp_path):
    s, m = traj.load("S"), traj.load("M")
    np.testing.assert_allclose(s(np.array(S_POINTS)), [ys_paper(x) for x in S_POINTS], atol=1e-15)
    np.testing.assert_allclose(m(np.array(M_POINTS)), [ym_paper(x) for x in M_POINTS], atol=1e-15)
    assert traj.load("S", duration=30.0).duration == 30.0
    path = write_csv(tmp_path, ["t,y", *ramp_rows(40)])
    ref = traj.load(str(path))
    assert ref.duration == 4.0
    assert float(ref(2.0)) == 4.0 / 200
    assert traj.load(path).duration == 4.0  # a Path works too
    assert traj.load(str(path), duration=4.0).duration == 4.0


def test_load_path_duration_mismatch(tmp_path):
    path = write_csv(tmp_path, ["t,y", *ramp_rows(40)])
    with pytest.raises(TrajectoryError) as exc:
        traj.load(str(path), duration=20.0)
    msg = str(exc.value)
    assert str(path) in msg
    assert_time(msg, "4")
    assert "20" in msg
