"""Per-pixel directions with a pose calibration on a rig whose sample rotates.

The truth is built in the lab, with numpy rotation matrices and nothing of the code under
test: the turntable turns the stage by ρ about the lab's vertical (X_lab = Rz(ρ) X_stage);
the sample sits on the stage with a small tilt and offset (X_stage = Q X_s + t), which turn
with it; the light is fixed at the lab's azimuth 0 and tilts with light_zenith; the camera
rides the detector arm, its image x axis along the arm's zenith axis. The pose calibration
is that scene's camera seen from the sample, at the stage angle and arm position of the
pose image, which ``gonio calibrate pose --detector-phi/--detector-theta`` records as the
configuration (φo, θo) in the sample's frame. Processing's code path
(:func:`acquisition.reduction.reduce_pixels.pose_mount` and :func:`~acquisition.reduction.reduce_pixels.capture_geometry`,
which :func:`~acquisition.reduction.reduce_pixels.load_pixel_samples` calls for every capture) must give
every pixel the directions the truth gives it, at every stage angle.
"""

import tomllib

import numpy as np
import pytest

from acquisition.reduction.reduce_pixels import capture_geometry, pose_mount
from calibration.board import BoardSpec
from calibration.pose import SamplePose, load_pose, save_pose
from drivers.kinematics import detector_arm_azimuth_deg, detector_camera, joints_to_angles, wrap_deg
from drivers.rig import parse_rig
from simulator.render import look_at

from ..numerics import EPS64, assert_within

TURNTABLE = """
[rig]
name = "turntable"
kinematics = "rotating-sample"
[bus.main]
driver = "simulated"
[axes.sample_rotation]
bus = "main"
id = 1
model = "XM430-W350"
min_deg = -180.0
max_deg = 180.0
max_velocity_deg_s = 60.0
max_acceleration_deg_s2 = 120.0
[axes.light_zenith]
bus = "main"
id = 2
model = "XM430-W350"
min_deg = -85.0
max_deg = 85.0
max_velocity_deg_s = 45.0
max_acceleration_deg_s2 = 90.0
[axes.detector_azimuth]
bus = "main"
id = 3
model = "XM430-W350"
min_deg = -180.0
max_deg = 180.0
max_velocity_deg_s = 60.0
max_acceleration_deg_s2 = 120.0
[axes.detector_zenith]
bus = "main"
id = 4
model = "XM430-W350"
min_deg = -85.0
max_deg = 85.0
max_velocity_deg_s = 45.0
max_acceleration_deg_s2 = 90.0
[detector]
driver = "simulated-camera"
width = 64
height = 48
[light]
driver = "simulated"
[geometry]
light_distance_m = 0.6
detector_distance_m = 0.25
detector_aperture_m = 0.004
"""

