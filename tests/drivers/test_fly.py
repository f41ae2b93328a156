"""The fly-scan segment (drivers/fly.py): a straight joint-space path whose every joint follows its own
scaled trapezoid and arrives with the lead; checked against drivers.motion joint by joint."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from drivers.fly import HELD_DEG, FlySegment
from drivers.motion import trapezoid_position, trapezoid_time_s

from ..numerics import EPS64

START = {"light_zenith": 10.0, "detector_azimuth": -30.0, "detector_zenith": 40.0, "light_azimuth": 5.0}
END = {"light_zenith": 30.0, "detector_azimuth": 50.0, "detector_zenith": 20.0, "light_azimuth": 5.0}


@pytest.fixture
def seg() -> FlySegment:
    return FlySegment(START, END, 20.0, 40.0)


def test_the_lead_travels_furthest_and_held_joints_do_not_move(seg):
    assert seg.moving == ("light_zenith", "detector_azimuth", "detector_zenith")  # in the order given
    assert seg.lead == "detector_azimuth" and seg.length_deg == 80.0
    tiny = FlySegment({"a": 0.0, "b": 0.0}, {"a": HELD_DEG / 2, "b": 1.0}, 1.0, 1.0)
    assert tiny.moving == ("b",)
    tie = FlySegment({"a": 0.0, "b": 0.0}, {"a": -3.0, "b": 3.0}, 1.0, 1.0)
    assert tie.lead == "a"  # the first on a tie


def test_each_joint_s_profile_is_the_lead_s_scaled_by_its_share(seg):
    assert seg.velocities_deg_s() == {"light_zenith": 5.0, "detector_azimuth": 20.0, "detector_zenith": 5.0}
    assert seg.accelerations_deg_s2() == {"light_zenith": 10.0, "detector_azimuth": 40.0, "detector_zenith": 10.0}
    # 80 deg at 20 deg/s, 40 deg/s²: 0.5 s (5 deg) up, 3.5 s (70 deg) cruising, 0.5 s down
    assert seg.duration_s == pytest.approx(4.5, rel=4 * EPS64)


def test_every_joint_follows_its_own_trapezoid_and_all_arrive_together_on_the_straight_line(seg):
    t = np.linspace(-0.5, seg.duration_s + 0.5, 401)
    got = seg.positions_deg(t)
    v, a = seg.velocities_deg_s(), seg.accelerations_deg_s2()
    for k in seg.moving:
        d = END[k] - START[k]
        alone = START[k] + trapezoid_position(t, d, v[k], a[k])  # the joint run as its own move
        assert np.abs(got[k] - alone).max() <= 8 * EPS64 * (abs(START[k]) + abs(d))
        assert float(trapezoid_time_s(d, v[k], a[k])) == pytest.approx(seg.duration_s, rel=4 * EPS64)
    s = seg.fraction(t)
    assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.diff(s) >= 0)
    for k in seg.moving:  # one path fraction for every joint: the straight line at every instant
        assert np.abs((got[k] - START[k]) / (END[k] - START[k]) - s).max() <= 16 * EPS64
    assert np.all(got["light_azimuth"] == 5.0)


def test_at_fraction_gives_the_ends_exactly_and_the_middle(seg):
    assert seg.at_fraction(0.0) == pytest.approx(START) and seg.at_fraction(1.0) == pytest.approx(END)
    mid = seg.at_fraction(0.5)
    assert {k: float(v) for k, v in mid.items()} == {k: (START[k] + END[k]) / 2 for k in START}


@pytest.mark.parametrize("start, end, v, a, message", [
    ({"a": 0.0}, {"b": 1.0}, 1.0, 1.0, "start names joints ['a'], end ['b']"),
    ({"a": 0.0}, {"a": 1.0}, 0.0, 1.0, "velocity_deg_s must be a positive number; got 0.0"),
    ({"a": 0.0}, {"a": 1.0}, 1.0, float("nan"), "acceleration_deg_s2 must be a positive number; got nan"),
    ({"a": 0.0}, {"a": 1.0}, "2", 1.0, "velocity_deg_s must be a positive number; got '2'"),
    ({"a": 3.0, "b": 1.0}, {"a": 3.0, "b": 1.0}, 1.0, 1.0, "start and end are the same position (nothing moves)"),
])
def test_an_impossible_segment_is_refused_where_it_is_made(start, end, v, a, message):
    with pytest.raises(ValueError, match="^fly segment: " + re.escape(message) + "$"):
        FlySegment(start, end, v, a)


def test_limits_are_checked_at_both_ends_and_profiles_against_the_axis_maxima(seg):
    limits = {k: (-90.0, 90.0) for k in START}
    seg.check_limits(limits, {"detector_azimuth": 20.0}, {"detector_azimuth": 40.0})  # exactly at the maxima: fine
    with pytest.raises(ValueError, match=r"^fly segment: detector_azimuth end 50 deg is outside the soft limits \[-90, 45\] deg$"):
        seg.check_limits({**limits, "detector_azimuth": (-90.0, 45.0)})
    with pytest.raises(ValueError, match=r"light_zenith start 10 deg is outside the soft limits \[15, 90\]"):
        seg.check_limits({**limits, "light_zenith": (15.0, 90.0)})
    with pytest.raises(ValueError, match="no soft limits for joint 'light_azimuth'"):  # a held joint is checked too
        seg.check_limits({k: r for k, r in limits.items() if k != "light_azimuth"})
    with pytest.raises(ValueError, match="^fly segment: light_zenith velocity 5 exceeds the axis maximum 4$"):
        seg.check_limits(limits, {"light_zenith": 4.0})
    with pytest.raises(ValueError, match="detector_zenith acceleration 10 exceeds the axis maximum 9.5"):
        seg.check_limits(limits, None, {"detector_zenith": 9.5})


def test_json_round_trips_through_text(seg):
    back = FlySegment.from_json(json.loads(json.dumps(seg.to_json())))
    assert back == seg and back.duration_s == seg.duration_s
