"""A mistyped long option or measurement-spec key gets the near name (issue 26, item 5)."""

from __future__ import annotations

import pytest

from host_ilc.cli import main
from host_ilc.measurement.base import MeasurementError
from host_ilc.measurement.sources import CsvSource


@pytest.mark.parametrize(
    "argv, near",
    [
        (["learn", "--trails", "3"], "--trials"),
        (["learn", "--trajectroy=S"], "--trajectory"),
        (["info", "--port", "sim://", "--baudd", "9600"], "--baud"),
        (["crawl", "--mocapp", "sim"], "--mocap"),
    ],
)
def test_a_mistyped_long_option_names_the_near_one(argv, near, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].endswith(f"; did you mean {near}?"), err
    assert err[0].startswith(f"host-ilc {argv[0]}: error: unrecognized arguments: ")


def test_an_option_near_nothing_gets_no_guess(capsys):
    with pytest.raises(SystemExit):
        main(["learn", "--zzzzqq"])
    assert "did you mean" not in capsys.readouterr().err


def test_a_mistyped_csv_key_names_the_near_one(tmp_path):
    with pytest.raises(MeasurementError, match=r"unknown option 'synk'; did you mean 'sync'\?"):
        CsvSource(f"csv:{tmp_path}?synk=Sync")
    with pytest.raises(MeasurementError, match=r"unknown option 'colour' \(options: time, x,"):
        CsvSource(f"csv:{tmp_path}?colour=red")


def test_a_one_trial_run_is_not_itn_0_of_0():
    from host_ilc.lab.learn import itn_label

    assert itn_label(0, 0) == "ITN 0"
    assert (itn_label(3, 10), itn_label(10, 10), itn_label(0, 1)) == ("ITN  3/10", "ITN 10/10", "ITN 0/1")