WIDTH, HEIGHT, FOCAL_PX = 64, 48, 300.0  # a wide view: the sample and beyond
K = np.array([[FOCAL_PX, 0.0, (WIDTH - 1) / 2], [0.0, FOCAL_PX, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
V_PX, U_PX = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)


def rx(deg):
    a = np.radians(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])


def ry(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


def rz(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


#: The sample on the stage: tilted by 1.5° and 1° about x and y, turned 2° about its normal,
#: off the axis by a millimetre or so.
Q = rx(1.5) @ ry(-1.0) @ rz(2.0)
T_M = np.array([0.8e-3, -1.1e-3, 0.4e-3])


class Lab:
    """The scene at one stage angle and arm position, in the lab (see the module notes)."""

    def __init__(self, rig, sample_rotation, light_zenith, detector_azimuth, detector_zenith):
        g = rig.geometry
        self.joints = {"sample_rotation": sample_rotation, "light_zenith": light_zenith,
                       "detector_azimuth": detector_azimuth, "detector_zenith": detector_zenith}
        a, z = np.radians(detector_azimuth), np.radians(detector_zenith)
        cam = g.detector_distance_m * np.array([np.sin(z) * np.cos(a), np.sin(z) * np.sin(a), np.cos(z)])
        x = np.array([-np.sin(a), np.cos(a), 0.0])  # the arm's zenith axis
        f = -cam / np.linalg.norm(cam)
        r_lab = np.stack([x, np.cross(f, x), f])
        lz = np.radians(light_zenith)
        light = g.light_distance_m * np.array([np.sin(lz), 0.0, np.cos(lz)])  # the lab's azimuth 0
        m, t = rz(sample_rotation) @ Q, rz(sample_rotation) @ T_M  # X_lab = M X_s + t
        self.r_lab, self.c_lab = r_lab, cam
        # x_c = R_lab (X_lab − C_lab) = R_lab M (X_s − Mᵀ (C_lab − t))
        self.rotation, self.position_m = r_lab @ m, m.T @ (cam - t)
        self.light_m = m.T @ (light - t)

    def pixels(self):
        """Per pixel: ωo, ωi, the point on the sample plane, from the pinhole's rays."""
        rays_c = np.stack([(U_PX - K[0, 2]) / K[0, 0], (V_PX - K[1, 2]) / K[1, 1], np.ones_like(U_PX)], axis=-1)
        rays_c /= np.linalg.norm(rays_c, axis=-1, keepdims=True)
        rays = rays_c @ self.rotation  # Rᵀ d, sample frame
        down = rays[..., 2] < 0
        s = -self.position_m[2] / np.where(down, rays[..., 2], -1.0)
        p = self.position_m + s[..., None] * rays
        p[..., 2] = 0.0
        to_light = self.light_m - p
        wi = to_light / np.linalg.norm(to_light, axis=-1, keepdims=True)
        nan = np.where(down[..., None], 1.0, np.nan)
        return -rays * nan, wi * nan, p * nan, s


def pose_at(rig, sample_rotation, detector_azimuth, detector_zenith, tmp_path):
    """The pose calibration from an image taken with the stage and the arm there, as
    ``gonio calibrate pose --detector-phi --detector-theta`` writes it (and processing reads it)."""
    lab = Lab(rig, sample_rotation, 0.0, detector_azimuth, detector_zenith)
    phi_o = float(wrap_deg(detector_azimuth - sample_rotation))  # the sample's frame, as journalled
    pose = SamplePose(lab.rotation, lab.position_m, np.zeros(3), np.zeros(3), 0.1, 24, (WIDTH, HEIGHT), None,
                      BoardSpec(7, 5, 0.03, 0.022), detector_deg=(phi_o, float(detector_zenith)))
    back = load_pose(save_pose(pose, tmp_path / "pose.toml").path)
    assert back.detector_deg == (phi_o, detector_zenith)
    return back


@pytest.fixture(scope="module")
def rig():
    return parse_rig(tomllib.loads(TURNTABLE), "turntable.toml")


#: Capture positions (sample_rotation, light_zenith, detector_azimuth, detector_zenith): three
#: stage angles; an arm through the pole (a negative zenith joint: the image upside down) and
#: one on the normal (its roll set by the arm's azimuth, turned with the stage).
CAPTURES = [(0.0, 30.0, 150.0, 40.0), (0.0, -45.0, 20.0, -25.0), (75.0, 20.0, -160.0, 35.0),
            (75.0, 50.0, 110.0, 0.0), (-140.0, 35.0, 60.0, 55.0), (-140.0, -20.0, -30.0, -50.0)]


@pytest.mark.parametrize("pose_position", [(30.0, 0.0, 0.0), (-50.0, 100.0, 25.0), (120.0, -70.0, 0.0)],
                         ids=["on-the-normal-stage-30", "off-the-normal-stage-minus-50", "on-the-normal-stage-120-arm-minus-70"])
def test_pose_corrected_directions_on_a_rotating_sample_rig(rig, pose_position, tmp_path):
    pose = pose_at(rig, *pose_position, tmp_path)
    mount = pose_mount(pose, rig.geometry)
    # the mount is the sample's own on the stage, whatever the stage angle of the pose image
    assert_within(mount.rotation, Q, 32 * EPS64, "mount rotation")
    assert_within(mount.translation_m, T_M, 32 * EPS64 * rig.geometry.detector_distance_m, "mount offset")
    rotations = set()
    for joints in CAPTURES:
        lab = Lab(rig, *joints)
        if joints[3] > 0:  # the truth's camera is the renderer's off the normal (the simulator's convention)
            assert_within(lab.r_lab, look_at(lab.c_lab).rotation, 8 * EPS64, "camera mount")
        config = tuple(float(v) for v in joints_to_angles(rig.kinematics, lab.joints))
        arm = detector_arm_azimuth_deg(rig.kinematics, lab.joints)
        geo, _ = capture_geometry(K, np.zeros(5), rig.geometry, config, U_PX, V_PX, mount=mount, arm_azimuth_deg=arm)
        wo, wi, p, s = lab.pixels()
        assert np.array_equal(geo.mask, np.isfinite(wo[..., 0])) and geo.mask.mean() > 0.9
        # float64 all through: a few products of rotations and normalizations (≤ 64 ulp on
        # unit vectors); the point on the plane scales that by the ray's length s, and ωi by
        # the point's error over the distance to the light
        what = f"capture at {joints}"
        assert_within(geo.wo, wo, 64 * EPS64, f"ωo, {what}")
        point_atol = 64 * EPS64 * (np.abs(s) + np.linalg.norm(lab.position_m))[..., None]
        assert_within(geo.point_m, p, point_atol, f"point, {what}")
        to_light = np.linalg.norm(lab.light_m - np.nan_to_num(p), axis=-1)[..., None]
        assert_within(geo.wi, wi, 64 * EPS64 + 2 * point_atol / to_light, f"ωi, {what}")
        rotations.add(joints[0])
        # and the correction matters here: without the pose the directions are off by the tilt
        nominal, _ = capture_geometry(K, np.zeros(5), rig.geometry, config, U_PX, V_PX, arm_azimuth_deg=arm)
        off = np.degrees(np.arccos(np.clip(np.sum(nominal.wo * wo, axis=-1), -1.0, 1.0)))
        assert np.nanmax(off) > 1.0
    assert len(rotations) >= 2


def test_on_the_normal_the_arm_azimuth_sets_the_roll():
    """Off the normal the detector camera is the renderer's look_at (up = the normal); on it,
    look_at falls back to a roll that is an arm at azimuth −90°, whatever the arm's azimuth;
    the camera on the arm turns with the arm (and with the sample on a turntable) instead."""
    d = 0.25
    for phi in (-120.0, 0.0, 37.0, 180.0):
        r, c = detector_camera(phi, 30.0, d)
        assert_within(r, look_at(c).rotation, 8 * EPS64, f"off the normal at {phi}")
        r0, c0 = detector_camera(phi, 0.0, d)
        # the image turned by the arm's azimuth about the optical axis (the normal)
        assert_within(r0, look_at(c0).rotation @ rz(-(phi + 90.0)), 8 * EPS64, f"on the normal at {phi}")
    # through the pole: the same direction from the other side, the image upside down
    r, _ = detector_camera(30.0, 20.0, d, arm_azimuth_deg=30.0 - 180.0)
    r_direct, _ = detector_camera(30.0, 20.0, d)
    assert_within(r @ r_direct.T, rz(180.0), 8 * EPS64, "through the pole")


def test_a_simulated_turntable_camera_campaign_of_a_tilted_sample_reduces_with_its_pose(tmp_path, monkeypatch):
    """End to end on the simulated turntable: the simulator's camera rides the arm as the
    truth above does (most captures here swing the detector through the pole), the sample is
    tilted on the stage, and the pose found on the normal gives the BRDF at each pixel's own
    directions."""
    from acquisition.campaign import parse_campaign
    from acquisition.reduction.reduce_pixels import load_pixel_samples
    from acquisition.run.journal import Journal
    from acquisition.run.staged import run_campaign
    from drivers.kinematics import directions
    from processing.models import CookTorrance

    from .test_camera_campaign import GRID_CAMPAIGN, _tilted_sample, _true_pose

    sample = '\n[sample]\nmodel = "CookTorrance"\nkd = 0.3\nks = 0.4\nroughness = 0.3\nior = 1.5\nseed = 5\n'
    rig = parse_rig(tomllib.loads(TURNTABLE + sample), "turntable.toml")
    campaign = parse_campaign(tomllib.loads(GRID_CAMPAIGN), "c.toml", GRID_CAMPAIGN)
    q = rx(3.0) @ ry(-2.0)
    with monkeypatch.context() as m:
        _tilted_sample(m, q)
        run_campaign(campaign, rig, tmp_path / "f", simulate=True)
    with Journal.open(tmp_path / "f") as j:
        rows = [r for r in j.rows() if r.kind != "dark"]
    assert len({r.joints["sample_rotation"] for r in rows}) >= 2
    assert any(r.joints["detector_zenith"] < 0 for r in rows) and any(r.joints["detector_zenith"] > 0 for r in rows)
    model = CookTorrance(0.3, 0.4, 0.3, 1.5)

    def error(s):
        return np.abs(s.f_r / model.eval(directions(s.phi_i, s.theta_i), directions(s.phi_o, s.theta_o)) - 1)

    nominal = load_pixel_samples(tmp_path / "f", stride=2)
    posed = load_pixel_samples(tmp_path / "f", stride=2, pose=_true_pose(rig, q))
    assert len(posed.f_r) == len(nominal.f_r) > 0
    # as close as the two-arm per-pixel tests (1 %), and the tilt left uncorrected is worse
    assert np.median(error(posed)) < 0.01 < np.median(error(nominal))
