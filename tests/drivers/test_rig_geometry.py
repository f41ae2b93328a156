"""The rig's declared geometry (drivers/rig_geometry.py): collision boxes in joint space and the
detector aperture's solid angle, against independent computations."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from drivers.rig_geometry import KINEMATICS_JOINTS, CollisionRule, Geometry

from ..numerics import EPS64

LOW_ARMS = CollisionRule("low arms", {"light_zenith": (60.0, 90.0), "detector_zenith": (60.0, 90.0)})


def joints(**kw):
    base = {"light_azimuth": 0.0, "light_zenith": 0.0, "detector_azimuth": 180.0, "detector_zenith": 0.0}
    return {**base, **kw}


def test_a_box_is_hit_only_when_every_listed_joint_is_inside_its_range_ends_included():
    assert LOW_ARMS.hits(joints(light_zenith=70.0, detector_zenith=60.0))
    assert LOW_ARMS.hits(joints(light_zenith=90.0, detector_zenith=90.0))
    assert not LOW_ARMS.hits(joints(light_zenith=70.0, detector_zenith=59.999))
    assert not LOW_ARMS.hits(joints(light_zenith=10.0, detector_zenith=70.0))


def test_arrays_of_joints_broadcast():
    zeniths = np.array([0.0, 65.0, 80.0, 95.0])
    got = LOW_ARMS.hits(joints(light_zenith=zeniths, detector_zenith=np.array([[70.0], [10.0]])))
    assert got.shape == (2, 4)
    assert got.tolist() == [[False, True, True, False], [False, False, False, False]]


@pytest.mark.parametrize("light, detector", [(-170.0, 170.0), (170.0, -170.0), (0.0, 180.0), (0.0, -180.0),
                                             (10.0, 10.0), (-400.0, 300.0), (90.0, -90.0)])
def test_delta_azimuth_is_wrapped_to_minus_180_exclusive_plus_180_inclusive(light, detector):
    delta = detector - light
    wrapped = delta - 360.0 * math.ceil((delta - 180.0) / 360.0)  # in (−180, 180], independently
    assert -180.0 < wrapped <= 180.0 and (wrapped - delta) % 360.0 == 0.0
    narrow = CollisionRule("arms side by side", {"delta_azimuth": (wrapped - 0.5, wrapped + 0.5)})
    assert narrow.hits(joints(light_azimuth=light, detector_azimuth=detector))
    beside = CollisionRule("elsewhere", {"delta_azimuth": (wrapped + 1.0, wrapped + 2.0)})
    assert not beside.hits(joints(light_azimuth=light, detector_azimuth=detector))


def test_a_rule_without_ranges_is_a_programming_error():
    with pytest.raises(AssertionError, match="collision rule 'empty' has no joint ranges"):
        CollisionRule("empty", {}).hits(joints())


@pytest.mark.parametrize("aperture_m, distance_m", [(0.005, 0.3), (0.6, 0.3), (0.02, 0.02), (1e-7, 0.3)])
def test_the_solid_angle_is_2_pi_one_minus_cos_alpha_without_cancellation(aperture_m, distance_m):
    g = Geometry(detector_aperture_m=aperture_m, detector_distance_m=distance_m)
    r, d = aperture_m / 2, distance_m
    assert g.detector_half_angle_rad == pytest.approx(math.atan(r / d), rel=4 * EPS64)
    # 1 − d/√(d² + r²) = r² / (√(d² + r²) · (√(d² + r²) + d)): the same cap, with no difference of near-equal terms
    s = math.hypot(d, r)
    exact = 2 * math.pi * r * r / (s * (s + d))
    assert g.detector_solid_angle_sr == pytest.approx(exact, rel=16 * EPS64)


def test_a_tiny_aperture_s_solid_angle_is_its_area_over_the_distance_squared():
    g = Geometry(detector_aperture_m=2e-6, detector_distance_m=0.5)
    assert g.detector_solid_angle_sr == pytest.approx(math.pi * 1e-12 / 0.25, rel=1e-10)  # the next term: (r/d)²


def test_the_defaults_and_the_two_kinematics_joints():
    g = Geometry()
    assert (g.light_distance_m, g.detector_distance_m, g.detector_aperture_m, g.min_separation_deg,
            g.max_zenith_deg, g.collisions) == (0.5, 0.3, 0.005, 5.0, 85.0, ())
    assert set(KINEMATICS_JOINTS) == {"two-arm", "rotating-sample"}
    assert all(len(set(j)) == 4 and {"light_zenith", "detector_azimuth", "detector_zenith"} <= set(j)
               for j in KINEMATICS_JOINTS.values())


def test_loading_it_imports_no_numpy():
    """gonio status and gonio move read a rig without numpy; a check of plain floats neither."""
    code = ("import sys; from drivers.rig_geometry import CollisionRule, Geometry; "
            "r = CollisionRule('b', {'light_zenith': (0.0, 10.0)}); assert r.hits({'light_zenith': 5.0}) is True; "
            "Geometry().detector_solid_angle_sr; print('numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
