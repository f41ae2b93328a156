"""The one check of a joint-space path against the soft limits and the collision boxes
(drivers.guard.path_blocked, path_point_reasons): what the guard checks a move's path with, and
the bench and the fly plan a fly segment's."""

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from drivers.guard import CollisionGuard, path_blocked, path_point_reasons
from drivers.kinematics import REASONS, CollisionRule
from drivers.rig import parse_rig
from simulator.bench import simulated_world
from simulator.devices import SimulatedAxisGroup

from .rig_examples import RIG

LOW = CollisionRule("both arms low", {"light_zenith": (30.0, 90.0), "detector_zenith": (30.0, 90.0)})
SIDE = CollisionRule("detector behind", {"detector_azimuth": (150.0, 170.0)})
JOINT_LIMITS, COLLISION = REASONS.index("joint-limits"), REASONS.index("collision")


def rig_with(*rules):
    rig = parse_rig(tomllib.loads(RIG), "rig.toml")  # zeniths 0 ... 85 deg, azimuths -170 ... 170 deg
    return replace(rig, geometry=replace(rig.geometry, collisions=rules))


def line(start, end, n=11):
    """A straight path from ``start`` to ``end`` (dicts of joints), ``n`` points."""
    s = np.linspace(0.0, 1.0, n)
    return {k: start[k] + (end[k] - start[k]) * s for k in start}


HOME = {"light_azimuth": 0.0, "light_zenith": 10.0, "detector_azimuth": 90.0, "detector_zenith": 70.0}


def test_a_clear_path_is_not_blocked():
    rig = rig_with(LOW, SIDE)
    path = line(HOME, {**HOME, "detector_azimuth": 140.0})
    assert path_blocked(rig, path) is None
    assert not path_point_reasons(rig, path).any()


def test_a_path_through_a_box_is_blocked_by_that_box_from_its_first_point_inside():
    rig = rig_with(SIDE, LOW)
    path = line(HOME, {**HOME, "light_zenith": 70.0, "detector_zenith": 10.0})  # passes (40, 40)
    block = path_blocked(rig, path)
    assert block is not None and (block.reason, block.rule, block.joint) == ("collision", LOW, None)
    inside = (path["light_zenith"] >= 30) & (path["detector_zenith"] >= 30)
    assert block.point == int(np.argmax(inside)) == 4
    np.testing.assert_array_equal(path_point_reasons(rig, path), np.where(inside, COLLISION, 0))
    assert path_point_reasons(rig, path).dtype == np.int8


def test_a_soft_limit_holds_along_the_path_with_a_hair_of_slack():
    rig = rig_with()
    beyond = {**HOME, "detector_zenith": 85.0 + 1e-6}
    block = path_blocked(rig, line(HOME, beyond))
    assert block is not None and (block.reason, block.joint, block.point) == ("joint-limits", "detector_zenith", 10)
    assert path_blocked(rig, line(HOME, {**HOME, "detector_zenith": 85.0 + 1e-10})) is None  # rounding onto the limit


def test_limits_are_named_before_boxes_and_a_point_outside_both_is_a_limit():
    rig = rig_with(LOW)
    path = {**{k: np.full(3, v) for k, v in HOME.items()}, "light_zenith": np.array([10.0, 40.0, 88.0]),
            "detector_zenith": np.array([70.0, 70.0, 70.0])}
    block = path_blocked(rig, path)
    assert block is not None and (block.reason, block.joint, block.point) == ("joint-limits", "light_zenith", 2)
    np.testing.assert_array_equal(path_point_reasons(rig, path), [0, COLLISION, JOINT_LIMITS])


def test_held_joints_broadcast():
    rig = rig_with(LOW)
    path = {**HOME, "light_zenith": np.array([10.0, 50.0])}  # floats for the joints that do not move
    np.testing.assert_array_equal(path_point_reasons(rig, path), [0, COLLISION])
    block = path_blocked(rig, path)
    assert block is not None and block.point == 1


def test_leaving_where_the_arms_are_is_allowed_only_when_asked():
    rig = rig_with(LOW, SIDE)
    inside = {**HOME, "light_zenith": 50.0, "detector_zenith": 50.0}
    out = line(inside, {**inside, "light_zenith": 10.0})
    assert path_blocked(rig, out, may_leave=True) is None
    block = path_blocked(rig, out)
    assert block is not None and block.rule == LOW and block.point == 0
    # out of one box into another: blocked by the other
    into_side = line(inside, {**inside, "light_zenith": 10.0, "detector_azimuth": 160.0})
    block = path_blocked(rig, into_side, may_leave=True)
    assert block is not None and block.rule == SIDE
    # beyond a soft limit at the start (a servo read back past it): back inside is allowed
    past = {**HOME, "detector_zenith": 85.5}
    assert path_blocked(rig, line(past, HOME), may_leave=True) is None
    assert path_blocked(rig, line(past, HOME)).joint == "detector_zenith"


def test_a_joint_the_rig_has_no_axis_for_is_named():
    with pytest.raises(ValueError, match="rig.toml: the path names joint 'sample_rotation', which the rig has no axis"):
        path_blocked(rig_with(), {**HOME, "sample_rotation": np.zeros(3)})
    with pytest.raises(ValueError, match="'sample_rotation'"):
        path_point_reasons(rig_with(), {**HOME, "sample_rotation": np.zeros(3)})


def test_the_guard_lets_the_arms_back_inside_their_limits():
    rig = rig_with(LOW)
    world = simulated_world(rig)
    guard = CollisionGuard(SimulatedAxisGroup(world), rig)
    guard.move({"detector_zenith": 20.0, "light_zenith": 10.0}, 60.0)
    world.joints["detector_zenith"] = 85.3  # read back past its limit (a crash, a slipped gear)
    moves = world.moves
    end = guard.move({"detector_zenith": 20.0}, 60.0)
    assert end["detector_zenith"] == 20.0 and world.moves - moves == 1
