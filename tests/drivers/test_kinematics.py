import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.kinematics import (
    COLLISION,
    FEASIBLE,
    JOINT_LIMITS,
    MAX_ZENITH,
    OCCLUSION,
    CollisionRule,
    Geometry,
    classify,
    joints_to_angles,
    separation_deg,
    solve_joints,
    wrap_deg,
)

LIMITS = {
    "two-arm": {"light_azimuth": (-170, 170), "light_zenith": (-85, 85), "detector_azimuth": (-170, 170), "detector_zenith": (0, 85)},
    "rotating-sample": {"sample_rotation": (-180, 180), "light_zenith": (0, 85), "detector_azimuth": (-175, 175),
                        "detector_zenith": (-85, 85)},
}
# limits that reach every direction within 85° zenith (the flipping arms cover ±180°)
REACH_ALL = {
    "two-arm": dict(LIMITS["two-arm"], detector_zenith=(-85, 85)),
    "rotating-sample": LIMITS["rotating-sample"],
}
angle = st.floats(-180, 180)
zenith = st.floats(0.5, 84.5)


@pytest.mark.parametrize("kin", REACH_ALL)
@given(phi_i=angle, theta_i=zenith, phi_o=angle, theta_o=zenith)
def test_inverse_then_forward_is_identity(kin, phi_i, theta_i, phi_o, theta_o):
    joints, ok = solve_joints(kin, phi_i, theta_i, phi_o, theta_o, REACH_ALL[kin])
    assert ok
    for j, (lo, hi) in REACH_ALL[kin].items():
        assert lo - 1e-9 <= joints[j] <= hi + 1e-9
    back = joints_to_angles(kin, joints)
    assert np.cos(np.radians(back[0] - phi_i)) == pytest.approx(1.0, abs=1e-12)
    assert back[1] == pytest.approx(theta_i) and back[3] == pytest.approx(theta_o)
    assert np.cos(np.radians(back[2] - phi_o)) == pytest.approx(1.0, abs=1e-12)


def test_two_arm_mapping_is_direct_and_flips_through_the_pole():
    j = {"light_azimuth": 30.0, "light_zenith": 40.0, "detector_azimuth": -150.0, "detector_zenith": 20.0}
    assert tuple(float(v) for v in joints_to_angles("two-arm", j)) == (30.0, 40.0, -150.0, 20.0)
    j["light_zenith"] = -40.0
    assert float(joints_to_angles("two-arm", j)[0]) == -150.0
    # φi = 175° is outside ±170 at zenith +θ: the solver swings the arm through the pole
    joints, ok = solve_joints("two-arm", 175.0, 30.0, 0.0, 30.0, LIMITS["two-arm"])
    assert ok and joints["light_zenith"] == -30.0 and joints["light_azimuth"] == pytest.approx(-5.0)
    # the detector arm cannot flip (its zenith limit starts at 0): φo = 175° is unreachable
    _, ok = solve_joints("two-arm", 0.0, 30.0, 175.0, 30.0, LIMITS["two-arm"])
    assert not ok


def test_rotating_sample_mapping():
    j = {"sample_rotation": 30.0, "light_zenith": 45.0, "detector_azimuth": 210.0 - 360.0, "detector_zenith": 10.0}
    phi_i, theta_i, phi_o, theta_o = (float(v) for v in joints_to_angles("rotating-sample", j))
    assert (phi_i, theta_i, theta_o) == (-30.0, 45.0, 10.0)
    assert phi_o == pytest.approx(180.0)  # 210 − 30


def test_preferred_solution_is_the_nearest():
    lim = {"light_azimuth": (-400, 400), "light_zenith": (0, 85), "detector_azimuth": (-400, 400), "detector_zenith": (0, 85)}
    joints, _ = solve_joints("two-arm", 10.0, 30.0, 0.0, 30.0, lim, prefer={"light_azimuth": 350.0})
    assert joints["light_azimuth"] == 370.0


def test_classify_reasons():
    geo = Geometry(min_separation_deg=5.0, max_zenith_deg=80.0,
                   collisions=(CollisionRule("low arms", {"light_zenith": (60, 90), "detector_zenith": (60, 90)}),))
    phi_i = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    theta_i = np.array([30.0, 82.0, 30.0, 30.0, 70.0])
    phi_o = np.array([180.0, 180.0, 0.0, 175.0, 180.0])
    theta_o = np.array([30.0, 30.0, 32.0, 30.0, 70.0])
    reason, joints = classify("two-arm", geo, LIMITS["two-arm"], phi_i, theta_i, phi_o, theta_o)
    # 180° is outside ±170 for the non-flipping detector arm, 175° too
    assert list(reason) == [JOINT_LIMITS, MAX_ZENITH, OCCLUSION, JOINT_LIMITS, JOINT_LIMITS]
    lim = dict(LIMITS["two-arm"], detector_azimuth=(-180, 180))
    reason, _ = classify("two-arm", geo, lim, phi_i, theta_i, phi_o, theta_o)
    assert list(reason) == [FEASIBLE, MAX_ZENITH, OCCLUSION, FEASIBLE, COLLISION]


def test_separation_is_exact_near_zero_and_geometry_solid_angle():
    assert separation_deg(0, 30, 0, 30 + 1e-7) == pytest.approx(1e-7, rel=1e-6)
    assert separation_deg(0, 45, 180, 45) == pytest.approx(90.0)
    g = Geometry(detector_distance_m=0.3, detector_aperture_m=0.006)
    assert g.detector_solid_angle_sr == pytest.approx(np.pi * 0.003**2 / 0.3**2, rel=1e-4)


def test_wrap():
    assert list(wrap_deg([180.0, -180.0, 190.0, 540.0, 0.0])) == [180.0, 180.0, -170.0, 180.0, 0.0]


def test_a_colliding_solution_does_not_hide_a_clear_one():
    # the nearest solution for detector (180°, 45°) with a flipping detector zenith is
    # azimuth 0 / zenith −45 — inside this box; azimuth 180 / zenith +45 is clear
    lim = {"light_azimuth": (-180, 180), "light_zenith": (0, 85), "detector_azimuth": (-180, 180), "detector_zenith": (-85, 85)}
    box = CollisionRule("detector through the pole", {"detector_zenith": (-90, -1)})
    geo = Geometry(collisions=(box,))
    reason, joints = classify("two-arm", geo, lim, 0.0, 30.0, 180.0, 45.0, prefer={"detector_azimuth": 0.0})
    assert reason == FEASIBLE and joints["detector_zenith"] == 45.0 and abs(joints["detector_azimuth"]) == 180.0
    # and where every solution collides, the reason is collision
    everywhere = CollisionRule("no low detector", {"detector_zenith": (-90, -40)})
    lim2 = dict(lim, detector_zenith=(-85, 35))
    reason, _ = classify("two-arm", Geometry(collisions=(everywhere,)), lim2, 0.0, 30.0, 180.0, 45.0)
    assert reason == COLLISION
