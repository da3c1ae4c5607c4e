"""The NatNet source's ``x=`` expressions: the CSV grammar on NatNet's numbered points."""

from __future__ import annotations

import math

import pytest

from host_ilc.measurement import natnet as nn
from host_ilc.measurement.base import MeasurementSettingError
from host_ilc.measurement.natnet_expr import DEA_MARKERS, DEFAULT_X, ExprError, NatNetX, Point
from host_ilc.robot.planar import dea_rim

POSITIONS = {  # m, Motive's axes
    Point("marker", 5): (0.10, 0.02, 0.00),
    Point("marker", 6): (-0.02, 0.02, 0.05),
    Point("body", 2): (0.30, 0.01, -0.40),
    Point("body", 3): (0.00, 0.01, 0.00),
}


def locate(_frame, point):
    return POSITIONS.get(point)


@pytest.mark.parametrize(
    "text, want",
    [
        ("distance(marker:5,marker:6)", 100 * math.dist(POSITIONS[Point("marker", 5)], POSITIONS[Point("marker", 6)])),
        ("distance( body:2 , body:3 )", 50.0),  # two rigid bodies, 0.3 m by 0.4 m apart
        ("diff(body:3,body:2,Z)", -40.0),  # Q minus P along Motive's Z
        ("diff(marker:6,marker:5,X)", 12.0),
        ("body:2/x", 30.0),  # one coordinate; the axis in either case
    ],
)
def test_expressions_evaluate_in_cm(text, want):
    assert NatNetX.parse(text).value(None, locate) == pytest.approx(want, abs=1e-9)


def test_a_point_not_seen_is_nan():
    assert math.isnan(NatNetX.parse("distance(marker:5,marker:9)").value(None, locate))


@pytest.mark.parametrize(
    "text, match",
    [
        ("distance(marker:5)", "takes two points"),
        ("distance(foot:1,marker:2)", "'foot:1' is not a point: marker:N"),
        ("diff(marker:1,marker:2)", "diff\\(P,Q,AXIS\\)"),
        ("diff(marker:1,marker:2,W)", "X, Y or Z"),
        ("marker:5", "distance\\(P,Q\\), diff\\(P,Q,AXIS\\) or P/AXIS"),
        ("marker:x/X", "not a point"),
        ("", "empty"),
    ],
)
def test_malformed_expressions_say_what_is_accepted(text, match):
    with pytest.raises(ExprError, match=match):
        NatNetX.parse(text)


def test_the_spec_takes_x_and_refuses_two_ways_of_saying_it():
    o = nn.NatNetOptions.parse("natnet:h?x=distance(body:2,body:3)")
    assert (o.x.bodies, o.x.markers) == ([2, 3], [])
    assert nn.NatNetOptions.parse("natnet:h").x == NatNetX.parse(DEFAULT_X)
    with pytest.raises(MeasurementSettingError, match="x= and markers= both say what is measured"):
        nn.NatNetOptions.parse("natnet:h?x=distance(body:2,body:3)&markers=1,3")
    with pytest.raises(MeasurementSettingError, match=r"--mocap 'natnet:h\?x=diff\(marker:1,marker:2\)'"):
        nn.NatNetOptions.parse("natnet:h?x=diff(marker:1,marker:2)")


def test_the_dea_rim_is_its_rest_diameter_plus_the_stroke_whatever_the_heading():
    for heading in (0.0, 0.7, -2.5):
        a, b = dea_rim(3.0, -1.0, heading, 5.0, 0.42)
        assert math.dist(a, b) == pytest.approx(10.42, abs=1e-12)
        assert ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2) == pytest.approx((3.0, -1.0), abs=1e-12)
        assert math.atan2(a[1] - b[1], a[0] - b[0]) == pytest.approx(heading, abs=1e-12)  # beside foot 1
    assert DEFAULT_X == f"distance(marker:{DEA_MARKERS[0]},marker:{DEA_MARKERS[1]})"
