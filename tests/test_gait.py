"""Gaits: chosen per run, given in trial time, turned into the knot events each trial's length needs."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from host_ilc.robot import gait as gaits
from host_ilc.robot.gait import GaitError
from host_ilc.robot.trajectory import load as load_trajectory


def grid(name, rate=25, duration=None):
    return load_trajectory(name, duration=duration).sample(1.0 / rate)


def test_default_gait_switches_at_the_turning_points_of_m():
    t, y = grid("M")
    events = gaits.load("default").events(t, y)
    # M rises to 10 s, falls to 20 s, rises to 30 s, falls to 40 s: feet 1+3 (0b0101) expanding, 2+4 contracting
    assert events == [(0, 0b0101), (250, 0b1010), (500, 0b0101), (750, 0b1010)]
    for k, _ in events[1:]:
        neighbourhood = y[max(k - 3, 0) : k + 4]
        assert y[k] in (neighbourhood.max(), neighbourhood.min())  # an extremum


@pytest.mark.parametrize("duration", [5.0, 10.0, 20.0, 34.0])
@pytest.mark.parametrize("rate", [10, 25, 50])
def test_default_gait_fits_any_trajectory_length_and_rate(duration, rate):
    t, y = grid("S", rate, duration)
    events = gaits.load("default").events(t, y)
    assert events[0][0] == 0 and all(0 <= k < t.size for k, _ in events)


def test_turning_points_ignore_noise_below_the_hysteresis():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 20, 501)
    y = 0.1 * np.sin(2 * np.pi * t / 20)  # up, down, up: two turning points
    noisy = y + 0.0002 * rng.standard_normal(t.size)  # 0.1 % of the range: chatter without the hysteresis
    assert [d for _, d in gaits.turning_points(noisy)] == [1, -1, 1]
    assert len(gaits.turning_points(noisy, hysteresis=0.0)) > 10  # the hysteresis is what stops the chatter


def test_a_flat_reference_holds_the_expand_feet():
    assert gaits.load("all").events(np.arange(10) * 0.04, np.zeros(10)) == [(0, 15)]


def test_timed_gait_by_seconds_and_fractions(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(
        'name = "g"\n[[switch]]\nat_s = 0\nfeet = [1, 3]\n[[switch]]\nfraction = 0.5\nfeet = [2, 4]\n'
        "[[switch]]\nat_s = 9\nfeet = []\n"
    )
    g = gaits.load(path)
    t, y = grid("S", 25, 10.0)
    assert g.events(t, y) == [(0, 5), (125, 10), (225, 0)]
    # the same gait on a 20 s trial: the fraction moves with it (knot 250), the time does not (knot 225), so the
    # switches are out of order there, and the error says which and where
    t2, y2 = grid("S", 25, 20.0)
    with pytest.raises(
        GaitError, match=r"switches 2 \(fraction = 0.5\) and 3 \(at_s = 9\) fall on knots 250 and 225 of the 20 s trial"
    ):
        g.events(t2, y2, trial="the 20 s trial")


def test_a_switch_beyond_the_trial_names_it_and_the_fix(tmp_path):
    path = tmp_path / "late.toml"
    path.write_text("[[switch]]\nat_s = 0\nfeet = [1]\n[[switch]]\nat_s = 12\nfeet = [2]\n")
    t, y = grid("S", 25, 10.0)
    with pytest.raises(GaitError) as exc:
        gaits.load(path).events(t, y, trial="the trial of trajectory S")
    text = str(exc.value)
    assert "late.toml" in text and "switch 2" in text and "12" in text and "10 s" in text and "fraction" in text


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("expand = [1]\n", "both expand"),
        ("expand = [1]\ncontract = [5]\n", "feet numbered 1-4"),
        ("expand = [1, 1]\ncontract = [2]\n", "distinct"),
        ("expand = [1]\ncontract = [2]\n[[switch]]\nat_s = 0\nfeet = [1]\n", "not both"),
        ("[[switch]]\nfeet = [1]\n", "exactly one of at_s"),
        ("[[switch]]\nat_s = 0\nfraction = 0\nfeet = [1]\n", "exactly one of at_s"),
        ("[[switch]]\nfraction = 1.5\nfeet = [1]\n", "0 to 1"),
        ("[[switch]]\nat_s = -1\nfeet = [1]\n", "≥ 0"),
        ("[[switch]]\nat_s = 0\n", "feet = [...] is missing"),
        ("speed = 3\n", "unknown key 'speed'"),
        ("name = 'x'\n", "no feet given"),
    ],
)
def test_bad_gait_files_name_the_item_and_the_fix(tmp_path, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(GaitError, match="bad.toml") as exc:
        gaits.load(path)
    assert fragment in str(exc.value)


def test_switches_on_the_same_knot_are_refused(tmp_path):
    path = tmp_path / "close.toml"
    path.write_text("[[switch]]\nat_s = 1.0\nfeet = [1]\n[[switch]]\nat_s = 1.01\nfeet = [2]\n")
    t, y = grid("S", 25, 10.0)
    with pytest.raises(GaitError, match=r"switches 1 \(at_s = 1\) and 2 \(at_s = 1.01\) fall on knots 25 and 25"):
        gaits.load(path).events(t, y)


def test_unknown_gait_lists_the_built_ins():
    with pytest.raises(GaitError, match="default, none, all"):
        gaits.load("paper-gait")


@pytest.mark.parametrize("name", list(gaits.BUILTIN))
def test_every_gait_round_trips_through_its_toml(name, tmp_path):
    g = gaits.load(name)
    path = tmp_path / "g.toml"
    path.write_text(g.to_toml())
    again = gaits.load(path)
    t, y = grid("M")
    assert again.events(t, y) == g.events(t, y) and again.name == g.name
    assert tomllib.loads(g.to_toml())["name"] == name


def test_timed_gait_round_trips(tmp_path):
    g = gaits.from_knot_events([(0, 5), (250, 10)], 25, "old", "robot.toml")
    path = tmp_path / "g.toml"
    path.write_text(g.to_toml())
    t, y = grid("M")
    assert gaits.load(path).events(t, y) == [(0, 5), (250, 10)]
